"""Bounded work (issue 14, item 2): limits refused before any work starts, each
naming the field, the value and the limit (and how to raise it), and the integrator
watchdog that stops a flight gone wrong instead of running for hours."""

import math

import numpy as np
import numpy.lib.format as npy_format
import pytest

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io import work_limits as limits
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.io.work_limits import LimitError
from drake_quad.reference.paths import load_path
from drake_quad.simulation.closed_loop import build_closed_loop
from drake_quad.simulation.scenario import ControllerSpec, PathSpec, Scenario


def test_a_flight_of_a_billion_seconds_is_refused_before_it_starts():
    with pytest.raises(LimitError, match=r"^duration: 1e\+09 s at dt = 0\.1 s is 10,000,000,001 control ticks, "
                                         r"beyond the limit of 1,000,000 ticks .*DRAKE_QUAD_MAX_TICKS"):
        build_closed_loop(Scenario(duration=1e9))


def test_a_limit_can_be_raised_or_lowered_with_its_environment_variable(monkeypatch):
    monkeypatch.setenv("DRAKE_QUAD_MAX_TICKS", "50")
    with pytest.raises(LimitError, match=r"101 control ticks, beyond the limit of 50 ticks"):
        build_closed_loop(Scenario())
    monkeypatch.setenv("DRAKE_QUAD_MAX_TICKS", "101")
    build_closed_loop(Scenario())
    monkeypatch.setenv("DRAKE_QUAD_MAX_TICKS", "lots")
    with pytest.raises(LimitError, match=r"^DRAKE_QUAD_MAX_TICKS: must be a number, got 'lots'"):
        build_closed_loop(Scenario())


def test_the_mpc_memory_is_estimated_from_the_problem_size_and_refused_before_allocating():
    # Upper bounds within 2× of the measured peaks: DAQP's condensed QP is dense in the N·m
    # inputs (N = 200: 151 MiB); the sparse back ends grow linearly (a flight with Clarabel
    # at N = 1000: 231 MB over the baseline).
    assert 151 * 1024**2 <= limits.mpc_memory_estimate(200, "daqp") <= 2 * 151 * 1024**2
    assert 231e6 <= limits.mpc_memory_estimate(1000, "clarabel") <= 2 * 231e6
    # DAQP itself stops at N = 100 (MpcConfig); the memory limit guards the sparse back ends,
    # here lowered to 100 MB so that a real horizon reaches it.
    with pytest.raises(ValueError, match=r"^solver: 'daqp' solves the condensed QP"):
        dq.MpcConfig(horizon=1000, terminal="cost", solver="daqp")


def test_a_program_beyond_the_memory_limit_is_refused_before_allocating(monkeypatch):
    monkeypatch.setenv("DRAKE_QUAD_MAX_MEMORY_BYTES", str(100 * 1000**2))
    with pytest.raises(LimitError, match=r"^horizon: 1000 steps with solver 'osqp' need an estimated .* beyond the "
                                         r"limit of"):
        dq.MpcController(dq.hover_linear_model(dt=0.1), dq.MpcConfig(horizon=1000, terminal="cost", solver="osqp"))
    with pytest.raises(LimitError, match=r"^horizon: an estimated .* \(the MPC program \(osqp, N = 1000\)"):
        build_closed_loop(Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=1000, terminal="cost",
                                                                             solver="osqp"))))


def test_the_logs_count_towards_the_memory_limit(monkeypatch):
    monkeypatch.setenv("DRAKE_QUAD_MAX_MEMORY_BYTES", str(10 * 1024**2))
    with pytest.raises(LimitError, match=r"^duration: an estimated .* the logs of 10,001 ticks"):
        build_closed_loop(Scenario(duration=1000.0,
                                   controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))


def _npy_with_header(path, shape, data_bytes):
    with open(path, "wb") as f:
        npy_format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": shape})
        f.write(b"\0" * data_bytes)
    return path


def test_a_npy_header_claiming_a_huge_array_allocates_nothing(tmp_path):
    liar = _npy_with_header(tmp_path / "liar.npy", (10**12, 3), 72)
    with pytest.raises(LimitError, match=r"liar\.npy': 1,000,000,000,000 waypoints \(shape \(1000000000000, 3\)\), "
                                         r"beyond the limit of 100,000 waypoints"):
        load_path(liar)
    short = _npy_with_header(tmp_path / "short.npy", (40, 3), 24)
    with pytest.raises(ValueError, match=r"header claims a 40×3 float64 array \(960 B\) but the file holds 24 B"):
        load_path(short)


def test_too_many_waypoints_are_refused_while_reading(tmp_path, monkeypatch):
    monkeypatch.setenv("DRAKE_QUAD_MAX_WAYPOINTS", "10")
    csv = tmp_path / "many.csv"
    csv.write_text("x,y,z\n" + "".join(f"{i},0,0\n" for i in range(1000)))
    with pytest.raises(LimitError, match=r"many\.csv': more than 10 waypoints \(line 12\), beyond the limit of 10"):
        load_path(csv)
    np.save(tmp_path / "many.npy", np.zeros((11, 3)))
    with pytest.raises(LimitError, match=r"11 waypoints"):
        load_path(tmp_path / "many.npy")
    monkeypatch.setenv("DRAKE_QUAD_MAX_PATH_FILE_BYTES", "100")
    with pytest.raises(LimitError, match=r"many\.csv': .* beyond the limit of 100 B \(size of a waypoint file\)"):
        load_path(csv)


def test_a_waypoint_or_target_beyond_the_coordinate_limit_is_refused(tmp_path):
    np.save(tmp_path / "far.npy", np.array([[0.0, 0, 0], [1e300, 0, 0], [1, 1, 1]]))
    with pytest.raises(LimitError, match=r"a coordinate of 1e\+300 m \(waypoint 1\), beyond the limit of 1e\+06 m"):
        dq.simulate(Scenario(path=PathSpec(shape="file", file=str(tmp_path / "far.npy"))))
    with pytest.raises(LimitError, match=r"^target: a coordinate of 1e\+300 m"):
        Scenario(target=(1e300, 0.0, 0.0))


def test_extreme_path_limits_are_messages_not_crashes():
    with pytest.raises(LimitError,
                       match=r"^path\.v_max: a path of 62 m at v_max = 1e-20 m/s takes at least 6\.2e\+21 s"):
        build_closed_loop(Scenario(path=PathSpec(shape="zigzag", v_max=1e-20)))
    with pytest.raises(ValueError,
                       match=r"^path: a_max: at 1e\+20 m/s² the 1 m segment to waypoint 1 takes 2e-10 s"):
        build_closed_loop(Scenario(path=PathSpec(shape="zigzag", a_max=1e20, profile="bang_bang")))


def test_yaml_size_depth_and_node_count_are_bounded(monkeypatch):
    huge_list = "target: [" + "0, " * 400_000 + "0]\n"  # 1.2 MB (the 10-million-item list took 4.2 GB)
    with pytest.raises(LimitError, match=r"^<yaml string>: 1\.1\d MiB, beyond the limit of 1 MiB"):
        Scenario.loads(huge_list)
    with pytest.raises(LimitError, match=r"line 1: nesting deeper than 32 levels"):
        Scenario.loads("target: " + "[" * 100 + "]" * 100 + "\n")
    laughs = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 10)}]\n" for i in range(8))
    with pytest.raises(LimitError, match=r"more than 100,000 values \(aliases expanded\)"):
        Scenario.loads(laughs)
    monkeypatch.setenv("DRAKE_QUAD_MAX_YAML_BYTES", "10")
    with pytest.raises(ConfigError, match=r"^<yaml string>: 13 B, beyond the limit of 10 B"):
        Scenario.loads("duration: 5.0")


# -- the watchdog ----------------------------------------------------------------------------

def test_a_tumbling_vehicle_is_stopped_at_once():
    r = dq.simulate(Scenario(initial_state=(0, 0, 0, 0, 0, 0, 0, 0, 0, 30, 30, 30)))
    assert r.metrics["verdict"] == "failed" and r.metrics["reasons"][0]["code"] == "tumbled"
    assert r.metrics["watchdog"]["time"] < 0.3 and r.num_ticks <= 3
    assert r.state.shape == (r.num_ticks, 12) and r.u.shape == (r.num_ticks, 4)


def test_lqr_to_a_far_target_is_stopped_instead_of_running_for_minutes():
    # Before the watchdog: > 400 s of wall time for this 10 s flight (4000 steps per tick).
    r = dq.simulate(Scenario(target=(1000.0, 0.0, 0.0), controller=ControllerSpec(kind="lqr")))
    assert r.metrics["verdict"] == "failed"
    assert r.metrics["watchdog"]["code"] == "body_rate_runaway" and r.metrics["watchdog"]["time"] < 0.1


def test_the_integrator_watchdog_counts_steps_per_tick(monkeypatch):
    monkeypatch.setenv("DRAKE_QUAD_MAX_STEPS_PER_TICK", "1")  # an ordinary tick takes a few
    r = dq.simulate(Scenario(duration=2.0))
    assert r.metrics["watchdog"]["code"] == "integrator_stalled"
    assert "integrator steps within one control tick (limit 1; DRAKE_QUAD_MAX_STEPS_PER_TICK" in \
        r.metrics["reasons"][0]["text"]
    assert r.metrics["verdict"] == "failed" and r.num_ticks < 21


def test_a_runaway_vehicle_is_stopped_at_the_scene_scale(monkeypatch):
    monkeypatch.setenv("DRAKE_QUAD_RUNAWAY_FACTOR", "0.5")
    monkeypatch.setenv("DRAKE_QUAD_RUNAWAY_MIN_DISTANCE", "0.5")
    r = dq.simulate(Scenario())  # flies 1.73 m: beyond 0.5 × 1.73 m
    assert r.metrics["watchdog"]["code"] == "position_runaway"
    position = r.state[-1, :3]
    assert np.linalg.norm(position) < 0.5 * math.sqrt(3) + 0.1


def test_normal_flights_are_never_stopped():
    r = dq.simulate(Scenario(path=PathSpec(shape="helix"), duration=20.0,
                             controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost", beta=4.0))))
    assert "watchdog" not in r.metrics and r.num_ticks == 201

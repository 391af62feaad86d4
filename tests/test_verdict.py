"""A verdict on every flight (issue 14, item 3): ok / degraded / failed with reasons,
labelled expected-by-design counts, the Lyapunov check only where it means something,
and ``drake-quad fly``'s verdict line, warning and exit code 3."""

import dataclasses
import json
import math

import numpy as np
import pytest

import drake_quad as dq
from drake_quad.cli import FLIGHT_FAILED, main
from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation import verdict as vd
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, Scenario


@pytest.fixture(scope="module")
def readme_flight():
    """The README's own example: N = 5 with terminal cost and set (the set is out of
    reach for the first 8 ticks with the defaults' ZOH model and force observer; 10 under
    preset paper)."""
    return dq.simulate(Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set"))))


@pytest.fixture(scope="module")
def default_flight():
    """The paper's point-to-point run (preset paper: its verdict's numbers are the paper's loop's)."""
    return dq.simulate(Scenario(preset="paper"))


def codes(result):
    return vd.reason_codes(result.metrics)


def test_every_flight_gets_a_verdict_in_its_metrics(default_flight):
    m = default_flight.metrics
    assert m["verdict"] in vd.VERDICTS
    assert m["verdict"] == "ok" and m["reasons"] == []
    json.dumps(m)  # plain JSON: the campaign puts it in a table row


def test_the_readme_example_is_ok_and_its_fallbacks_are_labelled_expected(readme_flight):
    m = readme_flight.metrics
    assert m["fallback_count"] == 8
    assert m["verdict"] == "ok", m["reasons"]
    note = [n for n in m["notes"] if n["code"] == "terminal_set_out_of_reach"]
    assert len(note) == 1 and "clipped-LQR fallback: 8 ticks" in note[0]["text"]
    assert 8 / 101 < vd.FALLBACK_SHARE_LIMIT


def test_divergence_at_a_long_control_period_fails():
    r = dq.simulate(Scenario(preset="paper", dt=0.5, duration=10.0))
    assert r.metrics["final_error"] > 3.0  # 3.1 m from 1.7 m: it moved away
    assert r.metrics["verdict"] == "failed"
    assert codes(r)[0] == "diverged"


def test_a_flight_mostly_on_the_fallback_is_degraded():
    r = dq.simulate(Scenario(preset="paper", dt=0.02, duration=10.0))
    share = r.metrics["fallback_count"] / r.metrics["num_ticks"]
    assert share == pytest.approx(92 / 501)
    assert r.metrics["verdict"] == "degraded"
    assert codes(r) == ["fallback_share"]
    # Still labelled: it is the same out-of-reach terminal set, for 1.84 s.
    assert any(n["code"] == "terminal_set_out_of_reach" for n in r.metrics["notes"])


def test_a_vehicle_that_never_moves_is_not_ok():
    r = dq.simulate(Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=1, terminal="none"))))
    assert r.metrics["final_error"] == pytest.approx(math.sqrt(3), rel=1e-6)
    assert r.metrics["verdict"] == "degraded"
    assert codes(r) == ["no_progress"]


def test_a_short_flight_that_has_not_arrived_yet_is_degraded_not_failed():
    r = dq.simulate(Scenario(duration=2.0))
    assert r.metrics["verdict"] == "degraded"
    assert codes(r) == ["target_not_reached"]


def _with(result, **arrays):
    r = dataclasses.replace(result, **arrays)
    r.metrics = dict(result.metrics)
    return r


def test_tumbling_and_non_finite_states_fail(default_flight):
    state = default_flight.state.copy()
    state[40:, 7] = np.linspace(0.5, 2.0, len(state) - 40)  # pitch through 90°
    first = default_flight.t[np.argmax(state[:, 7] >= math.pi / 2)]
    v = vd.judge(_with(default_flight, state=state))
    assert v.verdict == "failed" and v.reasons[0].code == "tumbled"
    assert f"t = {first:.2f} s" in v.reasons[0].text
    state = default_flight.state.copy()
    state[50:, 0] = np.nan
    v = vd.judge(_with(default_flight, state=state))
    assert v.verdict == "failed" and [r.code for r in v.reasons] == ["non_finite_state"]


def test_the_watchdog_record_makes_the_verdict_failed(default_flight):
    stop = {"code": "integrator_stalled", "text": "1200 integrator steps in one tick", "time": 3.2}
    v = vd.judge(default_flight, stop=stop)
    assert v.verdict == "failed" and v.reasons[0].code == "integrator_stalled"


def test_angle_bounds_overshoot_is_a_note_until_the_tolerance(default_flight):
    metrics = dict(default_flight.metrics, max_angle_violation=0.0105)
    v = vd.judge(default_flight, metrics=metrics)
    assert v.verdict == "ok" and [n.code for n in v.notes] == ["angle_bound_overshoot"]
    metrics["max_angle_violation"] = 1.5 * vd.ANGLE_TOLERANCE
    v = vd.judge(default_flight, metrics=metrics)
    assert v.verdict == "degraded" and [r.code for r in v.reasons] == ["left_angle_bounds"]


def test_fallbacks_that_are_not_an_initial_out_of_reach_run_are_counted_as_such(default_flight):
    fallback = default_flight.fallback.copy()
    status = default_flight.status.copy()
    fallback[30:50] = Fallback.CLIPPED_LQR
    status[30:50] = MpcStatus.SOLVER_FAILED
    v = vd.judge(_with(default_flight, fallback=fallback, status=status))
    assert v.verdict == "degraded" and [r.code for r in v.reasons] == ["fallback_share"]
    assert [n.code for n in v.notes] == ["fallback_ticks"] and "20 solver failures" in v.notes[0].text


def test_the_offset_case_is_judged_on_the_measured_output():
    """With the paper's output model the true position settles at y_ref − d, 0.5 m from
    y_ref: that is the design, not a missed target."""
    r = dq.simulate(Scenario(preset="paper", disturbance=DisturbanceSpec(output_offset=(0.0, 0.5, 0.0)),
                             controller=ControllerSpec(mpc=MpcConfig(terminal="cost", beta=4.0)), duration=20.0))
    assert r.metrics["final_error"] == pytest.approx(0.5, abs=1e-3)
    assert r.metrics["verdict"] == "ok", r.metrics["reasons"]


def test_lyapunov_is_checked_only_where_it_is_meaningful():
    # The paper's loop: the output observer's target settles (the force observer's keeps moving).
    lyap = dq.simulate(Scenario(preset="paper")).metrics["lyapunov"]
    # Nonlinear plant: the exact decrease fails at most ticks (the plant is not the model),
    # but V* still falls by more than 90 % of the stage cost at every tick.
    assert lyap["checked"] == 100 and lyap["violations"] > 50
    assert 0.9 < lyap["min_decrease_ratio"] < 1.0
    linear = dq.simulate(Scenario(preset="paper", plant="linear"))
    assert linear.metrics["lyapunov"]["violations"] == 0
    assert linear.metrics["lyapunov"]["min_decrease_ratio"] == pytest.approx(1.0, abs=1e-5)
    noisy = dq.simulate(Scenario(preset="paper", noise_std=0.01, duration=2.0))
    assert "measurement noise" in noisy.metrics["lyapunov"]["skipped"]
    path = dq.simulate(Scenario(preset="paper", path=PathSpec(shape="zigzag", v_max=3.0, a_max=3.0), duration=3.0,
                                controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))
    assert "path" in path.metrics["lyapunov"]["skipped"]
    assert codes(path) == ["path_end_not_reached"] and "had not reached its end" in path.metrics["reasons"][0]["text"]


def test_fly_prints_the_verdict_and_exits_3_when_it_failed(tmp_path, capsys):
    assert main(["fly", "--out", str(tmp_path / "ok"), "--preset", "paper", "--horizon", "5", "--no-replay",
                 "--no-plots"]) == 0
    out = capsys.readouterr()
    assert "verdict: ok" in out.out
    assert "terminal set out of reach from the start, clipped-LQR fallback: 10 ticks" in out.out
    assert "solver failures" not in out.out

    code = main(["fly", "--out", str(tmp_path / "bad"), "--preset", "paper", "--dt", "0.5", "--no-replay", "--no-plots",
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == FLIGHT_FAILED == 3
    assert err.count("\n") == 1 and "the flight failed (diverged:" in err
    assert (tmp_path / "bad" / "metrics.json").exists()  # the outputs are still written

    code = main(["fly", "--out", str(tmp_path / "short"), "--duration", "2", "--no-replay", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 0 and "warning: the flight is degraded (target_not_reached:" in err


def test_fly_help_documents_the_exit_codes(capsys):
    with pytest.raises(SystemExit):
        main(["fly", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "3 the flight ran and its outputs were written, but its verdict is 'failed'" in text

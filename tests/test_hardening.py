"""Hardening (issue 8): solver faults, non-finite port values, starts outside the
feasible set, failing file writes, damaged result files, two flights at once,
and a short version of the long flight."""

from __future__ import annotations

import base64
import errno
import json
import math
import os
import re
import struct
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator

from drake_quad.control.lqr import LqrController
from drake_quad.control.mpc import Fallback, MpcConfig, MpcController, MpcInfeasibleError, MpcStatus
from drake_quad.control.target_selection import OptimalTargetSelection
from drake_quad.estimation.observer import DisturbanceObserver, InputDisturbanceObserver
from drake_quad.estimation.sensor import OutputSensor
from drake_quad.io.result_files import ResultFileError
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.linear_plant import LinearQuadrotorPlant
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import ControllerSpec, Scenario
from drake_quad.viz.meshcat_scene import make_meshcat
from drake_quad.viz.replay import save_replay
from drake_quad_experiments import long_flight

REPO = Path(__file__).resolve().parents[1]

MODEL = hover_linear_model()
ANGLE_LIMIT = math.pi / 9
TARGET = (1.0, 1.0, 1.0)
DERANDOMIZED = settings(derandomize=True, database=None, deadline=None, max_examples=30,
                        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def short_flight(**changes) -> Scenario:
    controller = changes.pop("controller", ControllerSpec(mpc=MpcConfig(horizon=8, terminal="cost")))
    return Scenario(target=TARGET, duration=changes.pop("duration", 10.0), controller=controller, **changes)


# ----------------------------------------------------------------------------
# A solver that fails every k-th step
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fault_free():
    return simulate(short_flight())


@pytest.mark.parametrize("fallback,k", [("shift_then_lqr", 3), ("shift_then_lqr", 2), ("lqr", 4), ("lqr", 1)])
def test_injected_solver_faults_use_the_fallback_are_counted_and_the_flight_converges(fallback, k, fault_free):
    result = simulate(short_flight(controller=ControllerSpec(mpc=MpcConfig(
        horizon=8, terminal="cost", fallback=fallback, fault_injection_period=k))))
    T = result.num_ticks
    injected = (np.arange(T) + 1) % k == 0
    status, used = result.status.astype(int), result.fallback.astype(int)
    assert np.all(status[injected] == MpcStatus.SOLVER_FAILED)
    assert np.all(np.isin(status[~injected], [MpcStatus.OPTIMAL, MpcStatus.INACCURATE]))
    # Every injected fault, and nothing else, used a fallback; both counts agree.
    np.testing.assert_array_equal(used != Fallback.NONE, injected)
    assert result.metrics["fallback_count"] == result.metrics["solver_failures"] == int(injected.sum())
    if fallback == "shift_then_lqr" and k > 1:
        # The step after an optimal solve shifts that solve's plan.
        assert np.all(used[injected] == Fallback.SHIFTED_PLAN)
    else:
        assert np.all(used[injected] == Fallback.CLIPPED_LQR)
    assert np.all(np.isnan(result.cost[injected])) and np.all(np.isfinite(result.cost[~injected]))
    # The flight goes on and still converges, inside the bounds.
    m = result.metrics
    assert m["final_error"] < 0.01 and m["max_input_violation"] == 0.0
    assert m["settling_time"] < 10.0
    assert m["final_error"] < 10 * fault_free.metrics["final_error"] + 1e-3


def test_injected_faults_in_strict_mode_stop_the_flight_saying_why():
    scenario = short_flight(controller=ControllerSpec(mpc=MpcConfig(horizon=8, terminal="cost", fallback="strict",
                                                                    fault_injection_period=5)))
    with pytest.raises(MpcInfeasibleError, match="fault injection"):
        simulate(scenario)


# ----------------------------------------------------------------------------
# NaN or Inf at a port: an error from that system, naming the port
# ----------------------------------------------------------------------------


def _tick(system, context, t: float = 0.07) -> None:
    """Run the system's updates at t = 0 (and the linear plant's at dt/2)."""
    Simulator(system, context).AdvanceTo(t)


def _fixed(system, values: dict):
    context = system.CreateDefaultContext()
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, np.asarray(value, float))
    return context


CONTROLLER_INPUTS = {"state": np.zeros(12), "x_ref": np.r_[1.0, 1.0, 1.0, np.zeros(9)], "u_ref": MODEL.u_op,
                     "disturbance_force": np.zeros(3)}

SYSTEMS = {
    # name: (factory, valid inputs, how to make it read them)
    "MpcController": (lambda: MpcController(MODEL, MpcConfig(horizon=3, terminal="cost")), CONTROLLER_INPUTS, "tick"),
    "LqrController": (lambda: LqrController(MODEL, horizon=3), CONTROLLER_INPUTS, "tick"),
    "OptimalTargetSelection": (lambda: OptimalTargetSelection(MODEL), {"y_ref": [1.0, 1.0, 1.0], "d_hat": np.zeros(3)},
                               "x_ref"),
    "DisturbanceObserver": (lambda: DisturbanceObserver(MODEL), {"y": np.zeros(3), "state": np.zeros(12)}, "d_hat"),
    "InputDisturbanceObserver": (lambda: InputDisturbanceObserver(MODEL), {"state": np.zeros(12), "u": MODEL.u_op},
                                 "tick"),
    "OutputSensor": (lambda: OutputSensor(MODEL, noise_std=0.01), {"state": np.zeros(12)}, "y"),
    "QuadrotorPlant": (lambda: QuadrotorPlant(), {"u": MODEL.u_op, "external_force": np.zeros(3)}, "tick"),
    "LinearQuadrotorPlant": (lambda: LinearQuadrotorPlant(MODEL), {"u": MODEL.u_op, "external_force": np.zeros(3)},
                             "tick"),
}
PORT_CASES = [(name, port) for name, (_, inputs, _) in SYSTEMS.items() for port in inputs]


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("name,port", PORT_CASES, ids=[f"{n}.{p}" for n, p in PORT_CASES])
def test_a_non_finite_port_value_is_an_error_of_that_system_naming_the_port(name, port, bad):
    factory, inputs, read = SYSTEMS[name]
    system = factory()
    values = {k: np.array(v, float) for k, v in inputs.items()}
    values[port][len(values[port]) // 2] = bad
    context = _fixed(system, values)
    with pytest.raises(ValueError, match=rf"^{name}: input port '{port}' has a non-finite value"):
        if read == "tick":
            _tick(system, context)
        else:
            system.GetOutputPort(read).Eval(context)


def test_the_valid_inputs_of_the_port_table_raise_nothing():
    for _name, (factory, inputs, read) in SYSTEMS.items():
        system = factory()
        context = _fixed(system, inputs)
        _tick(system, context) if read == "tick" else system.GetOutputPort(read).Eval(context)


def test_a_diverged_plant_state_is_named():
    plant = QuadrotorPlant()
    context = _fixed(plant, {"u": MODEL.u_op})
    context.SetContinuousState(np.full(12, np.nan))
    with pytest.raises(ValueError, match=r"^QuadrotorPlant: state: the time derivative is not finite"):
        plant.EvalTimeDerivatives(context)


def test_the_plant_still_converts_to_autodiff_and_symbolic():
    """The float-only check must not touch the other scalar types."""
    from pydrake.symbolic import Variable
    from pydrake.systems.primitives import Linearize

    plant = QuadrotorPlant()
    context = _fixed(plant, {"u": MODEL.u_op, "external_force": np.zeros(3)})
    assert Linearize(plant, context).A().shape == (12, 12)
    symbolic = plant.ToSymbolic()
    sc = symbolic.CreateDefaultContext()
    symbolic.get_input_port(0).FixValue(sc, [Variable(f"u{i}") for i in range(4)])
    xdot = symbolic.EvalTimeDerivatives(sc).CopyToVector()
    assert "u0" in str(xdot[5])


# ----------------------------------------------------------------------------
# A start outside the feasible set
# ----------------------------------------------------------------------------


def _tilted_start(plant_kind: str) -> tuple:
    x0 = np.zeros(12)
    x0[6], x0[9] = 0.4, 1.0  # roll beyond π/9 and a roll rate pushing it further: φ_1 = 0.5 rad
    return tuple(x0)


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
@pytest.mark.parametrize("terminal,fallback", [("cost", "shift_then_lqr"), ("cost+set", "shift_then_lqr"),
                                               ("cost", "lqr")])
def test_a_start_outside_the_feasible_set_is_infeasible_then_recovers(plant, terminal, fallback):
    # the paper's loop: Euler's model gives φ_1 = φ_0 + dt·p_0 whatever the input
    scenario = Scenario(preset="paper", plant=plant, initial_state=_tilted_start(plant), target=TARGET,
                        duration=12.0,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal=terminal, fallback=fallback)))
    result = simulate(scenario)
    assert result.status[0] == MpcStatus.INFEASIBLE and result.fallback[0] == Fallback.CLIPPED_LQR
    assert np.all(np.isfinite(result.u)) and result.metrics["max_input_violation"] == 0.0
    # It recovers: the solves become optimal, the attitude returns inside the bound
    # within a second and stays there, and the flight reaches the target.
    recovered = int(np.flatnonzero(result.status == MpcStatus.OPTIMAL)[0])
    assert np.all(result.status[recovered:] == MpcStatus.OPTIMAL)
    after = result.t >= 1.0
    assert np.all(np.abs(result.state[after, 6:8]) <= ANGLE_LIMIT + 1e-9)
    assert result.metrics["final_error"] < 0.01


@pytest.mark.parametrize("terminal", ["cost", "cost+set"])
def test_a_start_outside_the_feasible_set_in_strict_mode_is_a_clear_error(terminal):
    scenario = Scenario(preset="paper", initial_state=_tilted_start("nonlinear"), target=TARGET, duration=5.0,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal=terminal, fallback="strict")))
    with pytest.raises(MpcInfeasibleError, match=r"roll φ of the first predicted step is 0\.5, outside "
                                                 r"\[-0\.3491, 0\.3491\] whatever the input"):
        simulate(scenario)


# ----------------------------------------------------------------------------
# Files: whole or nothing, clear errors on load
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flight():
    return simulate(Scenario(duration=1.0, controller=ControllerSpec(mpc=MpcConfig(horizon=3, terminal="cost"))))


def _listing(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def _full_disk_on_call(monkeypatch, n: int):
    """Make the n-th os.fsync (1-based) fail as a full disk does."""
    calls = []
    real = os.fsync

    def fsync(fd):
        calls.append(fd)
        if len(calls) == n:
            raise OSError(errno.ENOSPC, "No space left on device (simulated)")
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return calls


@pytest.mark.parametrize("failing_file", [1, 2], ids=["npz", "json"])
def test_a_full_disk_while_saving_changes_nothing(flight, tmp_path, monkeypatch, failing_file):
    """The .npz, then the .json, is written; either failing leaves the previous result
    (here a 1-tick one) exactly as it was, and no temporary file."""
    old = SimulationResult(**{n: getattr(flight, n)[:1] for n in
                              ("t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref", "status", "fallback",
                               "solve_time", "cost", "plan")})
    old.save(tmp_path / "run")
    before = _listing(tmp_path)
    _full_disk_on_call(monkeypatch, failing_file)
    with pytest.raises(OSError) as error:
        flight.save(tmp_path / "run")
    monkeypatch.undo()
    assert error.value.errno == errno.ENOSPC
    assert str(tmp_path / "run.") in str(error.value)
    assert _listing(tmp_path) == before, "the previous result changed or a temporary file was left"
    assert SimulationResult.load(tmp_path / "run").num_ticks == 1


def test_a_full_disk_while_saving_a_first_result_leaves_nothing(flight, tmp_path, monkeypatch):
    _full_disk_on_call(monkeypatch, 2)
    with pytest.raises(OSError, match="No space left"):
        flight.save(tmp_path / "run")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_saving_into_an_unwritable_folder_names_it_and_leaves_nothing(flight, unwritable_folder):
    folder = unwritable_folder
    with pytest.raises(OSError, match=re.escape(f"folder '{folder}': is not writable")):
        flight.save(folder / "run")
    assert not any(p.name.startswith((".run", "run.")) for p in folder.iterdir())


def test_a_full_disk_while_writing_a_replay_leaves_no_partial_file(flight, tmp_path, monkeypatch):
    target = tmp_path / "replay.html"
    target.write_text("the previous replay")
    _full_disk_on_call(monkeypatch, 1)
    with pytest.raises(OSError) as error:
        save_replay(flight, target)
    monkeypatch.undo()
    assert error.value.errno == errno.ENOSPC
    assert target.read_text() == "the previous replay"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replay.html"]


@pytest.fixture(scope="module")
def saved(flight, tmp_path_factory):
    folder = tmp_path_factory.mktemp("saved")
    npz, js = flight.save(folder / "run")
    return npz.read_bytes(), js.read_bytes()


@DERANDOMIZED
@given(which=st.sampled_from(("npz", "json")), fraction=st.floats(0.0, 1.0, exclude_max=True))
def test_a_truncated_results_file_is_a_result_file_error(saved, tmp_path_factory, which, fraction):
    folder = tmp_path_factory.mktemp("cut")
    data = dict(zip(("npz", "json"), saved))
    data[which] = data[which][: int(fraction * len(data[which]))]
    for suffix, content in data.items():
        (folder / f"run.{suffix}").write_bytes(content)
    with pytest.raises(ResultFileError, match=re.escape(str(folder / f"run.{which}"))):
        SimulationResult.load(folder / "run")


@DERANDOMIZED
@given(position=st.floats(0.0, 1.0, exclude_max=True), flip=st.integers(1, 255))
def test_a_corrupted_npz_is_an_error_or_loads_unchanged(saved, flight, tmp_path_factory, position, flip):
    """Any damaged byte is a ResultFileError, unless it hits a field that zip does
    not check (a timestamp, say) and the arrays load exactly as saved."""
    folder = tmp_path_factory.mktemp("flip")
    npz = bytearray(saved[0])
    npz[int(position * len(npz))] ^= flip
    (folder / "run.npz").write_bytes(bytes(npz))
    (folder / "run.json").write_bytes(saved[1])
    try:
        back = SimulationResult.load(folder / "run")
    except ResultFileError as e:
        assert str(folder / "run.npz") in str(e)
        return
    for name in ("t", "state", "u", "plan", "status"):
        np.testing.assert_array_equal(getattr(back, name), getattr(flight, name))


@pytest.mark.parametrize("version,message", [
    (3, "format version 3 is newer"), (10**6, "is newer"), (0, "format version 0 is not read by this drake_quad"),
    (1, "format version 1 is not read by this drake_quad (it reads format 2, with checksums)"),
    (-1, "format version -1 is not read"), (True, "format_version must be the integer 2, got bool true"),
    ("1", 'format_version must be the integer 2, got str "1"'),
    (1.0, "format_version must be the integer 2, got float 1.0"),
    (None, "format_version must be the integer 2, got NoneType null"),
])
def test_a_wrong_format_version_is_a_clear_error(saved, tmp_path, version, message):
    meta = json.loads(saved[1])
    meta["format_version"] = version
    (tmp_path / "run.npz").write_bytes(saved[0])
    (tmp_path / "run.json").write_text(json.dumps(meta))
    with pytest.raises(ResultFileError, match=re.escape(message)):
        SimulationResult.load(tmp_path / "run")


def test_other_damaged_results_are_clear_errors(saved, flight, tmp_path):
    def write(npz=saved[0], js=saved[1]):
        for p in tmp_path.iterdir():
            if p.is_dir():
                p.rmdir()
            else:
                p.unlink()
        if npz is not None:
            (tmp_path / "run.npz").write_bytes(npz)
        if js is not None:
            (tmp_path / "run.json").write_bytes(js)

    def fails(match):
        with pytest.raises(ResultFileError, match=match):
            SimulationResult.load(tmp_path / "run")

    write(npz=None)
    fails(r"run\.npz: no such results file")
    write(js=None)
    fails(r"run\.json: no such results file")
    write(js=None)
    (tmp_path / "run.json").mkdir()  # a folder where the file should be
    fails(r"run\.json: cannot be read")
    # Damage that the checksums do not see (files written with matching checksums):
    # one array with a row too few, named as the file's fault.
    import hashlib
    import io

    from drake_quad.io.result_files import _self_checksum

    def signed(meta, npz=saved[0]):
        meta = {**meta, "arrays_sha256": hashlib.sha256(npz).hexdigest()}
        return json.dumps({**meta, "sha256": _self_checksum(meta)}).encode()

    arrays = dict(np.load(tmp_path / "run.npz"))
    arrays["u"] = arrays["u"][:-1]
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write(npz=buffer.getvalue(), js=signed(json.loads(saved[1]), buffer.getvalue()))
    fails(r"run\.npz: malformed: u: expected 11 rows")
    meta = json.loads(saved[1])
    meta["metrics"] = [1, 2]
    write(js=signed(meta))
    fails(r"run\.json: 'metrics' must be a mapping, got list")
    meta = json.loads(saved[1])
    meta["num_ticks"] = 5
    write(js=signed(meta))
    fails(r"holds 11 ticks, .*run\.json says 5")
    meta["num_ticks"] = 11
    meta["scenario"]["dt"] = -1
    write(js=signed(meta))
    fails(r"run\.json: its scenario is not a valid scenario: .*dt")
    write(js=json.dumps(meta).encode())  # changed without a new checksum
    fails(r"run\.json: damaged: its checksum does not match its content")
    write(js=b"[]")
    fails("has no format_version")


# ----------------------------------------------------------------------------
# Two flights at once, each with its own Meshcat
# ----------------------------------------------------------------------------


def _recorded_target(html: str) -> np.ndarray:
    """The target sphere's position in a replay: the translation of the msgpack
    ``set_transform`` of /drake_quad/target (16 big-endian doubles, column-major)."""
    commands = [base64.b64decode(m) for m in
                re.findall(r'fetch\("data:application/octet-[a-z]+;base64,([^"]*)"\)', html)]
    (command,) = [c for c in commands if b"set_transform" in c and b"/drake_quad/target" in c]
    i = command.index(b"matrix\xdc\x00\x10") + len(b"matrix\xdc\x00\x10")
    values = []
    for _ in range(16):
        assert command[i] == 0xCB  # msgpack float64
        values.append(struct.unpack(">d", command[i + 1:i + 9])[0])
        i += 9
    return np.array(values).reshape(4, 4, order="F")[:3, 3]


FLIGHT_SCRIPT = textwrap.dedent("""
    import json, sys, time
    from pathlib import Path
    import drake_quad as dq
    from drake_quad.viz.meshcat_scene import make_meshcat
    from drake_quad.viz.replay import save_replay
    sys.path.insert(0, sys.argv[5])
    from net_check import listening_addresses
    index, target, out, barrier = int(sys.argv[1]), json.loads(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4])
    result = dq.simulate(dq.Scenario(target=target, duration=2.0,
                                     controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost"))))
    meshcat = make_meshcat()
    # Wait until the other flight's Meshcat is up too, so both listen at once.
    (barrier / f"ready_{index}").write_text(str(meshcat.port()))
    deadline = time.time() + 120
    while len(list(barrier.glob("ready_*"))) < 2 and time.time() < deadline:
        time.sleep(0.05)
    listening = sorted(listening_addresses(meshcat.port()))
    info = save_replay(result, out, meshcat=meshcat)
    print(json.dumps({"port": meshcat.port(), "url": meshcat.web_url(), "listening": listening,
                      "size": info.size_bytes, "final": list(result.state[-1, :3])}))
""")


def test_two_flights_in_two_processes_get_two_ports_and_their_own_replays(tmp_path):
    script = tmp_path / "fly.py"
    script.write_text(FLIGHT_SCRIPT)
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    targets = [(1.0, -0.5, 1.5), (-0.75, 1.25, 0.5)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    procs = [subprocess.Popen([sys.executable, str(script), str(i), json.dumps(t), str(tmp_path / f"r{i}.html"),
                               str(barrier), str(Path(__file__).parent)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for i, t in enumerate(targets)]
    outputs = []
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        outputs.append(json.loads(out.strip().splitlines()[-1]))
    assert outputs[0]["port"] != outputs[1]["port"]
    for i, (o, target) in enumerate(zip(outputs, targets)):
        assert o["url"].startswith("http://localhost:")
        if Path("/proc/net/tcp").exists():
            # 127.0.0.1 is 0100007F, ::1 is 0…01; never 0.0.0.0 or ::.
            assert o["listening"] and set(o["listening"]) <= {"0100007F", "00000000000000000000000001000000"}
        html = (tmp_path / f"r{i}.html").read_text()
        np.testing.assert_allclose(_recorded_target(html), target, atol=1e-12)
        # Each flight went towards its own target, not the other's.
        other = targets[1 - i]
        assert np.linalg.norm(np.subtract(o["final"], target)) < np.linalg.norm(np.subtract(o["final"], other))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["barrier", "fly.py", "r0.html", "r1.html"]


def test_two_flights_in_two_threads_get_two_ports_and_their_own_replays(tmp_path):
    targets = [(0.5, 0.25, 1.0), (-1.0, 0.75, 2.0)]
    results = [simulate(Scenario(target=t, duration=1.0,
                                 controller=ControllerSpec(mpc=MpcConfig(horizon=3, terminal="cost"))))
               for t in targets]
    barrier, ports, errors = threading.Barrier(2, timeout=60), {}, []

    def replay(i):
        try:
            meshcat = make_meshcat()
            ports[i] = meshcat.port()
            barrier.wait()  # both Meshcats are up at once
            save_replay(results[i], tmp_path / f"t{i}.html", meshcat=meshcat)
            barrier.wait()
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=replay, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors
    assert ports[0] != ports[1]
    for i, target in enumerate(targets):
        np.testing.assert_allclose(_recorded_target((tmp_path / f"t{i}.html").read_text()), target, atol=1e-12)


# ----------------------------------------------------------------------------
# A short long flight
# ----------------------------------------------------------------------------


def test_a_closed_lap_lasts_a_whole_number_of_control_periods():
    from drake_quad.reference.paths import path_from_spec
    from drake_quad.reference.trajectories import bang_bang_profile

    for points in (path_from_spec("lissajous", every=4), [[0, 0, 1], [1, 0, 1], [1, 1, 1.5]],
                   [[0, 0, 0], [1, 0, 0], [0, 0, 0]]):
        lap = long_flight.closed_lap(points, dt=0.1)
        np.testing.assert_array_equal(lap.waypoints[0], lap.waypoints[-1])
        trajectory = bang_bang_profile(long_flight.repeated_waypoints(lap, 3), v_max=1.0, a_max=1.0)
        assert trajectory.duration == pytest.approx(3 * lap.ticks * 0.1, abs=1e-9)
        assert lap.duration == pytest.approx(lap.ticks * 0.1, abs=1e-12)


def test_laps_flown_back_to_back_agree_and_memory_does_not_grow():
    triangle = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.5]]
    report = long_flight.fly_laps(waypoints=triangle, num_laps=5,
                                  controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set")))
    checks = long_flight.check_laps(report, rss_growth_mib=4.0, solve_growth=3.0)
    assert checks["ok"], checks["problems"]
    assert checks["compared_laps"] == [1, 2, 3, 4]
    assert report.settings["lap_start_drift_s"] < 1e-9
    rows = report.laps
    # The laps after the first are the same manoeuvre: their numbers agree far
    # below the 1e-3 relative tolerance of the script.
    assert max(abs(r.rmse - rows[-1].rmse) for r in rows[2:]) < 1e-6
    assert all(r.fallbacks == rows[1].fallbacks for r in rows[1:])
    assert all(r.max_input_violation == 0.0 for r in rows)
    # The table's last line states the script's own checks, which include a wall-clock one (solve
    # time growth: a benchmark figure, not a test's business); it must say what they found.
    last = long_flight.format_table(report).splitlines()[-1]
    assert last == "OK" if report.checks["ok"] else last == "PROBLEMS: " + "; ".join(report.checks["problems"])


def test_the_long_flight_script_writes_its_json_atomically(tmp_path, capsys):
    out = tmp_path / "long.json"
    code = long_flight.main(["--laps", "2", "--shape", "zigzag", "--subsample", "15", "--horizon", "3",
                             "--terminal", "cost", "--plant", "linear", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "lap" in printed and "VmRSS" in printed
    data = json.loads(out.read_text())
    assert code == (0 if data["checks"]["ok"] else 1)
    assert len(data["laps"]) == 2 and data["settings"]["plant"] == "linear"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.json"]
    with pytest.raises(SystemExit):
        long_flight.main(["--laps", "2", "--out", str(tmp_path / "missing" / "x.json")])

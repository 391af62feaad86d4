"""SimulationResult files and the metric functions."""

import json
import math

import numpy as np
import pytest

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation import lyapunov, metrics
from drake_quad.io.result_files import ResultFileError
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import ControllerSpec, Scenario

MODEL = hover_linear_model()


@pytest.fixture(scope="module")
def flight():
    return simulate(Scenario(preset="paper", duration=2.0,  # Euler's model, as MODEL
                             controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))


def test_rows_are_control_ticks(flight):
    assert flight.num_ticks == 21
    np.testing.assert_allclose(flight.t, 0.1 * np.arange(21), atol=1e-12)
    assert flight.state.shape == (21, 12) and flight.u.shape == (21, 4) and flight.plan.shape == (21, 6, 12)
    # Row k's plan starts at row k's state and its first input is row k's input.
    np.testing.assert_allclose(flight.plan[:, 0], flight.state, atol=1e-12)


def test_held_input_of_row_k_is_the_one_applied_from_t_k(flight):
    # The first row's input comes from solving at x_0 = hover at the origin.
    from drake_quad.control.mpc import MpcConfig, MpcController
    sol = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost")).solve(flight.state[0], flight.x_ref[0],
                                                                             flight.u_ref[0])
    np.testing.assert_allclose(flight.u[0], sol.u, atol=1e-9)


def test_save_and_load_round_trip(flight, tmp_path):
    npz, js = flight.save(tmp_path / "run")
    assert npz.name == "run.npz" and js.name == "run.json"
    back = SimulationResult.load(tmp_path / "run.npz")
    for name in ("t", "state", "u", "plan", "status", "cost"):
        np.testing.assert_array_equal(getattr(back, name), getattr(flight, name))
    assert back.metrics["final_error"] == flight.metrics["final_error"]
    assert back.scenario == flight.scenario and back.scenario.controller.mpc.horizon == 5
    assert not list(tmp_path.glob(".*tmp"))  # no temporary files left


def test_truncated_or_newer_files_are_clear_errors(flight, tmp_path):
    flight.save(tmp_path / "run")
    data = (tmp_path / "run.npz").read_bytes()
    (tmp_path / "run.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultFileError, match=r"run\.npz: not a valid results file"):
        SimulationResult.load(tmp_path / "run")
    flight.save(tmp_path / "run")
    meta = json.loads((tmp_path / "run.json").read_text())
    meta["format_version"] = 99
    (tmp_path / "run.json").write_text(json.dumps(meta))
    with pytest.raises(ResultFileError, match="format version 99 is newer"):
        SimulationResult.load(tmp_path / "run")
    (tmp_path / "run.json").write_text("{\"format_vers")
    with pytest.raises(ResultFileError, match=r"run\.json: not a valid results file"):
        SimulationResult.load(tmp_path / "run")
    with pytest.raises(ResultFileError, match="no such results file"):
        SimulationResult.load(tmp_path / "missing")


def test_saving_into_a_missing_folder_fails_before_writing(flight, tmp_path):
    with pytest.raises(OSError, match="does not exist"):
        flight.save(tmp_path / "nope" / "run")
    assert not (tmp_path / "nope").exists()


def test_a_result_checks_its_row_counts(flight):
    with pytest.raises(ValueError, match="^u: expected 21 rows"):
        SimulationResult(**{**{n: getattr(flight, n) for n in
                               ("t", "state", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref", "status", "fallback",
                                "solve_time", "cost", "plan")}, "u": flight.u[:-1]})


def test_settling_time_and_rmse():
    t = np.arange(5) * 0.1
    assert metrics.settling_time(t, [1.0, 0.5, 0.005, 0.002, 0.001], 0.01) == pytest.approx(0.2)
    assert metrics.settling_time(t, [1.0, 0.005, 0.5, 0.002, 0.001], 0.01) == pytest.approx(0.3)
    assert metrics.settling_time(t, [0.0] * 4 + [1.0], 0.01) == math.inf
    assert metrics.settling_time(t, [0.0] * 5, 0.01) == 0.0
    assert metrics.rmse([3.0, 4.0]) == pytest.approx(math.sqrt(12.5))


def test_constraint_violations():
    x = np.zeros((3, 12))
    x[1, 6] = np.pi / 9 + 0.05
    x[2, 7] = -np.pi / 9 - 0.1
    assert metrics.angle_violation(x, MODEL) == pytest.approx(0.1)
    u = np.tile(MODEL.u_op, (2, 1))
    u[1, 3] = MODEL.u_upper[3] + 0.2
    assert metrics.input_violation(u, MODEL) == pytest.approx(0.2)
    assert metrics.input_violation(u[:1], MODEL) == 0.0


def test_lyapunov_decrease_counts_only_finite_pairs():
    V = np.array([10.0, 8.0, np.nan, 5.0, 4.5])
    ell = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    out = lyapunov.lyapunov_decrease(V, ell)
    # pairs (10→8: −1 ok), (5→4.5: +0.5 excess): two checked, one violation
    assert out == {"checked": 2, "violations": 1, "max_excess": pytest.approx(0.5)}


def test_stage_costs_closed_form():
    x, u = np.ones((1, 12)), np.full((1, 4), 2.0)
    ell = lyapunov.stage_costs(x, u, np.zeros((1, 12)), np.zeros((1, 4)), 0.1 * np.eye(12), 0.01 * np.eye(4))
    assert ell[0] == pytest.approx(0.1 * 12 + 0.01 * 16)

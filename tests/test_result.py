"""SimulationResult (drake_quad/simulation/result.py): rows are control ticks, files round trip and fail
clearly, row counts are checked, the cost is what its documentation says."""

import json

import numpy as np
import pytest

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.result_files import ResultFileError
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import ControllerSpec, Scenario

MODEL = hover_linear_model()


@pytest.fixture(scope="module")
def flight():
    # preset paper: the controller's model is MODEL (eq. (5)'s Euler step)
    return simulate(Scenario(preset="paper", duration=2.0,
                             controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))


def test_rows_are_control_ticks(flight):
    assert flight.num_ticks == 21
    np.testing.assert_allclose(flight.t, 0.1 * np.arange(21), atol=1e-12)
    assert flight.state.shape == (21, 12) and flight.u.shape == (21, 4) and flight.plan.shape == (21, 6, 12)
    # Row k's plan starts at row k's state and its first input is row k's input.
    np.testing.assert_allclose(flight.plan[:, 0], flight.state, atol=1e-12)


def test_held_input_of_row_k_is_the_one_applied_from_t_k(flight):
    # The first row's input comes from solving at x_0 = hover at the origin.
    from drake_quad.control.mpc import MpcController
    from drake_quad.control.mpc_config import MpcConfig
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


# --- The cost, as documented -----------------------------------------------------------------------------


def test_cost_is_documented_as_it_is():
    lqr = dq.simulate(Scenario(duration=2.0, controller=ControllerSpec(kind="lqr")))
    assert np.all(np.isfinite(lqr.cost))  # the LQR's cost-to-go, not NaN
    assert "NaN for the LQR" not in SimulationResult.__doc__
    mpc = dq.simulate(Scenario(preset="paper",
                               controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set"))))
    fell_back = mpc.fallback != 0
    assert fell_back.sum() == 10
    assert np.all(np.isnan(mpc.cost[fell_back])) and np.all(np.isfinite(mpc.cost[~fell_back]))
    assert np.all(np.isfinite(mpc.u))  # a fallback never puts NaN on u

"""The experiments' framework: executors, the horizon study, composing by hand."""

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, Scenario
from drake_quad_experiments import fig04_05_horizon
from drake_quad_experiments.common import SerialExecutor, StudyOutput, make_executor, run_many
from drake_quad_experiments.compose_by_hand import fly_by_hand


def _flights():
    return [Scenario(duration=1.5, controller=ControllerSpec(mpc=MpcConfig(horizon=4, terminal="cost")),
                     disturbance=DisturbanceSpec(output_offset=(0, 0.5, 0)), noise_std=0.01, seed=s) for s in (1, 2, 3)]


def test_numbers_do_not_depend_on_the_executor():
    serial = run_many(_flights(), executor=SerialExecutor())
    pool = make_executor(2)
    try:
        parallel = run_many(_flights(), executor=pool)
    finally:
        pool.shutdown()
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.u, b.u)
    assert not np.array_equal(serial[0].y, serial[1].y)  # the seeds differ


def test_horizon_study_smoke(tmp_path):
    study = fig04_05_horizon.run(StudyOutput(tmp_path, "fig04_05_horizon"), smoke=True)
    names = {p.name for p in study.files}
    assert {"horizon_none.png", "horizon_cost_set.png", "numbers.json", "fig05_horizon_N5_terminal_set.html"} <= names
    runs = study.numbers["runs"]
    assert len(runs) == 2 * 2 * 2
    by = {(r["plant"], r["terminal"], r["horizon"]): r for r in runs}
    # Without terminal ingredients a short horizon is slower than a long one.
    assert by[("nonlinear", "none", 5)]["iae"] > by[("nonlinear", "none", 20)]["iae"]
    assert {c.plant for c in study.claims} == {"nonlinear", "linear"} and all(c.number == 1 for c in study.claims)


def test_composing_by_hand_swaps_the_controller():
    mpc = fly_by_hand(controller="mpc", duration=12.0, noise_std=0.0)
    lqr = fly_by_hand(controller="lqr", duration=12.0, noise_std=0.0)
    for logs in (mpc, lqr):
        # Offset-free: the true position goes to y_ref − d, d̂ to d.
        np.testing.assert_allclose(logs["state"][-1, :3], [1.0, 0.5, 1.0], atol=0.02)
        np.testing.assert_allclose(logs["d_hat"][-1], [0.0, 0.5, 0.0], atol=0.01)
        assert logs["u"].shape[1] == 4
    assert not np.allclose(mpc["u"], lqr["u"])

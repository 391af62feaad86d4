"""The closed loop: one tick = one pass of Algorithm 1, the paper's scenarios on the
nonlinear plant, force disturbances, seeding, and the scenario file."""

import numpy as np
import pytest

from drake_quad.control.mpc import MpcController, MpcStatus
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.target_selection import TargetSelector
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.simulation.closed_loop import build_closed_loop, simulate
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, Scenario

PAPER_DISTURBANCE = DisturbanceSpec(output_offset=(0.0, 0.5, 0.0), model="output")


def algorithm_1(scenario: Scenario, noise: np.ndarray) -> dict:
    """A plain numpy loop of Algorithm 1 on the linear plant, with the diagram's order:
    measure y_t, update d̂, select the target, solve, step. ``noise`` is v_t per tick."""
    scenario = scenario.resolved()  # the defaults filled in: observer_gain, tracking, ...
    model = hover_linear_model(dt=scenario.dt)
    mpc = MpcController(model, scenario.controller.mpc_config())
    ots = TargetSelector(model, disturbance_model="output")
    L = scenario.observer_gain * np.eye(3)
    d = np.array(scenario.disturbance.output_offset)
    y_ref = np.array(scenario.fixed_target)
    x, d_hat, prev = np.zeros(12), np.zeros(3), None
    logs = {k: [] for k in ("state", "y", "d_hat", "x_ref", "u")}
    for k in range(len(noise)):
        y = model.C @ x + d + noise[k]
        d_hat = d_hat + L @ (y - model.C @ x - d_hat)
        target = ots.select(y_ref, d_hat)
        sol = mpc.solve(x, target.x_ref, target.u_ref, previous=prev)
        for name, value in (("state", x), ("y", y), ("d_hat", d_hat), ("x_ref", target.x_ref), ("u", sol.u)):
            logs[name].append(value)
        x, prev = model.step(x, sol.u), sol
    return {k: np.array(v) for k, v in logs.items()}


@pytest.mark.parametrize("terminal,noise_std", [("cost+set", 0.01), ("cost", 0.0)])
def test_one_tick_of_the_diagram_is_one_pass_of_algorithm_1(terminal, noise_std):
    scenario = Scenario(preset="paper", plant="linear", duration=6.0,  # Algorithm 1: the paper's loop
                        controller=ControllerSpec(mpc=MpcConfig(horizon=8, terminal=terminal, beta=4.0)),
                        disturbance=PAPER_DISTURBANCE, noise_std=noise_std, seed=3)
    result = simulate(scenario)
    noise = result.y - result.state[:, :3] - result.d  # the diagram's own noise samples
    if noise_std == 0:
        assert np.abs(noise).max() < 1e-14
    reference = algorithm_1(scenario, noise)
    for name in ("state", "y", "d_hat", "x_ref", "u"):
        np.testing.assert_allclose(getattr(result, name), reference[name], rtol=0, atol=1e-9, err_msg=name)


def test_point_to_point_on_the_nonlinear_plant_with_terminal_set():
    result = simulate(Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set")), duration=10.0))
    m = result.metrics
    assert m["settling_time"] < 10.0 and m["settling_tolerance"] == 0.01
    assert m["final_error"] < 0.01
    assert m["max_angle_violation"] == 0.0 and m["max_input_violation"] == 0.0
    # The terminal set is out of reach from the origin in 5 steps: the first solves are infeasible.
    assert result.status[0] == MpcStatus.INFEASIBLE and result.status[-1] == MpcStatus.OPTIMAL


def test_paper_disturbance_case_on_the_nonlinear_plant():
    scenario = Scenario(duration=30.0, controller=ControllerSpec(mpc=MpcConfig(horizon=20, terminal="cost", beta=4.0)),
                        disturbance=PAPER_DISTURBANCE, noise_std=0.01, observer_gain=0.1, seed=0)
    result = simulate(scenario)
    m = result.metrics
    last = result.t >= 25.0
    # The measured output reaches y_ref (noise averaged over the last 5 s) ...
    assert np.linalg.norm(result.y[last].mean(axis=0) - result.y_ref[-1]) < 0.01
    # ... because the true position settles at y_ref − d.
    np.testing.assert_allclose(result.position[-1], np.array([1.0, 0.5, 1.0]), atol=0.02)
    # ‖d − d̂‖ falls from 0.5 to the noise level: for L = 0.1·I the estimate's noise has
    # std σ·sqrt(L/(2 − L)) = 0.0023 per axis, so ‖·‖ ~ 0.004 over 3 axes.
    err = np.linalg.norm(result.d - result.d_hat, axis=1)
    assert err[0] > 0.4 and np.mean(err[last]) < 0.01
    assert m["max_angle_violation"] == 0.0


def test_without_noise_on_the_linear_plant_both_errors_vanish():
    scenario = Scenario(plant="linear", duration=40.0,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=20, terminal="cost", beta=4.0)),
                        disturbance=PAPER_DISTURBANCE, noise_std=0.0)
    result = simulate(scenario)
    assert np.linalg.norm(result.y[-1] - result.y_ref[-1]) < 1e-5
    assert np.linalg.norm(result.d[-1] - result.d_hat[-1]) < 1e-5


@pytest.mark.parametrize("model,reaches", [("input", True), ("output", False)])
def test_constant_wind_needs_the_force_model(model, reaches):
    scenario = Scenario(duration=25.0, controller=ControllerSpec(mpc=MpcConfig(horizon=10, terminal="cost")),
                        disturbance=DisturbanceSpec(wind_force=(0.6, -0.4, 0.3), model=model))
    result = simulate(scenario)
    error = result.metrics["final_error"]
    if reaches:
        assert error < 1e-3
        # d̂ is the force that the hover model needs to explain the tilted hover it
        # sees: its steady state has m·g·θ + d̂_x = 0, −m·g·φ + d̂_y = 0, δu1 + d̂_z = 0.
        mg = 0.65 * 9.80665
        x, u = result.state[-1], result.u[-1]
        np.testing.assert_allclose(result.d_hat[-1], [-mg * x[7], mg * x[6], -(u[0] - mg)], atol=2e-3)
        # ... which is near the true force (tilt and thrust differ from the linear model's).
        np.testing.assert_allclose(result.d_hat[-1], [0.6, -0.4, 0.3], rtol=0.2, atol=0.05)
    else:
        assert error > 0.1  # the paper's observer sees no output offset, so nothing corrects the wind


def test_the_same_seed_gives_the_same_logs_and_another_seed_other_noise():
    base = Scenario(duration=3.0, controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost")),
                    disturbance=PAPER_DISTURBANCE, noise_std=0.01, seed=11)
    a, b, c = simulate(base), simulate(base), simulate(base.replace(seed=12))
    for name in ("state", "y", "u", "d_hat", "x_ref", "cost"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.allclose(a.y, c.y)


def test_a_misspelt_key_names_the_key_and_the_file(tmp_path):
    path = tmp_path / "flight.yaml"
    path.write_text("dt: 0.1\ncontroller:\n  kind: mpc\n  horizn: 5\n")
    expected = r"flight\.yaml: unknown key 'controller\.horizn' \(did you mean 'controller\.mpc\.horizon'\?\)"
    with pytest.raises(ConfigError, match=expected):
        Scenario.load(path)


def test_a_bad_value_in_a_file_names_the_key_the_value_and_the_file(tmp_path):
    path = tmp_path / "flight.yaml"
    path.write_text("controller: {mpc: {horizon: 0}}\n")
    with pytest.raises(ConfigError, match=r"flight\.yaml: controller\.mpc\.horizon: must be an integer >= 1, got 0"):
        Scenario.load(path)
    path.write_text("noise_std: lots\n")
    with pytest.raises(ConfigError, match=r"flight\.yaml: noise_std: expected a number, got 'lots'"):
        Scenario.load(path)


def test_a_scenario_round_trips_through_yaml(tmp_path):
    from pydrake.common.yaml import yaml_dump
    scenario = Scenario(plant="linear", target=(1.0, 2.0, 3.0),
                        controller=ControllerSpec(mpc=MpcConfig(horizon=7, terminal="cost")),
                        disturbance=PAPER_DISTURBANCE, noise_std=0.02, seed=5)
    path = tmp_path / "s.yaml"
    path.write_text(yaml_dump(scenario.to_dict()))
    assert Scenario.load(path) == scenario


def test_the_diagram_has_the_named_blocks_and_ports():
    loop = build_closed_loop(Scenario(disturbance=PAPER_DISTURBANCE, noise_std=0.01))
    names = {loop.diagram.GetSystems()[i].get_name() for i in range(len(loop.diagram.GetSystems()))}
    assert {"plant", "controller", "target_selection", "sensor", "observer", "reference"} <= names
    assert loop.num_ticks == 101 and loop.duration == 10.0


def test_lqr_scenario_runs_with_the_same_loop():
    result = simulate(Scenario(controller=ControllerSpec(kind="lqr"), duration=10.0))
    assert np.all(result.status == MpcStatus.UNCONSTRAINED)
    assert result.plan.shape == (101, 0, 12)
    assert result.metrics["final_error"] < 0.01


def test_the_loop_is_built_one_subsystem_at_a_time_through_named_port_accessors():
    import inspect

    from drake_quad.simulation import closed_loop
    source = inspect.getsource(closed_loop)
    assert "GetInputPort(" not in source and "GetOutputPort(" not in source  # get_input_port_u() & co.
    for helper in ("_add_plant", "_add_controller", "_add_sensor", "_add_reference_chain", "_add_observer",
                   "_add_loggers", "_add_visualizer"):
        assert callable(getattr(closed_loop, helper)), helper
    assert len(inspect.getsource(closed_loop.build_closed_loop).splitlines()) < 60

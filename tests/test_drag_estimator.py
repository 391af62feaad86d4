"""RotorDragEstimator and the drag in the stage models along a reference (estimation/drag_estimator.py,
reference/drag_stage_models.py)."""

import dataclasses

import numpy as np
import pytest

from drake_quad.estimation.drag_estimator import RotorDragEstimator, drag_regressor
from drake_quad.estimation.observer_design import EstimatorSpec
from drake_quad.io.validation import ConfigError
from drake_quad.model.dynamics import rotation_matrix
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.stage_models import unpack_stage_models
from drake_quad.model.state import ATTITUDE, POSITION, VELOCITY
from drake_quad.reference.drag_stage_models import drag_sensitivity, force_input_matrix
from drake_quad.reference.linearization import ReferenceLinearization
from drake_quad.simulation.closed_loop import build_closed_loop, simulate
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario

M = QuadrotorParams().mass
DT = 0.1


def _circle_state(t, speed=3.0, radius=2.0, tilt=0.2, climb=0.0):
    """On a circle, tilted into the turn, bobbing up and down at ``climb`` m/s."""
    w = speed / radius
    x = np.zeros(12)
    x[POSITION] = [radius * np.cos(w * t), radius * np.sin(w * t), 1.0 - climb / (2 * w) * np.cos(2 * w * t)]
    x[VELOCITY] = [-speed * np.sin(w * t), speed * np.cos(w * t), climb * np.sin(2 * w * t)]
    x[ATTITUDE] = [tilt * np.cos(w * t), tilt * np.sin(w * t), 0.0]
    return x


def _run(estimator, states, forces):
    """Feed the estimator (state, d_hat) tick by tick; return ĉ after each update."""
    context = estimator.CreateDefaultContext()
    out = []
    for x, f in zip(states, forces, strict=True):
        estimator.get_input_port_state().FixValue(context, x)
        estimator.get_input_port_d_hat().FixValue(context, f)
        state = estimator.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(state)
        out.append(estimator.get_output_port_drag_coefficient().Eval(context).copy())
    return np.array(out)


def test_the_regressor_is_the_drag_force_per_unit_coefficient():
    x = _circle_state(0.7)
    c = np.array([0.4, 0.4, 0.1])
    R = rotation_matrix(*x[ATTITUDE])
    force = -M * R @ np.diag(c) @ R.T @ x[VELOCITY]
    np.testing.assert_allclose(drag_regressor(x, M) @ c[[0, 2]], force, rtol=1e-12, atol=1e-15)


def test_a_curve_identifies_the_coefficients_and_a_wind_is_kept_apart():
    times = DT * np.arange(120)
    states = [_circle_state(t, climb=1.0) for t in times]
    wind = np.array([0.3, -0.2, 0.0])
    c = np.array([0.4, 0.1])
    # the observer's estimate of the step from t − 1 to t: the force at the step's midpoint
    forces = [wind] + [wind + drag_regressor(0.5 * (a + b), M) @ c for a, b in zip(states, states[1:])]
    c_hat = _run(RotorDragEstimator(dt=DT, params=QuadrotorParams(), prior_std=1.0, horizontal_only=False),
                 states, forces)
    np.testing.assert_allclose(c_hat[-1], [0.4, 0.4, 0.1], atol=1e-3)
    assert np.all(c_hat[0] == 0.0)  # nothing before two states have been seen


def test_what_the_velocity_does_not_excite_stays_zero():
    hover = [np.zeros(12)] * 50
    straight = [np.concatenate([[t, 0, 1], [1.0, 0, 0], np.zeros(6)]) for t in DT * np.arange(50)]
    for states in (hover, straight):
        forces = [np.array([0.5, 0.2, 0.0])] * len(states)  # a wind: no drag
        c_hat = _run(RotorDragEstimator(dt=DT), states, forces)
        assert np.abs(c_hat).max() < 1e-6


def test_bad_settings_name_the_field():
    with pytest.raises(ConfigError, match="^memory: must be longer than one control period"):
        RotorDragEstimator(dt=DT, memory=0.05)
    with pytest.raises(ConfigError, match="^prior_std"):
        RotorDragEstimator(dt=DT, prior_std=0.0)
    with pytest.raises(ConfigError, match="^rotor_drag_memory"):
        EstimatorSpec(rotor_drag_memory=-1.0)
    with pytest.raises(ValueError, match="^rotor_drag: must be true or false"):
        DisturbanceSpec(rotor_drag="yes")
    with pytest.raises(ValueError, match="^rotor_drag: needs model 'input'"):
        DisturbanceSpec(model="output", rotor_drag=True)
    with pytest.raises(ValueError, match="^disturbance.rotor_drag: needs controller.model 'along_reference'"):
        Scenario(path=RING, controller=ControllerSpec(model="hover"), disturbance=DisturbanceSpec(rotor_drag=True),
                 duration=2.0).resolved()


def test_drag_in_the_stage_models_is_the_velocity_derivative_through_the_force_input():
    states = np.array([_circle_state(t) for t in DT * np.arange(30)])
    inputs = np.tile(QuadrotorParams().hover_input, (30, 1))
    lin = ReferenceLinearization(DT * np.arange(30), states, inputs, dt=DT, horizon=5, discretization="zoh")
    t = 0.3
    nominal = lin.stage_model(t)
    assert np.array_equal(lin.stage_model(t, np.zeros(3)), nominal)  # no drag: the table itself
    c = np.array([0.4, 0.4, 0.1])
    A0, B0, c0 = unpack_stage_models(nominal, 5)
    A1, B1, c1 = unpack_stage_models(lin.stage_model(t, c), 5)
    Bf = force_input_matrix(DT, M, "zoh")
    first = lin.stage_indices(t)
    for k, j in enumerate(first):
        R = rotation_matrix(*states[j][ATTITUDE])
        dF = -M * R @ np.diag(c) @ R.T
        expected = np.zeros((12, 12))
        expected[:, VELOCITY] = Bf @ dF
        np.testing.assert_allclose(A1[k] - A0[k], expected, atol=1e-14)
        np.testing.assert_array_equal(B1[k], B0[k])
    R0 = rotation_matrix(*states[first[0]][ATTITUDE])
    f0 = -M * R0 @ np.diag(c) @ R0.T @ states[first[0]][VELOCITY]
    np.testing.assert_allclose(c0 - c1, np.tile(Bf @ f0, (5, 1)), atol=1e-14)
    assert drag_sensitivity(states, dt=DT, mass=M, discretization="euler").Bf[POSITION].max() == 0.0


RING = PathSpec(shape="circle", v_max=3.0, a_max=4.0)


def test_the_estimator_is_in_the_loop_by_default_along_a_path_and_not_under_the_paper_preset():
    loop = build_closed_loop(Scenario(path=RING, duration=2.0))
    assert loop.diagram.HasSubsystemNamed("drag_estimator") and loop.scenario.disturbance.rotor_drag
    hand_set = Scenario(path=RING, duration=2.0, observer_gain=0.3)  # the estimator group's defaults
    assert build_closed_loop(hand_set).diagram.HasSubsystemNamed("drag_estimator")
    off = Scenario(path=RING, duration=2.0, disturbance=DisturbanceSpec(rotor_drag=False))
    assert not build_closed_loop(off).diagram.HasSubsystemNamed("drag_estimator")
    assert not build_closed_loop(Scenario(path=RING, duration=2.0, preset="paper")).diagram.HasSubsystemNamed(
        "drag_estimator")
    assert not build_closed_loop(Scenario(duration=2.0)).diagram.HasSubsystemNamed("drag_estimator")  # a target


def test_rotor_drag_on_a_circle_is_identified_and_its_error_cut():
    drag = Scenario(path=RING, duration=14.0, plant_errors=PlantErrors(rotor_drag=(0.4, 0.4, 0.1)))
    with_estimate = simulate(drag, log_plan=False)
    without = simulate(dataclasses.replace(drag, disturbance=DisturbanceSpec(rotor_drag=False)), log_plan=False)
    assert with_estimate.metrics["tracking_rmse"] < 0.5 * without.metrics["tracking_rmse"], (
        with_estimate.metrics["tracking_rmse"], without.metrics["tracking_rmse"])


def test_the_drag_estimate_is_switched_off_in_yaml_and_on_the_command_line(tmp_path):
    import argparse

    from drake_quad.cli_fly import add_fly_arguments, scenario_from_args
    p = argparse.ArgumentParser()
    add_fly_arguments(p)
    off = scenario_from_args(p.parse_args(["--out", "o", "--path", "circle", "--no-drag-estimate"]))
    assert off.disturbance.rotor_drag is False
    on = scenario_from_args(p.parse_args(["--out", "o", "--path", "circle"])).resolved()
    assert on.disturbance.rotor_drag is True
    f = tmp_path / "s.yaml"
    f.write_text("path: {shape: circle}\ndisturbance: {rotor_drag: false}\nestimator: {rotor_drag_memory: 3.0}\n")
    loaded = Scenario.load(f)
    assert (loaded.disturbance.rotor_drag, loaded.estimator.rotor_drag_memory) == (False, 3.0)
    f.write_text("estimator: {rotor_drag_prior_std: -1}\n")
    with pytest.raises(ConfigError, match="rotor_drag_prior_std"):
        Scenario.load(f)

"""TrackingReference (drake_quad/reference/tracking_reference.py): ports, per-stage values, the
offset-free laws, and closed loops that must leave no steady tracking error."""

from __future__ import annotations

import numpy as np
import pytest

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.target_selection import TargetSelector
from drake_quad.model.dynamics import rotation_matrix
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.state import POSITION, YAW
from drake_quad.reference.flatness import flat_state_input
from drake_quad.reference.min_snap import min_snap_profile
from drake_quad.reference.paths import figure_eight_path
from drake_quad.reference.tracking_reference import TrackingReference, trajectory_reference
from drake_quad.reference.trajectories import constant_reference
from drake_quad.simulation.closed_loop import build_closed_loop, simulate_loop
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario

MODEL = hover_linear_model(dt=0.1, discretization="zoh")
N = 10
TRAJ = min_snap_profile(figure_eight_path(), v_max=1.5, a_max=2.0, start_time=1.0).with_yaw(0.3)


def _eval(system, t, d_hat=None):
    context = system.CreateDefaultContext()
    context.SetTime(t)
    if d_hat is not None:
        system.get_input_port_d_hat().FixValue(context, d_hat)
    return (system.get_output_port_x_ref().Eval(context).reshape(-1, 12),
            system.get_output_port_u_ref().Eval(context).reshape(-1, 4),
            system.get_output_port_y_ref().Eval(context))


def test_ports_and_sizes():
    system = TrackingReference(TRAJ, MODEL, horizon=N)
    assert [system.get_input_port(i).get_name() for i in range(system.num_input_ports())] == [
        "d_hat", "input_disturbance"]
    assert [system.get_output_port(i).get_name() for i in range(system.num_output_ports())] == [
        "x_ref", "u_ref", "y_ref"]
    assert system.get_output_port_x_ref().size() == (N + 1) * 12
    assert system.get_output_port_u_ref().size() == (N + 1) * 4
    assert system.get_input_port_d_hat().size() == 3 and system.get_output_port_y_ref().size() == 3
    assert system.get_input_port_input_disturbance().size() == 4
    assert ".. pydrake_system::" in TrackingReference.__doc__
    assert TrackingReference(TRAJ, MODEL, horizon=0).get_output_port_x_ref().size() == 12


@pytest.mark.parametrize("t", [7.3, 7.349])  # on the control grid (the precomputed table) and off it
def test_stage_k_is_the_flat_reference_at_t_plus_k_dt(t):
    system = TrackingReference(TRAJ, MODEL, horizon=N)
    x_ref, u_ref, y_ref = _eval(system, t)  # d_hat unconnected: zero
    times = t + MODEL.dt * np.arange(N + 1)
    expected = flat_state_input(*TRAJ.flat_outputs(times), MODEL.params)
    np.testing.assert_allclose(x_ref, expected.state, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u_ref, expected.input, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y_ref, TRAJ.position(t), atol=1e-12)
    np.testing.assert_allclose(x_ref[:, YAW], 0.3)
    assert np.abs(x_ref[:, 6:8]).max() > 0.02 and np.abs(x_ref[:, 3:6]).max() > 0.5  # moving and tilted
    ref = trajectory_reference(TRAJ, times, MODEL.params)
    np.testing.assert_allclose(ref.state, x_ref, atol=1e-12)
    state, inputs = system.reference(t)
    np.testing.assert_array_equal(state, x_ref)
    np.testing.assert_array_equal(inputs, u_ref)


def test_before_the_start_and_after_the_end_the_reference_is_held_in_hover():
    system = TrackingReference(TRAJ, MODEL, horizon=N)
    hover_u = MODEL.params.hover_input
    for t, point in ((0.0, TRAJ.position(TRAJ.start_time)), (TRAJ.end_time + 0.05, TRAJ.final_point)):
        x_ref, u_ref, _ = _eval(system, t)
        later = x_ref[-1] if t > TRAJ.end_time else x_ref[0]
        np.testing.assert_allclose(later[POSITION], point, atol=1e-12)
        np.testing.assert_allclose(later[3:12], [0, 0, 0, 0, 0, 0.3, 0, 0, 0], atol=1e-12)
    x_ref, u_ref, _ = _eval(system, TRAJ.end_time + 0.05)
    np.testing.assert_allclose(u_ref, np.tile(hover_u, (N + 1, 1)), atol=1e-12)
    # Straddling the start: stages before start_time are the first point at rest.
    x_ref, _, _ = _eval(system, TRAJ.start_time - 0.45)
    np.testing.assert_allclose(x_ref[:5, POSITION], np.tile(TRAJ.position(TRAJ.start_time), (5, 1)), atol=1e-12)


def test_output_model_shifts_only_the_position():
    d_hat = np.array([0.1, -0.2, 0.05])
    plain = _eval(TrackingReference(TRAJ, MODEL, horizon=N, disturbance_model="output"), 5.0)
    shifted = _eval(TrackingReference(TRAJ, MODEL, horizon=N, disturbance_model="output"), 5.0, d_hat)
    np.testing.assert_allclose(shifted[0][:, POSITION], plain[0][:, POSITION] - d_hat, atol=1e-12)
    np.testing.assert_array_equal(shifted[0][:, 3:], plain[0][:, 3:])
    np.testing.assert_array_equal(shifted[1], plain[1])
    np.testing.assert_array_equal(shifted[2], plain[2])  # y_ref is the trajectory's, for the log
    ignored = _eval(TrackingReference(TRAJ, MODEL, horizon=N, disturbance_model="none"), 5.0, d_hat)
    np.testing.assert_array_equal(ignored[0], plain[0])


def test_force_model_law_is_the_target_selections_shift():
    """"model": flat(nominal) + the OTS's steady-state change for d̂; in hover that is
    exactly eq. (8)'s target; "flat": the thrust vector compensates d̂ exactly."""
    d_hat = np.array([0.5, -0.3, 0.2])
    target = constant_reference([1.0, 2.0, 3.0], 10.0)
    x_ref, u_ref, _ = _eval(TrackingReference(target, MODEL, horizon=N, disturbance_model="input"), 2.0, d_hat)
    ots = TargetSelector(MODEL, disturbance_model="input").select([1.0, 2.0, 3.0], d_hat)
    np.testing.assert_allclose(x_ref, np.tile(ots.x_ref, (N + 1, 1)), atol=1e-12)
    np.testing.assert_allclose(u_ref, np.tile(ots.u_ref, (N + 1, 1)), atol=1e-12)
    assert abs(x_ref[0, 7]) > 0.05  # tilted into the force

    flat_law = TrackingReference(TRAJ, MODEL, horizon=N, disturbance_model="input", force_law="flat")
    x_ref, u_ref, _ = _eval(flat_law, 5.0, d_hat)
    accel = TRAJ.flat_outputs(5.0 + MODEL.dt * np.arange(N + 1))[0][2]
    m, g = MODEL.params.mass, MODEL.params.gravity
    for k in range(N + 1):
        thrust = np.asarray(rotation_matrix(*x_ref[k, 6:9]), float)[:, 2] * u_ref[k, 0]
        np.testing.assert_allclose(thrust, m * (accel[k] + [0, 0, g]) - d_hat, atol=1e-12)
    # An estimate that would turn the thrust downwards is capped, never an exception.
    x_ref, u_ref, _ = _eval(flat_law, 5.0, np.array([0.0, 0.0, 100.0]))
    assert np.all(np.isfinite(x_ref)) and u_ref[:, 0].min() >= 0.1 * m * g * 0.99


def test_bad_arguments_and_port_values():
    with pytest.raises(ValueError, match="^trajectory"):
        TrackingReference(figure_eight_path(), MODEL, horizon=N)
    with pytest.raises(ValueError, match="^model"):
        TrackingReference(TRAJ, MODEL.params, horizon=N)
    with pytest.raises(ValueError, match="^horizon"):
        TrackingReference(TRAJ, MODEL, horizon=-1)
    with pytest.raises(ValueError, match="^disturbance_model"):
        TrackingReference(TRAJ, MODEL, horizon=N, disturbance_model="wind")
    with pytest.raises(ValueError, match="^force_law"):
        TrackingReference(TRAJ, MODEL, horizon=N, force_law="exact")
    system = TrackingReference(TRAJ, MODEL, horizon=N, disturbance_model="input")
    with pytest.raises(ValueError, match="TrackingReference: input port 'd_hat' has a non-finite value"):
        _eval(system, 1.0, [np.nan, 0.0, 0.0])


# -- closed loops on the nonlinear plant ------------------------------------------------------

CIRCLE = PathSpec(shape="circle", profile="min_snap", v_max=0.5, a_max=0.5)  # radius 3 m: 0.083 m/s²


def _tracking_errors(scenario, *, steady_from: float):
    loop = build_closed_loop(scenario, log_plan=False)
    result = simulate_loop(loop)
    moving = (result.t >= steady_from) & (result.t <= loop.trajectory.end_time)
    position = np.linalg.norm(result.state[:, :3] - result.y_ref, axis=1)[moving]
    measured = np.linalg.norm(result.y - result.y_ref, axis=1)[moving]
    return position, measured, result


@pytest.fixture(scope="module")
def windy_heavy_circle():
    """A constant wind [0.5, −0.3, 0] N and a +10 % mass on a slow circle (0.5 m/s, radius
    3 m), tracked with the flat reference: with the force model, and without an estimate."""
    def scenario(model):
        # the hover model's force observer at L = 0.1 (the defaults would add the thrust offset)
        return Scenario(path=CIRCLE, duration=45.0, discretization="zoh",
                        controller=ControllerSpec(tracking="feedforward", model="hover",
                                                  mpc=MpcConfig(horizon=N, terminal="cost")),
                        disturbance=DisturbanceSpec(wind_force=(0.5, -0.3, 0.0), model=model, thrust_offset=False),
                        plant_errors=PlantErrors(mass_scale=1.1))
    return {model: _tracking_errors(scenario(model), steady_from=25.0) for model in ("input", "none")}


def test_force_model_leaves_no_steady_tracking_error_on_a_moving_reference(windy_heavy_circle):
    """Measured: 0.23 mm RMSE, 0.32 mm max over t ∈ [25, 45] s with the force model (what
    remains is of second order, speed² × force); 641 mm without an estimate. Bounds: 1 mm
    RMSE, 3 mm max, and at least 100× better than no estimate."""
    with_model, _, result = windy_heavy_circle["input"]
    without, _, _ = windy_heavy_circle["none"]
    rmse = float(np.sqrt(np.mean(with_model**2)))
    assert rmse <= 1e-3 and with_model.max() <= 3e-3, (rmse, with_model.max())
    assert float(np.sqrt(np.mean(without**2))) >= 100 * rmse
    # The estimate converged to the force as the hover model sees it: its horizontal
    # acceleration is g·tilt whatever the thrust, so the wind appears divided by the mass
    # ratio 1.1; in z the extra thrust for the extra mass, −0.1·m·g (and the tilt's cos term).
    m, g = MODEL.params.mass, MODEL.params.gravity
    np.testing.assert_allclose(result.d_hat[-1][:2], np.array([0.5, -0.3]) / 1.1, atol=2e-3)
    assert result.d_hat[-1][2] == pytest.approx(-0.1 * m * g, abs=0.05)


def test_output_model_makes_the_measured_output_track_the_reference():
    """An offset of 0.5 m on the measured y: the measured output tracks y_ref, the true
    position sits 0.5 m off (it must: y = C·x + d). Measured 0.09 mm RMSE of y − y_ref."""
    scenario = Scenario(path=CIRCLE, duration=45.0, discretization="zoh",
                        controller=ControllerSpec(tracking="feedforward", mpc=MpcConfig(horizon=N, terminal="cost")),
                        disturbance=DisturbanceSpec(output_offset=(0.0, 0.5, 0.0), model="output"))
    position, measured, _ = _tracking_errors(scenario, steady_from=25.0)
    assert float(np.sqrt(np.mean(measured**2))) <= 1e-3 and measured.max() <= 3e-3
    np.testing.assert_allclose(position, 0.5, atol=3e-3)


def test_the_grid_table_is_the_reference_served_at_the_ticks():
    """grid_times / grid_states / grid_inputs (what a model linearized along the reference is
    built from) are the flat reference at j·dt, cover the trajectory, and are what a tick gets."""
    system = TrackingReference(TRAJ, MODEL, horizon=N)
    times = system.grid_times
    assert times[0] <= TRAJ.start_time and times[-1] > TRAJ.end_time
    np.testing.assert_allclose(np.diff(times), MODEL.dt)
    ref = trajectory_reference(TRAJ, times, MODEL.params)
    np.testing.assert_array_equal(system.grid_states, ref.state)
    np.testing.assert_array_equal(system.grid_inputs, ref.input)
    with pytest.raises(ValueError):
        system.grid_states[0, 0] = 1.0
    j = 40
    x_ref, u_ref, _ = _eval(system, times[j])
    np.testing.assert_array_equal(x_ref, system.grid_states[j:j + N + 1])
    np.testing.assert_array_equal(u_ref, system.grid_inputs[j:j + N + 1])


def test_an_input_offset_lowers_every_stage_input_by_it():
    system = TrackingReference(TRAJ, MODEL, horizon=N)
    du = np.array([-0.4, 0.01, -0.02, 0.003])
    x0, u0 = system.reference(7.3)
    x1, u1 = system.reference(7.3, input_disturbance=du)
    np.testing.assert_array_equal(x1, x0)
    np.testing.assert_allclose(u1, u0 - du, atol=1e-15)

"""Differential flatness of the quadrotor (drake_quad/reference/flatness.py).

The strongest oracle: the flat inputs, applied open-loop to the nonlinear plant from
the flat initial state, reproduce the flat states. The trajectory is analytic (a
climbing circle with ψ(t) = 0.3 sin t), so its derivatives are exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from scipy.integrate import solve_ivp

from drake_quad.model.dynamics import quadrotor_dynamics, rotation_matrix
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.reference.flatness import FIXED_POINT_TOLERANCE, FlatnessError, flat_state_input, hover_reference

PARAMS = QuadrotorParams()
RADIUS, OMEGA, CLIMB = 2.0, 1.5, 0.3  # m, rad/s, m/s
WIND = np.array([0.4, -0.3, 0.2])  # N


def circle(t):
    """(5, T, 3) position derivatives and (3, T) yaw derivatives of a climbing circle
    with a wobble in z and ψ(t) = 0.3 sin t: all exact."""
    t = np.atleast_1d(np.asarray(t, float))
    c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
    d = np.zeros((5, len(t), 3))
    cos_k, sin_k = [c, -s, -c, s], [s, c, -s, -c]  # d^k/dτ^k of cos, sin
    for k in range(5):
        d[k, :, 0] = RADIUS * OMEGA**k * cos_k[k % 4]
        d[k, :, 1] = RADIUS * OMEGA**k * sin_k[k % 4]
    wobble = [np.sin(2 * t), 2 * np.cos(2 * t), -4 * np.sin(2 * t), -8 * np.cos(2 * t), 16 * np.sin(2 * t)]
    for k in range(5):
        d[k, :, 2] = 0.1 * wobble[k]
    d[0, :, 2] += CLIMB * t
    d[1, :, 2] += CLIMB
    yaw = np.array([0.3 * np.sin(t), 0.3 * np.cos(t), -0.3 * np.sin(t)])
    return d, yaw


def flat(t, force=None):
    return flat_state_input(*circle(t), PARAMS, force=force)


@pytest.mark.parametrize("force", [None, WIND], ids=["no wind", "wind"])
def test_flat_inputs_open_loop_reproduce_the_flat_states(force):
    """scipy (DOP853, 1e-12) on the plant's own quadrotor_dynamics, u(t) from the flat map at
    exactly t: the state after 1 s equals the flat state to ≤ 1e-6 (measured ~1e-12)."""
    x0 = flat(0.0, force).state[0]
    assert np.abs(x0[6:12]).max() > 0.1  # tilted, turning and yawing: the test is not trivial

    def rhs(t, x):
        return quadrotor_dynamics(x, flat(t, force).input[0], PARAMS, force)

    sol = solve_ivp(rhs, (0.0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    err = np.abs(sol.y[:, -1] - flat(1.0, force).state[0]).max()
    assert err <= 1e-6, err


def test_flat_inputs_drive_the_drake_plant_along_the_flat_states():
    """The same through Drake: QuadrotorPlant fed by a TrajectorySource of the flat inputs
    (a C² cubic spline through samples every 1 ms, clamped with the inputs' slopes at the
    ends) and the wind on external_force, RK5 at accuracy 1e-12: the state at 1 s matches
    the flat state to ≤ 1e-6."""
    ts = np.linspace(0.0, 1.0, 1001)
    inputs = flat(ts, WIND).input
    h = 1e-6
    du0 = (flat(h, WIND).input[0] - flat(-h, WIND).input[0]) / (2 * h)
    du1 = (flat(1 + h, WIND).input[0] - flat(1 - h, WIND).input[0]) / (2 * h)
    u_traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(ts, inputs.T, du0[:, None], du1[:, None])
    builder = DiagramBuilder()
    plant = builder.AddSystem(QuadrotorPlant(PARAMS))
    source = builder.AddSystem(TrajectorySource(u_traj))
    wind = builder.AddSystem(ConstantVectorSource(WIND))
    builder.Connect(source.get_output_port(), plant.get_input_port_u())
    builder.Connect(wind.get_output_port(), plant.get_input_port_external_force())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-12, max_step_size=1e-3),
                         simulator)
    context = simulator.get_mutable_context()
    plant.GetMyMutableContextFromRoot(context).SetContinuousState(flat(0.0, WIND).state[0])
    simulator.AdvanceTo(1.0)
    x1 = plant.GetMyContextFromRoot(context).get_continuous_state_vector().CopyToVector()
    err = np.abs(x1 - flat(1.0, WIND).state[0]).max()
    assert err <= 1e-6, err


def test_flat_state_and_input_satisfy_the_dynamics_at_random_times():
    """ẋ of the flat state (8th-order central differences, h = 1e-3 s) equals
    f(x, u, w) of the plant to ~1e-9 at 20 random times (seed 12)."""
    rng = np.random.default_rng(12)
    h = 1e-3
    weights = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
    worst = 0.0
    for t in rng.uniform(0.0, 10.0, 20):
        states = flat(t + h * np.arange(-4, 5), WIND).state
        xdot = weights @ states / h
        here = flat(t, WIND)
        f = quadrotor_dynamics(here.state[0], here.input[0], PARAMS, WIND)
        worst = max(worst, np.abs(xdot - f).max())
    assert worst <= 5e-9, worst


def test_attitude_and_thrust_are_the_plant_conventions():
    """R(φ, θ, ψ)·e3·u1 (dynamics.rotation_matrix) is the thrust vector m(p̈ + g e3) − w,
    and the angular acceleration is the derivative of the body rates."""
    t = np.linspace(0.0, 3.0, 7)
    ref = flat(t, WIND)
    d, _ = circle(t)
    for k in range(len(t)):
        phi, theta, psi = ref.state[k, 6:9]
        thrust = np.asarray(rotation_matrix(phi, theta, psi), float)[:, 2] * ref.input[k, 0]
        expected = PARAMS.mass * (d[2, k] + [0, 0, PARAMS.gravity]) - WIND
        np.testing.assert_allclose(thrust, expected, atol=1e-12)
        np.testing.assert_allclose(ref.thrust_vector[k], expected, atol=1e-12)
    h = 1e-5
    rate_dot = (flat(t + h, WIND).state[:, 9:12] - flat(t - h, WIND).state[:, 9:12]) / (2 * h)
    np.testing.assert_allclose(ref.angular_acceleration, rate_dot, atol=1e-7)
    np.testing.assert_allclose(ref.rotor_speeds_squared, ref.input @ PARAMS.mixer_inverse.T, rtol=1e-14)


def test_the_gyroscopic_fixed_point_is_solved():
    """u satisfies the torque equation with ω_r computed from that same u (to the fixed
    point's tolerance), and differs from the I_r = 0 answer by the gyroscopic term."""
    ref = flat(np.linspace(0.0, 4.0, 9))
    u, x, wdot = ref.input, ref.state, ref.angular_acceleration
    p, q = x[:, 9], x[:, 10]
    omega_r = np.sqrt(np.maximum(u @ PARAMS.mixer_inverse.T, 0.0)) @ np.array([-1.0, 1.0, -1.0, 1.0])
    ix, iy, iz, ir, arm = PARAMS.ix, PARAMS.iy, PARAMS.iz, PARAMS.rotor_inertia, PARAMS.arm_length
    r = x[:, 11]
    np.testing.assert_allclose(arm * u[:, 1], ix * wdot[:, 0] - (iy - iz) * q * r + ir * q * omega_r,
                               atol=10 * FIXED_POINT_TOLERANCE)
    np.testing.assert_allclose(arm * u[:, 2], iy * wdot[:, 1] - (iz - ix) * p * r - ir * p * omega_r,
                               atol=10 * FIXED_POINT_TOLERANCE)
    no_gyro = flat_state_input(*circle(np.linspace(0.0, 4.0, 9)), QuadrotorParams(rotor_inertia=1e-30))
    gap = np.abs(no_gyro.input[:, 1:3] - u[:, 1:3]).max()
    assert gap > 1e-4  # the gyroscopic term matters at these rates (measured ~4e-3 N)


def test_hover_and_constant_velocity_closed_forms():
    ref = hover_reference([1.0, -2.0, 3.0], 0.7, PARAMS)
    expected = np.zeros(12)
    expected[:3], expected[8] = [1.0, -2.0, 3.0], 0.7
    np.testing.assert_array_equal(ref.state, expected)
    np.testing.assert_allclose(ref.input, PARAMS.hover_input, atol=1e-15)
    d = np.zeros((5, 3))
    d[0], d[1] = [0.5, 0.0, 1.0], [1.0, -2.0, 0.5]
    moving = flat_state_input(d, np.array([-0.4, 0.0, 0.0]), PARAMS)
    np.testing.assert_allclose(moving.state[:6], np.concatenate([d[0], d[1]]))
    np.testing.assert_allclose(moving.state[6:], [0, 0, -0.4, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(moving.input, PARAMS.hover_input, atol=1e-15)
    # Hovering against a wind: tilted into it, u1 = ‖m g e3 − w‖.
    windy = hover_reference(np.zeros(3), 0.0, PARAMS, force=[0.5, 0.0, 0.0])
    assert windy.input[0] == pytest.approx(math.hypot(PARAMS.mass * PARAMS.gravity, 0.5), rel=1e-14)
    assert windy.state[7] == pytest.approx(-math.atan2(0.5, PARAMS.mass * PARAMS.gravity), rel=1e-14)


def test_shapes_are_vectorised():
    d, y = circle(np.linspace(0, 1, 6))
    one = flat_state_input(d[:, 2], y[:, 2], PARAMS)
    assert one.state.shape == (12,) and one.input.shape == (4,)
    grid = flat_state_input(d.reshape(5, 2, 3, 3), y.reshape(3, 2, 3), PARAMS)
    assert grid.state.shape == (2, 3, 12) and grid.input.shape == (2, 3, 4)
    np.testing.assert_allclose(grid.state.reshape(6, 12), flat_state_input(d, y, PARAMS).state)
    per_sample_force = flat_state_input(d, y, PARAMS, force=np.tile(WIND, (6, 1)))
    np.testing.assert_allclose(per_sample_force.input, flat_state_input(d, y, PARAMS, force=WIND).input)


def test_bad_flat_outputs_are_errors():
    d, y = circle([0.0, 1.0, 2.0])
    falling = d.copy()
    falling[2, 1, 2] = -PARAMS.gravity
    with pytest.raises(FlatnessError, match="of sample 1 does not point above the horizon"):
        flat_state_input(falling, y, PARAMS)
    with pytest.raises(ValueError, match="^position_derivatives: must have shape"):
        flat_state_input(d[:4], y, PARAMS)
    with pytest.raises(ValueError, match="^yaw_derivatives"):
        flat_state_input(d, y[:, :2], PARAMS)
    with pytest.raises(ValueError, match="^force"):
        flat_state_input(d, y, PARAMS, force=[1.0, 2.0])
    bad = d.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        flat_state_input(bad, y, PARAMS)

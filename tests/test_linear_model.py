"""hover_linear_model and the LQR ingredients."""

import math

import numpy as np
import pytest
import scipy.linalg
from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator

from drake_quad import QuadrotorParams
from drake_quad.control.terminal import lqr
from drake_quad.control.weights import default_weights
from drake_quad.model.dynamics import quadrotor_dynamics
from drake_quad.model.linear_model import hover_linear_model

P = QuadrotorParams()


def central_differences(params=P):
    x0, u0 = np.zeros(12), params.hover_input
    h = 1e-6
    Ac = np.column_stack([(quadrotor_dynamics(x0 + h * e, u0, params) - quadrotor_dynamics(x0 - h * e, u0, params))
                          / (2 * h) for e in np.eye(12)])
    Bc = np.column_stack([(quadrotor_dynamics(x0, u0 + h * e, params) - quadrotor_dynamics(x0, u0 - h * e, params))
                          / (2 * h) for e in np.eye(4)])
    Fc = np.column_stack([(quadrotor_dynamics(x0, u0, params, h * e) - quadrotor_dynamics(x0, u0, params, -h * e))
                          / (2 * h) for e in np.eye(3)])
    return Ac, Bc, Fc


@pytest.mark.parametrize("dt", [0.1, 0.05])
def test_euler_model_equals_central_differences_of_f(dt):
    m = hover_linear_model(P, dt=dt, discretization="euler")
    Ac, Bc, Fc = central_differences()
    np.testing.assert_allclose(m.A, np.eye(12) + dt * Ac, atol=1e-8)
    np.testing.assert_allclose(m.B, dt * Bc, atol=1e-8)
    np.testing.assert_allclose(m.B_force, dt * Fc, atol=1e-8)
    assert m.dt == dt and m.discretization == "euler"


def test_zoh_model_is_the_matrix_exponential():
    dt = 0.1
    m = hover_linear_model(P, dt=dt, discretization="zoh")
    Ac, Bc, Fc = central_differences()
    n, k = 12, 7
    M = np.zeros((n + k, n + k))
    M[:n, :n], M[:n, n:] = Ac, np.hstack([Bc, Fc])
    E = scipy.linalg.expm(M * dt)
    np.testing.assert_allclose(m.A, E[:n, :n], atol=1e-7)
    np.testing.assert_allclose(m.B, E[:n, n:n + 4], atol=1e-7)
    np.testing.assert_allclose(m.B_force, E[:n, n + 4:], atol=1e-7)


def test_hover_structure_follows_the_convention():
    m = hover_linear_model(P, dt=0.1)
    g, dt = P.gravity, 0.1
    assert m.A[3, 7] == pytest.approx(+g * dt)  # ẍ ≈ +g·θ
    assert m.A[4, 6] == pytest.approx(-g * dt)  # ÿ ≈ −g·φ
    assert m.B[5, 0] == pytest.approx(dt / P.mass)
    assert m.B[9, 1] == pytest.approx(dt * P.arm_length / P.ix)
    assert m.B[10, 2] == pytest.approx(dt * P.arm_length / P.iy)
    assert m.B[11, 3] == pytest.approx(dt / P.iz)  # u4 is already a torque
    np.testing.assert_array_equal(m.C, np.hstack([np.eye(3), np.zeros((3, 9))]))
    np.testing.assert_array_equal(m.u_op, P.hover_input)


def test_the_model_is_controllable():
    for disc in ("euler", "zoh"):
        m = hover_linear_model(P, dt=0.1, discretization=disc)
        assert m.controllability_rank == 12 and m.is_controllable
        assert m.controllability_matrix().shape == (12, 48)


def test_bounds_are_the_papers():
    m = hover_linear_model(P)
    np.testing.assert_allclose(m.du_lower, [-P.mass * P.gravity, -11.268, -11.268, -0.54], rtol=1e-12)
    np.testing.assert_allclose(m.du_upper, [45.072, 11.268, 11.268, 0.54], rtol=1e-12)
    np.testing.assert_allclose(m.u_lower, m.u_op + m.du_lower)
    assert list(m.bounded_states) == [6, 7]
    assert m.x_upper[6] == pytest.approx(math.pi / 9) and m.x_lower[7] == pytest.approx(-math.pi / 9)


def test_step_in_absolute_values():
    m = hover_linear_model(P)
    x = np.arange(12) * 0.01
    u = P.hover_input + 0.1
    f = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(m.step(x, u, f), m.A @ x + m.B @ (u - m.u_op) + m.B_force @ f)
    np.testing.assert_allclose(m.step(np.zeros(12), m.u_op), np.zeros(12))


def test_model_arrays_are_read_only():
    m = hover_linear_model(P)
    with pytest.raises(ValueError):
        m.A[0, 0] = 2.0


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan, math.inf, "0.1"])
def test_bad_dt_raises_naming_dt(dt):
    with pytest.raises(ValueError, match="^dt:"):
        hover_linear_model(P, dt=dt)


def test_bad_discretization_and_angle_limit():
    with pytest.raises(ValueError, match="^discretization:"):
        hover_linear_model(P, discretization="tustin")
    with pytest.raises(ValueError, match="^angle_limit:"):
        hover_linear_model(P, angle_limit=2.0)


def test_drake_dare_agrees_with_scipy_and_drake_lqr():
    m = hover_linear_model(P)
    Q, R = default_weights(m.num_states, m.num_inputs)
    design = lqr(m)
    P_scipy = scipy.linalg.solve_discrete_are(m.A, m.B, Q, R)
    np.testing.assert_allclose(design.P, P_scipy, rtol=1e-9, atol=1e-9)
    K_drake, S = DiscreteTimeLinearQuadraticRegulator(m.A, m.B, Q, R)
    np.testing.assert_allclose(design.K, -K_drake, rtol=1e-8, atol=1e-10)  # u = u_ref + K(x − x_ref)
    # The Riccati identity P = A_Kᵀ P A_K + Q + Kᵀ R K, and A_K is stable.
    AK, K = design.A_K, design.K
    np.testing.assert_allclose(AK.T @ design.P @ AK + Q + K.T @ R @ K, design.P, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(AK))) < 1

"""The plant linearized along a reference by Drake: at hover it is the hover model; away
from hover it reproduces the discrete step at the point and is first-order accurate near it."""

import numpy as np
import pytest

from drake_quad.model.dynamics import quadrotor_dynamics
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.stage_models import unpack_stage_models
from drake_quad.model.state import PITCH, ROLL, YAW
from drake_quad.reference.linearization import ReferenceLinearization, linearize_along

P = QuadrotorParams()
RNG = np.random.default_rng(3)


def flying_point():
    x = np.zeros(12)
    x[3:6] = [2.0, -1.0, 0.5]
    x[[ROLL, PITCH, YAW]] = [0.3, -0.25, 1.0]
    x[9:] = [0.4, -0.3, 0.2]
    return x, P.hover_input + np.array([1.5, 0.2, -0.1, 0.01])


@pytest.mark.parametrize("discretization", ["euler", "zoh"])
def test_at_hover_it_is_the_hover_model(discretization):
    hover = hover_linear_model(P, dt=0.1, discretization=discretization)
    A, B, c = linearize_along(np.zeros((2, 12)), np.tile(P.hover_input, (2, 1)), dt=0.1,
                              discretization=discretization)
    for j in range(2):
        np.testing.assert_allclose(A[j], hover.A, atol=1e-12)
        np.testing.assert_allclose(B[j], hover.B, atol=1e-12)
        np.testing.assert_allclose(c[j], hover.x_op - hover.A @ hover.x_op - hover.B @ hover.u_op, atol=1e-12)


def test_euler_models_reproduce_the_step_and_are_first_order_accurate():
    x, u = flying_point()
    dt = 0.1
    A, B, c = linearize_along(x[None], u[None], dt=dt)
    step = lambda x_, u_: x_ + dt * quadrotor_dynamics(x_, u_, P)  # noqa: E731  (eq. (5)'s Euler step)
    np.testing.assert_allclose(A[0] @ x + B[0] @ u + c[0], step(x, u), atol=1e-12)
    errors = []
    for h in (1e-2, 1e-3):
        dx, du = h * RNG.standard_normal(12), h * RNG.standard_normal(4)
        errors.append(np.abs(A[0] @ (x + dx) + B[0] @ (u + du) + c[0] - step(x + dx, u + du)).max())
    assert errors[1] < 0.03 * errors[0]  # O(h²): 100× smaller for a 10× smaller step (with margin)


def test_zoh_models_match_a_fine_integration_of_the_linearization():
    x, u = flying_point()
    A, B, c = linearize_along(x[None], u[None], dt=0.1, discretization="zoh")
    # Along the exact flow of the plant over dt, the affine ZOH model is exact to O(dt²·curvature);
    # at the linearization point it must be within the second-order remainder of the true step.
    from scipy.integrate import solve_ivp
    true = solve_ivp(lambda t, s: quadrotor_dynamics(s, u, P), (0, 0.1), x, rtol=1e-11, atol=1e-12).y[:, -1]
    assert np.abs(A[0] @ x + B[0] @ u + c[0] - true).max() < 5e-3


def test_the_port_serves_consecutive_stages_and_holds_the_last():
    dt, N = 0.1, 3
    x, u = flying_point()
    states = np.tile(x, (5, 1))
    states[:, 0] = np.arange(5)
    states[:, 3] = np.linspace(1.0, 2.0, 5)  # different velocities: different models
    inputs = np.tile(u, (5, 1))
    times = 2.0 + dt * np.arange(5)
    system = ReferenceLinearization(times, states, inputs, dt=dt, horizon=N)
    context = system.CreateDefaultContext()
    for t, first in ((2.0, 0), (2.1, 1), (2.3, 3), (9.0, 4), (0.0, 0)):
        context.SetTime(t)
        A, B, c = unpack_stage_models(system.get_output_port_stage_model().Eval(context), N)
        expected = np.clip(first + np.arange(N), 0, 4)
        np.testing.assert_array_equal(A, system.A[expected])
        np.testing.assert_array_equal(c, system.c[expected])


def test_bad_tables_name_the_field():
    x, u = flying_point()
    with pytest.raises(ValueError, match="^times: must be uniform"):
        ReferenceLinearization([0.0, 0.1, 0.3], np.tile(x, (3, 1)), np.tile(u, (3, 1)), dt=0.1, horizon=2)
    with pytest.raises(ValueError, match="^states, inputs"):
        linearize_along(np.zeros((3, 11)), np.zeros((3, 4)), dt=0.1)
    with pytest.raises(ValueError, match="^states, inputs: every entry must be finite"):
        linearize_along(np.full((1, 12), np.nan), np.zeros((1, 4)), dt=0.1)


@pytest.mark.parametrize("discretization", ["euler", "zoh"])
def test_it_is_drakes_first_order_taylor_approximation(discretization):
    from pydrake.systems.analysis import DiscreteTimeApproximation, SimulatorConfig
    from pydrake.systems.primitives import FirstOrderTaylorApproximation

    from drake_quad.model.plant import QuadrotorPlant
    x, u = flying_point()
    plant = QuadrotorPlant(P)
    if discretization == "euler":
        system = DiscreteTimeApproximation(plant, 0.1, SimulatorConfig(
            integration_scheme="explicit_euler", max_step_size=0.1, use_error_control=False))
    else:
        system = plant
    context = system.CreateDefaultContext()
    system.GetInputPort("external_force").FixValue(context, np.zeros(3))
    system.GetInputPort("u").FixValue(context, u)
    if discretization == "euler":
        context.SetDiscreteState(x)
    else:
        context.SetContinuousState(x)
    taylor = FirstOrderTaylorApproximation(system, context, input_port_index=system.GetInputPort("u").get_index(),
                                           output_port_index=system.GetOutputPort("state").get_index())
    if discretization == "zoh":
        taylor = DiscreteTimeApproximation(taylor, 0.1)
    A, B, c = linearize_along(x[None], u[None], dt=0.1, discretization=discretization)
    np.testing.assert_allclose(A[0], taylor.A(), atol=1e-12)
    np.testing.assert_allclose(B[0], taylor.B(), atol=1e-12)
    np.testing.assert_allclose(c[0], taylor.f0(), atol=1e-12)


def _reference_grid():
    """A min-snap figure-eight's flat reference on its tick grid, and points well away from it
    (tilted, spinning, inputs that drive a rotor below zero: the rotor-speed guard)."""
    from drake_quad.reference.tracking_reference import TrackingReference
    from drake_quad.simulation.closed_loop import build_trajectory
    from drake_quad.simulation.scenario import PathSpec, Scenario

    trajectory = build_trajectory(Scenario(path=PathSpec(shape="figure_eight", profile="min_snap", v_max=2.0,
                                                         a_max=3.0)))
    flat = TrackingReference(trajectory, hover_linear_model(P), horizon=1)
    states, inputs = flat.grid_states, flat.grid_inputs
    rng = np.random.default_rng(8)
    far_states = states + rng.normal(size=states.shape) * [1, 1, 1, 2, 2, 2, 0.4, 0.4, 2, 3, 3, 3]
    far_inputs = inputs + rng.normal(size=inputs.shape) * [3.0, 1.5, 1.5, 0.05]
    return np.vstack([states, far_states]), np.vstack([inputs, far_inputs])


@pytest.mark.parametrize("discretization", ["euler", "zoh"])
def test_the_batch_linearization_is_drakes_per_stage_one(discretization):
    from drake_quad.reference.linearization import linearize_along_drake

    states, inputs = _reference_grid()
    assert np.any(np.array([P.rotor_speeds_squared(u) for u in inputs]) < 0)  # the guard is exercised
    params = QuadrotorParams(mass=0.8, rotor_inertia=2e-4)  # not the default: params reach both paths
    fast = linearize_along(states, inputs, dt=0.1, params=params, discretization=discretization)
    oracle = linearize_along_drake(states, inputs, dt=0.1, params=params, discretization=discretization)
    on_grid = slice(0, len(states) // 2)
    for name, a, b in zip("ABc", fast, oracle):
        assert a.shape == b.shape, name
        # On the reference itself (what a flight uses): 1e-12 absolute. Far from it, where the
        # exponential of a fast continuous model has entries of a few hundred, 1e-12 relative.
        np.testing.assert_allclose(a[on_grid], b[on_grid], rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=name)

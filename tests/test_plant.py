"""QuadrotorPlant: ports, scalar conversion, and the physics against closed forms."""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.symbolic import Evaluate, Expression, Variable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.spatial.transform import Rotation

from drake_quad import QuadrotorParams, QuadrotorPlant
from drake_quad.model.dynamics import quadrotor_dynamics, rotation_matrix

P = QuadrotorParams()
RNG = np.random.default_rng(20261212)


def derivatives(x, u, f_ext=None, plant=None):
    plant = plant or QuadrotorPlant(P)
    ctx = plant.CreateDefaultContext()
    ctx.SetContinuousState(x)
    plant.GetInputPort("u").FixValue(ctx, u)
    if f_ext is not None:
        plant.GetInputPort("external_force").FixValue(ctx, f_ext)
    return plant.EvalTimeDerivatives(ctx).CopyToVector()


def random_state(scale=0.3):
    x = RNG.uniform(-scale, scale, 12)
    x[:3] = RNG.uniform(-5, 5, 3)
    return x


# -- structure ----------------------------------------------------------------

def test_ports_names_and_sizes():
    plant = QuadrotorPlant()
    assert plant.num_input_ports() == 2 and plant.num_output_ports() == 1
    assert plant.GetInputPort("u").size() == 4
    assert plant.GetInputPort("external_force").size() == 3
    assert plant.GetOutputPort("state").size() == 12
    assert plant.num_continuous_states() == 12
    assert "external_force (3)" in plant.__doc__ and "state (12)" in plant.__doc__


def test_output_is_the_state():
    plant = QuadrotorPlant()
    ctx = plant.CreateDefaultContext()
    x = random_state()
    ctx.SetContinuousState(x)
    np.testing.assert_array_equal(plant.GetOutputPort("state").Eval(ctx), x)


def test_converts_to_autodiff_and_symbolic():
    plant = QuadrotorPlant()
    ad, sym = plant.ToAutoDiffXd(), plant.ToSymbolic()
    assert ad.num_continuous_states() == 12 and sym.num_continuous_states() == 12
    assert ad.params is plant.params


def test_autodiff_derivatives_match_finite_differences_at_a_random_state():
    x, u = random_state(), P.hover_input + RNG.uniform(-0.5, 0.5, 4)
    ad = QuadrotorPlant(P).ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    xu = InitializeAutoDiff(np.concatenate([x, u]))
    ctx.SetContinuousState(xu[:12])
    ad.GetInputPort("u").FixValue(ctx, xu[12:])
    J = ExtractGradient(ad.EvalTimeDerivatives(ctx).CopyToVector())
    h = 1e-6
    J_fd = np.column_stack([
        (quadrotor_dynamics(x + h * e[:12], u + h * e[12:], P) - quadrotor_dynamics(x - h * e[:12], u - h * e[12:], P))
        / (2 * h)
        for e in np.eye(16)
    ])
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-6)


def test_symbolic_dynamics_evaluate_to_the_float_dynamics():
    xs = [Variable(f"x{i}") for i in range(12)]
    us = [Variable(f"u{i}") for i in range(4)]
    f = quadrotor_dynamics([Expression(s) for s in xs], [Expression(s) for s in us], P)
    x, u = random_state(), P.hover_input + RNG.uniform(-0.3, 0.3, 4)
    env = dict(zip(xs + us, np.concatenate([x, u])))
    np.testing.assert_allclose(Evaluate(f, env).ravel(), quadrotor_dynamics(x, u, P), rtol=1e-12, atol=1e-12)


def test_autodiff_derivative_is_finite_where_a_rotor_speed_is_zero():
    # u with Ω2² < 0: sqrt's derivative would be infinite at 0 without the guard.
    u_vals = np.array([1.0, 5.0, 0.0, 0.0])
    assert P.rotor_speeds_squared(u_vals)[1] < 0
    x = np.zeros(12)
    x[9:] = [0.3, -0.2, 0.1]
    for u_case in (u_vals, np.array([P.mass * P.gravity, 0, 0, 0]) + 0 * u_vals):
        xu = InitializeAutoDiff(np.concatenate([x, u_case]))
        f = quadrotor_dynamics(xu[:12], xu[12:], P)
        assert np.all(np.isfinite(ExtractGradient(f)))
    # Exactly zero squared speed on one rotor.
    w2 = np.array([1e5, 0.0, 1e5, 2e5])
    xu = InitializeAutoDiff(np.concatenate([x, P.mixer @ w2]))
    assert np.all(np.isfinite(ExtractGradient(quadrotor_dynamics(xu[:12], xu[12:], P))))


# -- physics against closed forms ------------------------------------------------

def test_hover_is_an_equilibrium():
    np.testing.assert_allclose(derivatives(np.zeros(12), P.hover_input), 0.0, atol=1e-12)
    x = np.zeros(12)
    x[:3] = [3.0, -2.0, 7.0]
    x[8] = 1.2  # any yaw
    np.testing.assert_allclose(derivatives(x, P.hover_input), 0.0, atol=1e-12)


def test_free_fall():
    x = random_state()
    x[9:] = 0.0
    xdot = derivatives(x, np.zeros(4))
    np.testing.assert_allclose(xdot[:3], x[3:6], atol=1e-15)
    np.testing.assert_allclose(xdot[3:6], [0.0, 0.0, -P.gravity], atol=1e-12)
    np.testing.assert_allclose(xdot[9:], 0.0, atol=1e-12)


@pytest.mark.parametrize("trial", range(5))
def test_thrust_along_body_z_for_zyx_euler_angles(trial):
    x = np.zeros(12)
    phi, theta, psi = RNG.uniform(-0.6, 0.6, 3)
    x[6:9] = phi, theta, psi
    thrust = 8.0
    xdot = derivatives(x, [thrust, 0, 0, 0])
    # Independent rotation: intrinsic Z-Y'-X'' (yaw, pitch, roll) = Rz(ψ)Ry(θ)Rx(φ).
    R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    np.testing.assert_allclose(rotation_matrix(phi, theta, psi), R, atol=1e-14)
    expected = R[:, 2] * thrust / P.mass - np.array([0, 0, P.gravity])
    np.testing.assert_allclose(xdot[3:6], expected, atol=1e-12)


def test_small_angle_signs_match_the_convention():
    # ẍ ≈ +g·θ, ÿ ≈ −g·φ at hover thrust (ERRATA.md).
    eps = 1e-4
    x = np.zeros(12)
    x[7] = eps
    assert derivatives(x, P.hover_input)[3] == pytest.approx(P.gravity * eps, rel=1e-6)
    x = np.zeros(12)
    x[6] = eps
    assert derivatives(x, P.hover_input)[4] == pytest.approx(-P.gravity * eps, rel=1e-6)


def test_external_force_adds_f_over_m():
    x = random_state()
    u = P.hover_input + RNG.uniform(-0.2, 0.2, 4)
    f = np.array([0.3, -0.5, 0.2])
    diff = derivatives(x, u, f) - derivatives(x, u)
    np.testing.assert_allclose(diff[3:6], f / P.mass, atol=1e-12)
    np.testing.assert_allclose(np.delete(diff, [3, 4, 5]), 0.0, atol=1e-15)


def test_euler_rates_agree_with_rdot_equals_r_skew_omega():
    x = random_state(0.5)
    xdot = derivatives(x, P.hover_input)
    h = 1e-6
    angles, rates = x[6:9], xdot[6:9]
    Rdot = (rotation_matrix(*(angles + h * rates)) - rotation_matrix(*(angles - h * rates))) / (2 * h)
    skew = rotation_matrix(*angles).T @ Rdot
    p, q, r = x[9:]
    np.testing.assert_allclose(skew, [[0, -r, q], [r, 0, -p], [-q, p, 0]], atol=1e-8)


def test_newton_euler_with_the_rotor_gyroscopic_term():
    p = P
    for _ in range(5):
        x = random_state(0.8)
        u = p.hover_input + RNG.uniform([-1, -0.2, -0.2, -0.01], [1, 0.2, 0.2, 0.01])
        xdot = derivatives(x, u)
        omega = x[9:]
        w = p.rotor_speeds(u)
        omega_r = -w[0] + w[1] - w[2] + w[3]
        J = p.inertia
        tau = np.array([p.arm_length * u[1], p.arm_length * u[2], u[3]])
        expected = np.linalg.solve(
            J, tau - np.cross(omega, J @ omega) - np.cross(omega, [0, 0, p.rotor_inertia * omega_r]))
        np.testing.assert_allclose(xdot[9:], expected, rtol=1e-12, atol=1e-12)


def test_positive_torque_inputs_give_positive_body_accelerations():
    x = np.zeros(12)
    for i in (1, 2, 3):
        u = P.hover_input.copy()
        u[i] += 0.01
        assert derivatives(x, u)[8 + i] > 0


def _simulate_torque_free(x0, duration=3.0):
    builder = DiagramBuilder()
    plant = builder.AddSystem(QuadrotorPlant(P))
    # Equal rotors: no torque and ω_r = 0; gravity does not act on the rotation.
    src = builder.AddSystem(ConstantVectorSource(P.hover_input))
    builder.Connect(src.get_output_port(), plant.GetInputPort("u"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(x0)
    integrator = sim.get_mutable_integrator()
    integrator.set_target_accuracy(1e-10)
    samples = []
    for t in np.linspace(0, duration, 31):
        sim.AdvanceTo(t)
        samples.append(plant.GetOutputPort("state").Eval(plant.GetMyContextFromRoot(ctx)).copy())
    return np.array(samples)


def test_torque_free_rotation_conserves_angular_momentum_and_energy():
    x0 = np.zeros(12)
    x0[9:] = [1.0, -0.7, 0.5]  # rad/s, tumbling about all axes (θ stays away from ±π/2)
    xs = _simulate_torque_free(x0, duration=1.0)
    J = P.inertia
    H = np.array([rotation_matrix(*x[6:9]) @ (J @ x[9:]) for x in xs])  # world frame
    E = np.array([0.5 * x[9:] @ J @ x[9:] for x in xs])
    assert np.max(np.abs(xs[:, 7])) < 1.2  # away from the Euler singularity
    np.testing.assert_allclose(H, np.broadcast_to(H[0], H.shape), atol=1e-7)
    np.testing.assert_allclose(E, E[0], rtol=1e-7)


def test_rotor_saturation_caps_thrust_at_the_rotor_limit():
    plant = QuadrotorPlant(P, saturate_rotors=True)
    u = np.array([100.0, 0, 0, 0])
    xdot = derivatives(np.zeros(12), u, plant=plant)
    max_thrust = 4 * P.thrust_coefficient * P.max_rotor_speed**2
    assert xdot[5] == pytest.approx(max_thrust / P.mass - P.gravity, rel=1e-12)
    # Inside the limits saturation changes nothing.
    u_ok = P.hover_input + np.array([1.0, 0.1, -0.1, 0.005])
    np.testing.assert_allclose(derivatives(np.zeros(12), u_ok, plant=plant), derivatives(np.zeros(12), u_ok))
    assert QuadrotorPlant(P, saturate_rotors=True).ToAutoDiffXd().saturate_rotors


def test_bad_params_argument():
    with pytest.raises(ValueError, match="^params:"):
        QuadrotorPlant({"mass": 1.0})


# -- the float fast path against the AutoDiffXd / symbolic path ---------------------------

def _random_cases(count):
    """States over wide angles and rates, inputs that drive rotors below zero (Ω² < 0, the
    guard) and beyond Ω_max (saturation), with and without an external force."""
    cases = []
    for i in range(count):
        x = RNG.uniform(-1.0, 1.0, 12) * [5, 5, 5, 3, 3, 3, 1.3, 1.3, 3.2, 6, 6, 6]
        u = P.hover_input + RNG.uniform(-1.0, 1.0, 4) * [40.0, 8.0, 8.0, 0.3]
        f = RNG.uniform(-3.0, 3.0, 3) if i % 2 else None
        cases.append((x, u, f))
    return cases


@pytest.mark.parametrize("saturate", [False, True])
def test_float_path_equals_the_autodiff_and_symbolic_paths(saturate):
    from pydrake.autodiffutils import AutoDiffXd, ExtractValue
    from pydrake.symbolic import Evaluate

    from drake_quad.model.dynamics import plant_constants, quadrotor_rhs
    from drake_quad.model.scalar_ops import DRAKE_OPS

    plant = QuadrotorPlant(P, saturate_rotors=saturate)
    ad = plant.ToAutoDiffXd()
    ad_ctx = ad.CreateDefaultContext()
    xs = [Variable(f"x{i}") for i in range(12)]
    us = [Variable(f"u{i}") for i in range(4)]
    fs = [Variable(f"f{i}") for i in range(3)]
    symbolic = quadrotor_rhs(DRAKE_OPS, [Expression(s) for s in xs], [Expression(s) for s in us],
                             [Expression(s) for s in fs], plant_constants(P), saturate)
    w2_max = P.max_rotor_speed**2
    hit = {"negative": 0, "saturated": 0, "omega_r": 0}
    for x, u, f in _random_cases(200):
        w2 = P.rotor_speeds_squared(u)
        hit["negative"] += bool(np.any(w2 < 0))
        hit["saturated"] += bool(np.any(w2 > w2_max))
        hit["omega_r"] += abs(P.rotor_relative_speed(u)) > 50.0
        fast = derivatives(x, u, f, plant=plant)
        ad_ctx.SetContinuousState([AutoDiffXd(e) for e in x])
        ad.GetInputPort("u").FixValue(ad_ctx, [AutoDiffXd(e) for e in u])
        ad.GetInputPort("external_force").FixValue(ad_ctx, [AutoDiffXd(e) for e in (np.zeros(3) if f is None else f)])
        slow = ExtractValue(ad.EvalTimeDerivatives(ad_ctx).CopyToVector()).ravel()
        env = dict(zip(xs + us + fs, np.concatenate([x, u, np.zeros(3) if f is None else f])))
        sym = np.array([Evaluate([e], env)[0, 0] for e in symbolic])
        for other in (slow, sym):
            np.testing.assert_allclose(fast, other, rtol=1e-12, atol=1e-12)
    # The cases reach every branch the paths could disagree on.
    assert min(hit.values()) >= 20, hit


def test_float_path_is_used_for_floats_and_raises_on_a_non_finite_state():
    plant = QuadrotorPlant(P)
    assert type(plant).DoCalcTimeDerivatives is not type(plant.ToAutoDiffXd()).DoCalcTimeDerivatives
    x = np.zeros(12)
    x[6] = np.inf  # math.sin(inf) raises in the float path: the plant's own message instead
    with pytest.raises(ValueError, match="^QuadrotorPlant: state: the time derivative is not finite"):
        derivatives(x, P.hover_input, plant=plant)
    with pytest.raises(ValueError, match="input port 'u'"):
        derivatives(np.zeros(12), [np.nan, 0, 0, 0], plant=plant)


def test_linearize_and_taylor_approximation_still_work_on_the_converted_plant():
    from pydrake.systems.primitives import FirstOrderTaylorApproximation, Linearize

    from drake_quad.model.linear_model import hover_linear_model

    plant = QuadrotorPlant(P)
    ctx = plant.CreateDefaultContext()
    plant.GetInputPort("u").FixValue(ctx, P.hover_input)
    plant.GetInputPort("external_force").FixValue(ctx, np.zeros(3))
    lin = Linearize(plant, ctx, input_port_index=plant.GetInputPort("u").get_index(),
                    output_port_index=plant.GetOutputPort("state").get_index())
    hover = hover_linear_model(P, dt=0.1, discretization="euler")
    np.testing.assert_allclose(np.eye(12) + 0.1 * lin.A(), hover.A, atol=1e-12)
    np.testing.assert_allclose(0.1 * lin.B(), hover.B, atol=1e-12)
    x, u = random_state(0.5), P.hover_input + RNG.uniform(-1, 1, 4)
    ctx.SetContinuousState(x)
    plant.GetInputPort("u").FixValue(ctx, u)
    taylor = FirstOrderTaylorApproximation(plant, ctx, input_port_index=plant.GetInputPort("u").get_index(),
                                           output_port_index=plant.GetOutputPort("state").get_index())
    np.testing.assert_allclose(taylor.A() @ x + taylor.B() @ u + taylor.f0(), derivatives(x, u, plant=plant),
                               atol=1e-12)

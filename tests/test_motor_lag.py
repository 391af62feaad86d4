"""MotorLag: ports, the derivative and the step response against their closed forms,
scalar conversion, and the plant driven through the lag."""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize

from drake_quad import ConfigError, QuadrotorParams, QuadrotorPlant
from drake_quad.model.motor_lag import MotorLag

P = QuadrotorParams()
TAU = 0.03  # s
STEP = P.hover_input + np.array([1.5, 0.2, -0.3, 0.01])


def test_ports_state_and_no_feedthrough():
    lag = MotorLag(TAU)
    assert lag.num_input_ports() == 1 and lag.num_output_ports() == 1
    assert lag.get_input_port_u().get_name() == "u" and lag.get_input_port_u().size() == 4
    assert lag.get_output_port_u_applied().get_name() == "u_applied" and lag.get_output_port_u_applied().size() == 4
    assert lag.num_continuous_states() == 4
    assert not lag.HasDirectFeedthrough(0, 0)


def test_the_state_is_the_rotor_thrusts_and_starts_at_hover():
    lag = MotorLag(TAU, params=P)
    ctx = lag.CreateDefaultContext()
    thrusts = ctx.get_continuous_state_vector().CopyToVector()
    np.testing.assert_allclose(thrusts, np.full(4, P.mass * P.gravity / 4), rtol=1e-14)
    np.testing.assert_allclose(thrusts, P.thrust_coefficient * P.rotor_speeds_squared(P.hover_input), rtol=1e-14)
    np.testing.assert_allclose(lag.get_output_port_u_applied().Eval(ctx), P.hover_input, atol=1e-14)


def test_time_derivative_is_command_minus_thrust_over_tau():
    lag = MotorLag(TAU)
    ctx = lag.CreateDefaultContext()
    thrusts = np.array([1.0, 2.0, 1.5, 0.5])
    ctx.SetContinuousState(thrusts)
    lag.get_input_port_u().FixValue(ctx, STEP)
    command = P.thrust_coefficient * P.mixer_inverse @ STEP
    np.testing.assert_allclose(lag.EvalTimeDerivatives(ctx).CopyToVector(), (command - thrusts) / TAU, rtol=1e-13)
    np.testing.assert_allclose(lag.get_output_port_u_applied().Eval(ctx), P.mixer @ thrusts / P.thrust_coefficient,
                               rtol=1e-14, atol=1e-15)


def test_step_response_is_first_order_with_time_constant_tau():
    builder = DiagramBuilder()
    lag = builder.AddNamedSystem("motor_lag", MotorLag(TAU))
    command = builder.AddNamedSystem("u", ConstantVectorSource(STEP))
    builder.Connect(command.get_output_port(), lag.get_input_port_u())
    simulator = Simulator(builder.Build())
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    ctx = simulator.get_mutable_context()
    lag_ctx = lag.GetMyContextFromRoot(ctx)
    for t in (0.5 * TAU, TAU, 3 * TAU, 10 * TAU):
        simulator.AdvanceTo(t)
        expected = STEP + (P.hover_input - STEP) * np.exp(-t / TAU)
        np.testing.assert_allclose(lag.get_output_port_u_applied().Eval(lag_ctx), expected, rtol=1e-8, atol=1e-9)


def test_set_applied_input_sets_the_state():
    lag = MotorLag(TAU)
    ctx = lag.CreateDefaultContext()
    lag.set_applied_input(ctx, STEP)
    np.testing.assert_allclose(lag.get_output_port_u_applied().Eval(ctx), STEP, rtol=1e-13, atol=1e-14)
    other = MotorLag(TAU, initial_input=STEP)
    np.testing.assert_allclose(other.get_output_port_u_applied().Eval(other.CreateDefaultContext()), STEP,
                               rtol=1e-13, atol=1e-14)


def test_linearization_is_one_over_tau_s_plus_one():
    lag = MotorLag(TAU)
    ctx = lag.CreateDefaultContext()
    lag.get_input_port_u().FixValue(ctx, P.hover_input)
    lin = Linearize(lag, ctx)
    np.testing.assert_allclose(lin.A(), -np.eye(4) / TAU, rtol=1e-12)
    # C(sI − A)⁻¹B = I/(τs + 1): DC gain I, high-frequency gain CB = I/τ, no feedthrough
    np.testing.assert_allclose(lin.C() @ np.linalg.solve(-lin.A(), lin.B()), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(lin.C() @ lin.B(), np.eye(4) / TAU, rtol=1e-10, atol=1e-9)
    np.testing.assert_array_equal(lin.D(), np.zeros((4, 4)))


def test_autodiff_derivative_gradient():
    ad = MotorLag(TAU).ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    thrusts = np.array([1.0, 2.0, 1.5, 0.5])
    xu = InitializeAutoDiff(np.concatenate([thrusts, STEP])).reshape(-1)
    ctx.SetContinuousState(xu[:4])
    ad.get_input_port_u().FixValue(ctx, xu[4:])
    gradient = ExtractGradient(ad.EvalTimeDerivatives(ctx).CopyToVector())
    np.testing.assert_allclose(gradient[:, :4], -np.eye(4) / TAU, rtol=1e-13)
    np.testing.assert_allclose(gradient[:, 4:], P.thrust_coefficient * P.mixer_inverse / TAU, rtol=1e-12)
    assert MotorLag(TAU).ToSymbolic().time_constant == TAU


def test_the_plant_through_the_lag_climbs_later_than_without():
    def height(with_lag):
        builder = DiagramBuilder()
        plant = builder.AddNamedSystem("plant", QuadrotorPlant(P))
        command = builder.AddNamedSystem("u", ConstantVectorSource(P.hover_input + [1.0, 0, 0, 0]))
        if with_lag:
            lag = builder.AddNamedSystem("motor_lag", MotorLag(TAU))
            builder.Connect(command.get_output_port(), lag.get_input_port_u())
            builder.Connect(lag.get_output_port_u_applied(), plant.get_input_port_u())
        else:
            builder.Connect(command.get_output_port(), plant.get_input_port_u())
        simulator = Simulator(builder.Build())
        simulator.get_mutable_integrator().set_target_accuracy(1e-10)
        simulator.AdvanceTo(1.0)
        return plant.GetMyContextFromRoot(simulator.get_context()).get_continuous_state_vector()[2]

    a = 1.0 / P.mass  # m/s² of the extra newton
    # z(t) = a/2·t² without the lag; with it, a·(t²/2 − τt + τ²(1 − e^(−t/τ)))
    np.testing.assert_allclose(height(False), a / 2, rtol=1e-7)
    np.testing.assert_allclose(height(True), a * (0.5 - TAU + TAU**2 * (1 - np.exp(-1 / TAU))), rtol=1e-7)


@pytest.mark.parametrize("bad, what", [
    (0.0, "0 means no motor lag"),
    (-0.01, "> 0"),
    (np.nan, "finite"),
    (np.inf, "finite"),
    ("fast", "real number"),
    (True, "real number"),
])
def test_bad_time_constants_raise_a_config_error_naming_the_field(bad, what):
    with pytest.raises(ConfigError, match=f"^motor_time_constant: .*{what}"):
        MotorLag(bad)


def test_bad_initial_input_is_refused():
    with pytest.raises(ConfigError, match="^initial_input: "):
        MotorLag(TAU, initial_input=[1.0, 2.0])


def test_a_non_finite_command_names_the_port():
    lag = MotorLag(TAU)
    ctx = lag.CreateDefaultContext()
    lag.get_input_port_u().FixValue(ctx, [np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="MotorLag: input port 'u'"):
        lag.EvalTimeDerivatives(ctx)

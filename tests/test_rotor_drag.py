"""RotorDrag: ports, the force against an independent rotation, scalar conversion, and the
plant with drag against the closed form of a coasting vehicle."""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Linearize
from scipy.spatial.transform import Rotation

from drake_quad import ConfigError, QuadrotorParams, QuadrotorPlant
from drake_quad.model.rotor_drag import RotorDrag

P = QuadrotorParams()
D = (0.4, 0.3, 0.1)
RNG = np.random.default_rng(20260519)


def drag_force(x, d=D, params=P, system=None):
    system = system or RotorDrag(d, params=params)
    ctx = system.CreateDefaultContext()
    system.get_input_port_state().FixValue(ctx, x)
    return system.get_output_port_drag_force().Eval(ctx)


def random_state():
    x = RNG.uniform(-0.6, 0.6, 12)
    x[3:6] = RNG.uniform(-5.0, 5.0, 3)
    x[8] = RNG.uniform(-np.pi, np.pi)
    return x


def independent_force(x, d=D, mass=P.mass):
    """−m·R·diag(d)·Rᵀ·v with R from scipy's intrinsic ZYX Euler angles."""
    R = Rotation.from_euler("ZYX", [x[8], x[7], x[6]]).as_matrix()
    return -mass * R @ np.diag(d) @ R.T @ x[3:6]


# -- structure ---------------------------------------------------------------------

def test_ports_names_sizes_and_feedthrough():
    drag = RotorDrag(D)
    assert drag.num_input_ports() == 1 and drag.num_output_ports() == 1
    assert drag.get_input_port_state().size() == 12 and drag.get_input_port_state().get_name() == "state"
    assert drag.get_output_port_drag_force().size() == 3
    assert drag.get_output_port_drag_force().get_name() == "drag_force"
    assert drag.num_continuous_states() == 0 and drag.num_discrete_state_groups() == 0
    assert drag.HasDirectFeedthrough(0, 0)
    assert drag.drag == D and drag.params == P


# -- behaviour ---------------------------------------------------------------------

def test_force_matches_an_independent_rotation_at_random_states():
    for _ in range(50):
        x = random_state()
        np.testing.assert_allclose(drag_force(x), independent_force(x), rtol=1e-12, atol=1e-13)


def test_level_flight_closed_form_and_the_true_mass_scales_it():
    x = np.zeros(12)
    x[3:6] = [1.0, -2.0, 3.0]
    np.testing.assert_allclose(drag_force(x), -P.mass * np.array([0.4 * 1.0, 0.3 * -2.0, 0.1 * 3.0]), rtol=1e-14)
    heavy = QuadrotorParams(mass=2 * P.mass)
    np.testing.assert_allclose(drag_force(x, params=heavy), 2 * drag_force(x), rtol=1e-14)


def test_yawed_by_90_degrees_the_body_y_coefficient_damps_world_x():
    x = np.zeros(12)
    x[3], x[8] = 1.0, np.pi / 2  # world x is then the body's −y axis
    np.testing.assert_allclose(drag_force(x), [-P.mass * D[1], 0.0, 0.0], atol=1e-15)


def test_drag_only_dissipates_and_vanishes_at_rest():
    for _ in range(50):
        x = random_state()
        assert drag_force(x) @ x[3:6] <= 1e-12
        x[3:6] = 0.0
        np.testing.assert_array_equal(drag_force(x), np.zeros(3))


def test_autodiff_gradient_with_respect_to_velocity_is_minus_m_r_d_rt():
    ad = RotorDrag(D).ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    x = random_state()
    ad.get_input_port_state().FixValue(ctx, InitializeAutoDiff(x).reshape(-1))
    out = ad.get_output_port_drag_force().Eval(ctx)
    R = Rotation.from_euler("ZYX", [x[8], x[7], x[6]]).as_matrix()
    np.testing.assert_allclose(ExtractValue(out).ravel(), drag_force(x), rtol=1e-14)
    np.testing.assert_allclose(ExtractGradient(out)[:, 3:6], -P.mass * R @ np.diag(D) @ R.T, rtol=1e-12, atol=1e-14)
    assert np.all(ExtractGradient(out)[:, :3] == 0.0) and np.all(ExtractGradient(out)[:, 9:] == 0.0)


def test_symbolic_conversion_keeps_the_coefficients():
    sym = RotorDrag(D).ToSymbolic()
    assert sym.drag == D and sym.get_output_port_drag_force().size() == 3


def _plant_with_drag(builder, wind=(0.0, 0.0, 0.0), u=None):
    plant = builder.AddNamedSystem("plant", QuadrotorPlant(P))
    drag = builder.AddNamedSystem("rotor_drag", RotorDrag(D, params=P))
    total = builder.AddNamedSystem("external_force", Adder(2, 3))
    source = builder.AddNamedSystem("wind", ConstantVectorSource(np.asarray(wind, float)))
    builder.Connect(plant.get_output_port_state(), drag.get_input_port_state())
    builder.Connect(drag.get_output_port_drag_force(), total.get_input_port(0))
    builder.Connect(source.get_output_port(), total.get_input_port(1))
    builder.Connect(total.get_output_port(), plant.get_input_port_external_force())
    if u is not None:
        thrust = builder.AddNamedSystem("u", ConstantVectorSource(np.asarray(u, float)))
        builder.Connect(thrust.get_output_port(), plant.get_input_port_u())
    return plant


def test_wired_to_the_plant_there_is_no_algebraic_loop_and_coasting_decays_exponentially():
    builder = DiagramBuilder()
    plant = _plant_with_drag(builder, u=P.hover_input)
    diagram = builder.Build()  # an algebraic loop would raise here
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    x0 = np.zeros(12)
    x0[3:5] = [2.0, -1.0]
    ctx = simulator.get_mutable_context()
    plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(x0)
    t = 2.0
    simulator.AdvanceTo(t)
    x = plant.GetMyContextFromRoot(ctx).get_continuous_state_vector().CopyToVector()
    # Level, with hover thrust: v_i(t) = v_i(0)·e^(−d_i t), p_i(t) = v_i(0)(1 − e^(−d_i t))/d_i.
    decay = np.exp(-np.array(D[:2]) * t)
    np.testing.assert_allclose(x[3:5], x0[3:5] * decay, rtol=1e-7)
    np.testing.assert_allclose(x[:2], x0[3:5] * (1 - decay) / np.array(D[:2]), rtol=1e-7)
    np.testing.assert_allclose(x[[2, 5, 6, 7, 8, 9, 10, 11]], 0.0, atol=1e-9)


def test_linearizing_the_plant_with_drag_gives_minus_d_on_the_velocity():
    builder = DiagramBuilder()
    plant = _plant_with_drag(builder)
    builder.ExportInput(plant.get_input_port_u(), "u")
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(ctx, P.hover_input)
    lin = Linearize(diagram, ctx)
    np.testing.assert_allclose(lin.A()[3:6, 3:6], -np.diag(D), atol=1e-14)
    # the rest of the hover linearization is the plant's own
    alone = QuadrotorPlant(P)
    actx = alone.CreateDefaultContext()
    alone.get_input_port_u().FixValue(actx, P.hover_input)
    alone.get_input_port_external_force().FixValue(actx, np.zeros(3))
    ref = Linearize(alone, actx, input_port_index=alone.get_input_port_u().get_index(),
                    output_port_index=alone.get_output_port_state().get_index())
    difference = lin.A() - ref.A()
    difference[3:6, 3:6] += np.diag(D)
    np.testing.assert_allclose(difference, 0.0, atol=1e-14)


# -- bad input ---------------------------------------------------------------------

@pytest.mark.parametrize("bad, what", [
    ((-0.1, 0.0, 0.0), ">= 0"),
    ((np.nan, 0.0, 0.0), "finite"),
    ((np.inf, 0.0, 0.0), "finite"),
    ((0.1, 0.2), "3 numbers"),
    ((0.1, 0.2, 0.3, 0.4), "3 numbers"),
    (0.3, "3 numbers"),
    ("abc", "list of numbers"),
])
def test_bad_coefficients_raise_a_config_error_naming_the_field(bad, what):
    with pytest.raises(ConfigError, match=f"^rotor_drag: .*{what}"):
        RotorDrag(bad)


def test_bad_params_are_refused():
    with pytest.raises(ConfigError, match="^params: "):
        RotorDrag(D, params="heavy")

"""controller.model: along_reference — the MPC predicts with the plant linearized at every
stage's flat reference, and the force observer estimates with the same model."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_quad import cli
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.estimation.observer import InputDisturbanceObserver
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.stage_models import pack_stage_models
from drake_quad.simulation.closed_loop import build_closed_loop, simulate
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario

MODEL = hover_linear_model()
FIG8 = PathSpec(shape="figure_eight", profile="min_snap", v_max=1.0, a_max=1.0)
ALONG = ControllerSpec(tracking="feedforward", model="along_reference", mpc=MpcConfig(horizon=10, terminal="cost"))


def tracking_rmse_after(result, t0=2.0):
    e = np.linalg.norm(result.position - result.y_ref, axis=1)[result.t >= t0]
    return float(np.sqrt(np.mean(e**2)))


def test_the_loop_wires_the_linearization_to_the_controller_and_the_observer():
    loop = build_closed_loop(Scenario(path=FIG8, controller=ALONG, disturbance=DisturbanceSpec(model="input")),
                             loggers=False)
    lin = loop.diagram.GetSubsystemByName("reference_linearization")
    assert loop.controller.config.prediction_model == "along_reference"
    assert lin.get_output_port_stage_model().size() == loop.controller.get_input_port_stage_model().size()
    assert loop.observer.get_input_port_stage_model().size() == 12 * 12 + 12 * 4 + 12
    # The table is the tracking reference's own grid: the model of a stage is taken at its reference.
    ref = loop.diagram.GetSubsystemByName("tracking_reference")
    np.testing.assert_array_equal(lin.stage_indices(ref.grid_times[3]), 3 + np.arange(10))


def test_along_the_reference_a_figure_eight_is_tracked_far_closer_than_with_the_hover_model():
    # ZOH: the stage models are the plant's own one-step maps to first order. (With Euler they
    # are eq. (5)'s Euler steps, which the continuous plant does not take: no better than hover.)
    bound = 1e-3
    base = Scenario(path=FIG8, discretization="zoh", controller=ALONG, disturbance=DisturbanceSpec(model="none"))
    along = tracking_rmse_after(simulate(base, log_plan=False))
    hover_controller = ControllerSpec(tracking="feedforward", model="hover", mpc=MpcConfig(horizon=10, terminal="cost"))
    hover = tracking_rmse_after(simulate(base.replace(controller=hover_controller), log_plan=False))
    assert along < bound and along < 0.6 * hover, (along, hover)


def test_the_observer_predicts_with_the_stage_model_it_is_given():
    """With a stage model (A, B, c) that is not the hover model, a constant force is recovered at
    the rate (1 − L) when the plant is that model; the hover observer would be biased."""
    rng = np.random.default_rng(4)
    A = np.asarray(MODEL.A) + 0.02 * rng.standard_normal((12, 12)) * (np.asarray(MODEL.A) != 0)
    B = np.asarray(MODEL.B) * 1.1
    c = 0.01 * rng.standard_normal(12)
    L, w = 0.3, np.array([0.2, -0.4, 0.1])
    obs = InputDisturbanceObserver(MODEL, L, along_reference=True)
    ctx = obs.CreateDefaultContext()
    sim = Simulator(obs, ctx)
    obs.get_input_port_stage_model().FixValue(ctx, pack_stage_models(A[None], B[None], c[None]))
    x, u_prev, errors = np.zeros(12), MODEL.u_op, []
    for k in range(10):
        obs.get_input_port_state().FixValue(ctx, x)
        obs.get_input_port_u().FixValue(ctx, u_prev)
        errors.append(np.linalg.norm(w - obs.get_output_port_d_hat().Eval(ctx)))
        sim.AdvanceTo(k * MODEL.dt + 1e-9)
        u = MODEL.u_op + rng.uniform(-0.1, 0.1, 4)
        x, u_prev = A @ x + B @ u + c + MODEL.B_force @ w, u
    for k in range(2, 10):
        assert errors[k] == pytest.approx((1 - L) * errors[k - 1], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("text,needle", [
    ("controller: {model: exact}", "controller.model: must be one of 'hover', 'along_reference'"),
    ("controller: {model: along_reference}", "controller.model: 'along_reference' needs kind 'mpc' and tracking"),
    ("controller: {model: along_reference, tracking: feedforward, mpc: {terminal: cost+set}}",
     "controller.model: 'along_reference' cannot use terminal 'cost+set'"),
    ("controller: {model: along_reference, tracking: feedforward, kind: lqr, mpc: {terminal: cost}}",
     "needs kind 'mpc'"),
])
def test_bad_model_settings_name_the_key_and_file(tmp_path, text, needle):
    f = tmp_path / "s.yaml"
    f.write_text(text + "\n")
    with pytest.raises(ConfigError) as info:
        Scenario.load(f)
    assert str(info.value).startswith(f"{f}: ") and needle in str(info.value), str(info.value)


def test_the_model_flag(tmp_path, capsys):
    args = cli.build_parser().parse_args(["fly", "--out", "x", "--path", "figure_eight", "--profile", "min_snap",
                                          "--tracking", "feedforward", "--model", "along_reference",
                                          "--terminal", "cost"])
    assert cli.scenario_from_args(args).controller.model == "along_reference"
    assert cli.main(["fly", "--out", str(tmp_path / "x"), "--model", "along_reference"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model: 'along_reference' needs kind 'mpc' and tracking 'feedforward'" in err[0]


def test_the_thrust_offset_observer_recovers_a_horizontal_force_and_a_thrust_offset():
    """[w_x, w_y, δT] through E = [B_force e_x, B_force e_y, B e_u1], at the rate (1 − L) on the
    linear model whatever the inputs; d_hat carries [ŵ_x, ŵ_y, 0], input_disturbance [δT̂, 0, 0, 0]."""
    rng = np.random.default_rng(8)
    L, w, dT = 0.3, np.array([0.4, -0.25, 0.0]), -0.6
    obs = InputDisturbanceObserver(MODEL, L, thrust_offset=True)
    ctx = obs.CreateDefaultContext()
    sim = Simulator(obs, ctx)
    x, u_prev, errors = np.zeros(12), MODEL.u_op, []
    for k in range(10):
        obs.get_input_port_state().FixValue(ctx, x)
        obs.get_input_port_u().FixValue(ctx, u_prev)
        force, du = obs.get_output_port_d_hat().Eval(ctx), obs.get_output_port_input_disturbance().Eval(ctx)
        assert force[2] == 0.0 and np.all(du[1:] == 0.0)
        errors.append(np.linalg.norm(np.r_[force[:2] - w[:2], du[0] - dT]))
        sim.AdvanceTo(k * MODEL.dt + 1e-9)
        u = MODEL.u_op + rng.uniform(-0.2, 0.2, 4)
        x, u_prev = MODEL.step(x, u + [dT, 0, 0, 0], w), u
    for k in range(2, 10):
        assert errors[k] == pytest.approx((1 - L) * errors[k - 1], rel=1e-8, abs=1e-12)


def test_a_mass_error_on_a_fast_circle_needs_the_thrust_offset():
    """+10 % mass at 5 m/s on the 3 m circle (40° of tilt): a constant world-frame force cannot
    follow a disturbance that turns with the thrust; the thrust offset can."""
    base = Scenario(dt=0.1, discretization="zoh", observer_gain=0.3, duration=9.0,
                    path=PathSpec(shape="circle", profile="min_snap", v_max=5.0, a_max=10.0),
                    controller=ControllerSpec(tracking="feedforward", model="along_reference", max_tilt=0.8,
                                              mpc=MpcConfig(horizon=10, terminal="cost")),
                    disturbance=DisturbanceSpec(model="input", thrust_offset=False),
                    plant_errors=PlantErrors(mass_scale=1.1))
    force_only = tracking_rmse_after(simulate(base, log_plan=False), 4.0)
    with_thrust = tracking_rmse_after(simulate(base.replace(disturbance=DisturbanceSpec(
        model="input", thrust_offset=True)), log_plan=False), 4.0)
    assert with_thrust < 0.02 < 0.1 < force_only, (with_thrust, force_only)


@pytest.mark.parametrize("text,needle", [
    ("disturbance: {thrust_offset: true, model: output}", "disturbance.thrust_offset: needs model 'input'"),
    ("disturbance: {thrust_offset: true, model: input}", "disturbance.thrust_offset: needs controller.tracking"),
    ("disturbance: {thrust_offset: 1, model: input}", "disturbance.thrust_offset: expected true or false"),
])
def test_bad_thrust_offset_settings_name_the_key(tmp_path, text, needle):
    f = tmp_path / "s.yaml"
    f.write_text(text + "\n")
    with pytest.raises(ConfigError) as info:
        Scenario.load(f)
    assert needle in str(info.value), str(info.value)


def test_the_input_disturbance_port_enters_the_prediction():
    from drake_quad.control.mpc import MpcConfig, MpcController
    controller = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost"))
    context = controller.CreateDefaultContext()
    x, target, du = np.zeros(12), np.r_[1.0, 1.0, 1.0, np.zeros(9)], np.array([-0.5, 0.0, 0.0, 0.0])
    controller.get_input_port_state().FixValue(context, x)
    controller.get_input_port_x_ref().FixValue(context, target)
    controller.get_input_port_u_ref().FixValue(context, MODEL.u_op)
    controller.get_input_port_input_disturbance().FixValue(context, du)
    simulator = Simulator(controller, context)
    simulator.AdvanceTo(1e-9)
    expected = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost")).solve(x, target, MODEL.u_op,
                                                                              input_disturbance=du)
    np.testing.assert_allclose(controller.get_output_port_u().Eval(simulator.get_context()), expected.u, atol=1e-12)
    plan = expected.plan
    np.testing.assert_allclose(plan[1], MODEL.step(x, expected.input_plan[0] + du), atol=1e-9)

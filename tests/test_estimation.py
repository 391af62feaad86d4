"""OutputSensor, the two disturbance observers and the target selection."""

import cvxpy as cp
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_quad.control.target_selection import (
    OptimalTargetSelection,
    OtsStatus,
    TargetSelector,
    TargetUnreachableError,
)
from drake_quad.estimation.observer import DisturbanceObserver, InputDisturbanceObserver, observer_gain
from drake_quad.estimation.sensor import GaussianNoise, OutputSensor, gaussian_sample
from drake_quad.model.linear_model import hover_linear_model

MODEL = hover_linear_model()


# -- sensor -------------------------------------------------------------------------

def _sensor_log(sensor, x, duration):
    builder = DiagramBuilder()
    s = builder.AddSystem(sensor)
    src = builder.AddSystem(ConstantVectorSource(x))
    builder.Connect(src.get_output_port(), s.GetInputPort("state"))
    log = LogVectorOutput(s.GetOutputPort("y"), builder, MODEL.dt)
    log_d = LogVectorOutput(s.GetOutputPort("d"), builder, MODEL.dt)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sensor.set_seed(sim.get_mutable_context(), 0) if sensor.noise is not None else None
    sim.AdvanceTo(duration)
    ctx = sim.get_context()
    return log.FindLog(ctx).sample_times(), log.FindLog(ctx).data().T, log_d.FindLog(ctx).data().T


def test_sensor_adds_the_offset_from_its_step_time():
    x = np.zeros(12)
    x[:3] = [1.0, 2.0, 3.0]
    t, y, d = _sensor_log(OutputSensor(MODEL, offset=(0.0, 0.5, 0.0), step_time=1.0), x, 2.0)
    before, after = t < 1.0 - 1e-9, t >= 1.0 - 1e-9
    np.testing.assert_allclose(y[before], np.broadcast_to([1, 2, 3], y[before].shape), atol=1e-15)
    np.testing.assert_allclose(y[after], np.broadcast_to([1, 2.5, 3], y[after].shape), atol=1e-15)
    np.testing.assert_allclose(d[after], np.broadcast_to([0, 0.5, 0], d[after].shape))


def test_sensor_noise_has_the_requested_std_per_axis():
    sigma = np.array([0.01, 0.02, 0.05])
    t, y, _ = _sensor_log(OutputSensor(MODEL, noise_std=sigma), np.zeros(12), 200.0)
    assert len(t) == 2001
    std = y.std(axis=0)
    # 2001 samples: the sample std is within ~4/sqrt(2·2001) ≈ 6 % of σ.
    np.testing.assert_allclose(std, sigma, rtol=0.07)
    assert abs(np.corrcoef(y[:-1, 0], y[1:, 0])[0, 1]) < 0.1  # a new sample every tick


def test_noise_samples_are_a_function_of_seed_and_index():
    noise = GaussianNoise(3, period=0.1, seed=4)
    ctx = noise.CreateDefaultContext()
    np.testing.assert_array_equal(noise.get_output_port().Eval(ctx), gaussian_sample(4, 0))
    sim = Simulator(noise, ctx)
    sim.AdvanceTo(0.25)  # updates at 0.0, 0.1, 0.2
    np.testing.assert_array_equal(noise.get_output_port().Eval(ctx), gaussian_sample(4, 3))
    assert not np.allclose(gaussian_sample(4, 3), gaussian_sample(5, 3))


def test_sensor_rejects_bad_arguments():
    with pytest.raises(ValueError, match="^noise_std:"):
        OutputSensor(MODEL, noise_std=-0.1)
    with pytest.raises(ValueError, match="^offset:"):
        OutputSensor(MODEL, offset=(0, 1))
    with pytest.raises(ValueError, match="^step_time:"):
        OutputSensor(MODEL, step_time=-1)


# -- observers ------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [0.0, 2.0, -0.5, np.diag([0.1, 0.1, 2.5])])
def test_observer_gain_must_make_i_minus_l_stable(bad):
    with pytest.raises(ValueError, match="^L:.*unit disk"):
        observer_gain(bad)


def test_output_observer_error_contracts_by_i_minus_l():
    L = 0.3
    obs = DisturbanceObserver(MODEL, L)
    ctx = obs.CreateDefaultContext()
    x = np.zeros(12)
    d = np.array([0.2, -0.5, 0.1])
    obs.GetInputPort("state").FixValue(ctx, x)
    obs.GetInputPort("y").FixValue(ctx, MODEL.C @ x + d)
    sim = Simulator(obs, ctx)
    errors = []
    for k in range(6):
        errors.append(d - obs.GetOutputPort("d_hat").Eval(ctx))
        sim.AdvanceTo((k + 1) * MODEL.dt - 1e-9)
    for e0, e1 in zip(errors, errors[1:]):
        np.testing.assert_allclose(e1, (1 - L) * e0, atol=1e-14)
    np.testing.assert_allclose(errors[0], (1 - L) * d)  # the first output already uses y_0


def test_force_observer_recovers_a_constant_force_on_the_linear_model():
    L = 0.4
    obs = InputDisturbanceObserver(MODEL, L)
    ctx = obs.CreateDefaultContext()
    w = np.array([0.3, -0.2, 0.5])
    rng = np.random.default_rng(1)
    x = np.zeros(12)
    estimates = []
    sim = Simulator(obs, ctx)
    u_prev = MODEL.u_op
    for k in range(12):
        u = MODEL.u_op + rng.uniform(-0.1, 0.1, 4)  # any inputs: the error dynamics do not depend on them
        obs.GetInputPort("state").FixValue(ctx, x)
        obs.GetInputPort("u").FixValue(ctx, u_prev)
        estimates.append(obs.GetOutputPort("d_hat").Eval(ctx).copy())
        sim.AdvanceTo(k * MODEL.dt + 1e-9)
        x, u_prev = MODEL.step(x, u, w), u
    err = [np.linalg.norm(w - e) for e in estimates]
    assert err[0] == pytest.approx(np.linalg.norm(w))  # nothing seen yet
    for k in range(2, 12):
        assert err[k] == pytest.approx((1 - L) * err[k - 1], rel=1e-9, abs=1e-12)


# -- target selection ------------------------------------------------------------------------

def _check_steady_state(target, d_hat, disturbance_model):
    dx, du = target.x_ref - MODEL.x_op, target.u_ref - MODEL.u_op
    w = d_hat if disturbance_model == "input" else np.zeros(3)
    np.testing.assert_allclose(MODEL.A @ dx + MODEL.B @ du + MODEL.B_force @ w, dx, atol=1e-9)


def test_output_model_target_is_the_offset_hover_point():
    sel = TargetSelector(MODEL, disturbance_model="output")
    t = sel.select([1.0, 1.0, 1.0], [0.0, 0.5, 0.0])
    np.testing.assert_allclose(t.x_ref, np.concatenate([[1.0, 0.5, 1.0], np.zeros(9)]), atol=1e-12)
    np.testing.assert_allclose(t.u_ref, MODEL.u_op, atol=1e-12)
    assert t.status == OtsStatus.EXACT
    _check_steady_state(t, np.zeros(3), "output")


def test_input_model_target_tilts_against_the_force():
    sel = TargetSelector(MODEL, disturbance_model="input")
    w = np.array([0.5, -0.3, 0.2])
    t = sel.select([1.0, 2.0, 3.0], w)
    _check_steady_state(t, w, "input")
    np.testing.assert_allclose(MODEL.C @ t.x_ref, [1, 2, 3], atol=1e-12)
    mg = MODEL.params.mass * MODEL.params.gravity
    assert t.x_ref[7] == pytest.approx(-w[0] / mg)  # pitch back against +x wind
    assert t.x_ref[6] == pytest.approx(w[1] / mg)
    assert t.u_ref[0] - mg == pytest.approx(-w[2])


@pytest.mark.parametrize("model", ["output", "input"])
def test_targets_match_the_qp_of_eq_8_and_an_independent_solve(model):
    fast = TargetSelector(MODEL, disturbance_model=model)
    qp = TargetSelector(MODEL, disturbance_model=model, fast_path=False)  # always the MathematicalProgram
    rng = np.random.default_rng(3)
    M = np.block([[np.eye(12) - MODEL.A, -MODEL.B], [MODEL.C, np.zeros((3, 4))]])
    for _ in range(4):
        y_ref, d_hat = rng.uniform(-3, 3, 3), rng.uniform(-0.5, 0.5, 3)
        a, b = fast.select(y_ref, d_hat), qp.select(y_ref, d_hat)
        z = cp.Variable(16)
        w = d_hat if model == "input" else np.zeros(3)
        y_t = y_ref - (d_hat if model == "output" else 0)
        cons = [M @ z == np.concatenate([MODEL.B_force @ w, y_t]), cp.abs(z[6:8]) <= np.pi / 9,
                z[12:] >= MODEL.du_lower, z[12:] <= MODEL.du_upper]
        cp.Problem(cp.Minimize(0.5 * cp.sum_squares(z)), cons).solve(solver="CLARABEL")
        for t in (a, b):
            np.testing.assert_allclose(np.concatenate([t.x_ref, t.u_ref - MODEL.u_op]), z.value, atol=1e-6)
            _check_steady_state(t, d_hat, model)
            assert t.status == OtsStatus.EXACT


def test_unreachable_target_gives_the_nearest_admissible_one_or_an_error():
    w = np.array([3.0, 0.0, 0.0])  # needs θ = −0.47 rad to hover: beyond 20°
    sel = TargetSelector(MODEL, disturbance_model="input")
    t = sel.select([1.0, 1.0, 1.0], w)
    assert t.status == OtsStatus.UNREACHABLE
    assert abs(t.x_ref[7]) <= np.pi / 9 + 1e-6  # admissible
    assert t.x_ref[7] == pytest.approx(-np.pi / 9, abs=1e-4)  # as much tilt as allowed
    strict = TargetSelector(MODEL, disturbance_model="input", strict=True)
    with pytest.raises(TargetUnreachableError, match="no steady state inside the state and input bounds"):
        strict.select([1.0, 1.0, 1.0], w)


def test_ots_system_is_direct_feedthrough_with_stages():
    ots = OptimalTargetSelection(MODEL, stages=3)
    ctx = ots.CreateDefaultContext()
    refs = np.array([[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    ots.GetInputPort("y_ref").FixValue(ctx, refs.ravel())
    ots.GetInputPort("d_hat").FixValue(ctx, [0.0, 0.1, 0.0])
    x_ref = ots.GetOutputPort("x_ref").Eval(ctx).reshape(3, 12)
    np.testing.assert_allclose(x_ref[:, :3], refs - [0, 0.1, 0], atol=1e-12)
    assert ots.GetOutputPort("u_ref").size() == 12 and ots.GetOutputPort("status").Eval(ctx)[0] == 0
    assert ots.HasDirectFeedthrough(0, 0) and ots.HasDirectFeedthrough(1, 0)
    with pytest.raises(ValueError, match="input port 'y_ref'"):
        ots.GetInputPort("y_ref").FixValue(ctx, np.full(9, np.nan))
        ots.GetOutputPort("x_ref").Eval(ctx)


@pytest.mark.parametrize("model", ["output", "input", "none"])
def test_ots_system_selects_every_stage_at_once_as_the_selector_does_one_by_one(model, monkeypatch):
    S = 11
    ots = OptimalTargetSelection(MODEL, disturbance_model=model, stages=S)
    ctx = ots.CreateDefaultContext()
    rng = np.random.default_rng(4)
    refs, d_hat = rng.uniform(-3, 3, (S, 3)), np.array([0.4, -0.3, 0.2])
    ots.GetInputPort("y_ref").FixValue(ctx, refs.ravel())
    ots.GetInputPort("d_hat").FixValue(ctx, d_hat)
    calls = []
    monkeypatch.setattr(ots.selector, "select", lambda *a: calls.append(a))
    x_ref = ots.GetOutputPort("x_ref").Eval(ctx).reshape(S, 12)
    u_ref = ots.GetOutputPort("u_ref").Eval(ctx).reshape(S, 4)
    assert calls == [] and ots.GetOutputPort("status").Eval(ctx)[0] == OtsStatus.EXACT  # no stage needed the QP
    monkeypatch.undo()
    one_by_one = TargetSelector(MODEL, disturbance_model=model)
    for k in range(S):
        t = one_by_one.select(refs[k], d_hat)
        np.testing.assert_allclose(x_ref[k], t.x_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(u_ref[k], t.u_ref, rtol=1e-12, atol=1e-12)


def test_ots_system_sends_only_the_stages_a_bound_excludes_to_the_qp():
    ots = OptimalTargetSelection(MODEL, disturbance_model="input", stages=3)
    ctx = ots.CreateDefaultContext()
    ots.GetInputPort("y_ref").FixValue(ctx, np.tile([1.0, 1.0, 1.0], 3))
    ots.GetInputPort("d_hat").FixValue(ctx, [3.0, 0.0, 0.0])  # needs θ = −0.47 rad: beyond 20°, every stage
    x_ref = ots.GetOutputPort("x_ref").Eval(ctx).reshape(3, 12)
    expected = TargetSelector(MODEL, disturbance_model="input").select([1.0, 1.0, 1.0], [3.0, 0.0, 0.0])
    np.testing.assert_allclose(x_ref, np.tile(expected.x_ref, (3, 1)), atol=1e-9)
    assert ots.GetOutputPort("status").Eval(ctx)[0] == OtsStatus.UNREACHABLE
def _tick_through(system, inputs, outputs, ticks, seed=7):
    """Feed random inputs tick by tick (outputs read before each tick's update, as the
    diagram does); returns the outputs per tick and the inputs used."""
    ctx, rng, seen, fed = system.CreateDefaultContext(), np.random.default_rng(seed), [], []
    for k in range(ticks):
        values = {name: make(rng) for name, make in inputs.items()}
        for name, value in values.items():
            system.GetInputPort(name).FixValue(ctx, value)
        seen.append({name: system.GetOutputPort(name).Eval(ctx).copy() for name in outputs})
        fed.append(values)
        ctx.SetTime(k * MODEL.dt)
        ctx.get_mutable_discrete_state().SetFrom(system.EvalUniquePeriodicDiscreteUpdate(ctx))
    return seen, fed


def test_output_observer_is_the_plain_formula_tick_after_tick():
    L = np.diag([0.2, 0.3, 0.5])
    seen, fed = _tick_through(DisturbanceObserver(MODEL, L), {"y": lambda r: r.normal(size=3),
                                                              "state": lambda r: r.normal(size=12)}, ["d_hat"], 20)
    d = np.zeros(3)
    for out, inp in zip(seen, fed):
        d = d + L @ (inp["y"] - MODEL.C @ inp["state"] - d)
        np.testing.assert_allclose(out["d_hat"], d, rtol=0, atol=1e-14)


@pytest.mark.parametrize("thrust", [False, True])
@pytest.mark.parametrize("along", [False, True])
def test_force_observer_is_the_plain_formula_tick_after_tick(thrust, along):
    from drake_quad.model.stage_models import pack_stage_models, unpack_stage_models

    L = 0.3
    obs = InputDisturbanceObserver(MODEL, L, thrust_offset=thrust, along_reference=along)
    A0, B0 = MODEL.A, MODEL.B
    inputs = {"state": lambda r: r.normal(size=12), "u": lambda r: MODEL.u_op + r.normal(size=4)}
    if along:
        inputs["stage_model"] = lambda r: pack_stage_models(A0[None] + 0.01 * r.normal(size=(1, 12, 12)),
                                                            B0[None] + 0.01 * r.normal(size=(1, 12, 4)),
                                                            0.01 * r.normal(size=(1, 12)))
    outputs = ["d_hat"] + (["input_disturbance"] if thrust else [])
    seen, fed = _tick_through(obs, inputs, outputs, 15)
    A, B, c = A0, B0, MODEL.x_op - A0 @ MODEL.x_op - B0 @ MODEL.u_op
    d, x_prev = np.zeros(3), None
    for out, inp in zip(seen, fed):
        if x_prev is not None:
            E = np.column_stack([MODEL.B_force[:, :2], B[:, 0]]) if thrust else MODEL.B_force
            d = d + L * np.linalg.pinv(E) @ (inp["state"] - (A @ x_prev + B @ inp["u"] + c + E @ d))
        force = np.array([d[0], d[1], 0.0]) if thrust else d
        np.testing.assert_allclose(out["d_hat"], force, rtol=0, atol=1e-12)
        if thrust:
            np.testing.assert_allclose(out["input_disturbance"], [d[2], 0, 0, 0], rtol=0, atol=1e-12)
        x_prev = inp["state"]
        if along:  # the next tick predicts with the model read at this one
            (A,), (B,), (c,) = unpack_stage_models(inp["stage_model"], 1)

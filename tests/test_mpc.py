"""MpcController: against an independent solve, against the LQR, its constraints,
the Lyapunov decrease, fallbacks, configuration errors and the Drake ports."""

import math

import cvxpy as cp
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_quad.control.constraints import input_polytope
from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.control.lqr import LqrController
from drake_quad.control.mpc import MpcController, MpcInfeasibleError
from drake_quad.control.mpc_config import TERMINAL_MODES, MpcConfig
from drake_quad.control.terminal import lqr, terminal_level_set
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import ControllerSpec, Scenario

MODEL = hover_linear_model()
U_RANGE = MODEL.u_upper - MODEL.u_lower
TARGET = np.concatenate([[1.0, 1.0, 1.0], np.zeros(9)])
RNG = np.random.default_rng(7)


def independent_solve(model, x0, x_ref, u_ref, *, N, terminal, beta=1.0, c=None, w=(0.0, 0.0, 0.0)):
    """Eq. (6)/(11) written from scratch in absolute variables, solved by cvxpy+Clarabel."""
    Q, R = 0.1 * np.eye(12), 0.01 * np.eye(4)
    P = lqr(model).P
    X, U = cp.Variable((N + 1, 12)), cp.Variable((N, 4))
    cons = [X[0] == x0]
    cost = 0
    for k in range(N):
        cons += [X[k + 1] == model.x_op + model.A @ (X[k] - model.x_op) + model.B @ (U[k] - model.u_op)
                 + model.B_force @ np.asarray(w)]
        cons += [U[k] >= model.u_lower, U[k] <= model.u_upper]
        cons += [X[k + 1][6:8] >= -math.pi / 9, X[k + 1][6:8] <= math.pi / 9]
        cost += cp.quad_form(X[k] - x_ref, Q) + cp.quad_form(U[k] - u_ref, R)
    if terminal in ("cost", "cost+set"):
        cost += beta * cp.quad_form(X[N] - x_ref, P)
    if terminal in ("set", "cost+set"):
        cons += [cp.quad_form(X[N] - x_ref, P) <= c]
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-9, tol_gap_rel=1e-9, tol_feas=1e-9)
    return prob, U.value, X.value


def start_near(x_ref, scale):
    x = x_ref + scale * RNG.uniform(-1, 1, 12)
    x[6:8] = np.clip(x[6:8], -0.2, 0.2)
    return x


CASES = [(N, mode) for N in (1, 3, 5, 12) for mode in TERMINAL_MODES]


@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
@pytest.mark.parametrize("N,mode", CASES)
def test_first_input_equals_an_independent_solve(N, mode):
    u_ref = MODEL.u_op
    c = terminal_level_set(MODEL, TARGET, u_ref)
    # Far starts make the bounds active; near starts keep the terminal set reachable.
    starts = [np.zeros(12)] if mode in ("none", "cost") else []
    starts += [start_near(TARGET, 0.15), start_near(TARGET, 0.3)]
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal=mode, beta=2.0))
    compared = 0
    for x0 in starts:
        prob, U, X = independent_solve(MODEL, x0, TARGET, u_ref, N=N, terminal=mode, beta=2.0, c=c)
        sol = controller.solve(x0, TARGET, u_ref)
        if prob.status not in ("optimal", "optimal_inaccurate"):
            assert sol.status == MpcStatus.INFEASIBLE
            continue
        assert sol.status == MpcStatus.OPTIMAL
        np.testing.assert_array_less(np.abs(sol.u - U[0]) / U_RANGE, 1e-4)
        np.testing.assert_allclose(sol.cost, prob.value, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(sol.plan, X, atol=1e-3)
        compared += 1
    assert compared >= 1


def test_a_bound_is_active_in_the_comparison():
    # Guard that the comparison above exercises the constraints, not only the KKT of an equality QP.
    prob, U, X = independent_solve(MODEL, np.zeros(12), TARGET * 3, MODEL.u_op, N=12, terminal="cost")
    at_angle = np.any(np.abs(np.abs(X[1:, 6:8]) - math.pi / 9) < 1e-6)
    at_input = np.any(np.minimum(np.abs(U - MODEL.u_lower), np.abs(U - MODEL.u_upper)) < 1e-6)
    assert at_angle or at_input
    sol = MpcController(MODEL, MpcConfig(horizon=12, terminal="cost")).solve(np.zeros(12), TARGET * 3, MODEL.u_op)
    np.testing.assert_array_less(np.abs(sol.u - U[0]) / U_RANGE, 1e-4)


def test_disturbance_force_enters_the_prediction():
    w = np.array([0.3, -0.2, 0.1])
    prob, U, X = independent_solve(MODEL, np.zeros(12), TARGET, MODEL.u_op, N=8, terminal="cost", w=w)
    sol = MpcController(MODEL, MpcConfig(horizon=8, terminal="cost")).solve(
        np.zeros(12), TARGET, MODEL.u_op, disturbance_force=w)
    np.testing.assert_array_less(np.abs(sol.u - U[0]) / U_RANGE, 1e-4)


@pytest.mark.parametrize("N", [1, 2, 5, 20, 40])
def test_mpc_equals_lqr_when_no_constraint_is_active(N):
    design = lqr(MODEL)
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", beta=1.0, eps_abs=1e-9, eps_rel=1e-9))
    for _ in range(3):
        x = TARGET + 0.02 * RNG.standard_normal(12)
        sol = controller.solve(x, TARGET, MODEL.u_op)
        u_lqr = MODEL.u_op + design.K @ (x - TARGET)
        np.testing.assert_allclose(sol.u, u_lqr, atol=1e-6)
        # With P as terminal cost, V_N* is the infinite-horizon cost (x − x_ref)ᵀP(x − x_ref).
        e = x - TARGET
        assert sol.cost == pytest.approx(e @ design.P @ e, rel=1e-6)


def test_lqr_controller_matches_the_law_and_shares_the_ports():
    lq = LqrController(MODEL, horizon=5)
    x = TARGET + 0.1
    sol = lq.solve(x, TARGET, MODEL.u_op)
    np.testing.assert_allclose(sol.u, MODEL.u_op + lqr(MODEL).K @ (x - TARGET))
    assert sol.status == MpcStatus.UNCONSTRAINED and sol.plan.shape == (6, 12)
    mpc = MpcController(MODEL, MpcConfig(horizon=5))
    for sys_ in (lq, mpc):
        names_in = [sys_.get_input_port(i).get_name() for i in range(sys_.num_input_ports())]
        names_out = [sys_.get_output_port(i).get_name() for i in range(sys_.num_output_ports())]
        assert names_in == ["state", "x_ref", "u_ref", "disturbance_force", "input_disturbance"]
        assert names_out == ["u", "status", "fallback", "fallback_count", "solve_time", "cost", "plan", "input_plan"]


@pytest.mark.parametrize("mode", TERMINAL_MODES)
@pytest.mark.parametrize("constraints", ["box", "rotor"])
def test_every_plan_satisfies_its_constraints(mode, constraints):
    N = 10
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal=mode, input_constraints=constraints))
    U = input_polytope(MODEL, constraints)
    design = controller.problem.lqr
    solved = 0
    for x0 in [np.zeros(12), start_near(TARGET, 0.3), start_near(TARGET, 0.6)]:
        sol = controller.solve(x0, TARGET, MODEL.u_op)
        if sol.status != MpcStatus.OPTIMAL:
            continue
        solved += 1
        tol = 1e-5
        assert np.all(np.abs(sol.plan[1:, 6:8]) <= math.pi / 9 + tol)
        assert U.violation_many(sol.input_plan).max() <= tol * np.abs(U.h).max()
        assert U.violation(sol.u) <= 1e-9 * np.abs(U.h).max()  # the applied input is projected
        for k in range(N):  # the plan obeys the model
            np.testing.assert_allclose(sol.plan[k + 1], MODEL.step(sol.plan[k], sol.input_plan[k]), atol=1e-5)
        if mode in ("set", "cost+set"):
            e = sol.plan[-1] - TARGET
            assert e @ design.P @ e <= sol.level * (1 + 1e-4) + 1e-7
    assert solved >= 1


def test_rotor_constraints_are_tighter_than_the_box():
    # The box admits u2 = 11 N at hover thrust; no rotor can give it (Ω2² < 0).
    U = input_polytope(MODEL, "rotor")
    u = MODEL.u_op + np.array([0, 11.0, 0, 0])
    assert input_polytope(MODEL, "box").violation(u) == 0 and U.violation(u) > 0


@pytest.mark.parametrize("N", [5, 10])
def test_lyapunov_decrease_on_the_linear_model(N):
    """§IV: V_N*(x⁺) − V_N*(x) ≤ −ℓ(x, u) whenever the step is feasible; once feasible,
    always feasible (recursive feasibility). From the origin, N = 5 cannot reach the
    terminal set in 5 steps (min V_f(x_5) = 1.70 > c* = 0.37), so its first steps are
    infeasible and the clipped-LQR fallback flies them; N = 10 is feasible at once."""
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost+set"))
    Q, R = controller.config.Q, controller.config.R
    x, prev, records = np.zeros(12), None, []
    for _ in range(80):
        sol = controller.solve(x, TARGET, MODEL.u_op, previous=prev)
        e, du = x - TARGET, sol.u - MODEL.u_op
        records.append((sol.status, sol.cost, e @ Q @ e + du @ R @ du))
        x, prev = MODEL.step(x, sol.u), sol
    status = np.array([r[0] for r in records])
    first = int(np.argmax(status == MpcStatus.OPTIMAL))
    assert np.all(status[first:] == MpcStatus.OPTIMAL)
    assert np.all(status[:first] == MpcStatus.INFEASIBLE)
    if N == 10:
        assert first == 0
    else:
        assert first > 0
    V = np.array([r[1] for r in records[first:]])
    ell = np.array([r[2] for r in records[first:]])
    decrease = V[1:] - V[:-1] + ell[:-1]
    assert np.all(decrease <= 1e-6 * V[:-1] + 1e-9), decrease.max()
    assert np.linalg.norm(x[:3] - TARGET[:3]) < 1e-3


def test_terminal_set_checks_and_vertices_are_conservative():
    from drake_quad.control.terminal import terminal_set
    for target in (TARGET, np.concatenate([[0.0, -2.0, 3.0], np.zeros(9)])):
        for constraints in ("box", "rotor"):
            exact = terminal_set(MODEL, target, MODEL.u_op, method="exact", input_constraints=constraints)
            vert = terminal_set(MODEL, target, MODEL.u_op, method="vertices", input_constraints=constraints)
            assert 0 < vert.c <= exact.c
            assert exact.check(num_samples=5000).ok and vert.check(num_samples=5000).ok
            # c* is the largest: 0.1 % more violates a bound at some boundary point.
            from dataclasses import replace
            assert not replace(exact, c=exact.c * 1.001).check(num_samples=100).ok


def test_target_on_a_bound_gives_an_empty_terminal_set():
    x_ref = TARGET.copy()
    x_ref[6] = math.pi / 9 + 0.01
    assert terminal_level_set(MODEL, x_ref, MODEL.u_op) == 0.0


def test_infeasible_start_falls_back_to_bounded_finite_inputs():
    controller = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost"))
    x0 = np.zeros(12)
    x0[6], x0[9] = 0.34, 3.0  # φ_1 = φ_0 + dt·p_0 = 0.64 rad whatever the input
    sol = controller.solve(x0, TARGET, MODEL.u_op)
    assert sol.status == MpcStatus.INFEASIBLE and sol.fallback == Fallback.CLIPPED_LQR
    assert np.all(np.isfinite(sol.u)) and np.all(sol.u >= MODEL.u_lower) and np.all(sol.u <= MODEL.u_upper)
    assert math.isnan(sol.cost)


def test_strict_mode_says_what_was_infeasible():
    controller = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost", fallback="strict"))
    x0 = np.zeros(12)
    x0[6], x0[9] = 0.34, 3.0
    with pytest.raises(MpcInfeasibleError, match=r"roll φ of the first predicted step is 0.64"):
        controller.solve(x0, TARGET, MODEL.u_op)
    far = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost+set", fallback="strict"))
    with pytest.raises(MpcInfeasibleError, match="terminal set"):
        far.solve(np.zeros(12), TARGET, MODEL.u_op)


def test_injected_failures_use_the_shifted_plan_then_the_lqr():
    N = 4
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", fault_injection_period=1))
    good = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost")).solve(np.zeros(12), TARGET, MODEL.u_op)
    prev, x = good, MODEL.step(np.zeros(12), good.u)
    fallbacks = []
    for k in range(N + 1):
        sol = controller.solve(x, TARGET, MODEL.u_op, previous=prev)
        assert sol.status == MpcStatus.SOLVER_FAILED
        assert np.all(np.isfinite(sol.u)) and np.all(sol.u >= MODEL.u_lower) and np.all(sol.u <= MODEL.u_upper)
        fallbacks.append(sol.fallback)
        if sol.fallback == Fallback.SHIFTED_PLAN:
            np.testing.assert_allclose(sol.u, np.clip(good.input_plan[k + 1], MODEL.u_lower, MODEL.u_upper))
        prev, x = sol, MODEL.step(x, sol.u)
    assert fallbacks == [Fallback.SHIFTED_PLAN] * (N - 1) + [Fallback.CLIPPED_LQR] * 2


def _one_tick(system, x, x_ref, u_ref):
    context = system.CreateDefaultContext()
    system.GetInputPort("state").FixValue(context, x)
    system.GetInputPort("x_ref").FixValue(context, x_ref)
    system.GetInputPort("u_ref").FixValue(context, u_ref)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(1e-9)  # processes the update at t = 0
    return simulator.get_context()


def test_the_system_holds_the_solution_of_its_update():
    controller = MpcController(MODEL, MpcConfig(horizon=6, terminal="cost"))
    x = start_near(TARGET, 0.2)
    context = _one_tick(controller, x, TARGET, MODEL.u_op)
    expected = MpcController(MODEL, MpcConfig(horizon=6, terminal="cost")).solve(x, TARGET, MODEL.u_op)
    np.testing.assert_allclose(controller.GetOutputPort("u").Eval(context), expected.u, atol=1e-9)
    np.testing.assert_allclose(controller.GetOutputPort("plan").Eval(context), expected.plan.ravel(), atol=1e-9)
    assert controller.GetOutputPort("status").Eval(context)[0] == MpcStatus.OPTIMAL
    assert controller.GetOutputPort("cost").Eval(context)[0] == pytest.approx(expected.cost)
    assert controller.GetOutputPort("plan").size() == 7 * 12 and controller.GetOutputPort("input_plan").size() == 24


def test_before_the_first_update_the_output_is_hover():
    controller = MpcController(MODEL, MpcConfig(horizon=3, terminal="cost"))
    context = controller.CreateDefaultContext()
    np.testing.assert_array_equal(controller.GetOutputPort("u").Eval(context), MODEL.u_op)


@pytest.mark.parametrize("port", ["state", "x_ref", "u_ref"])
def test_non_finite_port_value_names_the_port(port):
    controller = MpcController(MODEL, MpcConfig(horizon=3, terminal="cost"))
    values = {"state": np.zeros(12), "x_ref": TARGET, "u_ref": MODEL.u_op.copy()}
    values[port] = values[port].copy()
    values[port][1] = np.nan
    with pytest.raises(ValueError, match=f"input port '{port}'"):
        _one_tick(controller, values["state"], values["x_ref"], values["u_ref"])
    with pytest.raises(ValueError, match=f"input port '{port}'"):
        controller.solve(values["state"], values["x_ref"], values["u_ref"])


def test_preview_with_a_constant_target_equals_one_target():
    N = 6
    one = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost+set"))
    per_stage = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost+set", preview=True))
    x = start_near(TARGET, 0.2)
    a = one.solve(x, TARGET, MODEL.u_op)
    b = per_stage.solve(x, np.tile(TARGET, (N + 1, 1)), np.tile(MODEL.u_op, (N + 1, 1)))
    np.testing.assert_allclose(a.u, b.u, atol=1e-7)
    assert per_stage.GetInputPort("x_ref").size() == (N + 1) * 12
    assert per_stage.GetInputPort("u_ref").size() == (N + 1) * 4


BAD_CONFIGS = [
    ("horizon", 0), ("horizon", 2.5), ("horizon", True), ("horizon", 10**20),
    ("Q", -np.eye(12)), ("Q", np.ones((3, 3))), ("Q", np.triu(np.ones((12, 12)))), ("Q", "big"),
    ("R", np.zeros((4, 4))), ("R", [1.0, 1.0, 1.0]), ("R", np.full((4, 4), np.nan)),
    ("terminal", "both"), ("beta", -1.0), ("beta", math.inf), ("level_method", "sampling"),
    ("input_constraints", "polytope"), ("solver", "cplex"), ("eps_abs", 0.0), ("eps_rel", -1e-3),
    ("max_iterations", 0), ("fallback", "crash"), ("fault_injection_period", -1), ("preview", "yes"),
]


@pytest.mark.parametrize("name,value", BAD_CONFIGS)
def test_bad_config_values_raise_naming_the_field(name, value):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        MpcConfig(**{name: value})


def test_a_qp_solver_with_a_terminal_set_is_refused():
    with pytest.raises(ValueError, match="^solver:.*conic"):
        MpcConfig(terminal="cost+set", solver="osqp")


def test_weights_accept_scalars_and_diagonals():
    a = MpcConfig(Q=0.1, R=[0.01] * 4)
    np.testing.assert_array_equal(a.Q, 0.1 * np.eye(12))
    np.testing.assert_array_equal(a.R, 0.01 * np.eye(4))


def test_preview_with_moving_targets_matches_an_independent_solve():
    N, beta = 6, 3.0
    xs = np.zeros((N + 1, 12))
    xs[:, 0] = np.linspace(0.2, 0.8, N + 1)  # a target that moves along x, one per stage
    us = np.tile(MODEL.u_op, (N + 1, 1))
    P = lqr(MODEL).P
    X, U = cp.Variable((N + 1, 12)), cp.Variable((N, 4))
    x0 = np.zeros(12)
    cons, cost = [X[0] == x0], 0
    for k in range(N):
        cons += [X[k + 1] == MODEL.A @ X[k] + MODEL.B @ (U[k] - MODEL.u_op), U[k] >= MODEL.u_lower,
                 U[k] <= MODEL.u_upper, cp.abs(X[k + 1][6:8]) <= math.pi / 9]
        cost += 0.1 * cp.sum_squares(X[k] - xs[k]) + 0.01 * cp.sum_squares(U[k] - us[k])
    cost += beta * cp.quad_form(X[N] - xs[N], P)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-9, tol_gap_rel=1e-9, tol_feas=1e-9)
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", beta=beta, preview=True))
    sol = controller.solve(x0, xs.ravel(), us.ravel())  # flat, as on the ports
    np.testing.assert_array_less(np.abs(sol.u - U.value[0]) / U_RANGE, 1e-4)
    assert sol.cost == pytest.approx(prob.value, rel=1e-4)


def _rollout(x, inputs, w=np.zeros(3)):  # noqa: B008
    plan = [np.asarray(x, float)]
    for u in inputs:
        plan.append(MODEL.step(plan[-1], u, w))
    return np.array(plan)


def test_the_plan_is_computed_when_read_and_stays_the_steps_own():
    controller = MpcController(MODEL, MpcConfig(horizon=6, terminal="cost"))
    x1, x2, w = start_near(TARGET, 0.2), start_near(TARGET, 0.3), np.array([0.3, -0.2, 0.1])
    x1_value = x1.copy()
    first = controller.solve(x1, TARGET, MODEL.u_op)
    assert first._plan is None and first.theta is not None  # nothing built at the step
    x1[:] = 0.0  # the caller's array is not what the plan is computed from
    second = controller.solve(x2, TARGET, MODEL.u_op, disturbance_force=w)
    np.testing.assert_array_equal(first.plan[0], x1_value)
    np.testing.assert_allclose(first.plan, _rollout(first.plan[0], first.input_plan), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(second.plan, _rollout(x2, second.input_plan, w), rtol=1e-12, atol=1e-12)
    assert first.plan is first.plan  # computed once


def test_the_plan_port_is_computed_from_the_held_step():
    controller = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost", fault_injection_period=2))
    context = controller.CreateDefaultContext()
    x, w = start_near(TARGET, 0.2), np.array([0.2, 0.1, -0.1])
    for name, value in (("state", x), ("x_ref", TARGET), ("u_ref", MODEL.u_op), ("disturbance_force", w)):
        controller.GetInputPort(name).FixValue(context, value)
    np.testing.assert_array_equal(controller.GetOutputPort("plan").Eval(context), np.tile(MODEL.x_op, 6))
    simulator = Simulator(controller, context)
    simulator.AdvanceTo(1e-9)  # an optimal step: its plan from the held θ and inputs
    plan = controller.GetOutputPort("plan").Eval(simulator.get_context()).reshape(6, 12)
    inputs = controller.GetOutputPort("input_plan").Eval(simulator.get_context()).reshape(5, 4)
    np.testing.assert_allclose(plan, _rollout(x, inputs, w), rtol=1e-12, atol=1e-12)
    simulator.AdvanceTo(MODEL.dt + 1e-9)  # an injected fault: the shifted plan's prediction, held as it is
    ctx = simulator.get_context()
    assert controller.GetOutputPort("fallback").Eval(ctx)[0] == Fallback.SHIFTED_PLAN
    expected = controller._rollout(x, inputs[1:], TARGET[None].repeat(6, 0), MODEL.u_op[None].repeat(6, 0), w,
                                   None)[0]
    np.testing.assert_allclose(controller.GetOutputPort("plan").Eval(ctx).reshape(6, 12), expected, atol=1e-12)


def test_a_step_keeps_no_array_but_what_its_solution_owns():
    import tracemalloc

    N = 8
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost"))
    x = start_near(TARGET, 0.2)
    kept = [controller.solve(x, TARGET, MODEL.u_op) for _ in range(5)]  # warm: every buffer exists
    control = str(__import__("pathlib").Path(controller.problem.__module__.replace(".", "/")).parent)
    numpy_domain = tracemalloc.DomainFilter(True, 389047)  # numpy reports its array data in this domain
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot().filter_traces([numpy_domain])
        for _ in range(20):
            x = MODEL.step(x, kept[-1].u)
            kept.append(controller.solve(x, TARGET, MODEL.u_op))
        after = tracemalloc.take_snapshot().filter_traces([numpy_domain])
    finally:
        tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename") if control in s.traceback[0].filename)
    # Per step: DAQP's solution vector (the input plan) and θ = [x_0, ŵ, δû, 1] (20 numbers), nothing else.
    assert grown <= 20 * 8 * (N * 4 + 20)
    backend = controller.problem.backend
    assert backend._f.base is backend._buf and backend._lower.base is backend._buf


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning", "ignore:overflow:RuntimeWarning")
def test_a_non_finite_state_is_named_and_leaves_the_workspace_intact():
    controller = MpcController(MODEL, MpcConfig(horizon=6, terminal="cost"))
    fresh = MpcController(MODEL, MpcConfig(horizon=6, terminal="cost"))
    x = start_near(TARGET, 0.2)
    controller.solve(x, TARGET, MODEL.u_op)
    for bad in (np.inf, -np.inf, np.nan):
        state = x.copy()
        state[4] = bad
        with pytest.raises(ValueError, match="MpcController: input port 'state' has a non-finite value"):
            controller.solve(state, TARGET, MODEL.u_op)
    huge = x.copy()
    huge[0] = 1e200  # finite, but every product with it overflows: a failed step, not an error
    sol = controller.solve(huge, TARGET, MODEL.u_op)
    assert sol.status == MpcStatus.SOLVER_FAILED and np.all(np.isfinite(sol.u))
    np.testing.assert_allclose(controller.solve(x, TARGET, MODEL.u_op).u, fresh.solve(x, TARGET, MODEL.u_op).u,
                               rtol=1e-12, atol=1e-12)


def test_held_outputs_that_a_tick_leaves_unchanged_keep_their_values():
    """The update writes only the scalars that changed: every tick fails here (injected), so the status
    and fallback groups are written once and must still read SOLVER_FAILED and CLIPPED_LQR afterwards."""
    controller = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost", fault_injection_period=1,
                                                fallback="lqr"))
    context = controller.CreateDefaultContext()
    for name, value in (("state", np.zeros(12)), ("x_ref", TARGET), ("u_ref", MODEL.u_op)):
        controller.GetInputPort(name).FixValue(context, value)
    simulator = Simulator(controller, context)
    for k in range(4):
        simulator.AdvanceTo(k * MODEL.dt + 1e-9)
        ctx = simulator.get_context()
        held = [controller.GetOutputPort(p).Eval(ctx)[0] for p in ("status", "fallback", "fallback_count")]
        assert held == [MpcStatus.SOLVER_FAILED, Fallback.CLIPPED_LQR, k + 1]
# --- Solver faults and starts outside the feasible set, through whole flights ----------------------------


ANGLE_LIMIT = math.pi / 9
TARGET_POSITION = (1.0, 1.0, 1.0)


def short_flight(**changes) -> Scenario:
    controller = changes.pop("controller", ControllerSpec(mpc=MpcConfig(horizon=8, terminal="cost")))
    return Scenario(target=TARGET_POSITION, duration=changes.pop("duration", 10.0), controller=controller, **changes)


# ----------------------------------------------------------------------------
# A solver that fails every k-th step
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fault_free():
    return simulate(short_flight())


@pytest.mark.parametrize("fallback,k", [("shift_then_lqr", 3), ("shift_then_lqr", 2), ("lqr", 4), ("lqr", 1)])
def test_injected_solver_faults_use_the_fallback_are_counted_and_the_flight_converges(fallback, k, fault_free):
    result = simulate(short_flight(controller=ControllerSpec(mpc=MpcConfig(
        horizon=8, terminal="cost", fallback=fallback, fault_injection_period=k))))
    T = result.num_ticks
    injected = (np.arange(T) + 1) % k == 0
    status, used = result.status.astype(int), result.fallback.astype(int)
    assert np.all(status[injected] == MpcStatus.SOLVER_FAILED)
    assert np.all(np.isin(status[~injected], [MpcStatus.OPTIMAL, MpcStatus.INACCURATE]))
    # Every injected fault, and nothing else, used a fallback; both counts agree.
    np.testing.assert_array_equal(used != Fallback.NONE, injected)
    assert result.metrics["fallback_count"] == result.metrics["solver_failures"] == int(injected.sum())
    if fallback == "shift_then_lqr" and k > 1:
        # The step after an optimal solve shifts that solve's plan.
        assert np.all(used[injected] == Fallback.SHIFTED_PLAN)
    else:
        assert np.all(used[injected] == Fallback.CLIPPED_LQR)
    assert np.all(np.isnan(result.cost[injected])) and np.all(np.isfinite(result.cost[~injected]))
    # The flight goes on and still converges, inside the bounds.
    m = result.metrics
    assert m["final_error"] < 0.01 and m["max_input_violation"] == 0.0
    assert m["settling_time"] < 10.0
    assert m["final_error"] < 10 * fault_free.metrics["final_error"] + 1e-3


def test_injected_faults_in_strict_mode_stop_the_flight_saying_why():
    scenario = short_flight(controller=ControllerSpec(mpc=MpcConfig(horizon=8, terminal="cost", fallback="strict",
                                                                    fault_injection_period=5)))
    with pytest.raises(MpcInfeasibleError, match="fault injection"):
        simulate(scenario)


# ----------------------------------------------------------------------------
# A start outside the feasible set
# ----------------------------------------------------------------------------


def _tilted_start(plant_kind: str) -> tuple:
    x0 = np.zeros(12)
    x0[6], x0[9] = 0.4, 1.0  # roll beyond π/9 and a roll rate pushing it further: φ_1 = 0.5 rad (Euler)
    return tuple(x0)


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
@pytest.mark.parametrize("terminal,fallback", [("cost", "shift_then_lqr"), ("cost+set", "shift_then_lqr"),
                                               ("cost", "lqr")])
def test_a_start_outside_the_feasible_set_is_infeasible_then_recovers(plant, terminal, fallback):
    scenario = Scenario(preset="paper", plant=plant, initial_state=_tilted_start(plant), target=TARGET_POSITION,
                        duration=12.0,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal=terminal, fallback=fallback)))
    result = simulate(scenario)
    assert result.status[0] == MpcStatus.INFEASIBLE and result.fallback[0] == Fallback.CLIPPED_LQR
    assert np.all(np.isfinite(result.u)) and result.metrics["max_input_violation"] == 0.0
    # It recovers: the solves become optimal, the attitude returns inside the bound
    # within a second and stays there, and the flight reaches the target.
    recovered = int(np.flatnonzero(result.status == MpcStatus.OPTIMAL)[0])
    assert np.all(result.status[recovered:] == MpcStatus.OPTIMAL)
    after = result.t >= 1.0
    assert np.all(np.abs(result.state[after, 6:8]) <= ANGLE_LIMIT + 1e-9)
    assert result.metrics["final_error"] < 0.01


@pytest.mark.parametrize("terminal", ["cost", "cost+set"])
def test_a_start_outside_the_feasible_set_in_strict_mode_is_a_clear_error(terminal):
    scenario = Scenario(preset="paper", initial_state=_tilted_start("nonlinear"), target=TARGET_POSITION, duration=5.0,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal=terminal, fallback="strict")))
    with pytest.raises(MpcInfeasibleError, match=r"roll φ of the first predicted step is 0\.5, outside "
                                                 r"\[-0\.3491, 0\.3491\] whatever the input"):
        simulate(scenario)

"""The MPC written once as a MathematicalProgram and its compiled back ends:
the program is the oracle; the sparse QP (OSQP), the condensed QP (DAQP) and the
Drake solvers must all be that program."""

import math

import cvxpy as cp
import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, SolverOptions

from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.control.mpc import MpcController
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.sparse_qp import compile_sparse_qp
from drake_quad.control.terminal import lqr
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.stage_models import pack_stage_models, unpack_stage_models
from drake_quad.model.state import PITCH, ROLL

MODEL = hover_linear_model()
U_RANGE = MODEL.u_upper - MODEL.u_lower
TARGET = np.concatenate([[1.0, 1.0, 1.0], np.zeros(9)])
RNG = np.random.default_rng(2026)
TIGHT = SolverOptions()
for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
    TIGHT.SetOption(ClarabelSolver().solver_id(), key, 1e-10)


def moving_references(N, speed=0.8):
    xs = np.tile(TARGET, (N + 1, 1))
    xs[:, 0] += speed * MODEL.dt * np.arange(N + 1)
    xs[:, 3] = speed
    us = np.tile(MODEL.u_op, (N + 1, 1))
    return xs, us


def start(scale, rng=RNG):
    x = TARGET + scale * rng.uniform(-1, 1, 12)
    x[[ROLL, PITCH]] = np.clip(x[[ROLL, PITCH]], -0.25, 0.25)
    return x


def test_the_program_has_per_stage_variables_and_named_bindings():
    N = 4
    p = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost+set")).problem
    assert p.x_vars.shape == (N + 1, 12) and p.u_vars.shape == (N, 4)
    assert len(p.state_costs) == len(p.input_costs) == len(p.dynamics) == N
    assert p.terminal_cost is not None and p.terminal_set is not None and p.input_bounds is not None
    prog = p.prog
    assert prog.num_vars() == (N + 1) * 12 + N * 4
    assert len(prog.lorentz_cone_constraints()) == 1 and len(prog.linear_equality_constraints()) == N


@pytest.mark.parametrize("solver,terminal", [("daqp", "cost"), ("osqp", "cost"), ("clarabel", "cost+set"),
                                             ("daqp", "none")])
def test_solving_the_program_with_a_drake_solver_gives_the_step(solver, terminal):
    N = 6
    config = MpcConfig(horizon=N, terminal=terminal, solver=solver, preview=True, eps_abs=1e-9, eps_rel=1e-9)
    controller = MpcController(MODEL, config)
    xs, us = moving_references(N)
    w = np.array([0.2, -0.1, 0.05])
    for x in (xs[0] + 0.05, start(0.2)):
        sol = controller.solve(x, xs, us, disturbance_force=w)
        assert sol.status == MpcStatus.OPTIMAL
        result = ClarabelSolver().Solve(controller.problem.prog, None, TIGHT)
        assert result.is_success()
        u0 = result.GetSolution(controller.problem.u_vars[0])
        np.testing.assert_array_less(np.abs(sol.input_plan[0] - u0) / U_RANGE, 1e-6)
        assert sol.cost == pytest.approx(result.get_optimal_cost(), rel=1e-6, abs=1e-8)
        np.testing.assert_allclose(sol.plan, result.GetSolution(controller.problem.x_vars), atol=1e-5)


def _binding_values(prog, binding, z):
    idx = prog.FindDecisionVariableIndices(binding.variables())
    return binding.evaluator().Eval(z[idx])


@pytest.mark.parametrize("constraints", ["box", "rotor"])
def test_the_compiled_sparse_qp_reproduces_the_program_at_random_points(constraints):
    controller = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost", input_constraints=constraints))
    controller.solve(start(0.3), TARGET, MODEL.u_op, disturbance_force=[0.1, 0.2, -0.3])
    prog = controller.problem.prog
    qp = compile_sparse_qp(prog)
    for _ in range(5):
        z = RNG.normal(size=prog.num_vars())
        cost = sum(_binding_values(prog, b, z)[0] for b in prog.GetAllCosts())
        assert qp.cost(z) == pytest.approx(cost, rel=1e-12)
        values = qp.A @ z
        kinds = (("linear_equality", prog.linear_equality_constraints()), ("linear", prog.linear_constraints()))
        for kind, bindings in kinds:
            for rows, b in zip(qp.rows[kind], bindings, strict=True):
                np.testing.assert_allclose(values[rows], _binding_values(prog, b, z), rtol=1e-12, atol=1e-12)
                np.testing.assert_array_equal(qp.lower[rows], b.evaluator().lower_bound())
                np.testing.assert_array_equal(qp.upper[rows], b.evaluator().upper_bound())
        for rows, b in zip(qp.rows["bounding_box"], prog.bounding_box_constraints(), strict=True):
            ev = b.evaluator()
            finite = np.isfinite(ev.lower_bound()) | np.isfinite(ev.upper_bound())
            np.testing.assert_array_equal(values[rows], _binding_values(prog, b, z)[finite])


def test_the_condensed_qp_reproduces_the_program_at_random_inputs():
    N = 7
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", beta=2.5, preview=True))
    xs, us = moving_references(N)
    x0, w = start(0.3), np.array([0.3, 0.0, -0.2])
    controller.solve(x0, xs, us, disturbance_force=w)
    problem = controller.problem
    step = problem.qp_data().condensed
    prog = problem.prog
    for _ in range(5):
        U = MODEL.u_op + RNG.normal(scale=0.5, size=(N, 4))
        X = [x0]
        for k in range(N):
            X.append(MODEL.step(X[-1], U[k], w))
        z = np.concatenate([np.ravel(X), U.ravel()])
        cost = sum(_binding_values(prog, b, z)[0] for b in prog.GetAllCosts())
        u = U.ravel()
        assert 0.5 * u @ step.H @ u + step.f @ u + step.constant == pytest.approx(cost, rel=1e-9)
        # The state rows are the bounded states of x_1 … x_N that the inputs reach, shifted by the prediction.
        rows = step.A @ u
        lo, hi = step.lower[step.num_simple_bounds:], step.upper[step.num_simple_bounds:]
        c = problem.condensed_qp()
        bounded = np.ravel(X[1:])[c.state_index]
        np.testing.assert_allclose(rows - lo, bounded - c.state_lower, atol=1e-9)
        np.testing.assert_allclose(hi - rows, c.state_upper - bounded, atol=1e-9)


def independent_time_varying_solve(x0, xs, us, A, B, c, w, *, N, beta, du=np.zeros(4)):  # noqa: B008
    """The time-varying problem from scratch in cvxpy (absolute variables), Clarabel at 1e-10."""
    Q, R, P = 0.1 * np.eye(12), 0.01 * np.eye(4), lqr(MODEL).P
    X, U = cp.Variable((N + 1, 12)), cp.Variable((N, 4))
    cons, cost = [X[0] == x0], 0
    for k in range(N):
        cons += [X[k + 1] == A[k] @ X[k] + B[k] @ (U[k] + du) + c[k] + MODEL.B_force @ w,
                 U[k] >= MODEL.u_lower, U[k] <= MODEL.u_upper, cp.abs(X[k + 1][[ROLL, PITCH]]) <= math.pi / 9]
        cost += cp.quad_form(X[k] - xs[k], Q) + cp.quad_form(U[k] - us[k], R)
    cost += beta * cp.quad_form(X[N] - xs[N], P)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status == "optimal"
    return U.value[0], prob.value


def random_stage_models(N, scale=0.05):
    A, B = np.asarray(MODEL.A), np.asarray(MODEL.B)
    dA = scale * RNG.standard_normal((N, 12, 12)) * (A != 0)
    dB = scale * RNG.standard_normal((N, 12, 4)) * np.abs(B).max() * (B != 0)
    c = np.tile(-B @ MODEL.u_op, (N, 1)) + 0.01 * RNG.standard_normal((N, 12))
    return A + dA, B + dB, c


@pytest.mark.parametrize("solver", ["daqp", "osqp", "clarabel"])
def test_per_stage_models_match_an_independent_solve(solver):
    N, beta = 6, 2.0
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", beta=beta, solver=solver, preview=True,
                                                prediction_model="along_reference", eps_abs=1e-9, eps_rel=1e-9))
    xs, us = moving_references(N)
    w = np.array([0.1, -0.2, 0.0])
    for tick in range(3):  # new models every tick: the in-place updates must take each one
        A, B, c = random_stage_models(N)
        x0 = start(0.2)
        du = np.array([-0.4, 0.01, 0.0, 0.002]) * tick  # a thrust deficit, small torque offsets
        sol = controller.solve(x0, xs, us, disturbance_force=w, input_disturbance=du,
                               stage_model=pack_stage_models(A, B, c))
        u0, value = independent_time_varying_solve(x0, xs, us, A, B, c, w, N=N, beta=beta, du=du)
        assert sol.status == MpcStatus.OPTIMAL
        np.testing.assert_array_less(np.abs(sol.input_plan[0] - u0) / U_RANGE, 1e-5)
        assert sol.cost == pytest.approx(value, rel=1e-5)
        for k in range(N):  # the plan obeys the stage models
            np.testing.assert_allclose(sol.plan[k + 1], A[k] @ sol.plan[k] + B[k] @ (sol.input_plan[k] + du) + c[k]
                                       + MODEL.B_force @ w, atol=1e-5)


def test_hover_stage_models_give_the_hover_controller():
    N = 5
    hover = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", preview=True))
    along = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", preview=True,
                                           prediction_model="along_reference"))
    xs, us = moving_references(N)
    A, B = np.tile(MODEL.A, (N, 1, 1)), np.tile(MODEL.B, (N, 1, 1))
    c = np.tile(-np.asarray(MODEL.B) @ MODEL.u_op, (N, 1))
    along.solve(start(0.2), xs, us, stage_model=pack_stage_models(*random_stage_models(N)))
    x = start(0.2)
    a = hover.solve(x, xs, us)
    b = along.solve(x, xs, us, stage_model=pack_stage_models(A, B, c))
    np.testing.assert_allclose(a.u, b.u, atol=1e-9)
    np.testing.assert_allclose(a.plan, b.plan, atol=1e-9)


def test_the_stage_model_port_drives_the_controller():
    from pydrake.systems.analysis import Simulator
    N = 4
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", preview=True,
                                                prediction_model="along_reference"))
    xs, us = moving_references(N)
    A, B, c = random_stage_models(N)
    context = controller.CreateDefaultContext()
    x0 = start(0.2)
    controller.get_input_port_state().FixValue(context, x0)
    controller.get_input_port_x_ref().FixValue(context, xs.ravel())
    controller.get_input_port_u_ref().FixValue(context, us.ravel())
    controller.get_input_port_stage_model().FixValue(context, pack_stage_models(A, B, c))
    simulator = Simulator(controller, context)
    simulator.AdvanceTo(1e-9)
    u0, _ = independent_time_varying_solve(x0, xs, us, A, B, c, np.zeros(3), N=N, beta=1.0)
    u = controller.get_output_port_u().Eval(simulator.get_context())
    np.testing.assert_array_less(np.abs(u - u0) / U_RANGE, 1e-5)


def test_pack_and_unpack_are_inverse():
    A, B, c = random_stage_models(3)
    A2, B2, c2 = unpack_stage_models(pack_stage_models(A, B, c), 3)
    np.testing.assert_array_equal(A, A2), np.testing.assert_array_equal(B, B2), np.testing.assert_array_equal(c, c2)
    with pytest.raises(ValueError, match="^stage_model: expected 612 numbers"):
        unpack_stage_models(np.zeros(10), 3)


@pytest.mark.parametrize("N", [3, 12])
def test_the_back_ends_agree_when_bounds_are_active(N):
    ctrls = {s: MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", solver=s, eps_abs=1e-9, eps_rel=1e-9))
             for s in ("daqp", "osqp", "clarabel")}
    active, rng = 0, np.random.default_rng(5)
    for x in (np.zeros(12), start(1.5, rng), start(3.0, rng)):
        x[9:] = 0.0  # body rates that the bounds can absorb: the problem stays feasible
        sols = {s: c.solve(x, 3 * TARGET, MODEL.u_op) for s, c in ctrls.items()}
        assert {s.status for s in sols.values()} == {MpcStatus.OPTIMAL}
        for s in ("osqp", "clarabel"):
            np.testing.assert_array_less(np.abs(sols[s].u - sols["daqp"].u) / U_RANGE, 1e-5)
        plan = sols["daqp"].plan
        active += np.any(np.abs(np.abs(plan[1:, [ROLL, PITCH]]) - math.pi / 9) < 1e-6)
        active += np.any(np.isclose(sols["daqp"].input_plan, MODEL.u_lower) |
                         np.isclose(sols["daqp"].input_plan, MODEL.u_upper))
    assert active  # the comparison exercises the constraints


def test_auto_picks_daqp_for_qps_and_clarabel_for_the_cone():
    assert MpcConfig(terminal="cost").resolved_solver == "daqp"
    assert MpcConfig(terminal="none", horizon=101).resolved_solver == "osqp"  # the condensed form is dense
    assert MpcConfig(terminal="cost+set").resolved_solver == "clarabel"
    along = dict(terminal="cost", preview=True, prediction_model="along_reference")
    assert MpcConfig(horizon=40, **along).resolved_solver == "daqp"  # re-condensing is cheaper here
    assert MpcConfig(horizon=41, **along).resolved_solver == "osqp"  # refactorizing is, beyond
    assert type(MpcController(MODEL, MpcConfig(horizon=3, terminal="cost")).problem.backend).__name__ == "DaqpBackend"


@pytest.mark.parametrize("terminal", ["set", "cost+set"])
def test_daqp_with_a_terminal_set_is_refused_naming_the_field(terminal):
    with pytest.raises(ValueError, match=r"^solver: 'daqp' solves QPs only"):
        MpcConfig(terminal=terminal, solver="daqp")


def test_daqp_beyond_its_horizon_is_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"^solver: 'daqp' solves the condensed QP.*horizon ≤ 100, got 101"):
        MpcConfig(terminal="cost", solver="daqp", horizon=101)
    assert MpcConfig(terminal="cost", solver="daqp", horizon=100).resolved_solver == "daqp"


def test_along_reference_needs_per_stage_references_and_no_terminal_set():
    with pytest.raises(ValueError, match=r"^prediction_model: .*preview"):
        MpcConfig(terminal="cost", prediction_model="along_reference")
    with pytest.raises(ValueError, match=r"^prediction_model: .*terminal set"):
        MpcConfig(terminal="cost+set", preview=True, prediction_model="along_reference")
    with pytest.raises(ValueError, match="^stage_model:"):
        MpcController(MODEL, MpcConfig(horizon=3, terminal="cost")).solve(
            np.zeros(12), TARGET, MODEL.u_op, stage_model=np.zeros(612))


def test_a_daqp_failure_takes_the_fallback_never_nan():
    controller = MpcController(MODEL, MpcConfig(horizon=12, terminal="cost", solver="daqp", max_iterations=1))
    sol = controller.solve(np.zeros(12), 3 * TARGET, MODEL.u_op)  # needs many active-set iterations
    assert sol.status == MpcStatus.SOLVER_FAILED and sol.fallback == Fallback.CLIPPED_LQR
    assert np.all(np.isfinite(sol.u)) and np.all(sol.u >= MODEL.u_lower) and np.all(sol.u <= MODEL.u_upper)


def test_daqp_reports_an_infeasible_start():
    controller = MpcController(MODEL, MpcConfig(horizon=5, terminal="cost", solver="daqp"))
    x0 = np.zeros(12)
    x0[ROLL], x0[9] = 0.34, 3.0  # φ_1 = 0.64 rad whatever the input
    sol = controller.solve(x0, TARGET, MODEL.u_op)
    assert sol.status == MpcStatus.INFEASIBLE and np.all(np.isfinite(sol.u))
    assert not controller.problem.qp_data().condensed.fixed_states_feasible


def test_daqp_hot_starts_from_the_previous_active_set():
    controller = MpcController(MODEL, MpcConfig(horizon=10, terminal="cost", solver="daqp"))
    x = np.zeros(12)
    controller.solve(x, 3 * TARGET, MODEL.u_op)
    backend = controller.problem.backend
    *_, info = backend._model.solve()  # the same data again: the active set is already the optimal one
    assert info["iterations"] <= 1


@pytest.mark.parametrize("preview", [False, True])
def test_the_daqp_step_map_equals_the_plain_condensing(preview):
    """DaqpBackend's one affine map per step against CondensedQp.for_step, written plainly."""
    N = 6
    controller = MpcController(MODEL, MpcConfig(horizon=N, terminal="cost", preview=preview))
    backend = controller.problem.backend
    for k in range(4):
        xs, us = moving_references(N, speed=0.3 * k) if preview else (TARGET, MODEL.u_op)
        w = np.zeros(3) if k % 2 else RNG.normal(size=3)
        du = None if k < 2 else 0.1 * RNG.normal(size=4)
        sol = controller.solve(start(0.3), xs, us, disturbance_force=w, input_disturbance=du)
        step = controller.problem.condensed_qp().for_step(controller.problem.last_step)
        np.testing.assert_allclose(backend._f, step.f, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(backend._lower, step.lower, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(backend._upper, step.upper, rtol=1e-12, atol=1e-12)
        U = sol.input_plan.ravel()
        assert sol.cost == pytest.approx(0.5 * U @ step.H @ U + step.f @ U + step.constant, rel=1e-10, abs=1e-12)


def test_qp_data_is_the_compiled_problem_of_the_last_step():
    controller = MpcController(MODEL, MpcConfig(horizon=4, terminal="cost"))
    x = start(0.3)
    sol = controller.solve(x, TARGET, MODEL.u_op)
    data = controller.problem.qp_data()
    import daqp
    step = data.condensed
    U, fval, flag, _ = daqp.solve(step.H, step.f, step.A, step.upper, step.lower)
    assert flag == 1
    np.testing.assert_allclose(U.reshape(4, 4), sol.input_plan, atol=1e-9)
    assert fval + step.constant == pytest.approx(sol.cost, rel=1e-9)
    assert data.sparse.num_vars == 5 * 12 + 4 * 4

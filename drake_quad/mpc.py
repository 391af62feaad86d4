"""Linear MPC of eq. (6) (and eq. (11)) as a Drake discrete-time system.

The optimal control problem, in deviations δx = x − x_op, δu = u − u_op from hover,
over z = [δu_0 … δu_{N−1}, δx_1 … δx_N]:

    min  Σ_{k=0}^{N−1} (x_k − x_ref)ᵀQ(x_k − x_ref) + (u_k − u_ref)ᵀR(u_k − u_ref)
         + β (x_N − x_ref)ᵀP(x_N − x_ref)                          (terminal cost)
    s.t. δx_{k+1} = A δx_k + B δu_k + B_force ŵ,   δx_0 = x − x_op (measured)
         u_k ∈ 𝕌 (k = 0…N−1),  x_k ∈ 𝕏 (k = 1…N)
         (x_N − x_ref)ᵀP(x_N − x_ref) ≤ c                           (terminal set)

It is built once. A step changes only vectors: the linear cost (the target), the
right-hand side of the first dynamics block (the measured state) and of all of
them (the force estimate ŵ), and the cone's offset (target and level c).

Two back ends solve it:
* ``osqp`` (the default for QPs): one OSQP workspace set up once from the
  program's matrices and warm-started; Drake's OsqpSolver would redo the KKT
  factorization on every Solve (docs/performance.md);
* any Drake solver through ``MathematicalProgram`` (Clarabel by default when the
  terminal set makes the problem conic; the set is a Lorentz cone ‖Lᵀ(x_N − x_ref)‖ ≤ √c
  with P = L·Lᵀ, which Clarabel and SCS accept, unlike a quadratic constraint).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import (
    ClarabelSolver,
    CommonSolverOption,
    GurobiSolver,
    IpoptSolver,
    MathematicalProgram,
    MosekSolver,
    OsqpSolver,
    ScsSolver,
    SnoptSolver,
    SolutionResult,
    SolverOptions,
)
from pydrake.systems.framework import LeafSystem

from . import _validation as v
from . import limits
from .constraints import INPUT_CONSTRAINTS, input_polytope, project_input, state_polytope
from .linear_model import LinearModel
from .terminal import LEVEL_METHODS, exact_level, lqr, vertices_level

__all__ = [
    "CONIC_CAPABLE",
    "DRAKE_SOLVERS",
    "FALLBACKS",
    "Fallback",
    "HeldController",
    "MAX_HORIZON",
    "MpcConfig",
    "MpcController",
    "MpcInfeasibleError",
    "MpcProblem",
    "MpcSolution",
    "MpcStatus",
    "SOLVERS",
    "TERMINAL_MODES",
]

TERMINAL_MODES = ("none", "cost", "set", "cost+set")
MAX_HORIZON = 1000  # steps; beyond this the program is too large to be a real-time MPC
FALLBACKS = ("shift_then_lqr", "lqr", "strict")
# "osqp" is the persistent workspace; the others go through MathematicalProgram.
DRAKE_SOLVERS = {
    "clarabel": ClarabelSolver,
    "scs": ScsSolver,
    "drake_osqp": OsqpSolver,
    "mosek": MosekSolver,
    "gurobi": GurobiSolver,
    "ipopt": IpoptSolver,
    "snopt": SnoptSolver,
}
SOLVERS = ("auto", "osqp", *DRAKE_SOLVERS)
CONIC_CAPABLE = ("clarabel", "scs", "mosek", "gurobi", "ipopt", "snopt")


class MpcStatus(enum.IntEnum):
    """What the solve of one step found (the ``status`` port carries the number)."""

    OPTIMAL = 0
    INACCURATE = 1  # the solver stopped at its tolerance limit; its solution is used
    INFEASIBLE = 2  # no admissible input sequence exists; a fallback is applied
    SOLVER_FAILED = 3  # iteration limit, numerical trouble, or an injected fault; fallback
    UNCONSTRAINED = 4  # the LQR baseline: nothing was solved


class Fallback(enum.IntEnum):
    """Where the applied input came from (the ``fallback`` port carries the number)."""

    NONE = 0  # this step's optimal solution
    SHIFTED_PLAN = 1  # the previous plan, shifted by one more step
    CLIPPED_LQR = 2  # u_ref + K(x − x_ref), projected onto 𝕌


class MpcInfeasibleError(RuntimeError):
    """Raised in strict mode when a step cannot be solved; says what was infeasible."""


def _as_weight(field_name: str, value, n: int, default: float, *, definite: bool) -> np.ndarray:
    """A weight given as None (default·I), a scalar s (s·I), a diagonal (n,), or n×n."""
    if value is None:
        W = default * np.eye(n)
    else:
        arr = None
        if not isinstance(value, (str, bytes, bool, np.bool_)):
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError, OverflowError):  # a dict, an object, a list of strings, 10**400
                arr = None
        if arr is None or arr.dtype == object:
            raise ValueError(f"{field_name}: must be a number, a list of {n} numbers or a {n}x{n} matrix")
        if arr.ndim == 0:
            W = v.real_scalar(field_name, float(arr)) * np.eye(n)
        elif arr.ndim == 1:
            W = np.diag(v.finite_vector(field_name, arr, n))
        else:
            W = v.finite_matrix(field_name, arr, (n, n))
    if not np.all(np.isfinite(W)):
        raise ValueError(f"{field_name}: every entry must be finite")
    if not np.allclose(W, W.T, rtol=0, atol=1e-12 * max(1.0, np.abs(W).max())):
        raise ValueError(f"{field_name}: must be symmetric")
    lam_min = float(np.linalg.eigvalsh(W).min())
    if definite and lam_min <= 0:
        raise ValueError(f"{field_name}: must be positive definite (smallest eigenvalue {lam_min:.3g})")
    if not definite and lam_min < -1e-12 * max(1.0, np.abs(W).max()):
        raise ValueError(f"{field_name}: must be positive semidefinite (smallest eigenvalue {lam_min:.3g})")
    W = 0.5 * W + 0.5 * W.T  # not 0.5·(W + Wᵀ): the sum overflows to inf near the float limit
    W.setflags(write=False)
    return W


@dataclass(frozen=True, eq=False)
class MpcConfig:
    """Settings of the MPC (validated on construction; bad values raise ValueError
    naming the field).

    Fields:
        horizon: N prediction steps of the model's dt each, 1 ≤ N ≤ 1000.
        Q: state weight, 12×12 symmetric PSD; also a scalar s (s·I) or a diagonal
            (12,). Default 0.1·I (the paper's).
        R: input weight, 4×4 symmetric positive definite (same forms). Default 0.01·I.
        terminal: "none", "cost" (β·V_f), "set" (x_N ∈ X_f) or "cost+set".
        beta: β ≥ 0, the scale of the terminal cost βP (eq. (11)).
        level_method: how c of X_f is found: "exact" (closed form, the largest
            admissible c; microseconds) or "vertices" (the paper's Algorithm 2,
            corrected, run as written: tens of milliseconds each time the target
            moves; for reproducing the paper).
        input_constraints: "box" (the paper's bounds) or "rotor" (0 ≤ Ω² ≤ Ω_max²).
        solver: "auto" (OSQP workspace for QPs, Clarabel with a terminal set),
            "osqp", or a Drake solver: "clarabel", "scs", "drake_osqp", "mosek",
            "gurobi", "ipopt", "snopt" (must be available here).
        eps_abs, eps_rel: OSQP's tolerances (> 0). Interior-point solvers use their
            own (tighter) defaults.
        max_iterations: OSQP's iteration limit (≥ 1).
        fallback: on a failed step, "shift_then_lqr" (the previous plan shifted by
            one step while it lasts, then the clipped LQR law), "lqr" (the clipped
            LQR law at once), or "strict" (raise MpcInfeasibleError).
        fault_injection_period: k ≥ 0; for tests, report every k-th solve as failed
            without solving it (0: never).
        preview: use a target per stage k = 0…N (x_ref and u_ref ports become (N+1)·12
            and (N+1)·4 long) instead of one target per solve.
    """

    horizon: int = 20
    Q: object = None
    R: object = None
    terminal: str = "cost+set"
    beta: float = 1.0
    level_method: str = "exact"
    input_constraints: str = "box"
    solver: str = "auto"
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iterations: int = 20000
    fallback: str = "shift_then_lqr"
    fault_injection_period: int = 0
    preview: bool = False

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        set_("horizon", v.positive_int("horizon", self.horizon))
        if self.horizon > MAX_HORIZON:
            raise ValueError(f"horizon: must be at most {MAX_HORIZON} steps, got {self.horizon}")
        set_("Q", _as_weight("Q", self.Q, 12, 0.1, definite=False))
        set_("R", _as_weight("R", self.R, 4, 0.01, definite=True))
        v.one_of("terminal", self.terminal, TERMINAL_MODES)
        set_("beta", v.nonnegative_finite("beta", self.beta))
        v.one_of("level_method", self.level_method, LEVEL_METHODS)
        v.one_of("input_constraints", self.input_constraints, INPUT_CONSTRAINTS)
        v.one_of("solver", self.solver, SOLVERS)
        set_("eps_abs", v.positive_finite("eps_abs", self.eps_abs))
        set_("eps_rel", v.positive_finite("eps_rel", self.eps_rel))
        set_("max_iterations", v.positive_int("max_iterations", self.max_iterations))
        v.one_of("fallback", self.fallback, FALLBACKS)
        set_("fault_injection_period", v.positive_int("fault_injection_period", self.fault_injection_period, minimum=0))
        if not isinstance(self.preview, bool):
            raise ValueError(f"preview: must be true or false, got {self.preview!r}")
        if self.has_terminal_set and self.solver in ("osqp", "drake_osqp"):
            raise ValueError(
                f"solver: {self.solver!r} solves QPs only; terminal {self.terminal!r} needs a conic solver "
                f"(clarabel, scs, mosek or gurobi) or 'auto'"
            )
        if self.resolved_solver in DRAKE_SOLVERS:
            solver = DRAKE_SOLVERS[self.resolved_solver]()
            if not (solver.available() and solver.enabled()):
                raise ValueError(f"solver: {self.resolved_solver!r} is not available or not licensed here")

    @property
    def has_terminal_cost(self) -> bool:
        return self.terminal in ("cost", "cost+set")

    @property
    def has_terminal_set(self) -> bool:
        return self.terminal in ("set", "cost+set")

    @property
    def resolved_solver(self) -> str:
        """The solver "auto" stands for: "clarabel" with a terminal set, else "osqp"."""
        if self.solver != "auto":
            return self.solver
        return "clarabel" if self.has_terminal_set else "osqp"


@dataclass(frozen=True, eq=False)
class MpcSolution:
    """The outcome of one MPC step.

    u (4,): absolute input to apply (always finite and inside 𝕌).
    plan ((N+1)×12): predicted absolute states x_0 … x_N.
    input_plan (N×4): predicted absolute inputs u_0 … u_{N−1}.
    cost: optimal value V_N*(x) (NaN when a fallback was applied).
    status: MpcStatus; fallback: Fallback; solve_time: wall time of the step, s.
    level: the terminal level c used (NaN without a terminal set).
    """

    u: np.ndarray
    plan: np.ndarray
    input_plan: np.ndarray
    cost: float
    status: MpcStatus
    fallback: Fallback
    solve_time: float
    level: float = float("nan")
    plan_age: int = 0
    detail: str = field(default="", repr=False)


# ----------------------------------------------------------------------------
# The program, built once
# ----------------------------------------------------------------------------


class _Layout:
    """Indices into z = [δu_0 … δu_{N−1}, δx_1 … δx_N]."""

    def __init__(self, n: int, m: int, N: int):
        self.n, self.m, self.N = n, m, N
        self.nu = m * N
        self.nz = (m + n) * N

    def u(self, k: int) -> slice:
        return slice(k * self.m, (k + 1) * self.m)

    def x(self, k: int) -> slice:  # k = 1 … N
        start = self.nu + (k - 1) * self.n
        return slice(start, start + self.n)


class _OsqpBackend:
    """A persistent OSQP workspace; only q, l, u change between solves."""

    def __init__(self, P2, A, lower, upper, config: MpcConfig):
        import osqp  # noqa: PLC0415  (a runtime dependency; imported where used)

        self._osqp = osqp
        self._l, self._u = lower.copy(), upper.copy()
        self._solver = osqp.OSQP()
        self._solver.setup(
            sp.triu(P2, format="csc"), np.zeros(P2.shape[0]), A.tocsc(), lower, upper,
            eps_abs=config.eps_abs, eps_rel=config.eps_rel, max_iter=config.max_iterations,
            polishing=False, warm_starting=True, verbose=False,
        )
        self._status = osqp.SolverStatus

    def solve(self, q, eq_rows: slice, b_eq, cone_b):
        self._l[eq_rows] = b_eq
        self._u[eq_rows] = b_eq
        self._solver.update(q=q, l=self._l, u=self._u)
        res = self._solver.solve(raise_error=False)
        s = self._status(res.info.status_val)
        if s == self._status.OSQP_SOLVED:
            status = MpcStatus.OPTIMAL
        elif s == self._status.OSQP_SOLVED_INACCURATE:
            status = MpcStatus.INACCURATE
        elif s in (self._status.OSQP_PRIMAL_INFEASIBLE, self._status.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            status = MpcStatus.INFEASIBLE
        else:
            status = MpcStatus.SOLVER_FAILED
        # OSQP's obj_val is ½zᵀ(2H)z + qᵀz at the returned (unscaled) z: no need to recompute it.
        return status, res.x, res.info.status, res.info.obj_val


class _DrakeBackend:
    """The same program in a MathematicalProgram, solved by a Drake solver."""

    def __init__(self, P2, q_dummy, A_eq, b_eq, lb, ub, rows_ineq, layout: _Layout, cone, config: MpcConfig):
        prog = MathematicalProgram()
        z = prog.NewContinuousVariables(layout.nz, "z")
        prog.AddQuadraticCost(P2.toarray(), np.zeros(layout.nz), z, is_convex=True)
        self._linear_cost = prog.AddLinearCost(q_dummy, 0.0, z)
        self._dynamics = prog.AddLinearEqualityConstraint(A_eq, b_eq, z)
        G, g_lb, g_ub = rows_ineq
        if G.shape[0]:
            prog.AddLinearConstraint(G, g_lb, g_ub, z)
        finite = np.isfinite(lb) | np.isfinite(ub)
        if np.any(finite):
            prog.AddBoundingBoxConstraint(lb[finite], ub[finite], z[finite])
        self._cone = None
        if cone is not None:
            A_lc, b_lc = cone
            self._cone_A = A_lc
            self._cone = prog.AddLorentzConeConstraint(A_lc, b_lc, z[layout.x(layout.N)])
        self.prog, self.z = prog, z
        name = config.resolved_solver
        self._solver = DRAKE_SOLVERS[name]()
        self._options = SolverOptions()
        if name == "drake_osqp":
            sid = self._solver.solver_id()
            for key, value in (("eps_abs", config.eps_abs), ("eps_rel", config.eps_rel),
                               ("max_iter", config.max_iterations), ("polishing", 0)):
                self._options.SetOption(sid, key, value)
        self._options.SetOption(CommonSolverOption.kPrintToConsole, 0)

    def solve(self, q, eq_rows: slice, b_eq, cone_b):
        self._linear_cost.evaluator().UpdateCoefficients(q, 0.0)
        self._dynamics.evaluator().set_bounds(b_eq, b_eq)
        if self._cone is not None:
            self._cone.evaluator().UpdateCoefficients(self._cone_A, cone_b)
        result = self._solver.Solve(self.prog, None, self._options)
        r = result.get_solution_result()
        if r == SolutionResult.kSolutionFound:
            status = MpcStatus.OPTIMAL
        elif r in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
            status = MpcStatus.INFEASIBLE
        else:
            status = MpcStatus.SOLVER_FAILED
        return status, result.GetSolution(self.z), str(r), None


class MpcProblem:
    """Eq. (6)/(11) for one model and config, built once; ``solve`` per step.

    Everything here works in absolute values at its boundary (x, x_ref, u_ref, u)
    and in deviations from hover inside.
    """

    def __init__(self, model: LinearModel, config: MpcConfig):
        self.model, self.config = model, config
        n, m, N = model.num_states, model.num_inputs, config.horizon
        limits.check_mpc_memory(N, config.resolved_solver)  # before allocating anything
        self.layout = L = _Layout(n, m, N)
        self.lqr = lqr(model, config.Q, config.R)
        Q, R, A, B = config.Q, config.R, np.asarray(model.A), np.asarray(model.B)
        W_N = config.beta * self.lqr.P if config.has_terminal_cost else np.zeros((n, n))
        self._W_N = W_N

        # Hessian of zᵀHz (OSQP and Drake minimize ½zᵀ(2H)z).
        blocks = [R] * N + [Q] * (N - 1) + [W_N]
        self._P2 = sp.csc_matrix(2.0 * sp.block_diag(blocks))

        # Dynamics: δx_1 − Bδu_0 = Aδx_0 + B_force ŵ; δx_{k+1} − Aδx_k − Bδu_k = B_force ŵ.
        A_eq = sp.lil_matrix((n * N, L.nz))
        for k in range(N):
            rows = slice(k * n, (k + 1) * n)
            A_eq[rows, L.x(k + 1)] = np.eye(n)
            A_eq[rows, L.u(k)] = -B
            if k > 0:
                A_eq[rows, L.x(k)] = -A
        self._A_eq = A_eq.tocsc()

        # Inequalities: 𝕌 on every δu_k, 𝕏 on every δx_k (k ≥ 1).
        lb, ub = np.full(L.nz, -np.inf), np.full(L.nz, np.inf)
        ineq_rows, ineq_lb, ineq_ub = [], [], []
        self.input_set = input_polytope(model, config.input_constraints)
        self.state_set = state_polytope(model)
        if config.input_constraints == "box":
            for k in range(N):
                lb[L.u(k)], ub[L.u(k)] = model.du_lower, model.du_upper
        else:
            G, h = self.input_set.G, self.input_set.h - self.input_set.G @ model.u_op
            for k in range(N):
                row = sp.lil_matrix((G.shape[0], L.nz))
                row[:, L.u(k)] = G
                ineq_rows.append(row)
                ineq_lb.append(np.full(G.shape[0], -np.inf))
                ineq_ub.append(h)
        for k in range(1, N + 1):
            lb[L.x(k)] = model.x_lower - model.x_op
            ub[L.x(k)] = model.x_upper - model.x_op
        G_ineq = sp.vstack(ineq_rows).tocsc() if ineq_rows else sp.csc_matrix((0, L.nz))
        g_lb = np.concatenate(ineq_lb) if ineq_lb else np.zeros(0)
        g_ub = np.concatenate(ineq_ub) if ineq_ub else np.zeros(0)

        self._eq_rows = slice(0, n * N)
        b_eq0 = np.zeros(n * N)
        self._B_force = np.asarray(model.B_force)

        cone = None
        if config.has_terminal_set:
            chol_T = self.lqr.P_cholesky.T
            self._cone_A = np.vstack([np.zeros((1, n)), chol_T])
            cone = (self._cone_A, np.zeros(n + 1))
        # Rows on e = x − x_ref for the level c (see terminal.py).
        self._level_F = np.vstack([self.state_set.G, self.input_set.G @ self.lqr.K])

        if config.resolved_solver == "osqp":
            finite = np.isfinite(lb) | np.isfinite(ub)
            sel = sp.eye(L.nz, format="csr")[np.flatnonzero(finite)]
            A_all = sp.vstack([self._A_eq, G_ineq, sel]).tocsc()
            l_all = np.concatenate([b_eq0, g_lb, lb[finite]])
            u_all = np.concatenate([b_eq0, g_ub, ub[finite]])
            self.backend = _OsqpBackend(self._P2, A_all, l_all, u_all, config)
        else:
            self.backend = _DrakeBackend(
                self._P2, np.zeros(L.nz), self._A_eq, b_eq0, lb, ub, (G_ineq, g_lb, g_ub), L, cone, config
            )
        self._ref_key = None
        self._level_key = None
        self._stage_key, self._stage_refs = None, None
        self.num_solves = 0

    # -- per-step data ---------------------------------------------------------

    def stage_references(self, x_ref, u_ref) -> tuple[np.ndarray, np.ndarray]:
        """(N+1)×12 and (N+1)×4 absolute targets from one target or from per-stage ones,
        flat (as on the ports) or stacked (stage N's pair is the centre of the terminal
        set; its input is not applied)."""
        N = self.layout.N
        x_ref = np.asarray(x_ref, float)
        u_ref = np.asarray(u_ref, float)
        key = (x_ref.shape, x_ref.tobytes(), u_ref.shape, u_ref.tobytes())
        if key == self._stage_key:
            return self._stage_refs
        # Own copies: the caller's buffers (e.g. a port's cache entry) may be reused.
        x_ref, u_ref = x_ref.copy(), u_ref.copy()
        xs = np.broadcast_to(x_ref, (N + 1, 12)) if x_ref.size == 12 else x_ref.reshape(N + 1, 12)
        us = np.broadcast_to(u_ref, (N + 1, 4)) if u_ref.size == 4 else u_ref.reshape(N + 1, 4)
        self._stage_key, self._stage_refs = key, (xs, us)
        return xs, us

    def _reference_terms(self, xs, us):
        """Linear cost q and the constant (without the x_0 term) for the targets."""
        key = (xs.tobytes(), us.tobytes())
        if key != self._ref_key:
            N, Q, R = self.layout.N, self.config.Q, self.config.R
            dxs = xs - self.model.x_op
            dus = us[:N] - self.model.u_op
            q_u = -2.0 * dus @ R  # R symmetric
            q_x = -2.0 * dxs[1:] @ Q
            q_x[-1] = -2.0 * self._W_N @ dxs[N]
            self._q = np.concatenate([q_u.ravel(), q_x.ravel()])
            self._const = (
                np.einsum("ij,jk,ik->", dus, R, dus)
                + np.einsum("ij,jk,ik->", dxs[1:N], Q, dxs[1:N])
                + dxs[N] @ self._W_N @ dxs[N]
            )
            self._ref_key = key
        return self._q, self._const

    def terminal_level(self, x_ref, u_ref) -> float:
        """c for the target (recomputed only when the target moved)."""
        key = (x_ref.tobytes(), u_ref.tobytes())
        if key != self._level_key:
            f = np.concatenate([
                self.state_set.h - self.state_set.G @ x_ref,
                self.input_set.h - self.input_set.G @ u_ref,
            ])
            if self.config.level_method == "exact":
                self._level = exact_level(self._level_F, f, self.lqr.P_inverse)
            else:
                self._level = vertices_level(self._level_F, f, self.lqr.P)
            self._level_key = key
        return self._level

    def solve_qp(self, x, xs, us, w):
        """One solve: returns (status, z or None, cost, level, detail)."""
        n, N = self.layout.n, self.layout.N
        q, const = self._reference_terms(xs, us)
        dx0 = x - self.model.x_op
        b_eq = np.tile(self._B_force @ w, N) if w.any() else np.zeros(n * N)
        b_eq[:n] += np.asarray(self.model.A) @ dx0
        level, cone_b = np.nan, None
        if self.config.has_terminal_set:
            level = self.terminal_level(xs[N], us[N])
            cone_b = np.concatenate([[np.sqrt(level)], -self._cone_A[1:] @ (xs[N] - self.model.x_op)])
        status, z, detail, objective = self.backend.solve(q, self._eq_rows, b_eq, cone_b)
        self.num_solves += 1
        if z is None or not np.isfinite(z).all():
            return (MpcStatus.SOLVER_FAILED if status <= MpcStatus.INACCURATE else status), None, np.nan, level, detail
        e0 = x - xs[0]
        # A sum of squares: clamp the round-off (≈ −1e-15) at the optimum of a zero-error step.
        if objective is None:  # Drake back ends: ½zᵀ(2H)z + qᵀz
            objective = z @ (0.5 * (self._P2 @ z)) + q @ z
        cost = max(0.0, float(objective + const + e0 @ self.config.Q @ e0))
        return status, z, cost, level, detail

    def unpack(self, x, z) -> tuple[np.ndarray, np.ndarray]:
        """Absolute (N+1)×12 state plan and N×4 input plan from z."""
        L = self.layout
        dus = z[: L.nu].reshape(L.N, L.m)
        dxs = z[L.nu :].reshape(L.N, L.n)
        plan = np.empty((L.N + 1, L.n))
        plan[0] = x
        np.add(dxs, self.model.x_op, out=plan[1:])
        return plan, dus + self.model.u_op


# ----------------------------------------------------------------------------
# The controller
# ----------------------------------------------------------------------------


class HeldController(LeafSystem):
    """Shared Drake side of MpcController and LqrController: the ports, the held
    outputs, and a periodic update that validates the inputs and calls ``_step``.

    Input ports:
        state (12): measured plant state x, absolute.
        x_ref (12, or (N+1)·12 with preview): target state(s), absolute.
        u_ref (4, or (N+1)·4 with preview): target input(s), absolute (N, N, N, N·m).
        disturbance_force (3): estimated external force ŵ in the world frame, N,
            added to the prediction through B_force (the input-disturbance model).
            Optional: zero when not connected.

    Output ports (all held in discrete state, updated every dt from t = 0):
        u (4): absolute input [u1 (N), u2 (N), u3 (N), u4 (N·m)]; u_op before the first update.
        status (1): MpcStatus of the last step.
        fallback (1): Fallback used for the last input.
        fallback_count (1): number of steps so far that used a fallback.
        solve_time (1): wall time of the last step, s.
        cost (1): optimal value V_N*(x) of the last step (NaN after a fallback).
        plan ((N+1)·12): predicted states x_0 … x_N, row-major.
        input_plan (N·4): predicted inputs u_0 … u_{N−1}, row-major.

    A non-finite value on an input port raises ValueError naming the port.
    """

    def __init__(self, model: LinearModel, horizon: int, preview: bool, initial_status: int):
        super().__init__()
        self.model = model
        N, n, m = horizon, model.num_states, model.num_inputs
        self.horizon = N
        self._state_port = self.DeclareVectorInputPort("state", n)
        self._xref_port = self.DeclareVectorInputPort("x_ref", n * (N + 1) if preview else n)
        self._uref_port = self.DeclareVectorInputPort("u_ref", m * (N + 1) if preview else m)
        self._force_port = self.DeclareVectorInputPort("disturbance_force", 3)

        u0 = np.asarray(model.u_op, float)
        self._u_idx = self.DeclareDiscreteState(u0)
        self._status_idx = self.DeclareDiscreteState(np.array([float(initial_status)]))
        self._fallback_idx = self.DeclareDiscreteState(np.zeros(1))
        self._count_idx = self.DeclareDiscreteState(np.zeros(1))
        self._time_idx = self.DeclareDiscreteState(np.zeros(1))
        self._cost_idx = self.DeclareDiscreteState(np.full(1, np.nan))
        self._plan_idx = self.DeclareDiscreteState(np.tile(np.asarray(model.x_op, float), N + 1))
        self._uplan_idx = self.DeclareDiscreteState(np.tile(u0, N))
        # [age of the stored input plan (N = none), number of steps so far]
        self._book_idx = self.DeclareDiscreteState(np.array([float(N), 0.0]))
        for name, idx in (("u", self._u_idx), ("status", self._status_idx), ("fallback", self._fallback_idx),
                          ("fallback_count", self._count_idx), ("solve_time", self._time_idx),
                          ("cost", self._cost_idx), ("plan", self._plan_idx), ("input_plan", self._uplan_idx)):
            self.DeclareStateOutputPort(name, idx)
        self.DeclarePeriodicDiscreteUpdateEvent(model.dt, 0.0, self._update)

    def _step(self, x, x_ref, u_ref, w, prev_input_plan, age: int, index: int) -> MpcSolution:
        raise NotImplementedError

    def _update(self, context, discrete_state):
        name = type(self).__name__
        x = v.finite_port_value(name, "state", self._state_port.Eval(context))
        x_ref = v.finite_port_value(name, "x_ref", self._xref_port.Eval(context))
        u_ref = v.finite_port_value(name, "u_ref", self._uref_port.Eval(context))
        w = self._force_port.Eval(context) if self._force_port.HasValue(context) else np.zeros(3)
        w = v.finite_port_value(name, "disturbance_force", w)
        age, index = context.get_discrete_state(self._book_idx).get_value()
        prev = context.get_discrete_state(self._uplan_idx).get_value()
        sol = self._step(x, x_ref, u_ref, w, prev, int(age), int(index))
        count = context.get_discrete_state(self._count_idx).get_value()[0] + (sol.fallback != Fallback.NONE)
        values = (
            (self._u_idx, sol.u), (self._status_idx, [float(sol.status)]), (self._fallback_idx, [float(sol.fallback)]),
            (self._count_idx, [count]), (self._time_idx, [sol.solve_time]), (self._cost_idx, [sol.cost]),
            (self._plan_idx, sol.plan.ravel()), (self._uplan_idx, sol.input_plan.ravel()),
            (self._book_idx, [float(sol.plan_age), index + 1.0]),
        )
        for idx, value in values:
            discrete_state.get_mutable_vector(idx).SetFromVector(np.asarray(value, float))


class MpcController(HeldController):
    """Linear MPC (eq. (6), or eq. (11) with β) with terminal cost and/or set.

    A periodic discrete update every ``model.dt`` (first at t = 0) solves the
    problem from the values on its input ports; the outputs hold the result until
    the next update (zero-order hold). Ports: see ``HeldController`` — state, x_ref,
    u_ref, disturbance_force (optional) in; u, status, fallback, fallback_count,
    solve_time, cost, plan, input_plan out.

    Args:
        model: the linear model the controller predicts with.
        config: MpcConfig (default: MpcConfig()).
    """

    def __init__(self, model: LinearModel, config: MpcConfig | None = None):
        config = MpcConfig() if config is None else config
        if not isinstance(config, MpcConfig):
            raise ValueError(f"config: must be an MpcConfig, got {type(config).__name__}")
        super().__init__(model, config.horizon, config.preview, MpcStatus.OPTIMAL)
        self.config = config
        self.problem = MpcProblem(model, config)

    # -- the step --------------------------------------------------------------

    def solve(self, x, x_ref, u_ref, *, disturbance_force=None, previous: MpcSolution | None = None,
              solve_index: int | None = None) -> MpcSolution:
        """Solve one step from state ``x`` for the target (``x_ref``, ``u_ref``).

        Args:
            x (12,), x_ref (12,) or (N+1, 12), u_ref (4,) or (N+1, 4): absolute values.
            disturbance_force (3,): estimated world-frame force, N (default zero).
            previous: the last step's solution, for the shifted-plan fallback.
            solve_index: index of this solve (for fault injection); default: a
                counter of this controller's solves.
        """
        x = v.finite_port_value("MpcController", "state", x)
        x_ref = v.finite_port_value("MpcController", "x_ref", x_ref)
        u_ref = v.finite_port_value("MpcController", "u_ref", u_ref)
        w = np.zeros(3) if disturbance_force is None else v.finite_port_value(
            "MpcController", "disturbance_force", disturbance_force)
        prev_plan, age = None, self.config.horizon
        if previous is not None:
            prev_plan, age = previous.input_plan, previous.plan_age
        index = self.problem.num_solves if solve_index is None else solve_index
        return self._step(x, x_ref, u_ref, w, prev_plan, age, index)

    def _step(self, x, x_ref, u_ref, w, prev_input_plan, age: int, index: int) -> MpcSolution:
        start = time.perf_counter()
        cfg, problem = self.config, self.problem
        xs, us = problem.stage_references(x_ref, u_ref)
        period = cfg.fault_injection_period
        if period and (index + 1) % period == 0:
            problem.num_solves += 1
            status, z, cost, level, detail = MpcStatus.SOLVER_FAILED, None, np.nan, np.nan, "injected fault"
        else:
            status, z, cost, level, detail = problem.solve_qp(x, xs, us, w)
        if z is not None and status in (MpcStatus.OPTIMAL, MpcStatus.INACCURATE):
            plan, input_plan = problem.unpack(x, z)
            u = project_input(self.model, input_plan[0], cfg.input_constraints)
            return MpcSolution(u=u, plan=plan, input_plan=input_plan, cost=cost, status=status,
                               fallback=Fallback.NONE, solve_time=time.perf_counter() - start,
                               level=level, plan_age=0, detail=detail)
        if cfg.fallback == "strict":
            raise MpcInfeasibleError(self.diagnose(x, xs, us, status, detail))
        N = cfg.horizon
        if cfg.fallback == "shift_then_lqr" and prev_input_plan is not None and age + 1 < N:
            age += 1
            inputs = np.asarray(prev_input_plan, float).reshape(N, 4)[age:]
            fallback = Fallback.SHIFTED_PLAN
        else:
            age, inputs, fallback = N, np.zeros((0, 4)), Fallback.CLIPPED_LQR
        plan, input_plan = self._rollout(x, inputs, xs, us, w)
        # The stored plan keeps its original indexing so that ``age`` still points into it.
        stored = np.asarray(prev_input_plan, float).reshape(N, 4) if fallback == Fallback.SHIFTED_PLAN else input_plan
        return MpcSolution(u=input_plan[0], plan=plan, input_plan=stored, cost=np.nan, status=status,
                           fallback=fallback, solve_time=time.perf_counter() - start, level=level,
                           plan_age=age, detail=detail)

    def _rollout(self, x, inputs, xs, us, w):
        """Predict with the given inputs, then the clipped LQR law; all inputs in 𝕌."""
        N, K, kind = self.config.horizon, self.problem.lqr.K, self.config.input_constraints
        plan, input_plan = [np.asarray(x, float)], []
        for k in range(N):
            if k < len(inputs):
                u = inputs[k]
            else:
                u = us[k] + K @ (plan[-1] - xs[k])
            u = project_input(self.model, u, kind)
            input_plan.append(u)
            plan.append(self.model.step(plan[-1], u, w))
        return np.array(plan), np.array(input_plan)

    def diagnose(self, x, xs, us, status, detail) -> str:
        """A sentence on why a step could not be solved (for strict mode)."""
        model, N = self.model, self.config.horizon
        bounded = model.bounded_states
        names = {6: "roll φ", 7: "pitch θ"}
        if status == MpcStatus.SOLVER_FAILED and detail == "injected fault":
            return "MpcController: solve reported as failed by fault injection (fault_injection_period)"
        x1_free = model.step(x, model.u_op)
        for i in bounded:
            if not np.any(model.B[i]):  # x_1[i] does not depend on u_0
                if not (model.x_lower[i] <= x1_free[i] <= model.x_upper[i]):
                    return (f"MpcController: infeasible: {names.get(i, f'state {i}')} of the first predicted step is "
                            f"{x1_free[i]:.4g}, outside [{model.x_lower[i]:.4g}, {model.x_upper[i]:.4g}] "
                            f"whatever the input (start state x = {np.array2string(x, precision=3)})")
        if self.problem.state_set.violation(xs[N]) > 0 or self.problem.input_set.violation(us[N]) > 0:
            return "MpcController: infeasible: the target (x_ref, u_ref) itself violates the state or input bounds"
        if self.config.has_terminal_set and self.problem.terminal_level(xs[N], us[N]) <= 0:
            return "MpcController: infeasible: the terminal set is empty (level c = 0: the target lies on a bound)"
        what = "reported infeasible" if status == MpcStatus.INFEASIBLE else f"failed ({detail})"
        extra = " and reach the terminal set" if self.config.has_terminal_set else ""
        return (f"MpcController: the solver {what}: no input sequence keeps the state and input bounds{extra} "
                f"within N = {N} steps from x = {np.array2string(x, precision=3)}")


"""Solvers for the MPC's MathematicalProgram, compiled from it once and updated in place.

* ``compile_sparse_qp``: any program made of quadratic/linear costs, linear
  (equality) constraints and bounding boxes, read from its bindings (``Q()``, ``b()``,
  ``get_sparse_A()``, the bounds) into one sparse QP
  ``min ½zᵀPz + qᵀz + constant  s.t.  lower ≤ A z ≤ upper`` over all its variables.
* ``OsqpBackend``: a persistent OSQP workspace on that sparse QP, warm-started. A step
  changes q and the bounds of the rows of ``initial_state`` and ``dynamics``; new stage
  models change the values of the dynamics' nonzeros (OSQP's ``Ax`` update: its KKT
  matrix is refactorized, the pattern kept).
* ``DaqpBackend``: DAQP (a dual active-set solver) on the condensed QP over the inputs
  U = [u_0 … u_{N−1}] alone (the states eliminated through the dynamics, once), hot-
  started from the previous active set. A step changes only the gradient and the
  bounds of the state rows; new stage models re-condense.
* ``DrakeBackend``: a Drake solver (Clarabel for the terminal cone, or any other) on the
  program itself.

Every back end returns absolute plans and V_N* with the constants of the costs, so the
cost of a step does not depend on the solver.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import CommonSolverOption, SolutionResult, SolverOptions

from drake_quad.control.controller_base import MpcStatus
from drake_quad.control.mpc_config import DRAKE_SOLVERS
from drake_quad.control.mpc_problem import QpOutcome, StepData

__all__ = ["CondensedQp", "DaqpBackend", "DrakeBackend", "OsqpBackend", "SparseQp", "compile_sparse_qp",
           "make_backend"]


# ----------------------------------------------------------------------------------------
# The program as one sparse QP
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SparseQp:
    """min ½zᵀPz + qᵀz + constant  s.t.  lower ≤ A z ≤ upper, z = the program's variables in order.

    P (nz×nz, symmetric, csc), q (nz,), A (rows×nz, csc), lower/upper (rows,).
    rows: for each kind ("linear_equality", "linear", "bounding_box"), one slice of A's
        rows per binding, in the program's order (a bounding box gets a row per finitely
        bounded variable, in the binding's variable order).
    cones: the Lorentz cones, not part of the QP: (A (dense), b, variable indices) each,
        meaning ‖(A z_idx + b)[1:]‖ ≤ (A z_idx + b)[0].
    """

    P: sp.csc_matrix
    q: np.ndarray
    constant: float
    A: sp.csc_matrix
    lower: np.ndarray
    upper: np.ndarray
    rows: dict
    cones: tuple

    @property
    def num_vars(self) -> int:
        return self.P.shape[0]

    def cost(self, z) -> float:
        """The objective at z."""
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self.constant)


def compile_sparse_qp(prog, *, dense_bindings=()) -> SparseQp:
    """Read a program's costs and constraints into a SparseQp.

    Args:
        prog: a MathematicalProgram with quadratic and linear costs, linear equality,
            linear and bounding-box constraints (and Lorentz cones, kept aside).
        dense_bindings: indices into ``prog.linear_equality_constraints()`` whose every
            matrix entry is kept as a structural nonzero (zeros included), so that their
            values can later change in place.

    Raises:
        ValueError: for a cost or constraint of another kind (it would be silently lost).
    """
    nz = prog.num_vars()
    p_rows, p_cols, p_vals = [], [], []
    q, constant = np.zeros(nz), 0.0
    for binding in prog.quadratic_costs():
        idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
        ev = binding.evaluator()
        Qb = ev.Q()
        r, c = np.meshgrid(idx, idx, indexing="ij")
        p_rows.append(r.ravel()), p_cols.append(c.ravel()), p_vals.append(Qb.ravel())
        np.add.at(q, idx, ev.b())
        constant += ev.c()
    for binding in prog.linear_costs():
        idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
        np.add.at(q, idx, binding.evaluator().a())
        constant += binding.evaluator().b()
    P = sp.csc_matrix((np.concatenate(p_vals) if p_vals else [], (np.concatenate(p_rows) if p_rows else [],
                                                                  np.concatenate(p_cols) if p_cols else [])),
                      shape=(nz, nz))

    blocks, lower, upper = [], [], []
    rows = {"linear_equality": [], "linear": [], "bounding_box": []}
    count = 0

    def add_rows(kind, A_local, idx, lb, ub, dense=False):
        nonlocal count
        A_local = sp.coo_matrix(A_local)
        if dense:
            full = np.asarray(A_local.todense())
            rr, cc = np.meshgrid(np.arange(full.shape[0]), np.arange(full.shape[1]), indexing="ij")
            A_local = sp.coo_matrix((full.ravel(), (rr.ravel(), cc.ravel())), shape=full.shape)
        blocks.append((A_local.row + count, idx[A_local.col], A_local.data))
        rows[kind].append(slice(count, count + A_local.shape[0]))
        lower.append(np.asarray(lb, float)), upper.append(np.asarray(ub, float))
        count += A_local.shape[0]

    dense_set = set(dense_bindings)
    for i, binding in enumerate(prog.linear_equality_constraints()):
        ev = binding.evaluator()
        idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
        A_local = ev.GetDenseA() if i in dense_set else ev.get_sparse_A()
        add_rows("linear_equality", A_local, idx, ev.lower_bound(), ev.upper_bound(), dense=i in dense_set)
    for binding in prog.linear_constraints():
        ev = binding.evaluator()
        idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
        add_rows("linear", ev.get_sparse_A(), idx, ev.lower_bound(), ev.upper_bound())
    for binding in prog.bounding_box_constraints():
        ev = binding.evaluator()
        idx = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
        lb, ub = ev.lower_bound(), ev.upper_bound()
        finite = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        add_rows("bounding_box", sp.eye(len(idx), format="csr")[finite], idx, lb[finite], ub[finite])
    cones = tuple(
        (np.asarray(b.evaluator().A().todense()), np.asarray(b.evaluator().b()),
         np.asarray(prog.FindDecisionVariableIndices(b.variables())))
        for b in prog.lorentz_cone_constraints())

    unsupported = [name for name, items in (
        ("generic costs", prog.generic_costs()), ("generic constraints", prog.generic_constraints()),
        ("quadratic constraints", prog.quadratic_constraints()),
        ("rotated Lorentz cones", prog.rotated_lorentz_cone_constraints()),
        ("positive semidefinite constraints", prog.positive_semidefinite_constraints()),
        ("exponential cones", prog.exponential_cone_constraints())) if items]
    if unsupported:
        raise ValueError(f"compile_sparse_qp: the program has {', '.join(unsupported)}, which a QP cannot hold")

    # One COO → CSC conversion: it keeps explicit zeros (the dense bindings' pattern), where
    # sparse sums would drop them.
    if blocks:
        rows_, cols_, vals_ = (np.concatenate(parts) for parts in zip(*blocks, strict=True))
    else:
        rows_, cols_, vals_ = np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    A = sp.coo_matrix((vals_, (rows_, cols_)), shape=(count, nz)).tocsc()
    A.sort_indices()
    return SparseQp(P=sp.csc_matrix(P), q=q, constant=float(constant), A=A,
                    lower=np.concatenate(lower) if lower else np.zeros(0),
                    upper=np.concatenate(upper) if upper else np.zeros(0), rows=rows, cones=cones)


def _gradient(problem, step: StepData) -> tuple[np.ndarray, float]:
    """q and the constant of the error costs for the step's references, over
    z = [x_0 … x_N, u_0 … u_{N−1}] (the same numbers ``MpcProblem.sync_program``
    writes into the cost bindings)."""
    N = problem.horizon
    Q, R, W = problem.config.Q, problem.config.R, problem.terminal_weight
    xs, us = step.xs, step.us[:N]
    Qx, Ru, Wx = xs[:N] @ Q, us @ R, W @ xs[N]
    q = -2.0 * np.concatenate([Qx.ravel(), Wx, Ru.ravel()])
    constant = float(np.einsum("ij,ij->", Qx, xs[:N]) + np.einsum("ij,ij->", Ru, us) + Wx @ xs[N])
    return q, constant


# ----------------------------------------------------------------------------------------
# OSQP on the sparse QP
# ----------------------------------------------------------------------------------------


class OsqpBackend:
    """A persistent OSQP workspace on ``compile_sparse_qp(problem.prog)``; only q, l, u
    change between solves (and the dynamics' values when the stage models change)."""

    def __init__(self, problem):
        import osqp  # a runtime dependency, imported where used

        self.problem = problem
        N, n = problem.horizon, problem.num_states
        dense = range(N) if problem.time_varying else ()
        qp = compile_sparse_qp(problem._prog, dense_bindings=dense)
        _check_layout(problem, qp)
        self._x0_rows = qp.rows["bounding_box"][0]
        dyn = qp.rows["linear_equality"]
        self._dyn_rows = slice(dyn[0].start, dyn[-1].stop)
        self._l, self._u = qp.lower.copy(), qp.upper.copy()
        self._nx = (N + 1) * n
        self._status = osqp.SolverStatus
        cfg = problem.config
        self._solver = osqp.OSQP()
        self._solver.setup(sp.triu(qp.P, format="csc"), qp.q, qp.A, self._l, self._u,
                           eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel, max_iter=cfg.max_iterations,
                           polishing=False, warm_starting=True, verbose=False)
        self._ax_index = _dynamics_value_index(problem, qp) if problem.time_varying else None
        self.last_update_time = 0.0

    def update_models(self) -> None:
        start = time.perf_counter()
        p = self.problem
        values = np.concatenate([p._dynamics_matrix(k).ravel() for k in range(p.horizon)])
        self._solver.update(Ax=values, Ax_idx=self._ax_index)
        self.last_update_time = time.perf_counter() - start

    def solve(self, step: StepData) -> QpOutcome:
        q, constant = _gradient(self.problem, step)
        self._l[self._x0_rows] = self._u[self._x0_rows] = step.x0
        self._l[self._dyn_rows] = self._u[self._dyn_rows] = step.offsets.ravel()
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
        if status > MpcStatus.INACCURATE or res.x is None or not np.isfinite(res.x).all():
            return QpOutcome(max(status, MpcStatus.SOLVER_FAILED) if status <= MpcStatus.INACCURATE else status,
                             None, None, np.nan, res.info.status)
        p = self.problem
        plan = res.x[: self._nx].reshape(p.horizon + 1, p.num_states)
        input_plan = res.x[self._nx:].reshape(p.horizon, p.num_inputs)
        # obj_val is ½zᵀPz + qᵀz at the returned z; a sum of squares: clamp the round-off at zero.
        return QpOutcome(status, plan, input_plan, max(0.0, res.info.obj_val + constant), res.info.status)


def _check_layout(problem, qp: SparseQp) -> None:
    """The back ends read z as [x_0 … x_N, u_0 … u_{N−1}] and the bindings in the order
    MpcProblem adds them; check both against the program."""
    prog = problem._prog
    order = np.concatenate([prog.FindDecisionVariableIndices(problem.x_vars.ravel()),
                            prog.FindDecisionVariableIndices(problem.u_vars.ravel())])
    if not np.array_equal(order, np.arange(qp.num_vars)):
        raise AssertionError("MpcProblem: the program's variables are not stored stage-major")
    first_box = prog.bounding_box_constraints()[0]
    if list(prog.FindDecisionVariableIndices(first_box.variables())) != list(range(problem.num_states)):
        raise AssertionError("MpcProblem: the first bounding box must be initial_state")
    if len(qp.rows["linear_equality"]) != problem.horizon:
        raise AssertionError("MpcProblem: the linear equalities must be the N dynamics stages")


def _dynamics_value_index(problem, qp: SparseQp) -> np.ndarray:
    """Positions in A.data (csc) of the entries of [−A_k, −B_k, I], stage by stage, row-major."""
    prog, A = problem._prog, qp.A
    out = []
    for k, binding in enumerate(problem.dynamics):
        rows = np.arange(qp.rows["linear_equality"][k].start, qp.rows["linear_equality"][k].stop)
        cols = np.asarray(prog.FindDecisionVariableIndices(binding.variables()))
        r, c = np.meshgrid(rows, cols, indexing="ij")
        for ri, ci in zip(r.ravel(), c.ravel(), strict=True):
            start, stop = A.indptr[ci], A.indptr[ci + 1]
            pos = start + np.searchsorted(A.indices[start:stop], ri)
            if pos >= stop or A.indices[pos] != ri:
                raise AssertionError("OsqpBackend: a dynamics entry is missing from the sparsity pattern")
            out.append(pos)
    return np.asarray(out, dtype=np.int64)


# ----------------------------------------------------------------------------------------
# DAQP on the condensed QP
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CondensedStep:
    """The condensed QP of one step: min ½UᵀHU + fᵀU + constant s.t. lower ≤ [U; A U] ≤ upper,
    where the first ``num_simple_bounds`` entries of lower/upper bound U itself (DAQP's form).
    fixed_states_feasible: whether the bounded states that no input moves (φ_1, θ_1 under
    Euler) are inside their bounds; if not, the program is infeasible whatever U."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    num_simple_bounds: int
    constant: float
    fixed_states_feasible: bool


class CondensedQp:
    """The program with the states eliminated: X = [x_1 … x_N] = Γ U + s, s = Φ x_0 + S_c + S_d·[ŵ, δû]
    (S_c the offsets' and S_d the disturbances' contributions, E_k = [B_force, B_k] per stage).

    The cost is ½UᵀHU + fᵀU + constant with H = ΓᵀP_XXΓ + P_UU and f = ΓᵀP_XX(s − X_ref) −
    P_UU U_ref, where P_XX, P_UU are the blocks of the sparse QP's Hessian (the costs are the
    program's error costs, so q = −P·ref). The state bounds become rows of Γ with bounds
    shifted by s; the input box stays a set of simple bounds (rotor rows stay rows).
    """

    def __init__(self, problem, sparse: SparseQp):
        self.problem = problem
        N, n, m = problem.horizon, problem.num_states, problem.num_inputs
        nx0, nX = n, N * n
        P = sparse.P
        self.P00 = P[:nx0, :nx0].toarray()
        self.P_XX = P[nx0:nx0 + nX, nx0:nx0 + nX].toarray()
        self.P_UU = P[nx0 + nX:, nx0 + nX:].toarray()
        if P[nx0 + nX:, :nx0 + nX].count_nonzero() or P[:nx0, nx0:].count_nonzero():
            raise AssertionError("CondensedQp: the costs couple stages; condensing assumes stage-wise costs")
        # P_XX is block-diagonal (one error cost per stage): products with it go block by block.
        self.P_blocks = np.array([self.P_XX[k * n:(k + 1) * n, k * n:(k + 1) * n] for k in range(N)])
        if not np.array_equal(self.P_XX, _block_diag(self.P_blocks)):
            raise AssertionError("CondensedQp: a state cost couples two stages")
        # State bounds: the rows of the state_bounds box, as indices into X.
        box_rows = sparse.rows["bounding_box"]
        self.all_state_index = np.zeros(0, dtype=int)
        self.all_state_lower = self.all_state_upper = np.zeros(0)
        u_simple_lower = u_simple_upper = None
        A_csr = sparse.A.tocsr()
        for rows in box_rows[1:]:  # [0] is initial_state
            cols = A_csr[rows].indices
            if cols.min() >= nx0 + nX:  # on the inputs: the box of 𝕌
                u_simple_lower, u_simple_upper = sparse.lower[rows], sparse.upper[rows]
                if not np.array_equal(cols - nx0 - nX, np.arange(N * m)):
                    raise AssertionError("CondensedQp: the input box must cover every input in order")
            else:
                self.all_state_index = cols - nx0
                self.all_state_lower, self.all_state_upper = sparse.lower[rows], sparse.upper[rows]
        self.simple_lower, self.simple_upper = u_simple_lower, u_simple_upper
        # Rows on the inputs alone (the rotor polytope): constant in U.
        lin = sparse.rows["linear"]
        if lin:
            sel = slice(lin[0].start, lin[-1].stop)
            self.input_rows = A_csr[sel][:, nx0 + nX:].toarray()
            self.input_rows_lower, self.input_rows_upper = sparse.lower[sel], sparse.upper[sel]
        else:
            self.input_rows = np.zeros((0, N * m))
            self.input_rows_lower = self.input_rows_upper = np.zeros(0)
        self.num_simple_bounds = 0 if self.simple_lower is None else N * m
        self.rebuild()

    def rebuild(self) -> None:
        """Condense the problem's current stage models (A_k, B_k, c_k)."""
        p = self.problem
        N, n, m = p.horizon, p.num_states, p.num_inputs
        A_st, B_st = p.A_stages, p.B_stages
        Bf = np.asarray(p.model.B_force)
        nd = Bf.shape[1] + m  # the disturbance [ŵ, δû]
        Phi = np.zeros((N * n, n))
        Gamma = np.zeros((N * n, N * m))
        s_offset = np.zeros(N * n)
        s_dist = np.zeros((N * n, nd))
        prev = np.eye(n)
        for k in range(N):  # block row k is x_{k+1} = A_k x_k + B_k u_k + c_k + E_k d
            rk = slice(k * n, (k + 1) * n)
            Phi[rk] = A_st[k] @ prev
            prev = Phi[rk]
            E_k = np.hstack([Bf, B_st[k]])
            if k:
                rp = slice((k - 1) * n, k * n)
                Gamma[rk, : k * m] = A_st[k] @ Gamma[rp, : k * m]
                s_offset[rk] = A_st[k] @ s_offset[rp] + p.c_stages[k]
                s_dist[rk] = A_st[k] @ s_dist[rp] + E_k
            else:
                s_offset[rk], s_dist[rk] = p.c_stages[k], E_k
            Gamma[rk, k * m:(k + 1) * m] = B_st[k]
        self.Phi, self.Gamma = Phi, Gamma
        self.GammaT = np.ascontiguousarray(Gamma.T)  # f = Γᵀ·P_XX(s − X_ref) − P_UU·U_ref
        self.s_offset, self.s_dist = s_offset, s_dist
        # For fixed references the gradient and the cost's constant are affine and quadratic in
        # θ = [x_0, ŵ, δû]: f = F·θ + f_0, constant = θᵀ(½G)θ + gᵀθ + k_0 (f_0, g, k_0: per reference).
        self.PhiW = np.hstack([Phi, self.s_dist])
        self.PhiW_T = np.ascontiguousarray(self.PhiW.T)
        # P_XX is block-diagonal: every product with it goes stage by stage, as a stack of small
        # products (one large one is no cheaper, and a threaded BLAS shared with other work can
        # make it a hundred times slower: 63 ms instead of 0.5 ms measured for N = 10 under load).
        G_st, W_st = Gamma.reshape(N, n, N * m), self.PhiW.reshape(N, n, n + nd)
        PG, PW = np.matmul(self.P_blocks, G_st), np.matmul(self.P_blocks, W_st)
        G_stT = G_st.transpose(0, 2, 1)
        H = np.matmul(G_stT, PG).sum(axis=0) + self.P_UU
        self.H = 0.5 * (H + H.T)
        F = np.matmul(G_stT, PW).sum(axis=0)
        self.F_x, self.F_w = np.ascontiguousarray(F[:, :n]), np.ascontiguousarray(F[:, n:])
        G = np.matmul(W_st.transpose(0, 2, 1), PW).sum(axis=0)
        G[:n, :n] += self.P00
        self.half_G = 0.25 * (G + G.T)  # ½G, symmetrized
        self.version = getattr(self, "version", 0) + 1
        # A bounded state that no input reaches (φ_1 does not depend on u_0 under Euler) has a
        # zero row, which DAQP is not given: the step checks those bounds itself.
        reached = np.any(Gamma[self.all_state_index] != 0.0, axis=1)
        self.state_index = self.all_state_index[reached]
        self.state_lower, self.state_upper = self.all_state_lower[reached], self.all_state_upper[reached]
        self.free_index = self.all_state_index[~reached]
        self.free_lower, self.free_upper = self.all_state_lower[~reached], self.all_state_upper[~reached]
        self.free_lower_list, self.free_upper_list = self.free_lower.tolist(), self.free_upper.tolist()
        self.A_rows = np.vstack([Gamma[self.state_index], self.input_rows])

    def prediction_offset(self, step: StepData) -> np.ndarray:
        """s = Φ x_0 + S_c + S_d·[ŵ, δû]: the states for U = 0, (N·12,)."""
        s = self.Phi @ step.x0 + self.s_offset
        if step.has_disturbance:
            s = s + self.s_dist @ step.disturbance
        return s

    def for_step(self, step: StepData) -> CondensedStep:
        """The condensed QP's vectors for a step (a copy; the back end updates in place)."""
        N = self.problem.horizon
        s = self.prediction_offset(step)
        r = s - step.xs[1:].ravel()
        Us = step.us[:N].ravel()
        f = self.GammaT @ (self.P_XX @ r) - self.P_UU @ Us
        e0 = step.x0 - step.xs[0]
        constant = 0.5 * (r @ self.P_XX @ r + Us @ self.P_UU @ Us + e0 @ self.P00 @ e0)
        lower, upper = self.bounds(s)
        free = s[self.free_index]
        feasible = bool(np.all(free >= self.free_lower - _FEASIBILITY_TOL)
                        and np.all(free <= self.free_upper + _FEASIBILITY_TOL))
        return CondensedStep(H=self.H.copy(), f=f, A=self.A_rows.copy(), lower=lower, upper=upper,
                             num_simple_bounds=self.num_simple_bounds, constant=float(constant),
                             fixed_states_feasible=feasible)

    def bounds(self, s) -> tuple[np.ndarray, np.ndarray]:
        """DAQP's [simple bounds on U, state rows, input rows] for the prediction offset s."""
        parts_l, parts_u = [], []
        if self.num_simple_bounds:
            parts_l.append(self.simple_lower), parts_u.append(self.simple_upper)
        shift = s[self.state_index]
        parts_l += [self.state_lower - shift, self.input_rows_lower]
        parts_u += [self.state_upper - shift, self.input_rows_upper]
        return np.concatenate(parts_l), np.concatenate(parts_u)


def _block_diag(blocks) -> np.ndarray:
    N, n, _ = blocks.shape
    out = np.zeros((N * n, N * n))
    for k in range(N):
        out[k * n:(k + 1) * n, k * n:(k + 1) * n] = blocks[k]
    return out


# DAQP's exit flags (daqp/include/constants.h)
_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL, _DAQP_INFEASIBLE = 1, 2, -1
_FEASIBILITY_TOL = 1e-9  # on a state row that no input moves (rad for the angles)


class DaqpBackend:
    """DAQP on the condensed QP: set up once, then per step only f and the state rows'
    bounds change, and DAQP starts from the previous step's active set (hot start).

    The per-step work is one affine map of the measurement: for fixed references, the
    gradient f, the prediction offset s, the state rows' bounds, the inputs-free rows and the
    cost's x_0-dependent term are all K_x·x_0 (+ K_d·[ŵ, δû]) + k, with K_x, K_d built when the
    models change and k when the references do (``CondensedQp.for_step`` is the same
    computation written plainly; the tests hold the two together).
    """

    def __init__(self, problem):
        import daqp  # a runtime dependency, imported where used

        self.problem = problem
        sparse = compile_sparse_qp(problem._prog)
        _check_layout(problem, sparse)
        self._daqp = daqp
        self.condensed = CondensedQp(problem, sparse)
        N, n, m = problem.horizon, problem.num_states, problem.num_inputs
        self._n, self._N, self._nU = n, N, N * m
        self._setup()
        self.last_update_time = 0.0

    # -- the affine map of a step -------------------------------------------------------------

    def _build_map(self) -> None:
        """K_x, K_d and the views of the step buffer: [f | x_0 | s | h | lower | upper | free] (x_0 and s
        side by side: together they are the plan for U = 0)."""
        c, n = self.condensed, self._n
        nU, nX = self._nU, self._N * n
        ns, nb, ni = c.num_simple_bounds, len(c.state_index), len(c.input_rows_lower)
        nf = len(c.free_index)
        half_G = c.half_G

        def rows(M):  # M: nX×k (the prediction's dependence on x_0 or ŵ) → every block of the buffer
            k = M.shape[1]
            bounds = np.vstack([np.zeros((ns, k)), -M[c.state_index], np.zeros((ni, k))])
            return bounds, M[c.free_index]

        bx, fx = rows(c.Phi)
        bw, fw = rows(c.s_dist)
        nd = c.s_dist.shape[1]
        self._K_x = np.ascontiguousarray(np.vstack([c.F_x, np.eye(n), c.Phi, half_G[:n, :n], bx, bx, fx]))
        self._K_d = np.ascontiguousarray(np.vstack([c.F_w, np.zeros((n, nd)), c.s_dist, 2.0 * half_G[:n, n:],
                                                    bw, bw, fw]))
        self._half_G_dd = np.ascontiguousarray(half_G[n:, n:])
        nl = ns + nb + ni
        edges = np.cumsum([0, nU, n, nX, n, nl, nl, nf])
        self._buf = np.empty(edges[-1])
        self._f, x0, self._s, self._h, self._lower, self._upper, self._free = (
            self._buf[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True))
        self._free_plan = self._buf[edges[1]:edges[3]]  # [x_0, s]: the plan for U = 0
        self._ref_key = (None, None, None)

    def _references(self, step: StepData):
        """k (the buffer's constant part), g_d and k_0 for the step's references, cached while the
        references and the models stay (MpcProblem.stage_references returns the same arrays
        while the references do)."""
        c = self.condensed
        key = (step.xs, step.us, c.version)
        if key[0] is not self._ref_key[0] or key[1] is not self._ref_key[1] or key[2] != self._ref_key[2]:
            n, N = self._n, self._N
            Us, xs0 = step.us[:N].ravel(), step.xs[0]
            d = c.s_offset - step.xs[1:].ravel()
            Pd = np.matmul(c.P_blocks, d.reshape(N, n, 1)).ravel()
            PU = c.P_UU @ Us
            g = c.PhiW_T @ Pd
            P0x = c.P00 @ xs0
            g[:n] -= P0x
            shift = c.s_offset[c.state_index]
            simple_l = c.simple_lower if c.num_simple_bounds else np.zeros(0)
            simple_u = c.simple_upper if c.num_simple_bounds else np.zeros(0)
            k = np.concatenate([
                c.GammaT @ Pd - PU, np.zeros(n), c.s_offset, g[:n],
                simple_l, c.state_lower - shift, c.input_rows_lower,
                simple_u, c.state_upper - shift, c.input_rows_upper,
                c.s_offset[c.free_index]])
            k0 = 0.5 * float(d @ Pd + xs0 @ P0x + Us @ PU)
            self._refs = (k, np.ascontiguousarray(g[n:]), k0)
            self._ref_key = key
        return self._refs

    def _fill(self, step: StepData) -> float:
        """Write the step's vectors into the buffer; return the cost's constant."""
        k, g_d, k0 = self._references(step)
        np.matmul(self._K_x, step.x0, out=self._buf)
        self._buf += k
        constant = k0
        if step.has_disturbance:
            d = step.disturbance
            self._buf += self._K_d @ d
            constant += d.dot(self._half_G_dd @ d + g_d)
        return constant + step.x0.dot(self._h)

    def _setup(self) -> None:
        """A new DAQP workspace for the current condensed matrices (at hover at x_op)."""
        c, p = self.condensed, self.problem
        self._build_map()
        hover = p.step_data(np.asarray(p.model.x_op, float), *p.stage_references(p.model.x_op, p.model.u_op),
                            np.zeros(3))
        self._fill(hover)
        self._model = self._daqp.Model()
        flag, _ = self._model.setup(c.H, self._f, c.A_rows, self._upper, self._lower)
        if flag < 0:
            raise RuntimeError(f"DaqpBackend: DAQP could not set up the condensed QP (exit flag {flag})")
        self._model.settings = {"iter_limit": p.config.max_iterations}
        self._structure_changed = False

    def update_models(self) -> None:
        start = time.perf_counter()
        rows_before = self.condensed.A_rows.shape
        self.condensed.rebuild()
        if self.condensed.A_rows.shape != rows_before:  # another set of states became reachable
            self._setup()
        else:
            self._build_map()
            self._structure_changed = True
        self.last_update_time = time.perf_counter() - start

    # -- the step ---------------------------------------------------------------------------------

    def solve(self, step: StepData) -> QpOutcome:
        c = self.condensed
        constant = self._fill(step)
        if len(self._free):  # a handful of rows: plain floats are cheaper than array reductions
            for value, lo, hi in zip(self._free.tolist(), c.free_lower_list, c.free_upper_list, strict=True):
                if value < lo - _FEASIBILITY_TOL or value > hi + _FEASIBILITY_TOL:
                    return QpOutcome(MpcStatus.INFEASIBLE, None, None, np.nan,
                                     "infeasible: a bounded state that no input moves is outside its bound")
        if self._structure_changed:
            self._model.update(H=c.H, f=self._f, A=c.A_rows, bupper=self._upper, blower=self._lower)
            self._structure_changed = False
        else:
            self._model.update(f=self._f, bupper=self._upper, blower=self._lower)
        U, fval, flag, info = self._model.solve()
        if flag == _DAQP_INFEASIBLE:
            return QpOutcome(MpcStatus.INFEASIBLE, None, None, np.nan, "DAQP: infeasible")
        if flag not in (_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL) or not math.isfinite(U.dot(U)):
            return QpOutcome(MpcStatus.SOLVER_FAILED, None, None, np.nan, f"DAQP: exit flag {flag}")
        plan = self._free_plan.copy()
        plan[self._n:] += c.Gamma @ U
        cost = fval + constant
        return QpOutcome(MpcStatus.OPTIMAL, plan.reshape(self._N + 1, self._n), U.reshape(self._N, -1),
                         cost if cost > 0.0 else 0.0, "DAQP: optimal")


# ----------------------------------------------------------------------------------------
# Drake's solvers on the program itself
# ----------------------------------------------------------------------------------------


class DrakeBackend:
    """A Drake solver (Clarabel, SCS, Drake's OSQP, …) on ``problem.prog`` itself."""

    def __init__(self, problem):
        self.problem = problem
        cfg = problem.config
        name = cfg.resolved_solver
        self._solver = DRAKE_SOLVERS[name]()
        self._options = SolverOptions()
        if name == "drake_osqp":
            sid = self._solver.solver_id()
            for key, value in (("eps_abs", cfg.eps_abs), ("eps_rel", cfg.eps_rel),
                               ("max_iter", cfg.max_iterations), ("polishing", 0)):
                self._options.SetOption(sid, key, value)
        self._options.SetOption(CommonSolverOption.kPrintToConsole, 0)
        self.last_update_time = 0.0

    def update_models(self) -> None:
        pass  # written into the program's dynamics by sync_program

    def solve(self, step: StepData) -> QpOutcome:
        p = self.problem
        prog = p.prog  # writes this step's data into the bindings
        result = self._solver.Solve(prog, None, self._options)
        r = result.get_solution_result()
        if r == SolutionResult.kSolutionFound:
            status = MpcStatus.OPTIMAL
        elif r in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
            status = MpcStatus.INFEASIBLE
        else:
            status = MpcStatus.SOLVER_FAILED
        plan = result.GetSolution(p.x_vars)
        input_plan = result.GetSolution(p.u_vars)
        if status == MpcStatus.OPTIMAL and not (np.isfinite(plan).all() and np.isfinite(input_plan).all()):
            status = MpcStatus.SOLVER_FAILED
        if status != MpcStatus.OPTIMAL:
            return QpOutcome(status, None, None, np.nan, str(r))
        plan[0] = step.x0
        return QpOutcome(status, plan, input_plan, max(0.0, result.get_optimal_cost()), str(r))


def make_backend(name: str, problem):
    """The back end for a resolved solver name: "daqp", "osqp", or a Drake solver."""
    if name == "daqp":
        return DaqpBackend(problem)
    if name == "osqp":
        return OsqpBackend(problem)
    return DrakeBackend(problem)

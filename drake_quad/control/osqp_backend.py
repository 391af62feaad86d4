"""OSQP on the MPC's sparse QP: ``OsqpBackend``, a persistent workspace updated in place.

The workspace is set up once on ``compile_sparse_qp(problem.prog)`` and warm-started. A step
changes q and the bounds of the rows of ``initial_state`` and ``dynamics``; new stage models
change the values of the dynamics' nonzeros (OSQP's ``Ax`` update; its KKT matrix is
refactorized, the pattern kept).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from drake_quad.control.controller_base import MpcStatus
from drake_quad.control.mpc_step import QpOutcome
from drake_quad.control.sparse_qp import SparseQp, compile_sparse_qp

__all__ = ["OsqpBackend"]


class OsqpBackend:
    """A persistent OSQP workspace on ``compile_sparse_qp(problem.prog)``; only q, l, u
    change between solves (and the dynamics' values when the stage models change)."""

    def __init__(self, problem):
        import osqp  # a runtime dependency, imported where used

        self.problem = problem
        N, n = problem.horizon, problem.num_states
        dense = range(N) if problem.time_varying else ()
        qp = compile_sparse_qp(problem._prog, dense_bindings=dense)
        problem.check_layout(qp)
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
        self._q, self._constant, self._ref_key = qp.q.copy(), 0.0, (None, None)
        self._offsets = np.empty((N, n))
        self.last_update_time = 0.0

    def update_models(self) -> None:
        start = time.perf_counter()
        p = self.problem
        values = np.concatenate([p._dynamics_matrix(k).ravel() for k in range(p.horizon)])
        self._solver.update(Ax=values, Ax_idx=self._ax_index)
        self.last_update_time = time.perf_counter() - start

    def solve(self, x0, xs, us, disturbance) -> QpOutcome:
        """One step: x0 (12,), references xs ((N+1)×12), us ((N+1)×4) (the same arrays while they
        do not change), disturbance (7,) = [ŵ, δû] or None (zero)."""
        if xs is not self._ref_key[0] or us is not self._ref_key[1]:
            self._q[...], self._constant = _gradient(self.problem, xs, us)
            self._ref_key = (xs, us)
        p = self.problem
        self._l[self._x0_rows] = x0
        self._u[self._x0_rows] = x0
        offsets = p.c_stages
        if disturbance is not None:
            offsets = self._offsets
            np.matmul(p.B_stages, disturbance[3:], out=offsets)
            offsets += p.c_stages
            offsets += p._B_force @ disturbance[:3]
        self._l[self._dyn_rows] = offsets.ravel()
        self._u[self._dyn_rows] = self._l[self._dyn_rows]
        self._solver.update(q=self._q, l=self._l, u=self._u)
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
        plan = res.x[: self._nx].reshape(p.horizon + 1, p.num_states)
        input_plan = res.x[self._nx:].reshape(p.horizon, p.num_inputs)
        # obj_val is ½zᵀPz + qᵀz at the returned z; a sum of squares: clamp the round-off at zero.
        return QpOutcome(status, plan, input_plan, max(0.0, res.info.obj_val + self._constant), res.info.status)


def _gradient(problem, xs, us) -> tuple[np.ndarray, float]:
    """q and the constant of the error costs for the references xs, us, over
    z = [x_0 … x_N, u_0 … u_{N−1}] (the numbers ``MpcProblem.sync_program`` writes into the
    cost bindings)."""
    N = problem.horizon
    Q, R, W = problem.config.Q, problem.config.R, problem.terminal_weight
    us = us[:N]
    Qx, Ru, Wx = xs[:N] @ Q, us @ R, W @ xs[N]
    q = -2.0 * np.concatenate([Qx.ravel(), Wx, Ru.ravel()])
    constant = float(np.einsum("ij,ij->", Qx, xs[:N]) + np.einsum("ij,ij->", Ru, us) + Wx @ xs[N])
    return q, constant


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

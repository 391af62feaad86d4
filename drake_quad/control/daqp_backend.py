"""DAQP on the MPC's condensed QP: ``DaqpBackend``, set up once and hot-started.

DAQP (a dual active-set solver) works on the condensed QP over the inputs U = [u_0 … u_{N−1}]
(``CondensedQp``); it starts each step from the previous step's active set. A step changes
only the gradient and the bounds of the state rows; new stage models re-condense.
"""

from __future__ import annotations

import math
import time

import numpy as np

from drake_quad.control.condensed_qp import FEASIBILITY_TOL, CondensedQp
from drake_quad.control.controller_base import MpcStatus
from drake_quad.control.mpc_step import QpOutcome, StepData
from drake_quad.control.sparse_qp import compile_sparse_qp

__all__ = ["DaqpBackend"]

# DAQP's exit flags (daqp/include/constants.h)
_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL, _DAQP_INFEASIBLE = 1, 2, -1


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
        problem.check_layout(sparse)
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
                if value < lo - FEASIBILITY_TOL or value > hi + FEASIBILITY_TOL:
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

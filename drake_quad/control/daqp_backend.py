"""DAQP on the MPC's condensed QP: ``DaqpBackend``, set up once and hot-started.

DAQP (a dual active-set solver) works on the condensed QP over the inputs U = [u_0 … u_{N−1}]
(``CondensedQp``) and starts each step from the previous step's active set. A step writes
every vector DAQP reads — the gradient f, the bounds of the state rows, the bounded states no
input moves and the cost's constant — as one affine map of θ = [x_0, ŵ, δû, 1] into one
preallocated buffer (``K θ``, K built when the models or the references change); new stage
models re-condense. ``CondensedQp.for_step`` is the same computation written plainly.
"""

from __future__ import annotations

import math
import time

import numpy as np

from drake_quad.control.condensed_qp import FEASIBILITY_TOL, CondensedQp
from drake_quad.control.controller_base import MpcStatus
from drake_quad.control.mpc_step import QpOutcome
from drake_quad.control.sparse_qp import compile_sparse_qp

__all__ = ["DaqpBackend"]

# DAQP's exit flags (daqp/include/constants.h)
_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL, _DAQP_INFEASIBLE = 1, 2, -1
# OpenBLAS runs a matrix-vector product of fewer than 2304·4 entries on one thread
# (interface/gemv.c); the map is applied in row blocks below that (docs/performance.md).
_SINGLE_THREAD_GEMV = 2304 * 4


class DaqpBackend:
    """DAQP on ``CondensedQp(problem)``: ``solve(x0, xs, us, disturbance) -> QpOutcome``,
    ``update_models()`` after new stage models. With the hover model the outcome's plan is
    left to be computed when read (``QpOutcome.theta``, ``prediction``)."""

    def __init__(self, problem):
        import daqp  # a runtime dependency, imported where used

        self.problem = problem
        sparse = compile_sparse_qp(problem._prog)
        problem.check_layout(sparse)
        self._daqp = daqp
        self.condensed = CondensedQp(problem, sparse)
        self._lazy_plans = not problem.time_varying  # the hover model's prediction never changes
        self._theta = np.zeros(self.condensed.nv)
        self._theta[-1] = 1.0
        self._has_disturbance = False
        self._setup()
        self.last_update_time = 0.0

    # -- the affine map of a step -------------------------------------------------------------

    def _build_map(self) -> None:
        """K (rows × nv) and the views of the buffer K θ: [f | h | free | lower | upper], where
        h = M θ gives the cost's constant θ·h (M: θ's quadratic form)."""
        c = self.condensed
        nU, nv = c.N * c.m, c.nv
        ns, nb, ni, nf = c.num_simple_bounds, len(c.state_index), len(c.input_rows_lower), len(c.free_index)
        nl = ns + nb + ni
        edges = np.cumsum([0, nU, nv, nf, nl, nl])
        K = np.zeros((edges[-1], nv))
        self._K_f, self._M, K_free, K_lower, K_upper = (K[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True))
        self._K_f[...] = c.F
        self._M[...] = 0.5 * c.G
        K_free[...] = c.state_rows(c.free_index)
        state_rows = c.state_rows(c.state_index)
        for K_bound, state_bound, simple, rows in ((K_lower, c.state_lower, c.simple_lower, c.input_rows_lower),
                                                   (K_upper, c.state_upper, c.simple_upper, c.input_rows_upper)):
            K_bound[ns:ns + nb] = -state_rows
            K_bound[ns:ns + nb, -1] += state_bound
            K_bound[ns + nb:, -1] = rows
            if ns:
                K_bound[:ns, -1] = simple
        self._F_offset = c.F[:, -1].copy()  # the model's part of the columns the references change
        self._M_offset = self._M[:, -1].copy()
        self._K = K
        self._buf = np.empty(len(K))
        step = max(1, _SINGLE_THREAD_GEMV // nv - 1)
        self._blocks = [(K[a:a + step], self._buf[a:a + step]) for a in range(0, len(K), step)]
        self._f, self._h, self._free, self._lower, self._upper = (
            self._buf[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True))
        self._free_bounds = list(zip(c.free_lower.tolist(), c.free_upper.tolist(), strict=True))
        self._ref_key = (None, None, None)

    def _set_references(self, xs, us) -> None:
        """The references' part of K: f's and M's last columns (for θ's constant 1)."""
        c = self.condensed
        N, n = c.N, c.n
        xr = xs[1:]
        Pxr = np.matmul(c.P_blocks, xr[:, :, None])
        WPx = np.matmul(c.WT, Pxr).sum(axis=0)[:, 0]  # [VᵀP_XX X_ref; ΓᵀP_XX X_ref]
        PU = np.matmul(c.R_blocks, us[:N, :, None])
        self._K_f[:, -1] = self._F_offset - WPx[c.nv:] - PU.ravel()
        r = -WPx[:c.nv]
        P0x = c.P00 @ xs[0]
        r[:n] -= P0x
        k0 = 0.5 * float(np.einsum("ki,ki->", xr, Pxr[:, :, 0]) + np.einsum("ki,ki->", us[:N], PU[:, :, 0])
                         + xs[0] @ P0x)
        self._M[:, -1] = self._M_offset + 0.5 * r
        self._M[-1, :] = self._M[:, -1]
        self._M[-1, -1] = self._M_offset[-1] + r[-1] + k0
        self._ref_key = (xs, us, c.version)

    def _fill(self, x0, xs, us, disturbance) -> float:
        """Write θ and the step's vectors K θ; return the cost's constant."""
        key = self._ref_key
        if xs is not key[0] or us is not key[1] or self.condensed.version != key[2]:
            self._set_references(xs, us)
        theta = self._theta
        n = self.condensed.n
        theta[:n] = x0
        if disturbance is not None:
            theta[n:-1] = disturbance
            self._has_disturbance = True
        elif self._has_disturbance:
            theta[n:-1] = 0.0
            self._has_disturbance = False
        for K, out in self._blocks:
            np.dot(K, theta, out=out)
        return theta.dot(self._h)

    def _setup(self) -> None:
        """A new DAQP workspace for the current condensed matrices (at hover at x_op)."""
        c, p = self.condensed, self.problem
        self._build_map()
        self._fill(np.asarray(p.model.x_op, float), *p.stage_references(p.model.x_op, p.model.u_op), None)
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

    def solve(self, x0, xs, us, disturbance) -> QpOutcome:
        """One step: x0 (12,), references xs ((N+1)×12), us ((N+1)×4) (the same arrays while they
        do not change), disturbance (7,) = [ŵ, δû] or None (zero)."""
        constant = self._fill(x0, xs, us, disturbance)
        if self._free_bounds:  # a handful of rows: plain floats are cheaper than array reductions
            for value, (lo, hi) in zip(self._free.tolist(), self._free_bounds, strict=True):
                if value < lo - FEASIBILITY_TOL or value > hi + FEASIBILITY_TOL:
                    return QpOutcome(MpcStatus.INFEASIBLE, None, None, math.nan,
                                     "infeasible: a bounded state that no input moves is outside its bound")
        model = self._model
        if self._structure_changed:
            c = self.condensed
            model.update(H=c.H, f=self._f, A=c.A_rows, bupper=self._upper, blower=self._lower)
            self._structure_changed = False
        else:
            model.update(f=self._f, bupper=self._upper, blower=self._lower)
        U, fval, flag, _ = model.solve()
        if flag == _DAQP_INFEASIBLE:
            return QpOutcome(MpcStatus.INFEASIBLE, None, None, math.nan, "DAQP: infeasible")
        if (flag != _DAQP_OPTIMAL and flag != _DAQP_SOFT_OPTIMAL) or not math.isfinite(U.dot(U)):
            return QpOutcome(MpcStatus.SOLVER_FAILED, None, None, math.nan, f"DAQP: exit flag {flag}")
        cost = fval + constant
        input_plan = U.reshape(self.condensed.N, -1)
        prediction = self.condensed.prediction
        if self._lazy_plans:
            return QpOutcome(MpcStatus.OPTIMAL, None, input_plan, cost if cost > 0.0 else 0.0, "DAQP: optimal",
                             self._theta.copy(), prediction)
        return QpOutcome(MpcStatus.OPTIMAL, prediction.states(self._theta, U), input_plan,
                         cost if cost > 0.0 else 0.0, "DAQP: optimal")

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
from drake_quad.control.mpc_step import NON_FINITE_DATA, QpOutcome
from drake_quad.control.sparse_qp import compile_sparse_qp
from drake_quad.control.well_posed import check_numbers, culprit
from drake_quad.io.validation import ConfigError

__all__ = ["DaqpBackend"]

# DAQP's exit flags (daqp/include/constants.h)
_DAQP_OPTIMAL, _DAQP_SOFT_OPTIMAL, _DAQP_INFEASIBLE = 1, 2, -1
_DAQP_FLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
               -5: "the Hessian is not positive definite to working precision", -6: "overdetermined start"}
# OpenBLAS runs a matrix-vector product of fewer than 2304·4 entries on one thread
# (interface/gemv.c); the map is applied in row blocks below that (docs/performance.md).
_SINGLE_THREAD_GEMV = 2304 * 4


def _outcome(fields: tuple) -> QpOutcome:
    """QpOutcome(*fields) without NamedTuple's Python-level __new__ (once per step on the hot path)."""
    return tuple.__new__(QpOutcome, fields)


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
        c = self.condensed
        check_numbers("the condensed QP (H, F, G)", (c.H, c.F, c.G), **problem.scales)
        self._input_shape = (c.N, c.m)
        self._lazy_plans = not problem.time_varying  # the hover model's prediction never changes
        self._theta = problem.theta  # the step's θ, written by the problem
        self._setup()
        self.last_update_time = 0.0

    # -- the affine map of a step -------------------------------------------------------------

    def _allocate_map(self) -> None:
        """K (rows × nv), its constant rows, and the views of the buffer K θ: [f | h | free | lower | upper],
        where h = M θ gives the cost's constant θ·h (M: θ's quadratic form); for the current split of the
        bounded states into rows and free ones (``CondensedQp.A_rows``)."""
        c = self.condensed
        nU, nv = c.N * c.m, c.nv
        ns, nb, ni, nf = c.num_simple_bounds, len(c.state_index), len(c.input_rows_lower), len(c.free_index)
        edges = np.cumsum([0, nU, nv, nf, ns + nb + ni, ns + nb + ni])
        K = np.zeros((edges[-1], nv))
        self._K_f, self._M, self._K_free, K_lower, K_upper = (K[a:b] for a, b in zip(edges[:-1], edges[1:],
                                                                                     strict=True))
        self._K_state = (K_lower[ns:ns + nb], K_upper[ns:ns + nb])
        # The state rows' constant parts: the bounds, carried by θ's constant 1.
        self._state_bound = tuple(np.zeros((nb, nv)) for _ in range(2))
        self._state_bound[0][:, -1], self._state_bound[1][:, -1] = c.state_lower, c.state_upper
        self._state_V = np.zeros((nb, nv))
        for K_bound, simple, rows in ((K_lower, c.simple_lower, c.input_rows_lower),
                                      (K_upper, c.simple_upper, c.input_rows_upper)):
            K_bound[ns + nb:, -1] = rows  # the rotor rows and the simple bounds do not move with θ
            if ns:
                K_bound[:ns, -1] = simple
        # θ's entries as flat indices into WT, for the rows of the bounded states (free ones, then the rest)
        n, cols = c.n, c.WT.shape[1]
        self._free_index, self._state_index = ((i // n * cols * n + i % n)[:, None] + n * np.arange(nv)[None, :]
                                               for i in (c.free_index, c.state_index))
        self._K = K
        self._buf = np.empty(len(K))
        step = max(1, _SINGLE_THREAD_GEMV // nv - 1)
        self._blocks = [(K[a:a + step], self._buf[a:a + step]) for a in range(0, len(K), step)]
        self._f, self._h, self._free, self._lower, self._upper = (
            self._buf[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True))
        self._free_bounds = list(zip(c.free_lower.tolist(), c.free_upper.tolist(), strict=True))
        self._Pxr = np.zeros((c.N, n, 1))
        self._WPx = np.zeros((c.N, cols, 1))
        self._WPx_sum = np.zeros((cols, 1))
        self._PU = np.zeros((c.N, c.m, 1))

    def _fill_map(self) -> None:
        """K's values for the current condensed matrices (its references' part: ``_set_references``)."""
        c = self.condensed
        np.copyto(self._K_f, c.F)
        np.multiply(c.G, 0.5, out=self._M)
        WT = c.WT.reshape(-1)
        np.take(WT, self._free_index, out=self._K_free)
        np.take(WT, self._state_index, out=self._state_V)  # (V θ)[idx]
        for K_state, bound in zip(self._K_state, self._state_bound, strict=True):
            np.subtract(bound, self._state_V, out=K_state)  # bound − (V θ)[idx]
        self._ref_key = (None, None, None)

    def _set_references(self, xs, us) -> None:
        """The references' part of K: f's and M's last columns (for θ's constant 1)."""
        c = self.condensed
        N, n = c.N, c.n
        xr = xs[1:]
        Pxr, WPx, PU = self._Pxr, self._WPx_sum[:, 0], self._PU
        np.matmul(c.P_blocks, xr[:, :, None], out=Pxr)
        np.matmul(c.WT, Pxr, out=self._WPx)
        np.sum(self._WPx, axis=0, out=self._WPx_sum)  # [VᵀP_XX X_ref; ΓᵀP_XX X_ref]
        np.matmul(c.R_blocks, us[:N, :, None], out=PU)
        K_f = self._K_f[:, -1]
        np.subtract(c.F[:, -1], WPx[c.nv:], out=K_f)  # the model's part (F's last column) minus the references
        K_f -= PU.reshape(-1)
        P0x = c.P00 @ xs[0]
        k0 = 0.5 * float(np.einsum("ki,ki->", xr, Pxr[:, :, 0]) + np.einsum("ki,ki->", us[:N], PU[:, :, 0])
                         + xs[0] @ P0x)
        r = self._M[:, -1]  # M's last column: ½G's + ½r, with r = −VᵀP_XX X_ref − [P00 x_ref,0; 0]
        np.multiply(WPx[:c.nv], -0.5, out=r)
        r[:n] -= 0.5 * P0x
        last = 2.0 * r[-1]
        M_offset = c.G[:, -1]  # ½G's last column is the model's part
        r += 0.5 * M_offset
        self._M[-1, :] = r
        self._M[-1, -1] = 0.5 * M_offset[-1] + last + k0
        self._ref_key = (xs, us, c.version)

    def _fill(self, xs, us) -> float:
        """Write the step's vectors K θ into the buffer; return the cost's constant."""
        key = self._ref_key
        if xs is not key[0] or us is not key[1] or self.condensed.version != key[2]:
            self._set_references(xs, us)
        theta = self._theta
        for K, out in self._blocks:
            K.dot(theta, out=out)
        return theta.dot(self._h)

    def _setup(self) -> None:
        """A new DAQP workspace for the current condensed matrices (at hover at x_op)."""
        c, p = self.condensed, self.problem
        self._allocate_map()
        self._fill_map()
        theta = self._theta.copy()
        self._theta[:-1] = 0.0  # the hover step at x_op: x_0 = x_op, no disturbance
        self._theta[:c.n] = p.model.x_op
        self._fill(*p.stage_references(p.model.x_op, p.model.u_op))
        self._theta[...] = theta
        self._model = self._daqp.Model()
        flag, _ = self._model.setup(c.H, self._f, c.A_rows, self._upper, self._lower)
        if flag < 0:
            field, phrase = culprit(**p.scales)
            raise ConfigError(f"{field}: DAQP cannot set up the condensed QP with {phrase} (exit flag {flag}: "
                              f"{_DAQP_FLAGS.get(flag, 'failed')}); bring {field} nearer its usual scale")
        self._model.settings = {"iter_limit": p.config.max_iterations}
        self._structure_changed = False

    def update_models(self) -> None:
        start = time.perf_counter()
        rows_before = self.condensed.A_rows.shape
        self.condensed.rebuild()
        if self.condensed.A_rows.shape != rows_before:  # another set of states became reachable
            self._setup()
        else:
            self._fill_map()
            self._structure_changed = True
        self.last_update_time = time.perf_counter() - start

    # -- the step ---------------------------------------------------------------------------------

    def solve(self, x0, xs, us, disturbance) -> QpOutcome:
        """One step for the data the problem wrote into θ (x0 and disturbance are views of it, the
        latter None when zero) and the references xs ((N+1)×12), us ((N+1)×4) (the same arrays
        while they do not change)."""
        constant = self._fill(xs, us)
        if not math.isfinite(constant):  # θ is not finite (θᵀMθ is, for every finite θ short of overflow)
            return QpOutcome(MpcStatus.SOLVER_FAILED, None, None, math.nan, NON_FINITE_DATA)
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
        cost = fval + constant
        # ½UᵀHU + fᵀU with H positive definite is finite only when U is: one test for both.
        if (flag != _DAQP_OPTIMAL and flag != _DAQP_SOFT_OPTIMAL) or not math.isfinite(cost):
            return QpOutcome(MpcStatus.SOLVER_FAILED, None, None, math.nan, f"DAQP: exit flag {flag}")
        input_plan = U.reshape(self._input_shape)
        if self._lazy_plans:
            return _outcome((MpcStatus.OPTIMAL, None, input_plan, cost if cost > 0.0 else 0.0, "DAQP: optimal",
                             self._theta.copy(), self.condensed.prediction))
        return QpOutcome(MpcStatus.OPTIMAL, self.condensed.prediction.states(self._theta, U), input_plan,
                         cost if cost > 0.0 else 0.0, "DAQP: optimal")

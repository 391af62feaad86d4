"""The MPC's program with the states eliminated through the dynamics: ``CondensedQp``.

Over the inputs U = [u_0 … u_{N−1}] the predicted states are

    X = [x_1 … x_N] = V θ + Γ U,   θ = [x_0, ŵ, δû, 1],   V = [Φ, S_d, s_c]

(Φ the free response to x_0, S_d to the disturbance [ŵ, δû] through E_k = [B_force, B_k],
s_c to the offsets c_k), and the program becomes the QP

    min ½UᵀHU + fᵀU + constant   s.t.   lower ≤ [U; A_rows U] ≤ upper

with H = ΓᵀP_XXΓ + P_UU, f = F θ − ΓᵀP_XX X_ref − P_UU U_ref, F = ΓᵀP_XX V (P_XX, P_UU the
blocks of the sparse QP's Hessian), the state bounds as rows of Γ shifted by V θ, the input
box as DAQP's simple bounds and the rotor rows as rows.

The matrices are stored per stage: ``WT[k]`` = [Φ_k, S_d,k, s_c,k, Γ_k]ᵀ ((nv + N·m) × 12, with
nv = 12 + 7 + 1), so that x_{k+1} = WT[k]ᵀ·[θ; U].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_quad.control.mpc_step import StepData
from drake_quad.control.sparse_qp import SparseQp

__all__ = ["FEASIBILITY_TOL", "CondensedQp", "CondensedStep", "Prediction"]

FEASIBILITY_TOL = 1e-9  # on a state row that no input moves (rad for the angles)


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


class Prediction:
    """The states x_0 … x_N predicted from θ = [x_0, ŵ, δû, 1] and U: ``states(theta, U)``.

    Holds the per-stage matrices ``WT`` (N × (nv + N·m) × 12) it was given; x_{k+1} = WT[k]ᵀ[θ; U].
    ``frozen``: WT does not change after the first prediction (the hover model), so the prediction
    keeps [V, Γ] as one matrix (built when first needed) and predicts with one product per row block.
    """

    __slots__ = ("WT", "_nv", "_frozen", "_W", "_z", "_chunks")

    def __init__(self, WT: np.ndarray, nv: int, *, frozen: bool):
        self.WT, self._nv, self._frozen, self._W = WT, nv, frozen, None

    def states(self, theta: np.ndarray, U: np.ndarray) -> np.ndarray:
        """(N+1)×12 absolute states for θ (nv,) and the inputs U (N·4, or N×4), a new array."""
        N, cols, n = self.WT.shape
        out = np.empty((N + 1, n))
        out[0] = theta[:n]
        if not self._frozen:
            np.matmul(np.concatenate((theta, np.ravel(U))), self.WT, out=out[1:])  # one small product per stage
            return out
        if self._W is None:
            self._W = np.ascontiguousarray(self.WT.transpose(0, 2, 1).reshape(N * n, cols))  # rows x_1 … x_N
            self._z = np.empty(cols)
            step = max(1, 2304 * 4 // cols - 1)  # row blocks OpenBLAS runs on one thread (daqp_backend)
            self._chunks = [(self._W[a:a + step], slice(a, a + step)) for a in range(0, N * n, step)]
        z = self._z
        z[:self._nv] = theta
        z[self._nv:] = U.reshape(-1)
        flat = out[1:].reshape(-1)
        for W, rows in self._chunks:
            W.dot(z, out=flat[rows])
        return out

    def invalidate(self) -> None:
        """Forget the kept matrix (WT changed)."""
        self._W = None


class CondensedQp:
    """The condensed form of an MpcProblem (see the module docstring), rebuilt in place by
    ``rebuild()`` when the problem's stage models change.

    Attributes (views into the per-stage storage unless said otherwise):
        WT (N × cols × 12): [Φ_k, S_d,k, s_c,k, Γ_k]ᵀ per stage. prediction: a ``Prediction`` on it.
        H (N·m × N·m). F (N·m × nv): ΓᵀP_XX V. G (nv × nv): VᵀP_XX V + P00 on x_0 (θ's Gram).
        Phi, s_dist, s_offset, Gamma: Φ (N·12 × 12), S_d (N·12 × 7), s_c (N·12,), Γ (N·12 × N·m)
            (copies, made when read).
        P00, P_XX, P_UU, P_blocks: the Hessian blocks (x_0; x_1 … x_N; U; the N blocks of P_XX).
        state_index, state_lower, state_upper: the bounded entries of X that some input moves
            (indices into X) and their bounds; free_index, free_lower, free_upper: those no input
            moves. A_rows: [Γ[state_index]; input_rows]. num_simple_bounds: N·m with the input box.
        version: incremented by every rebuild.
    """

    def __init__(self, problem, sparse: SparseQp):
        self.problem = problem
        N, n, m = problem.horizon, problem.num_states, problem.num_inputs
        self.N, self.n, self.m = N, n, m
        self.nd = np.asarray(problem.model.B_force).shape[1] + m  # the disturbance [ŵ, δû]
        self.nv = n + self.nd + 1
        self._read_costs(sparse)
        self._read_bounds(sparse)
        self._allocate()
        self.version = 0
        self.rebuild()

    # -- the static part, read once from the sparse QP -------------------------------------------

    def _read_costs(self, sparse: SparseQp) -> None:
        N, n, m = self.N, self.n, self.m
        P, nX = sparse.P, N * n
        self.P00 = P[:n, :n].toarray()
        self.P_XX = P[n:n + nX, n:n + nX].toarray()
        self.P_UU = P[n + nX:, n + nX:].toarray()
        if P[n + nX:, :n + nX].count_nonzero() or P[:n, n:].count_nonzero():
            raise AssertionError("CondensedQp: the costs couple stages; condensing assumes stage-wise costs")
        self.P_blocks = np.array([self.P_XX[k * n:(k + 1) * n, k * n:(k + 1) * n] for k in range(N)])
        self.R_blocks = np.array([self.P_UU[k * m:(k + 1) * m, k * m:(k + 1) * m] for k in range(N)])
        if not (np.array_equal(self.P_XX, _block_diag(self.P_blocks))
                and np.array_equal(self.P_UU, _block_diag(self.R_blocks))):
            raise AssertionError("CondensedQp: a cost couples two stages")

    def _read_bounds(self, sparse: SparseQp) -> None:
        N, n, m = self.N, self.n, self.m
        nX = N * n
        self.all_state_index = np.zeros(0, dtype=int)
        self.all_state_lower = self.all_state_upper = np.zeros(0)
        self.simple_lower = self.simple_upper = None
        A_csr = sparse.A.tocsr()
        for rows in sparse.rows["bounding_box"][1:]:  # [0] is initial_state
            cols = A_csr[rows].indices
            if cols.min() >= n + nX:  # on the inputs: the box of 𝕌
                self.simple_lower, self.simple_upper = sparse.lower[rows], sparse.upper[rows]
                if not np.array_equal(cols - n - nX, np.arange(N * m)):
                    raise AssertionError("CondensedQp: the input box must cover every input in order")
            else:
                self.all_state_index = cols - n
                self.all_state_lower, self.all_state_upper = sparse.lower[rows], sparse.upper[rows]
        lin = sparse.rows["linear"]  # rows on the inputs alone (the rotor polytope): constant in U
        if lin:
            sel = slice(lin[0].start, lin[-1].stop)
            self.input_rows = A_csr[sel][:, n + nX:].toarray()
            self.input_rows_lower, self.input_rows_upper = sparse.lower[sel], sparse.upper[sel]
        else:
            self.input_rows = np.zeros((0, N * m))
            self.input_rows_lower = self.input_rows_upper = np.zeros(0)
        self.num_simple_bounds = 0 if self.simple_lower is None else N * m

    def _allocate(self) -> None:
        """The per-stage storage and the views the recursions write through (made once)."""
        N, n, m, nv, nd = self.N, self.n, self.m, self.nv, self.nd
        p = self.problem
        cols = nv + N * m
        self.WT = np.zeros((N, cols, n))
        self.prediction = Prediction(self.WT, nv, frozen=not p.time_varying)
        # The increments of the forward recursion: WT[k] = WT[k−1]·A_kᵀ + inc[k], with
        # inc[k] = [0, E_kᵀ, c_k, B_kᵀ in block k].
        self._inc = np.zeros((N, cols, n))
        self._inc[:, n:n + nd - m] = np.asarray(p.model.B_force).T
        self._inc_B = self._inc[:, n + nd - m:n + nd]
        self._inc_c = self._inc[:, n + nd]
        stages = _view(self._inc[:, nv:].reshape(N, N, m, n))  # stage k, block j
        s0, s1, s2, s3 = stages.strides
        self._inc_gamma = np.lib.stride_tricks.as_strided(stages, shape=(N, m, n), strides=(s0 + s1, s2, s3))
        start = np.zeros((cols, n))
        start[:n] = np.eye(n)
        self._forward = []
        for k in range(N):  # stage k writes the rows its inputs u_0 … u_k reach; the rest stay zero
            rows = nv + (k + 1) * m
            previous = start if k == 0 else self.WT[k - 1]
            self._forward.append((previous[:rows], p.A_stages[k].T, self.WT[k, :rows], self._inc[k, :rows]))
        # The backward recursion: RT[i] = R_iᵀ with R_i = P_i W_i + A_{i+1}ᵀ R_{i+1}, W_i = [V_i, Γ_i]
        # (x_{i+1}'s rows); then [F, H] has block row i B_iᵀR_i (H: the Γ part, up to symmetry).
        self._CT = np.zeros((N, cols, n))  # W_iᵀP_i
        self._RT = np.zeros((N, cols, n))
        self._backward = [(self._RT[i + 1], p.A_stages[i + 1], self._RT[i], self._CT[i]) for i in range(N - 1)]
        self._BT = p.B_stages.transpose(0, 2, 1)
        self._FH = np.empty((N, m, cols))  # block row i of [F, ΓᵀP_XXΓ]: B_iᵀR_i
        FH = self._FH.reshape(N * m, cols)
        self.F, self._H_raw = FH[:, :nv], FH[:, nv:]
        self.H = np.empty((N * m, N * m))
        self._H_diagonal = _block_diagonal(self.H.reshape(N, m, N, m))
        self.G = np.empty((nv, nv))
        self._G_sum = np.empty((nv, nv))
        self._G_stages = np.empty((N, nv, nv))
        # The views the condensing reads and writes through, made once.
        self._views = (self._RT.transpose(0, 2, 1), self._H_raw.T, self._CT[:, :nv],
                       self.WT[:, :nv].transpose(0, 2, 1), self._G_sum.T, self._G_sum[:n, :n])
        # The bounded entries of X as flat indices into WT: Γ's row of entry i is WT[k_i, nv:, r_i].
        idx = self.all_state_index
        self._gamma_index = (idx // n * cols * n + idx % n)[:, None] + n * np.arange(nv, cols)[None, :]
        self._gamma_rows = np.zeros(self._gamma_index.shape)
        self._nonzero = np.zeros(self._gamma_index.shape, dtype=bool)
        self._reached = np.zeros(len(idx), dtype=bool)
        self.A_rows = None

    # -- condensing ------------------------------------------------------------------------------------

    def rebuild(self) -> None:
        """Condense the problem's current stage models (A_k, B_k, c_k) into WT, H, F, G and the rows."""
        p = self.problem
        self._inc_B[...] = self._BT
        self._inc_c[...] = p.c_stages
        self._inc_gamma[...] = self._BT
        for previous, AT, out, inc in self._forward:
            np.dot(previous, AT, out=out)
            np.add(out, inc, out=out)
        self._condense_costs()
        self._select_rows()
        self.prediction.invalidate()
        self.version += 1

    def _condense_costs(self) -> None:
        R_T, H_raw_T, CT_V, V, G_sum_T, G_sum_x0 = self._views
        np.matmul(self.WT, self.P_blocks, out=self._CT)  # W_iᵀP_i
        np.copyto(self._RT[-1], self._CT[-1])
        for nxt, A, out, C in reversed(self._backward):
            np.dot(nxt, A, out=out)  # R_{i+1}ᵀA_{i+1}
            np.add(out, C, out=out)
        np.matmul(self._BT, R_T, out=self._FH)
        np.add(self._H_raw, H_raw_T, out=self.H)
        self.H *= 0.5
        self._H_diagonal += self.R_blocks
        np.matmul(CT_V, V, out=self._G_stages)  # V_kᵀP_kV_k
        np.sum(self._G_stages, axis=0, out=self._G_sum)
        G_sum_x0 += self.P00
        np.add(self._G_sum, G_sum_T, out=self.G)
        self.G *= 0.5

    def _select_rows(self) -> None:
        """Split the bounded states into those some input moves (rows for DAQP) and the rest;
        A_rows is a new array only when that split changes."""
        np.take(self.WT.reshape(-1), self._gamma_index, out=self._gamma_rows)  # Γ[idx]
        # A bounded state that no input reaches (φ_1 does not depend on u_0 under Euler) has a
        # zero row, which DAQP is not given: the step checks those bounds itself.
        np.not_equal(self._gamma_rows, 0.0, out=self._nonzero)
        reached = self._reached
        if self.A_rows is None or not np.array_equal(np.any(self._nonzero, axis=1), reached):
            np.any(self._nonzero, axis=1, out=reached)
            idx = self.all_state_index
            self.state_index = idx[reached]
            self.state_lower, self.state_upper = self.all_state_lower[reached], self.all_state_upper[reached]
            self.free_index = idx[~reached]
            self.free_lower, self.free_upper = self.all_state_lower[~reached], self.all_state_upper[~reached]
            self._reached_rows = np.flatnonzero(reached)
            self.A_rows = np.vstack([self._gamma_rows[reached], self.input_rows])
        else:
            np.take(self._gamma_rows, self._reached_rows, axis=0, out=self.A_rows[:len(self._reached_rows)])

    def state_rows(self, index: np.ndarray) -> np.ndarray:
        """V's rows for the entries ``index`` of X: X[index] = V[index]·θ + Γ[index]·U, (len × nv)."""
        n = self.n
        return self.WT[index // n, :self.nv, index % n]

    # -- plain forms (tests, qp_data) -----------------------------------------------------------------

    @property
    def Gamma(self) -> np.ndarray:
        return self.WT[:, self.nv:].transpose(0, 2, 1).reshape(self.N * self.n, -1)

    @property
    def Phi(self) -> np.ndarray:
        return self.WT[:, :self.n].transpose(0, 2, 1).reshape(self.N * self.n, -1)

    @property
    def s_dist(self) -> np.ndarray:
        return self.WT[:, self.n:self.nv - 1].transpose(0, 2, 1).reshape(self.N * self.n, -1)

    @property
    def s_offset(self) -> np.ndarray:
        return self.WT[:, self.nv - 1].ravel()

    def theta(self, step: StepData) -> np.ndarray:
        """θ = [x_0, ŵ, δû, 1] for a step."""
        return np.concatenate([step.x0, step.w, step.du, [1.0]])

    def for_step(self, step: StepData) -> CondensedStep:
        """The condensed QP of a step, computed plainly from Γ, V and the dense Hessian blocks (new arrays)."""
        N = self.N
        Gamma, P_XX, P_UU = self.Gamma, self.P_XX, self.P_UU
        V = np.hstack([self.Phi, self.s_dist, self.s_offset[:, None]])
        s = V @ self.theta(step)  # the states for U = 0
        r = s - step.xs[1:].ravel()
        Us = step.us[:N].ravel()
        f = Gamma.T @ (P_XX @ r) - P_UU @ Us
        H = Gamma.T @ P_XX @ Gamma + P_UU
        e0 = step.x0 - step.xs[0]
        constant = 0.5 * (r @ P_XX @ r + Us @ P_UU @ Us + e0 @ self.P00 @ e0)
        shift = s[self.state_index]
        simple_l = self.simple_lower if self.num_simple_bounds else np.zeros(0)
        simple_u = self.simple_upper if self.num_simple_bounds else np.zeros(0)
        lower = np.concatenate([simple_l, self.state_lower - shift, self.input_rows_lower])
        upper = np.concatenate([simple_u, self.state_upper - shift, self.input_rows_upper])
        free = s[self.free_index]
        feasible = bool(np.all(free >= self.free_lower - FEASIBILITY_TOL)
                        and np.all(free <= self.free_upper + FEASIBILITY_TOL))
        A = np.vstack([Gamma[self.state_index], self.input_rows])
        return CondensedStep(H=0.5 * (H + H.T), f=f, A=A, lower=lower, upper=upper,
                             num_simple_bounds=self.num_simple_bounds, constant=float(constant),
                             fixed_states_feasible=feasible)


def _view(a: np.ndarray) -> np.ndarray:
    """``a`` itself, checked to be a view (a reshape that silently copied would be written in vain)."""
    if a.base is None:
        raise AssertionError("CondensedQp: a reshaped storage is a copy, not a view")
    return a


def _block_diagonal(a: np.ndarray) -> np.ndarray:
    """The writable view of the blocks a[k, :, k, :] of an (N, p, N, q) view, as (N, p, q)."""
    s0, s1, s2, s3 = _view(a).strides
    return np.lib.stride_tricks.as_strided(a, shape=(a.shape[0], a.shape[1], a.shape[3]), strides=(s0 + s2, s1, s3))


def _block_diag(blocks) -> np.ndarray:
    N, n, k = blocks.shape
    out = np.zeros((N * n, N * k))
    for i in range(N):
        out[i * n:(i + 1) * n, i * k:(i + 1) * k] = blocks[i]
    return out

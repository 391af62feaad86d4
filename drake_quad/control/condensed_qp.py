"""The MPC's program with the states eliminated through the dynamics: ``CondensedQp``.

X = [x_1 … x_N] = Γ U + s over the inputs U = [u_0 … u_{N−1}], s = Φ x_0 + S_c + S_d·[ŵ, δû];
the cost ½UᵀHU + fᵀU + constant and the state bounds as rows of Γ (DAQP's form).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_quad.control.mpc_step import StepData
from drake_quad.control.sparse_qp import SparseQp

__all__ = ["FEASIBILITY_TOL", "CondensedQp", "CondensedStep"]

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
        feasible = bool(np.all(free >= self.free_lower - FEASIBILITY_TOL)
                        and np.all(free <= self.free_upper + FEASIBILITY_TOL))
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

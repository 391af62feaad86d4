"""Terminal ingredients: the DARE, the LQR law, and the terminal level set.

The terminal set is X_f = {x : (x − x_ref)ᵀ P (x − x_ref) ≤ c}. It is admissible
for the LQR law u = u_ref + K (x − x_ref) when every x in it satisfies the state
bounds and its u the input bounds; it is then invariant under A + BK because
(A+BK)ᵀP(A+BK) = P − Q − KᵀRK ≺ P.

Two ways to find c (docs/choices.md):
* ``exact``: for each constraint row aᵀe ≤ b on e = x − x_ref (state rows, and input
  rows gᵀK e ≤ h − gᵀu_ref), max over the ellipsoid of aᵀe is sqrt(c·aᵀP⁻¹a), so
  the largest admissible level is c* = minᵢ bᵢ² / (aᵢᵀP⁻¹aᵢ) (0 if some bᵢ < 0);
* ``vertices``: the paper's Algorithm 2 with its vertices corrected: the box
  around the ellipsoid in P's eigenbasis has the 2¹² vertices V·(s ⊙ sqrt(c/λ));
  start at c = 1 and divide by 1.01 until all vertices are admissible. The box
  contains the ellipsoid, so this c is never larger than c*.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pydrake.math import DiscreteAlgebraicRiccatiEquation

from drake_quad.control.constraints import INPUT_CONSTRAINTS, Polytope, input_polytope, state_polytope
from drake_quad.control.weights import DEFAULT_Q_WEIGHT, DEFAULT_R_WEIGHT, weight_matrix
from drake_quad.model.linear_model import LinearModel

__all__ = [
    "LEVEL_METHODS",
    "Lqr",
    "SetCheck",
    "TerminalSet",
    "exact_level",
    "lqr",
    "terminal_level_set",
    "terminal_set",
    "vertices_level",
]

LEVEL_METHODS = ("exact", "vertices")


@dataclass(frozen=True, eq=False)
class Lqr:
    """The infinite-horizon LQR of (A, B, Q, R): P from the DARE and the law
    u = u_ref + K (x − x_ref) (K = −(R + BᵀPB)⁻¹BᵀPA; note the sign is the
    opposite of Drake's u = −Kx)."""

    P: np.ndarray
    K: np.ndarray
    A_K: np.ndarray

    @cached_property
    def P_inverse(self) -> np.ndarray:
        return np.linalg.inv(self.P)

    @cached_property
    def P_cholesky(self) -> np.ndarray:
        """L with P = L·Lᵀ (lower triangular)."""
        return np.linalg.cholesky(self.P)


def lqr(model: LinearModel, Q=None, R=None) -> Lqr:
    """Solve the DARE of (A, B, Q, R) with Drake; Q, R default to the paper's."""
    Q = weight_matrix("Q", Q, model.num_states, default=DEFAULT_Q_WEIGHT, definite=False)
    R = weight_matrix("R", R, model.num_inputs, default=DEFAULT_R_WEIGHT, definite=True)
    A, B = np.asarray(model.A), np.asarray(model.B)
    P = DiscreteAlgebraicRiccatiEquation(A, B, Q, R)
    P = 0.5 * (P + P.T)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    # Drake checks detectability with a tolerance that the exact ZOH model's round-off can pass
    # (Q = 0 on the position): the "solution" then leaves a mode on the unit circle. A stabilizing
    # solution has ρ(A + BK) < 1 by definition; which weight is to blame is the PBH test's answer.
    radius = float(np.max(np.abs(np.linalg.eigvals(A + B @ K))))
    if not radius < 1.0 - 1e-9:
        if not _detectable(A, Q):
            raise ValueError("Q: leaves the Riccati equation (DARE) of the LQR without a solution: (A, Q) is not "
                             "detectable; give every state a positive weight, at least the position's")
        raise ValueError(f"the Riccati equation (DARE) has no stabilizing solution (ρ(A + BK) = {radius:.6g})")
    return Lqr(P=P, K=K, A_K=A + B @ K)


def _detectable(A: np.ndarray, Q: np.ndarray, *, tol: float = 1e-6) -> bool:
    """PBH: every mode of A with |λ| ≥ 1 is seen by Q, rank [A − λI; Q^½] = n (to ``tol``
    relative; numerical eigenvalues of a Jordan block are off by √eps, far inside it)."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    root = (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(root, 2)))
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1.0 - 1e-9:
            sigma = np.linalg.svd(np.vstack([A - lam * np.eye(n), root]), compute_uv=False)
            if sigma[-1] < tol * scale:
                return False
    return True


@dataclass(frozen=True, eq=False)
class SetCheck:
    """What sampling the boundary of a terminal set found.

    state_violation: largest bound violation of a sampled point, rad (0 = none).
    input_violation: largest input-bound violation of u_ref + K e, in the units of
        the violated row (N, N·m, or rad²/s² for rotor rows).
    invariance_ratio: largest V_f((A+BK) e) / c over the samples (≤ 1 = invariant).
    """

    num_samples: int
    state_violation: float
    input_violation: float
    invariance_ratio: float

    @property
    def ok(self) -> bool:
        return self.state_violation <= 1e-9 and self.input_violation <= 1e-9 and self.invariance_ratio <= 1 + 1e-9


@dataclass(frozen=True, eq=False)
class TerminalSet:
    """X_f = {x : (x − x_ref)ᵀ P (x − x_ref) ≤ c} for a target (x_ref, u_ref)."""

    x_ref: np.ndarray
    u_ref: np.ndarray
    c: float
    method: str
    lqr: Lqr
    state_set: Polytope
    input_set: Polytope

    def contains(self, x, tol: float = 1e-9) -> bool:
        e = np.asarray(x, float) - self.x_ref
        return float(e @ self.lqr.P @ e) <= self.c * (1 + tol) + tol

    def boundary_samples(self, num_samples: int, seed: int) -> np.ndarray:
        """Points e = x − x_ref uniformly spread over directions with eᵀPe = c (rows)."""
        rng = np.random.default_rng(seed)
        z = rng.standard_normal((num_samples, len(self.x_ref)))
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        # e = sqrt(c)·L⁻ᵀ z gives eᵀPe = c·zᵀz = c.
        return np.sqrt(self.c) * np.linalg.solve(self.lqr.P_cholesky.T, z.T).T

    def extreme_points(self) -> np.ndarray:
        """For each constraint row a of the state and input sets, the boundary point
        e = sqrt(c)·P⁻¹a / sqrt(aᵀP⁻¹a) that maximizes aᵀe (rows). Random samples
        almost never come near these in 12 dimensions; they make the check tight."""
        F, _ = _error_rows(self.lqr, self.x_ref, self.u_ref, self.state_set, self.input_set)
        PiF = F @ self.lqr.P_inverse
        spread = np.sqrt(np.maximum(np.einsum("ij,ij->i", PiF, F), 1e-300))
        return np.sqrt(self.c) * PiF / spread[:, None]

    def check(self, num_samples: int = 20000, seed: int = 0) -> SetCheck:
        """Check the boundary — random samples plus every row's extreme point — against
        the state bounds, the input bounds of the LQR law, and invariance."""
        e = np.vstack([self.boundary_samples(num_samples, seed), self.extreme_points()])
        if self.c > 0:
            e_next = e @ self.lqr.A_K.T
            ratio = float(np.max(np.einsum("ij,jk,ik->i", e_next, self.lqr.P, e_next)) / self.c)
        else:
            ratio = 0.0
        return SetCheck(
            num_samples=len(e),
            state_violation=float(np.max(self.state_set.violation_many(self.x_ref + e))),
            input_violation=float(np.max(self.input_set.violation_many(self.u_ref + e @ self.lqr.K.T))),
            invariance_ratio=ratio,
        )


def _error_rows(lq: Lqr, x_ref, u_ref, state_set: Polytope, input_set: Polytope):
    """Rows F e ≤ f on e = x − x_ref, for the state bounds and the inputs of the LQR law."""
    F = np.vstack([state_set.G, input_set.G @ lq.K])
    f = np.concatenate([state_set.h - state_set.G @ x_ref, input_set.h - input_set.G @ u_ref])
    return F, f


def exact_level(F: np.ndarray, f: np.ndarray, P_inverse: np.ndarray) -> float:
    """c* = minᵢ fᵢ² / (Fᵢ P⁻¹ Fᵢᵀ): the largest level whose ellipsoid satisfies F e ≤ f.
    0 when the centre itself violates a row."""
    if np.any(f < 0):
        return 0.0
    spread = np.einsum("ij,jk,ik->i", F, P_inverse, F)
    active = spread > 1e-300
    if not np.any(active):
        return np.inf
    return float(np.min(f[active] ** 2 / spread[active]))


_SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=12)))


def vertices_level(F: np.ndarray, f: np.ndarray, P: np.ndarray, *, c0: float = 1.0, shrink: float = 1.01,
                   max_iterations: int = 10000) -> float:
    """The paper's Algorithm 2 (corrected vertices): start at c0, divide by ``shrink``
    until every vertex V·(s ⊙ sqrt(c/λ)) of the box around the ellipsoid satisfies
    F e ≤ f. Returns 0 when the centre itself is not admissible."""
    if np.any(f < 0):
        return 0.0
    lam, V = np.linalg.eigh(P)
    signs = _SIGNS if len(lam) == 12 else np.array(list(itertools.product((-1.0, 1.0), repeat=len(lam))))
    c = c0
    for _ in range(max_iterations):
        vertices = (signs * np.sqrt(c / lam)) @ V.T
        if np.all(vertices @ F.T <= f):
            return c
        c /= shrink
    return 0.0


def terminal_set(
    model: LinearModel,
    x_ref,
    u_ref,
    *,
    method: str = "exact",
    Q=None,
    R=None,
    input_constraints: str = "box",
    lqr_design: Lqr | None = None,
) -> TerminalSet:
    """The terminal set for the target (x_ref, u_ref) (absolute, (12,) and (4,)).

    Args:
        method: "exact" (closed form, the largest admissible c) or "vertices"
            (the paper's Algorithm 2, corrected).
        Q, R: weights of the DARE (default the paper's); ignored if ``lqr_design`` is given.
        input_constraints: "box" or "rotor" (see constraints.input_polytope).
    """
    if method not in LEVEL_METHODS:
        raise ValueError(f"method: must be one of {LEVEL_METHODS}; got {method!r}")
    if input_constraints not in INPUT_CONSTRAINTS:
        raise ValueError(f"input_constraints: must be one of {INPUT_CONSTRAINTS}; got {input_constraints!r}")
    lq = lqr_design if lqr_design is not None else lqr(model, Q, R)
    x_ref = np.asarray(x_ref, float)
    u_ref = np.asarray(u_ref, float)
    xs, us = state_polytope(model), input_polytope(model, input_constraints)
    F, f = _error_rows(lq, x_ref, u_ref, xs, us)
    c = exact_level(F, f, lq.P_inverse) if method == "exact" else vertices_level(F, f, lq.P)
    return TerminalSet(x_ref=x_ref, u_ref=u_ref, c=c, method=method, lqr=lq, state_set=xs, input_set=us)


def terminal_level_set(model: LinearModel, x_ref, u_ref, *, method: str = "exact", **kwargs) -> float:
    """The level c of the terminal set for the target (x_ref, u_ref); see ``terminal_set``."""
    return terminal_set(model, x_ref, u_ref, method=method, **kwargs).c

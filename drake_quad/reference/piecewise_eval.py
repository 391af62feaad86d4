"""Fast, vectorised evaluation of a ``PiecewisePolynomial`` and its derivatives.

A tracking reference evaluates the trajectory's derivatives 0…4 at N + 1 times every
control tick. Drake's ``PiecewisePolynomial.value``/``vector_values`` evaluate one
trajectory (one derivative order) per call; ``DerivativeTable`` copies the coefficients
out once and evaluates every order at every time with one searchsorted and one einsum.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

__all__ = ["DerivativeTable"]


class DerivativeTable:
    """The coefficients of a column ``PiecewisePolynomial`` (rows×1), ready to evaluate.

    Args:
        trajectory: a ``PiecewisePolynomial`` with one column.
        max_order: the highest derivative ``evaluate`` returns (≥ 0).

    Drake's convention is kept: piece i is a polynomial in the local time τ = t − t_i.
    Times outside [start_time, end_time] are *held*: the value at the nearest end and
    zero derivatives (the end-hold rule of ``trajectories.ReferenceTrajectory``).
    At a break, the piece that starts there is used (right limit), except at end_time.
    """

    def __init__(self, trajectory: PiecewisePolynomial, *, max_order: int):
        if not isinstance(trajectory, PiecewisePolynomial):
            raise ValueError(f"trajectory: must be a PiecewisePolynomial, got {type(trajectory).__name__}")
        if trajectory.cols() != 1:
            raise ValueError(f"trajectory: must have one column, got {trajectory.rows()}×{trajectory.cols()}")
        self.max_order = int(max_order)
        if self.max_order < 0:
            raise ValueError(f"max_order: must be ≥ 0, got {max_order}")
        rows, S = trajectory.rows(), trajectory.get_number_of_segments()
        coeffs = []
        for i in range(S):
            mat = trajectory.getPolynomialMatrix(i)
            coeffs.append([np.asarray(mat[j, 0].GetCoefficients(), dtype=float) for j in range(rows)])
        degree = max(len(c) for seg in coeffs for c in seg) - 1
        D = max(degree, self.max_order)
        self.degree = D
        C = np.zeros((S, rows, D + 1))
        for i, seg in enumerate(coeffs):
            for j, c in enumerate(seg):
                C[i, j, : len(c)] = c
        # Derivative k of Σ c_d τ^d is Σ_{d ≥ k} c_d d!/(d−k)! τ^(d−k): stored aligned to τ^(d−k).
        self._tables = np.zeros((self.max_order + 1, S, rows, D + 1))
        for k in range(self.max_order + 1):
            factor = np.array([math.perm(d, k) for d in range(k, D + 1)], dtype=float)
            self._tables[k, :, :, : D + 1 - k] = C[:, :, k:] * factor
        self.breaks = np.asarray(trajectory.get_segment_times(), dtype=float)
        self.rows = rows
        self.start_time, self.end_time = float(self.breaks[0]), float(self.breaks[-1])
        self._powers = np.arange(D + 1)

    def evaluate(self, t, *, order: int | None = None) -> np.ndarray:
        """Derivatives 0…order (default max_order) at times t (s).

        Returns (order+1, T, rows) for t of shape (T,) (a scalar t gives (order+1, rows)).
        """
        order = self.max_order if order is None else int(order)
        if not 0 <= order <= self.max_order:
            raise ValueError(f"order: must be in [0, {self.max_order}], got {order}")
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, dtype=float))
        clipped = np.clip(t, self.start_time, self.end_time)
        idx = np.clip(np.searchsorted(self.breaks, clipped, side="right") - 1, 0, len(self.breaks) - 2)
        tau = clipped - self.breaks[idx]
        powers = tau[:, None] ** self._powers  # (T, D+1)
        values = np.einsum("ktrd,td->ktr", self._tables[: order + 1, idx], powers)
        outside = (t < self.start_time) | (t > self.end_time)
        if order and np.any(outside):
            values[1:, outside] = 0.0
        return values[:, 0] if scalar else values

    def evaluate_on_segment(self, segment: int, tau) -> np.ndarray:
        """Derivatives 0…max_order of piece ``segment`` at local times tau (s), (K+1, T, rows):
        both one-sided limits at a break are reachable (tau = 0 or the piece's duration)."""
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        powers = tau[:, None] ** self._powers
        return np.einsum("krd,td->ktr", self._tables[:, segment], powers)

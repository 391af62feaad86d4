"""Exact peak speed and acceleration of piecewise polynomials (the limits a reference must meet).

Per piece, the largest of the norms at the ends and at the real roots of v·a (speed) and
of a·j (acceleration): the companion matrices of all pieces of one degree go to one
batched eigenvalue call, so the cost is linear in the pieces.

    v_peak, a_peak = peak_speed_and_acceleration(trajectory)   # a 3×1 PiecewisePolynomial
"""

from __future__ import annotations

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

__all__ = ["exact_peaks", "peak_speed_and_acceleration"]


def _derivative(c: np.ndarray) -> np.ndarray:
    """Ascending coefficients (last axis) of the derivative."""
    return c[..., 1:] * np.arange(1, c.shape[-1])


def _dot_polynomial(f: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Σ_axes f_j·g_j as ascending coefficients (S, n + m − 1), for f (S, 3, n), g (S, 3, m)."""
    outer = np.einsum("sjn,sjm->snm", f, g)
    n, m = f.shape[-1], g.shape[-1]
    out = np.zeros((f.shape[0], n + m - 1))
    for i in range(n):
        out[:, i:i + m] += outer[:, i, :]
    return out


def _real_roots_in_unit(c: np.ndarray) -> np.ndarray:
    """(S, K): for each polynomial (ascending coefficients, rows of c), the real parts of its
    roots clipped to [0, 1], padded with 0. A complex pair contributes points too: extra
    candidates in [0, 1] never raise a maximum above the true one, and none is missed."""
    S, n = c.shape
    out = np.zeros((S, n - 1))
    scale = np.abs(c).max(axis=1)
    nonzero = np.abs(c) > 1e-14 * scale[:, None]
    degree = np.where(nonzero.any(axis=1), n - 1 - np.argmax(nonzero[:, ::-1], axis=1), 0)
    for d in range(1, n):
        rows = np.flatnonzero(degree == d)
        if not rows.size:
            continue
        monic = c[rows, :d] / c[rows, d:d + 1]
        companion = np.zeros((rows.size, d, d))
        companion[:, 1:, :-1] = np.eye(d - 1)
        companion[:, :, -1] = -monic
        out[rows, :d] = np.clip(np.linalg.eigvals(companion).real, 0.0, 1.0)
    return out


def _max_norm(c: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """max over the candidates and s ∈ {0, 1} of ‖c(s)‖, per piece: c (S, 3, n), candidates (S, K)."""
    s = np.concatenate([np.zeros((len(c), 1)), np.ones((len(c), 1)), candidates], axis=1)  # (S, K + 2)
    value = np.zeros(c.shape[:2] + s.shape[1:])
    for k in range(c.shape[-1] - 1, -1, -1):  # Horner
        value = value * s[:, None, :] + c[:, :, k:k + 1]
    return np.linalg.norm(value, axis=1).max(axis=1)


def exact_peaks(a: np.ndarray, h: np.ndarray) -> tuple[float, float]:
    """Exact peak speed and acceleration norm of pieces with normalised coefficients a (S, 3, n)
    and durations h (S,): per piece at the ends and at the real roots of p'·p'' (speed) and
    of p''·p''' (acceleration) in s ∈ (0, 1)."""
    d1 = _derivative(a)
    d2 = _derivative(d1) if d1.shape[-1] > 1 else np.zeros(a.shape[:2] + (1,))
    d3 = _derivative(d2) if d2.shape[-1] > 1 else np.zeros(a.shape[:2] + (1,))
    speed = _max_norm(d1, _real_roots_in_unit(_dot_polynomial(d1, d2))) / h
    accel = _max_norm(d2, _real_roots_in_unit(_dot_polynomial(d2, d3))) / h**2
    return float(speed.max()), float(accel.max())


def peak_speed_and_acceleration(trajectory: PiecewisePolynomial, *, segments=None) -> tuple[float, float]:
    """The exact maximum speed (m/s) and acceleration norm (m/s²) of a 3×1 piecewise
    polynomial: per piece, the largest of its values at the ends and at the real roots
    of v·a (speed) and of a·j (acceleration) inside the piece. ``segments`` restricts
    it to some pieces (indices)."""
    indices = list(range(trajectory.get_number_of_segments()) if segments is None else segments)
    degree = max(1, max((trajectory.getPolynomialMatrix(i)[j, 0].GetDegree() for i in indices for j in range(3)),
                        default=1))
    c = np.zeros((len(indices), 3, degree + 1))
    h = np.array([trajectory.duration(i) for i in indices])
    for row, i in enumerate(indices):
        mat = trajectory.getPolynomialMatrix(i)
        for j in range(3):
            coeffs = np.asarray(mat[j, 0].GetCoefficients(), dtype=float)
            c[row, j, : len(coeffs)] = coeffs
    if not len(indices):
        return 0.0, 0.0
    normalised = c * h[:, None, None] ** np.arange(degree + 1)  # coefficients in s = τ/h
    return exact_peaks(normalised, h)

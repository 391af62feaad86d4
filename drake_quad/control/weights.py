"""The cost weights Q and R: the paper's defaults, in one place, and how a weight is given.

Every consumer (MpcConfig, LqrController, the scenario's q_weight/r_weight, the
metrics' stage cost) takes its default from here: Q = 0.1·I₁₂, R = 0.01·I₄.
"""

from __future__ import annotations

import numpy as np

from drake_quad.io import validation as v

__all__ = ["DEFAULT_Q_WEIGHT", "DEFAULT_R_WEIGHT", "default_weights", "weight_matrix"]

DEFAULT_Q_WEIGHT = 0.1  # Q = 0.1·I₁₂ (the paper's)
DEFAULT_R_WEIGHT = 0.01  # R = 0.01·I₄ (the paper's)


def default_weights(num_states: int = 12, num_inputs: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The paper's Q = 0.1·I and R = 0.01·I (new arrays)."""
    return DEFAULT_Q_WEIGHT * np.eye(num_states), DEFAULT_R_WEIGHT * np.eye(num_inputs)


def weight_matrix(field_name: str, value, n: int, *, default: float, definite: bool) -> np.ndarray:
    """A read-only n×n weight from None (default·I), a scalar s (s·I), a diagonal (n,), or an n×n matrix.

    Raises ValueError naming ``field_name`` unless the result is finite, symmetric and
    positive semidefinite (positive definite when ``definite``).
    """
    if value is None:
        W = default * np.eye(n)
    else:
        arr = None
        if not isinstance(value, (str, bytes, bool, np.bool_)):
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError, OverflowError):  # a dict, an object, a list of strings, 10**400
                arr = None
        if arr is None or arr.dtype == object:
            raise ValueError(f"{field_name}: must be a number, a list of {n} numbers or a {n}x{n} matrix")
        if arr.ndim == 0:
            W = v.real_scalar(field_name, float(arr)) * np.eye(n)
        elif arr.ndim == 1:
            W = np.diag(v.finite_vector(field_name, arr, n))
        else:
            W = v.finite_matrix(field_name, arr, (n, n))
    if not np.all(np.isfinite(W)):
        raise ValueError(f"{field_name}: every entry must be finite")
    if not np.allclose(W, W.T, rtol=0, atol=1e-12 * max(1.0, np.abs(W).max())):
        raise ValueError(f"{field_name}: must be symmetric")
    lam_min = float(np.linalg.eigvalsh(W).min())
    if definite and lam_min <= 0:
        raise ValueError(f"{field_name}: must be positive definite (smallest eigenvalue {lam_min:.3g})")
    if not definite and lam_min < -1e-12 * max(1.0, np.abs(W).max()):
        raise ValueError(f"{field_name}: must be positive semidefinite (smallest eigenvalue {lam_min:.3g})")
    W = 0.5 * W + 0.5 * W.T  # not 0.5·(W + Wᵀ): the sum overflows to inf near the float limit
    W.setflags(write=False)
    return W

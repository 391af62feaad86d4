"""Whether a model and its weights can be set up at all: ``ConfigError`` naming the field, before a solver sees them.

* ``check_dare``: the DARE of (A, B, Q, R) has a stabilizing solution only if (A, B) is
  stabilizable and (A, Q) detectable; both are checked on the modes of A (its uncontrollable
  and unobservable subspaces), so that Drake's assertion is never reached.
* ``check_numbers``: the numbers a back end is given (the DARE's P, the compiled QP) are
  finite and at most ``MAX_MAGNITUDE``.
* ``culprit``: which of the weights, β and the model's dt is furthest from its usual scale
  (the field a failed set-up is reported on).
"""

from __future__ import annotations

import math

import numpy as np

from drake_quad.control.weights import DEFAULT_Q_WEIGHT, DEFAULT_R_WEIGHT
from drake_quad.io.validation import ConfigError
from drake_quad.model.state import STATE_LABELS

__all__ = ["MAX_MAGNITUDE", "check_dare", "check_numbers", "culprit", "uncontrolled_modes", "unobserved_modes"]

MAX_MAGNITUDE = 1e100  # largest entry accepted in the DARE's P and the compiled QP
_TYPICAL_DT = 0.1  # s, the paper's


def _uncontrollable_basis(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """An orthonormal basis (columns) of the complement of span[B, AB, …, Aⁿ⁻¹B], each block scaled to
    norm 1 first (A may have large entries); the rank is numerical (SVD, relative tolerance n·eps)."""
    n = A.shape[0]
    blocks, block = [], np.asarray(B, float)
    for _ in range(n):
        norm = np.abs(block).max() if block.size else 0.0
        if not norm > 0:
            break
        block = block / norm
        blocks.append(block)
        block = A @ block
    if not blocks:
        return np.eye(n)
    U, s, _ = np.linalg.svd(np.hstack(blocks), full_matrices=True)
    rank = int(np.count_nonzero(s > n * np.finfo(float).eps * s[0]))
    return U[:, rank:]


def uncontrolled_modes(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The complement W (orthonormal columns) of (A, B)'s controllable subspace and the eigenvalues
    of A on it (those of Wᵀ A W: the controllable subspace is A-invariant)."""
    W = _uncontrollable_basis(A, B)
    return W, np.linalg.eigvals(W.T @ A @ W) if W.shape[1] else np.zeros(0)


def unobserved_modes(A: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unobservable subspace Z of (A, Q) (orthonormal columns: the states the cost never sees)
    and the eigenvalues of A on it."""
    lam, V = np.linalg.eigh(Q)
    C = np.sqrt(np.clip(lam, 0.0, None))[:, None] * V.T  # CᵀC = Q: the scale Drake's DARE checks
    Z = _uncontrollable_basis(A.T, C.T)  # duality: ker of [C; CA; …] = complement of range [Cᵀ, AᵀCᵀ, …]
    return Z, np.linalg.eigvals(Z.T @ A @ Z) if Z.shape[1] else np.zeros(0)


def _states_in(Z: np.ndarray) -> str:
    """The states a subspace (orthonormal columns) involves, by name."""
    weights = np.abs(Z).max(axis=1)
    names = STATE_LABELS if len(weights) == len(STATE_LABELS) else [f"x[{i}]" for i in range(len(weights))]
    return ", ".join(name for name, w in zip(names, weights, strict=True) if w > 1e-6)


def check_dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, *, dt: float | None = None) -> None:
    """Raise ConfigError unless the DARE of (A, B, Q, R) has a stabilizing solution: (A, Q)
    detectable (field Q) and (A, B) stabilizable (field model)."""
    Z, eig = unobserved_modes(A, Q)
    if np.any(np.abs(eig) >= 1.0 - 1e-9):
        raise ConfigError(
            f"Q: leaves the Riccati equation (DARE) of the LQR without a solution: (A, Q) is not detectable, the "
            f"state weight leaves states unpenalized that never decay ({_states_in(Z)}), and the terminal cost and "
            f"the fallback need that LQR; give those states (or a state they drive) a positive weight")
    W, eig = uncontrolled_modes(A, B)
    if np.any(np.abs(eig) >= 1.0 - 1e-9):
        at = f" at dt = {dt:g} s" if dt is not None else ""
        raise ConfigError(f"model: the linear model{at} has states no input can steer that never decay "
                          f"({_states_in(W)}): (A, B) is not stabilizable, so the LQR has no solution")


def culprit(*, Q=None, R=None, beta: float | None = None, dt: float | None = None) -> tuple[str, str]:
    """The field whose value is furthest (in orders of magnitude) from its usual scale among the
    weights (Q: 0.1, R: 0.01), β (1) and the model's dt (0.1 s), and a phrase with all of them."""
    scales = {}
    if Q is not None:
        scales["Q"] = (float(np.abs(Q).max()), DEFAULT_Q_WEIGHT)
    if R is not None:
        scales["R"] = (float(np.abs(R).max()), DEFAULT_R_WEIGHT)
    if beta:
        scales["beta"] = (float(beta), 1.0)
    if dt is not None:
        scales["dt"] = (float(dt), _TYPICAL_DT)
    spread = {name: abs(math.log10(value / usual)) if value > 0 else math.inf
              for name, (value, usual) in scales.items()}
    field = max(spread, key=spread.get)
    phrase = ", ".join(f"{name} {'up to ' if name in ('Q', 'R') else ''}{value:.3g} (usual {usual:g})"
                       for name, (value, usual) in scales.items())
    return field, phrase


def check_numbers(what: str, arrays, *, Q=None, R=None, beta=None, dt=None) -> None:
    """Raise ConfigError, on the ``culprit`` field, unless every array is finite with entries of at
    most MAX_MAGNITUDE in absolute value (``what``: what the arrays are, for the message)."""
    worst = 0.0
    for a in arrays:
        a = np.asarray(a, float)
        if a.size:  # NaN first: max(0.0, nan) is 0.0, so a NaN would pass as small
            worst = max(worst, float(np.abs(a).max()) if np.all(np.isfinite(a)) else math.inf)
    if math.isfinite(worst) and worst <= MAX_MAGNITUDE:
        return
    field, phrase = culprit(Q=Q, R=R, beta=beta, dt=dt)
    size = "overflow" if not math.isfinite(worst) else f"reach {worst:.3g} (the limit is {MAX_MAGNITUDE:g})"
    raise ConfigError(f"{field}: the numbers of {what} {size} with {phrase}; bring {field} nearer its usual scale")

"""Forward-mode derivatives over a batch of points: the plant's Jacobians along a whole reference.

A ``Dual`` holds, for J points at once, a value (J,) and its derivatives (J, n) with respect
to n seeded variables, and propagates them through +, −, ×, ÷ and the ``DUAL_OPS`` functions
by the chain rule, as AutoDiffXd does for one point. Evaluating the plant's equations
(``dynamics.quadrotor_rhs``, written once for every kind of number) on Duals therefore gives
the same Jacobians Drake's AutoDiffXd differentiation of the plant gives, for all J points in
one pass of numpy operations instead of J passes of Python scalar arithmetic; no Jacobian is
written by hand. ``jacobian_batch`` is the entry point.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DUAL_OPS", "Dual", "jacobian_batch"]


class Dual:
    """Values v (J,) and derivatives d (J, n) of one scalar expression at J points."""

    __slots__ = ("v", "d")
    __array_ufunc__ = None  # a numpy scalar or array on the left defers to Dual's reflected operators

    def __init__(self, v: np.ndarray, d: np.ndarray):
        self.v, self.d = v, d

    def __add__(self, other):
        if isinstance(other, Dual):
            return Dual(self.v + other.v, self.d + other.d)
        return Dual(self.v + other, self.d)

    __radd__ = __add__

    def __sub__(self, other):
        if isinstance(other, Dual):
            return Dual(self.v - other.v, self.d - other.d)
        return Dual(self.v - other, self.d)

    def __rsub__(self, other):
        return Dual(other - self.v, -self.d)

    def __neg__(self):
        return Dual(-self.v, -self.d)

    def __mul__(self, other):
        if isinstance(other, Dual):
            return Dual(self.v * other.v, self.d * other.v[:, None] + other.d * self.v[:, None])
        return Dual(self.v * other, self.d * other)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Dual):
            return Dual(self.v / other.v,
                        (self.d * other.v[:, None] - other.d * self.v[:, None]) / (other.v * other.v)[:, None])
        return Dual(self.v / other, self.d / other)

    def __rtruediv__(self, other):  # other / self, other a constant
        return Dual(other / self.v, self.d * (-other / (self.v * self.v))[:, None])


def _sin(x: Dual) -> Dual:
    return Dual(np.sin(x.v), x.d * np.cos(x.v)[:, None])


def _cos(x: Dual) -> Dual:
    return Dual(np.cos(x.v), x.d * (-np.sin(x.v))[:, None])


def _tan(x: Dual) -> Dual:
    c = np.cos(x.v)
    return Dual(np.tan(x.v), x.d * (1.0 / (c * c))[:, None])


def _clamp(x: Dual, lo: float, hi: float) -> Dual:
    """min(max(x, lo), hi): the bound (derivative zero) where x is outside, x elsewhere."""
    below, above = x.v < lo, x.v > hi
    clipped = below | above
    if not clipped.any():
        return x
    return Dual(np.where(below, lo, np.where(above, hi, x.v)), np.where(clipped[:, None], 0.0, x.d))


def _rotor_speed(w2: Dual) -> Dual:
    """sqrt(max(w2, 0)): value and derivative 0 where w2 ≤ 0 (sqrt's derivative is infinite at 0)."""
    positive = w2.v > 0.0
    root = np.sqrt(np.where(positive, w2.v, 1.0))
    return Dual(np.where(positive, root, 0.0), np.where(positive[:, None], w2.d * (0.5 / root)[:, None], 0.0))


class DUAL_OPS:  # noqa: N801  (a namespace, like scalar_ops.FLOAT_OPS)
    sin, cos, tan = staticmethod(_sin), staticmethod(_cos), staticmethod(_tan)
    clamp = staticmethod(_clamp)
    rotor_speed = staticmethod(_rotor_speed)


def jacobian_batch(fn, points) -> tuple[np.ndarray, np.ndarray]:
    """Values and Jacobians of ``fn`` at J points.

    Args:
        fn: a function of a list of n Duals returning a list of m Duals (or constants),
            written for any ``ops`` (pass it ``DUAL_OPS``).
        points (J×n): where to evaluate.

    Returns:
        values (J×m), jacobians (J×m×n): ∂fn_i/∂z_k at every point.
    """
    points = np.asarray(points, float)
    J, n = points.shape
    eye = np.eye(n)
    seeded = [Dual(points[:, k].copy(), np.broadcast_to(eye[k], (J, n))) for k in range(n)]
    outputs = fn(seeded)
    values = np.empty((J, len(outputs)))
    jacobians = np.zeros((J, len(outputs), n))
    for i, out in enumerate(outputs):
        if isinstance(out, Dual):
            values[:, i] = out.v
            jacobians[:, i, :] = out.d
        else:  # a constant
            values[:, i] = out
    return values, jacobians

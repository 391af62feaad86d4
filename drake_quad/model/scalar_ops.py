"""The scalar functions the plant's equations use, once per kind of number.

The dynamics (``dynamics.quadrotor_rhs``) are written once, on scalars, against an ``ops``
namespace; the caller picks the namespace for its numbers:

* ``FLOAT_OPS``: Python floats and the ``math`` module (the simulation's fast path: no
  numpy scalars, no object arrays);
* ``DRAKE_OPS``: ``pydrake.math`` on AutoDiffXd and symbolic Expression (what Drake's
  ``Linearize``, ``ToAutoDiffXd`` and ``ToSymbolic`` evaluate);
* ``batch_dual.DUAL_OPS``: forward-mode derivatives over a whole batch of points at once
  (``linearization.linearize_along``).

Every namespace provides ``sin``, ``cos``, ``tan``, ``clamp(w, lo, hi)`` (min(max(w, lo), hi)
whose derivative is zero where it clips) and ``rotor_speed(w2)`` (sqrt(max(w2, 0)) with a
zero derivative at w2 ≤ 0, where sqrt's is infinite); arithmetic is the numbers' own
operators. docs/performance.md ("The plant's float fast path") describes the pattern.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import cos as drake_cos
from pydrake.math import sin as drake_sin
from pydrake.math import sqrt as drake_sqrt
from pydrake.math import tan as drake_tan
from pydrake.symbolic import Expression
from pydrake.symbolic import max as sym_max
from pydrake.symbolic import min as sym_min

__all__ = ["DRAKE_OPS", "FLOAT_OPS", "ops_for"]


def _float_clamp(w: float, lo: float, hi: float) -> float:
    return lo if w < lo else hi if w > hi else w


def _float_rotor_speed(w2: float) -> float:
    return math.sqrt(w2) if w2 > 0.0 else 0.0


class FLOAT_OPS:  # noqa: N801  (a namespace, used like a module)
    """Python floats (``math``); NaN propagates, ``math.sin(inf)`` raises ValueError."""

    sin, cos, tan = staticmethod(math.sin), staticmethod(math.cos), staticmethod(math.tan)
    clamp = staticmethod(_float_clamp)
    rotor_speed = staticmethod(_float_rotor_speed)


def _constant_like(w, c: float):
    if isinstance(w, AutoDiffXd):
        return AutoDiffXd(c, np.zeros_like(w.derivatives()))
    return type(w)(c) if isinstance(w, Expression) else float(c)


def _drake_clamp(w, lo: float, hi: float):
    if isinstance(w, Expression):
        return sym_min(sym_max(w, lo), hi)
    value = w.value() if isinstance(w, AutoDiffXd) else w
    if value < lo:
        return _constant_like(w, lo)
    if value > hi:
        return _constant_like(w, hi)
    return w


def _drake_rotor_speed(w2):
    if isinstance(w2, Expression):
        return drake_sqrt(sym_max(w2, 0.0))
    value = w2.value() if isinstance(w2, AutoDiffXd) else w2
    if value <= 0.0:
        return _constant_like(w2, 0.0)
    return drake_sqrt(w2)


class DRAKE_OPS:  # noqa: N801
    """AutoDiffXd, symbolic Expression (and floats, through pybind: slower than FLOAT_OPS)."""

    sin, cos, tan = staticmethod(drake_sin), staticmethod(drake_cos), staticmethod(drake_tan)
    clamp = staticmethod(_drake_clamp)
    rotor_speed = staticmethod(_drake_rotor_speed)


def ops_for(values):
    """FLOAT_OPS when every entry of ``values`` is a real number (float, int, numpy scalar),
    else DRAKE_OPS."""
    for value in values:
        if not isinstance(value, (float, int, np.floating, np.integer)):
            return DRAKE_OPS
    return FLOAT_OPS

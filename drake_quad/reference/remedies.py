"""What to change so that a refused reference passes: the searches behind the feasibility check's advice.

A trajectory of the same shape flown s× as fast, q(t) = p(s·t), has every k-th derivative
scaled by s^k: speed by s, acceleration by s², jerk by s³, snap by s⁴ (the yaw's values are
unchanged, its rates scale the same way). Every profile of ``trajectories`` and ``min_snap``
is time-homogeneous in its limits: built with (s·v_max, s²·a_max) it is the same path flown
s× as fast. So the largest flyable time scale s* (``largest_time_scale``) gives the limits
that pass together, and seeds the search for one limit alone (``largest_passing_value``).

* The tilt of a flat reference depends on its acceleration and yaw only: with the
  acceleration b in the yaw frame (b = Rz(ψ)ᵀ p̈) the body's z axis points along σ·b + g·e3
  for the time scale σ = s², so |θ| ≤ θ_max is linear and |φ| ≤ φ_max quadratic in σ and
  their first crossing is known in closed form (``tilt_time_scale``).
* Inputs and rotor speeds involve jerk and snap: a bisection on s keeps a passing lower
  end and a failing upper end, so the answer always passes and a slightly faster one fails.

Suggested values lie on the grid of ``SIGNIFICANT_DIGITS`` significant digits, on the
safe side (limits rounded down, the tilt bound up): the value passes and the next value
of the grid beyond it fails (where the search converged). Nothing here checks a
reference: the caller (``feasibility``) passes its checks in as functions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "HEADROOM",
    "MAX_REBUILDS",
    "REMEDY_FLAGS",
    "SCALE_TOLERANCE",
    "SIGNIFICANT_DIGITS",
    "Remedy",
    "grid_ceil",
    "grid_floor",
    "grid_next",
    "largest_passing_value",
    "largest_time_scale",
    "remedy_text",
    "tilt_time_scale",
]

SIGNIFICANT_DIGITS = 3
SCALE_TOLERANCE = 1e-6  # relative width at which the bisection on the time scale stops
MAX_REBUILDS = 5  # trajectories rebuilt per searched limit at most (a 129-waypoint min-snap rebuild takes ~1.5 s)
REMEDY_FLAGS = {"path.a_max": "--a-max", "path.v_max": "--v-max", "controller.max_tilt": "--max-tilt"}
"""The fly command's flag of each field a remedy names."""

_UNITS = {"path.a_max": "m/s²", "path.v_max": "m/s", "controller.max_tilt": "rad"}


@dataclass(frozen=True)
class Remedy:
    """A change of the scenario that makes the reference pass the feasibility check.

    changes: ((field, value), ...): set every field to its value together, e.g.
        (("path.a_max", 2.27),); an upper bound for path.a_max and path.v_max, a lower
        bound for controller.max_tilt. Empty for a bare time scale (``time_scale``).
    current: the fields' values now (None where unknown), in the order of changes.
    time_scale: the same path flown this many times as fast passes (every speed ×s,
        every acceleration ×s²), where the remedy is one; else None.
    text: the phrase of the message, e.g. "path.a_max ≤ 2.27 m/s² (--a-max; now 3)".
    """

    changes: tuple[tuple[str, float], ...]
    current: tuple[float | None, ...]
    text: str
    time_scale: float | None = None


# -- the grid of suggested values --------------------------------------------------------------

def _grid_index(x: float) -> tuple[int, int]:
    """(decade, mantissa) with x ≈ mantissa·10^(decade − digits + 1), mantissa in [10^(d−1), 10^d)."""
    decade = math.floor(math.log10(x))
    mantissa = x / 10.0 ** (decade - SIGNIFICANT_DIGITS + 1)
    return decade, mantissa


def _grid_value(decade: int, mantissa: int) -> float:
    low, high = 10 ** (SIGNIFICANT_DIGITS - 1), 10**SIGNIFICANT_DIGITS
    if mantissa >= high:
        decade, mantissa = decade + 1, low
    elif mantissa < low:
        decade, mantissa = decade - 1, high - 1
    return float(f"{mantissa}e{decade - SIGNIFICANT_DIGITS + 1}")


def grid_floor(x: float) -> float:
    """The largest value of SIGNIFICANT_DIGITS significant digits ≤ x (x > 0)."""
    decade, mantissa = _grid_index(x)
    value = _grid_value(decade, math.floor(mantissa + 1e-9))
    return value if value <= x else _grid_value(decade, math.floor(mantissa + 1e-9) - 1)


def grid_ceil(x: float) -> float:
    """The smallest value of SIGNIFICANT_DIGITS significant digits ≥ x (x > 0)."""
    decade, mantissa = _grid_index(x)
    value = _grid_value(decade, math.ceil(mantissa - 1e-9))
    return value if value >= x else _grid_value(decade, math.ceil(mantissa - 1e-9) + 1)


def grid_next(x: float, steps: int = 1) -> float:
    """The grid value ``steps`` places above the grid value x (below for steps < 0)."""
    decade, mantissa = _grid_index(x)
    mantissa = round(mantissa)
    for _ in range(abs(steps)):
        value = _grid_value(decade, mantissa + (1 if steps > 0 else -1))
        decade, mantissa = _grid_index(value)
        mantissa = round(mantissa)
    return _grid_value(decade, mantissa)


# -- the searches ------------------------------------------------------------------------------

def tilt_time_scale(acceleration, yaw, max_tilt: float, gravity: float) -> float:
    """The largest time scale s at which no sample's roll or pitch exceeds ``max_tilt``, in
    closed form (inf if none ever does): the first crossing over σ = s² ∈ (0, ∞) of

        |θ| ≤ θ_max  ⇔  σ·(|b_x| − T·b_z) ≤ g·T,
        |φ| ≤ φ_max  ⇔  σ²·(b_y² − T²(b_x² + b_z²)) − 2T²g·b_z·σ − T²g² ≤ 0,

    T = tan(max_tilt), b = Rz(ψ)ᵀ p̈ per sample (acceleration (T, 3) m/s², yaw (T,) rad).
    Past free fall (σ·b_z ≤ −g) the tilt is not defined; the feasibility check reports
    that separately."""
    a = np.asarray(acceleration, float).reshape(-1, 3)
    psi = np.asarray(yaw, float).reshape(-1)
    cp, sp = np.cos(psi), np.sin(psi)
    bx, by, bz = cp * a[:, 0] + sp * a[:, 1], -sp * a[:, 0] + cp * a[:, 1], a[:, 2]
    tan = math.tan(max_tilt)
    g = gravity
    c = np.abs(bx) - tan * bz
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma_theta = np.where(c > 0.0, g * tan / c, np.inf)
        qa = by**2 - tan**2 * (bx**2 + bz**2)
        qb = -2.0 * tan**2 * g * bz
        qc = -(tan**2) * g**2  # < 0: hover passes
        disc = qb**2 - 4.0 * qa * qc
        root = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (qb + np.where(qb >= 0.0, root, -root))  # the stable pair of roots q/qa and qc/q
        first = np.where(qa != 0.0, q / qa, np.inf)
        second = np.where(q != 0.0, qc / q, np.inf)
        roots = np.stack([first, second])
        roots = np.where((roots > 0.0) & np.isfinite(roots) & (disc >= 0.0)[None, :], roots, np.inf)
        sigma_phi = roots.min(axis=0)
    sigma = float(min(sigma_theta.min(initial=np.inf), sigma_phi.min(initial=np.inf)))
    return math.sqrt(sigma) if math.isfinite(sigma) else math.inf


def largest_time_scale(passes: Callable[[float], bool], *, tilt_scale: float = math.inf,
                       upper: float = 1.0) -> float | None:
    """The largest time scale s ∈ (0, upper] at which ``passes(s)`` (``upper`` itself if it
    passes; None if not even hover, s = 0, does). ``tilt_scale``: the closed-form bound of
    the tilt (``tilt_time_scale``); where nothing else binds first it is the answer, else a
    bisection keeps a passing lower end and a failing upper end, to SCALE_TOLERANCE."""
    if passes(upper):
        return upper
    if not passes(0.0):
        return None
    lo, hi = 0.0, upper
    if tilt_scale < upper:
        below, above = tilt_scale * (1.0 - 1e-9), tilt_scale * (1.0 + 1e-9)
        if passes(below):
            lo = below
            if not passes(above):
                return below
        else:
            hi = below
    while hi - lo > SCALE_TOLERANCE * hi:
        mid = 0.5 * (lo + hi)
        if passes(mid):
            lo = mid
        else:
            hi = mid
    return lo if lo > 0.0 else None


HEADROOM = 2.0
"""The largest time scale ``largest_passing_value`` asks about (a margin above 1 shows how
far a passing trajectory is from its limit)."""


def largest_passing_value(headroom: Callable[[float], float | None], now: float, guess: float, *,
                          exponent: float) -> float | None:
    """The largest grid value x < ``now`` whose trajectory passes, for a limit (v_max, a_max)
    that the trajectory's speeds follow as x^(1/exponent) (exponent 1 for a speed, 2 for
    an acceleration: a limit scaled by s^exponent flies the path about s× as fast).

    ``headroom(x)``: the largest time scale (≤ HEADROOM) at which the trajectory built
    with x passes (≥ 1: it passes as built; None: not even hover does, or the builder
    refused x). From the grid value below ``guess``, each call predicts the boundary
    x·h(x)^exponent and moves to the grid value below it, until a passing value whose
    next grid value lies beyond the predicted boundary (predicted to fail). So the answer
    has passed its own check; the next grid value fails where the profile is as
    homogeneous in its limit as bang-bang and min-snap are (tests/test_remedies.py). At
    most MAX_REBUILDS calls; None when no passing value was found, or when lowering the
    limit does not move the headroom (e.g. v_max for a bang-bang profile's tilt, which
    depends on a_max only)."""
    top = grid_floor(now)
    top = top if top < now else grid_next(top, -1)  # the largest grid value below now
    x, best, last = grid_floor(min(guess, top)), None, None
    for _ in range(MAX_REBUILDS):
        try:
            scale = headroom(x)
        except ValueError:  # a limit the builder refuses
            scale = None
        if scale is None:
            return best
        boundary = x * scale**exponent
        if scale >= 1.0:
            best = x
            if grid_next(x) > min(boundary, top):
                return x
            x = grid_floor(min(boundary, top))
        else:
            if last is not None and x < last[0] and scale <= last[1] * (1.0 + 1e-3):
                return best  # lower and no better: this limit does not bind
            last = (x, scale)
            lower = grid_floor(boundary)
            if best is not None and lower <= best:
                return best
            x = lower if lower < x else grid_next(x, -1)
    return best


def remedy_text(remedies) -> str:
    """"; it passes with A, or with B" for the message (empty for no remedy)."""
    if not remedies:
        return ""
    return "; it passes with " + ", or with ".join(r.text for r in remedies)


def change_text(field: str, value: float, current: float | None, *, at_least: bool = False) -> str:
    """"path.a_max ≤ 2.27 m/s² (--a-max; now 3)"."""
    relation = "≥" if at_least else "≤"
    now = "" if current is None else f"; now {current:.3g}"
    flag = REMEDY_FLAGS.get(field)
    where = f" ({flag}{now})" if flag else (f" (now {current:.3g})" if current is not None else "")
    return f"{field} {relation} {value:g} {_UNITS.get(field, '')}".rstrip() + where

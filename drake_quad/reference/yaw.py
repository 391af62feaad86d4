"""The yaw channel of a path's reference: a constant, the direction of travel, or one yaw per waypoint.

A path's ``yaw`` setting (``PathSpec.yaw``, ``fly --yaw``) is one of

* a number ψ (rad): the yaw is ψ throughout;
* ``"tangent"``: the yaw follows the horizontal direction of travel, ψ = atan2(ẏ, ẋ) of the
  position trajectory, unwrapped (continuous, so a circle flown twice ends 4π further on);
* a list of one yaw per waypoint (rad), in the order of the waypoints *as flown*, i.e. after
  ``subsample``; each is a heading, and consecutive ones are joined by the shorter turn (a
  change is taken in (−π, π]: 0 then 3π/2 turns −π/2; to turn further between two waypoints,
  add waypoints), so the list may be written in (−π, π] or in [0, 2π) alike.

Every yaw given (the number, every entry of the list) must be within ±``MAX_YAW`` = 2π rad
(one turn either way): a larger one is taken for a mistake (degrees given as radians; a yaw
of 1e20 rad has no representable rate).

``with_path_yaw`` returns the trajectory with its yaw channel ψ(t) as a ``PiecewisePolynomial``
(``ReferenceTrajectory.yaw_trajectory``), C² everywhere (the flat feed-forward needs ψ, ψ̇
and ψ̈: the body rate r and the yaw torque), on the position's time range; before and after
it the yaw is held like the position.

**tangent**: the heading ψ = atan2(ẏ, ẋ) and its exact derivatives ψ̇ = (v × a)_z/|v_h|² and ψ̈
(from the jerk) are taken from the position trajectory at knots at most
``TANGENT_KNOT_SPACING`` apart (the spacing grows for very long references: at most
``MAX_TANGENT_KNOTS`` knots) and joined by quintic Hermite pieces (value, ψ̇ and ψ̈ matched at
every knot: C², and a smooth heading is reproduced to ~1e-9 rad). The heading is followed
where the horizontal speed is above ``TANGENT_MIN_SPEED`` (or a tenth of the path's peak
horizontal speed, if smaller) and it turns within ``TURN_RATE`` and ``TURN_ACCELERATION``.
Across the other knots the yaw makes one smooth turn, a quintic from the heading (and its rate
and acceleration) before to the one after, the shorter way where the vehicle stops (a corner
of the bang-bang profile, a vertical segment, a reversal) and the way travelled otherwise,
widened on both sides until it stays within those limits (a quarter turn at a stop takes
1.2 s). Before the motion starts and after it ends the yaw comes to rest from the first and
last heading within the limits and is held there, so the flight starts facing its initial
direction of travel; a path with no horizontal motion at all keeps yaw 0.

**per waypoint**: the yaws are placed at the waypoints' passing times
(``ReferenceTrajectory.waypoint_times``). With the bang-bang profile, which rests at every
waypoint, each segment turns rest-to-rest (a quintic smoothstep from one waypoint's yaw to
the next); with the smooth and min-snap profiles, which fly through the waypoints, the yaw is
the minimum-acceleration interpolant (a C² cubic spline, the yaw part of Mellinger & Kumar's
minimum-snap trajectories, ICRA 2011), its first and last pieces quintics that come to rest
(zero ψ̇ and ψ̈) at the ends. A repeated waypoint is passed
at the time of the one before it, so it must repeat that waypoint's yaw.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.io import validation as v

if TYPE_CHECKING:
    from drake_quad.reference.trajectories import ReferenceTrajectory

__all__ = [
    "MAX_TANGENT_KNOTS",
    "MAX_YAW",
    "TANGENT_KNOT_SPACING",
    "TANGENT_MIN_SPEED",
    "TURN_ACCELERATION",
    "TURN_RATE",
    "YAW_TANGENT",
    "check_yaw_count",
    "check_yaw_value",
    "is_constant_yaw",
    "quintic_hermite",
    "tangent_yaw",
    "waypoint_yaw",
    "with_path_yaw",
    "yaw_setting",
    "yaw_trajectory",
]

YAW_TANGENT = "tangent"
MAX_YAW = 2.0 * math.pi  # rad: |ψ| of any yaw given (one turn either way)
TANGENT_MIN_SPEED = 0.05  # m/s: below this horizontal speed the direction of travel is not used
TANGENT_KNOT_SPACING = 0.05  # s between the knots of a tangent yaw (at most)
MAX_TANGENT_KNOTS = 20_000  # knots of a tangent yaw at most (the spacing grows beyond 1000 s)
TURN_RATE = math.pi  # rad/s: the fastest yaw rate a tangent yaw follows or turns at
TURN_ACCELERATION = 2.0 * math.pi  # rad/s²: the largest yaw acceleration it follows or turns with

_SAME_TIME = 1e-9  # s: waypoints passed closer than this are passed together


# -- the setting ------------------------------------------------------------------------------------

def check_yaw_value(field: str, value) -> float:
    """``value`` as a finite yaw within ±MAX_YAW rad, else ValueError naming ``field``."""
    yaw = v.real_scalar(field, value)
    if abs(yaw) > MAX_YAW:
        hint = f" ({yaw:g}° is {math.radians(yaw):.4g} rad)" if 10.0 <= abs(yaw) <= 360.0 else ""
        raise ValueError(f"{field}: must be within ±2π rad (one turn), got {yaw:g} rad{hint}")
    return yaw


def yaw_setting(field: str, value) -> float | str | tuple[float, ...]:
    """A path's yaw setting, checked: a float (rad), ``"tangent"``, or a tuple of floats (rad,
    one per waypoint, at least two). ValueError naming ``field`` otherwise."""
    if isinstance(value, str):
        if value.strip().lower() != YAW_TANGENT:
            raise ValueError(f"{field}: must be a number (rad), '{YAW_TANGENT}' or a list of one yaw per "
                             f"waypoint (rad), got {v.cut(value)}")
        return YAW_TANGENT
    if isinstance(value, (list, tuple, np.ndarray)):
        items = list(np.ravel(value)) if isinstance(value, np.ndarray) and value.ndim == 1 else value
        if isinstance(value, np.ndarray) and value.ndim != 1:
            items = [value]  # refused below: not a flat list
        if len(items) < 2:
            raise ValueError(f"{field}: a list of yaws needs one number per waypoint (at least two), got "
                             f"{v.cut(value)}")
        out = []
        for i, item in enumerate(items):
            try:
                out.append(check_yaw_value(field, item))
            except ValueError as e:
                raise ValueError(f"{e} (entry {i} of the list)") from None
        return tuple(out)
    return check_yaw_value(field, value)


def is_constant_yaw(yaw) -> bool:
    """True for a yaw setting that is one number."""
    return not isinstance(yaw, (str, tuple, list, np.ndarray))


def check_yaw_count(field: str, yaw, num_waypoints: int, *, where: str = "the path",
                    every: int | None = None) -> None:
    """ValueError naming ``field`` if a per-waypoint yaw list does not have one entry per
    waypoint flown (``num_waypoints``, after subsampling by ``every``); nothing for the
    other settings."""
    if isinstance(yaw, (tuple, list, np.ndarray)) and len(yaw) != num_waypoints:
        after = "" if every is None else f" after subsample {every}"
        raise ValueError(f"{field}: {len(yaw)} yaws given for the {num_waypoints} waypoints of {where}{after}; "
                         "give one yaw per waypoint flown")


# -- the trajectory ---------------------------------------------------------------------------------

def with_path_yaw(trajectory: ReferenceTrajectory, yaw, *, field: str = "path.yaw") -> ReferenceTrajectory:
    """A copy of ``trajectory`` whose yaw channel is the setting ``yaw`` (a number, "tangent" or
    one yaw per waypoint; see the module docstring). Errors name ``field``."""
    return dataclasses.replace(trajectory, yaw_trajectory=yaw_trajectory(trajectory, yaw, field=field))


def yaw_trajectory(trajectory: ReferenceTrajectory, yaw, *, field: str = "path.yaw") -> PiecewisePolynomial:
    """The yaw ψ(t) (1×1 ``PiecewisePolynomial``, rad) of the setting ``yaw`` along ``trajectory``."""
    yaw = yaw_setting(field, yaw)
    if yaw == YAW_TANGENT:
        return tangent_yaw(trajectory)
    if isinstance(yaw, tuple):
        return waypoint_yaw(trajectory, yaw, field=field)
    return PiecewisePolynomial.ZeroOrderHold([trajectory.start_time, trajectory.end_time], [[yaw, yaw]])


def _hermite_coefficients(h, y0, dy0, ddy0, y1, dy1, ddy1) -> np.ndarray:
    """(..., 6) coefficients c_0…c_5 (in the local time τ ∈ [0, h]) of the quintic with the
    given value, first and second derivative at both ends."""
    c0, c1, c2 = y0, dy0, 0.5 * ddy0
    d0 = y1 - (c0 + h * (c1 + h * c2))
    d1 = dy1 - (c1 + 2.0 * h * c2)
    d2 = ddy1 - 2.0 * c2
    c3 = (10.0 * d0 - 4.0 * h * d1 + 0.5 * h * h * d2) / h**3
    c4 = (-15.0 * d0 + 7.0 * h * d1 - h * h * d2) / h**4
    c5 = (6.0 * d0 - 3.0 * h * d1 + 0.5 * h * h * d2) / h**5
    return np.stack(np.broadcast_arrays(c0, c1, c2, c3, c4, c5), axis=-1)


def _quintic_values(c: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second derivative of the quintic with coefficients c (6,) at τ."""
    value = np.polynomial.polynomial.polyval(tau, c)
    rate = np.polynomial.polynomial.polyval(tau, c[1:] * np.arange(1, 6))
    accel = np.polynomial.polynomial.polyval(tau, c[2:] * np.array([2.0, 6.0, 12.0, 20.0]))
    return value, rate, accel


def quintic_hermite(times, values, rates, accelerations) -> PiecewisePolynomial:
    """The C² piecewise quintic (1×1) with the given value, first and second derivative at
    every break ``times`` (strictly increasing, at least two)."""
    t = np.asarray(times, float)
    y, dy, ddy = (np.asarray(a, float) for a in (values, rates, accelerations))
    coeffs = _hermite_coefficients(np.diff(t), y[:-1], dy[:-1], ddy[:-1], y[1:], dy[1:], ddy[1:])
    return PiecewisePolynomial([np.array([[Polynomial(c)]]) for c in coeffs], t.tolist())


def _wrap(angle):
    """angle in (−π, π]."""
    return math.pi - np.mod(math.pi - np.asarray(angle, float), 2.0 * math.pi)


def _heading(derivs):
    """(ψ, ψ̇, ψ̈, horizontal speed) of the direction of travel from position derivatives
    (5, T, 3): ψ = atan2(ẏ, ẋ), ψ̇ = (v × a)_z/|v|², ψ̈ its derivative (v, a, the jerk j
    horizontal); ψ̇, ψ̈ are not finite where the speed is zero (the caller masks them)."""
    vel, acc, jerk = derivs[1][:, :2], derivs[2][:, :2], derivs[3][:, :2]
    s = np.einsum("ij,ij->i", vel, vel)
    cross_a = vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]
    cross_j = vel[:, 0] * jerk[:, 1] - vel[:, 1] * jerk[:, 0]
    s_dot = 2.0 * np.einsum("ij,ij->i", vel, acc)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = cross_a / s
        accel = (cross_j * s - cross_a * s_dot) / (s * s)
    return np.arctan2(vel[:, 1], vel[:, 0]), rate, accel, np.sqrt(s)


def tangent_yaw(trajectory: ReferenceTrajectory, *, turn_rate: float = TURN_RATE,
                turn_acceleration: float = TURN_ACCELERATION) -> PiecewisePolynomial:
    """ψ(t) following the horizontal direction of travel of ``trajectory`` (module docstring);
    ``turn_rate`` (rad/s) and ``turn_acceleration`` (rad/s²) bound the heading it follows and
    the turns where it cannot."""
    turn_rate = v.positive_finite("turn_rate", turn_rate)
    turn_acceleration = v.positive_finite("turn_acceleration", turn_acceleration)
    t0, t1 = float(trajectory.start_time), float(trajectory.end_time)
    n = int(min(MAX_TANGENT_KNOTS, max(2, math.ceil((t1 - t0) / TANGENT_KNOT_SPACING))))
    t = np.linspace(t0, t1, n + 1)
    raw, rate, accel, speed = _heading(trajectory.flat_outputs(t)[0])
    peak = float(speed.max())
    if peak == 0.0:  # no horizontal motion: no direction of travel anywhere
        return PiecewisePolynomial.ZeroOrderHold([t0, t1], [[0.0, 0.0]])
    moving = speed > min(TANGENT_MIN_SPEED, 0.1 * peak)
    with np.errstate(invalid="ignore"):
        good = moving & (np.abs(rate) <= turn_rate) & (np.abs(accel) <= turn_acceleration)
    if not good.any():
        good = moving & (speed == speed[moving].max())
        rate[good], accel[good] = 0.0, 0.0
    heading = _unwrapped(raw, rate, t, good, moving)
    value, d1, d2 = np.where(good, heading, 0.0), np.where(good, rate, 0.0), np.where(good, accel, 0.0)
    for a, b in _turn_windows(t, heading, d1, d2, good, turn_rate, turn_acceleration):
        if a is None or b is None:  # before the first or after the last direction: at rest, held
            _come_to_rest(t, heading, value, d1, d2, b if a is None else a, a is None, turn_rate, turn_acceleration)
            continue
        c = _hermite_coefficients(t[b] - t[a], heading[a], d1[a], d2[a], heading[b], d1[b], d2[b])
        value[a:b + 1], d1[a:b + 1], d2[a:b + 1] = _quintic_values(c, t[a:b + 1] - t[a])
    return quintic_hermite(t, value, d1, d2)


def _unwrapped(raw, rate, t, good, moving) -> np.ndarray:
    """The heading at the good knots, continuous: between good neighbours the change closest to
    the one ψ̇ predicts; across other knots the change along them where the vehicle keeps
    moving, else the shorter turn. Not meaningful at the other knots."""
    heading = np.array(raw, float)
    idx = np.flatnonzero(good)
    for i, j in zip(idx[:-1], idx[1:]):
        if j == i + 1:
            predicted = 0.5 * (t[j] - t[i]) * (rate[i] + rate[j])
            heading[j] = heading[i] + predicted + _wrap(raw[j] - raw[i] - predicted)
        elif moving[i:j + 1].all():  # turning too fast to follow, but a direction throughout
            heading[j] = heading[i] + float(np.sum(_wrap(np.diff(raw[i:j + 1]))))
        else:
            heading[j] = heading[i] + _wrap(raw[j] - raw[i])
    return heading


def _turn_windows(t, heading, d1, d2, good, turn_rate, turn_acceleration):
    """[(a, b)] knot windows over the knots that are not good: a, b good knots (None before the
    first / after the last), each widened (merging neighbours) until one quintic from the
    heading at a to the heading at b stays within the turn limits."""
    n = len(t)
    bad = np.flatnonzero(~good)
    if not bad.size:
        return []
    starts = bad[np.concatenate([[True], np.diff(bad) > 1])]
    ends = bad[np.concatenate([np.diff(bad) > 1, [True]])]
    windows = []
    for s, e in zip(starts, ends):
        a, b = (None if s == 0 else s - 1), (None if e == n - 1 else e + 1)
        if a is not None and b is not None:
            if windows and windows[-1][1] is not None and windows[-1][1] >= a:
                a = windows.pop()[0]  # overlapping the previous window: one turn
            a, b = _widened(t, heading, d1, d2, good, a, b, turn_rate, turn_acceleration)
            while windows and windows[-1][1] is not None and a is not None and windows[-1][1] >= a:
                a = windows.pop()[0]
                if a is not None:
                    a, b = _widened(t, heading, d1, d2, good, a, b, turn_rate, turn_acceleration)
        elif windows and windows[-1][1] is not None and a is not None and windows[-1][1] >= a:
            a = windows.pop()[0]
        windows.append((a, b))
    return windows


def _within(c, h, turn_rate, turn_acceleration) -> bool:
    """Whether the quintic c over [0, h] keeps |ψ̇| ≤ turn_rate and |ψ̈| ≤ turn_acceleration."""
    _, rate, accel = _quintic_values(c, np.linspace(0.0, h, 65))
    return bool(np.abs(rate).max() <= turn_rate * (1 + 1e-9) and np.abs(accel).max() <= turn_acceleration * (1 + 1e-9))


def _come_to_rest(t, heading, value, d1, d2, k, leading, turn_rate, turn_acceleration) -> None:
    """Fill the knots before (``leading``) or after the good knot k: a quintic between the
    heading at k and rest (zero ψ̇, ψ̈) at a knot j, as close to k as the limits allow, at
    ψ_k ∓ ψ̇_k·|t_k − t_j|/2 (the heading coasting to a stop), then held."""
    n, rate, accel = len(t), d1[k], d2[k]
    m = 2
    while True:
        j = max(0, k - m) if leading else min(n - 1, k + m)
        h = abs(t[k] - t[j])
        rest = heading[k] + (-0.5 if leading else 0.5) * rate * h
        if leading:
            c = _hermite_coefficients(h, rest, 0.0, 0.0, heading[k], rate, accel) if h > 0 else None
        else:
            c = _hermite_coefficients(h, heading[k], rate, accel, rest, 0.0, 0.0) if h > 0 else None
        if c is None or j in (0, n - 1) or _within(c, h, turn_rate, turn_acceleration):
            break
        m *= 2
    lo, hi = (j, k) if leading else (k, j)
    if c is not None:
        value[lo:hi + 1], d1[lo:hi + 1], d2[lo:hi + 1] = _quintic_values(c, t[lo:hi + 1] - t[lo])
    held = slice(0, j) if leading else slice(j + 1, None)
    value[held], d1[held], d2[held] = rest, 0.0, 0.0


def _widened(t, heading, d1, d2, good, a, b, turn_rate, turn_acceleration):
    """(a, b) moved outwards to good knots until the quintic between them is within the limits
    (or one end reaches the trajectory's: that end is then held, None)."""
    while True:
        h = t[b] - t[a]
        if _within(_hermite_coefficients(h, heading[a], d1[a], d2[a], heading[b], d1[b], d2[b]), h, turn_rate,
                   turn_acceleration):
            return a, b
        grow = max(1, (b - a) // 4)
        left = np.flatnonzero(good[:max(0, a - grow + 1)])
        right = np.flatnonzero(good[b + grow:]) + b + grow
        if not left.size or not right.size:
            return (None if not left.size else a), (None if not right.size else b)
        a, b = int(left[-1]), int(right[0])


def waypoint_yaw(trajectory: ReferenceTrajectory, yaws, *, field: str = "path.yaw") -> PiecewisePolynomial:
    """ψ(t) through one yaw per waypoint of ``trajectory`` at its waypoint_times (module
    docstring). ValueError naming ``field`` for a list of the wrong length or a repeated
    waypoint with another yaw."""
    yaws = np.array(yaw_setting(field, tuple(yaws)), float)
    times = np.asarray(trajectory.waypoint_times, float)
    check_yaw_count(field, yaws, len(times))
    headings = yaws[0] + np.concatenate([[0.0], np.cumsum(_wrap(np.diff(yaws)))])
    # Headings unwrapped by the shorter turn: ψ_i = ψ_{i−1} + wrap(y_i − y_{i−1}) (the entries
    # themselves are headings, so y_i − ψ_{i−1} ≡ y_i − y_{i−1} mod 2π).
    keep = np.concatenate([[True], np.diff(times) > _SAME_TIME])
    for i in np.flatnonzero(~keep):
        if abs(_wrap(yaws[i] - yaws[i - 1])) > 1e-9:
            raise ValueError(f"{field}: waypoints {i - 1} and {i} are passed at the same time (a repeated waypoint) "
                             f"but ask for different yaws ({yaws[i - 1]:g} and {yaws[i]:g} rad); give them the "
                             "same yaw")
    knots, psi = times[keep], headings[keep]
    t0, t1 = float(trajectory.start_time), float(trajectory.end_time)
    if len(knots) == 1:
        return PiecewisePolynomial.ZeroOrderHold([t0, t1], [[psi[0], psi[0]]])
    if trajectory.profile == "bang_bang":  # rest at every waypoint: rest-to-rest turns
        rate, accel = np.zeros(len(knots)), np.zeros(len(knots))
    else:
        spline = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            knots.tolist(), psi[None, :], np.zeros((1, 1)), np.zeros((1, 1)))
        rate = np.array([spline.EvalDerivative(k, 1)[0, 0] for k in knots])
        accel = np.array([spline.EvalDerivative(k, 2)[0, 0] for k in knots])
        accel[[0, -1]] = 0.0  # at rest at both ends (the first and last pieces: quintics to rest)
    # Held before the first waypoint's time (hold_start) and after the last.
    if knots[0] > t0 + _SAME_TIME:
        knots, psi = np.concatenate([[t0], knots]), np.concatenate([[psi[0]], psi])
        rate, accel = np.concatenate([[0.0], rate]), np.concatenate([[0.0], accel])
    if knots[-1] < t1 - _SAME_TIME:
        knots, psi = np.concatenate([knots, [t1]]), np.concatenate([psi, [psi[-1]]])
        rate, accel = np.concatenate([rate, [0.0]]), np.concatenate([accel, [0.0]])
    return quintic_hermite(knots, psi, rate, accel)

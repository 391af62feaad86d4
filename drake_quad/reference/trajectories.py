"""Time-parametrisation of reference paths as Drake ``PiecewisePolynomial``\\ s.

A profile turns a path (an M×3 waypoint array from ``paths``) into a
``ReferenceTrajectory`` (drake_quad.reference.reference_trajectory): an exact position
trajectory y_ref(t) (a ``PiecewisePolynomial``, 3×1), its derivative and a yaw.

- ``bang_bang_profile``: the paper's rest-to-rest motion; every straight segment
  between consecutive waypoints is flown with a trapezoidal (or, when v_max is
  not reached, triangular) speed profile at ±a_max. Piecewise quadratic and exact.
- ``smooth_profile``: a C² cubic spline through the waypoints that does not stop
  at them, slowed down uniformly until its speed and acceleration limits hold.
- ``min_snap.min_snap_profile``: the minimum-snap piecewise polynomial (degree 7,
  C⁶ at interior waypoints, at rest at both ends), the profile whose derivatives up
  to snap exist and are continuous, so the flat reference (attitude, body rates,
  torques; see ``flatness``) is dynamically consistent.

``time_parametrize`` picks one by name. Every reference carries the fourth flat
output, a yaw ψ(t) (rad): a constant ``yaw`` (default 0) unless a yaw trajectory is
given. Time outside the reference's range is held (see ``ReferenceTrajectory``).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.io import validation as v
from drake_quad.reference.min_snap import min_snap_profile
from drake_quad.reference.reference_trajectory import FLAT_ORDER, ReferenceTrajectory, profile_args, snap_to_breaks
from drake_quad.reference.speed_plan import knot_speeds

__all__ = [
    "FLAT_ORDER",
    "PROFILES",
    "ReferenceTrajectory",
    "bang_bang_profile",
    "bang_bang_segment_duration",
    "constant_reference",
    "smooth_profile",
    "time_parametrize",
]

PROFILES = ("bang_bang", "smooth", "min_snap")
# Drake's PiecewiseTrajectory wants strictly increasing breaks; pieces shorter than
# this (s) are not worth a polynomial and are folded into their neighbours.
_MIN_PIECE_DURATION = 1e-9
# Consecutive waypoints closer than this (m) are treated as one repeated waypoint.
_MIN_SEGMENT_LENGTH = 1e-9


def _poly_piece(c0, c1, c2) -> np.ndarray:
    """A 3×1 matrix of univariate Polynomials c0 + c1·τ + c2·τ² (τ = local time)."""
    return np.array([[Polynomial(np.array([c0[j], c1[j], c2[j]]))] for j in range(3)])


def bang_bang_segment_duration(length: float, *, v_max: float, a_max: float) -> float:
    """Closed-form time (s) of a rest-to-rest straight move of ``length`` m.

    Trapezoid when the cruise speed is reached (length ≥ v_max²/a_max):
    T = length/v_max + v_max/a_max; otherwise a triangle: T = 2·sqrt(length/a_max).
    """
    length = v.nonnegative_finite("length", length)
    v_max = v.positive_finite("v_max", v_max)
    a_max = v.positive_finite("a_max", a_max)
    if length >= v_max**2 / a_max:
        return length / v_max + v_max / a_max
    return 2.0 * math.sqrt(length / a_max)


def bang_bang_profile(waypoints, *, v_max: float, a_max: float, start_time: float = 0.0,
                      hold_start: float = 0.0) -> ReferenceTrajectory:
    """The paper's rest-to-rest ("bang-bang") motion through the waypoints.

    Each straight segment w_i → w_{i+1} (length L, direction e) is flown from rest
    to rest: accelerate at a_max along e, cruise at v_max if it is reached
    (L ≥ v_max²/a_max: a trapezoidal speed profile), brake at a_max. Otherwise the
    profile is a triangle with peak speed sqrt(L·a_max). Segment time: see
    ``bang_bang_segment_duration``. The position is piecewise quadratic and built
    exactly from per-phase polynomial coefficients (accelerating phases anchored at
    their start waypoint, braking phases at their end waypoint, so the reference is
    at w_{i+1} at rest at waypoint_times[i+1], up to rounding).

    Args:
        waypoints: M×3 (m), M ≥ 2, finite. Repeated consecutive waypoints (closer
            than 1e-9 m, or a move shorter than 1e-9 s) are skipped: they are
            "passed" at the time of the previous one.
        v_max: speed limit along each segment, m/s (> 0).
        a_max: acceleration limit, m/s² (> 0).
        start_time: s, when the reference trajectory begins (at waypoint 0).
        hold_start: s (≥ 0), time spent at rest at waypoint 0 before moving.

    Raises ``ValueError`` naming the field for bad arguments, or if every
    waypoint coincides (use ``constant_reference``).
    """
    w = v.points("waypoints", waypoints, min_rows=2)
    v_max, a_max, start_time, hold_start = profile_args(v_max, a_max, start_time, hold_start)
    phases, seg_durations = _bang_bang_phases(w, v_max=v_max, a_max=a_max, hold_start=hold_start)
    # The polynomials are built once the break times are known, from the durations Drake
    # will actually use (diff of the cumulative breaks), so that each phase lands exactly
    # on its anchor.
    breaks = start_time + np.concatenate([[0.0], np.cumsum([p[0] for p in phases])])
    position = PiecewisePolynomial([_phase_polynomial(kind, data, h) for (_, kind, data), h
                                    in zip(phases, np.diff(breaks))], breaks.tolist())
    waypoint_times = start_time + hold_start + np.concatenate([[0.0], np.cumsum(seg_durations)])
    # Use the exact break times for the passing times, so y_ref(waypoint_times[i]) = w[i].
    return ReferenceTrajectory(
        position_trajectory=position,
        velocity_trajectory=position.derivative(1),
        waypoints=w,
        waypoint_times=snap_to_breaks(waypoint_times, breaks),
        start_time=float(breaks[0]),
        end_time=float(breaks[-1]),
        profile="bang_bang",
    )


def _bang_bang_phases(w: np.ndarray, *, v_max: float, a_max: float,
                      hold_start: float) -> tuple[list[tuple[float, str, tuple]], np.ndarray]:
    """The motion as phases (duration s, kind, data): an optional "hold" at w_0, then per
    segment "accel", optional "cruise" and "brake" (``_segment_phases``); and the duration
    of each segment (S,) s, zero for a repeated waypoint."""
    phases: list[tuple[float, str, tuple]] = [(hold_start, "hold", (w[0],))] if hold_start > 0.0 else []
    seg_durations = np.zeros(len(w) - 1)
    current = w[0]  # where the reference actually is (skipped points are not moved to)
    for i in range(len(w) - 1):
        delta = w[i + 1] - current
        length = float(np.linalg.norm(delta))
        if length < _MIN_SEGMENT_LENGTH:
            continue  # a repeated waypoint: no motion, passed now
        if 2.0 * math.sqrt(length / a_max) < _MIN_PIECE_DURATION:
            raise ValueError(f"a_max: at {a_max:g} m/s² the {length:.3g} m segment to waypoint {i + 1} takes "
                             f"{2.0 * math.sqrt(length / a_max):.2g} s, below the {_MIN_PIECE_DURATION:g} s "
                             "resolution of the reference; use a smaller a_max")
        segment = _segment_phases(current, w[i + 1], delta / length, length, v_max=v_max, a_max=a_max)
        phases += segment
        seg_durations[i] = sum(p[0] for p in segment)
        current = w[i + 1]
    if not any(kind != "hold" for _, kind, _ in phases):
        raise ValueError("waypoints: all waypoints coincide; use constant_reference for a fixed target")
    return phases, seg_durations


def _segment_phases(start: np.ndarray, target: np.ndarray, e: np.ndarray, length: float, *, v_max: float,
                    a_max: float) -> list[tuple[float, str, tuple]]:
    """One rest-to-rest move from ``start`` to ``target`` (direction e, ``length`` m): a
    trapezoid (accelerate, cruise at v_max, brake) or a triangle."""
    t_cruise = (length - v_max**2 / a_max) / v_max
    if t_cruise >= _MIN_PIECE_DURATION:  # trapezoid
        t_acc = v_max / a_max
        ea = e * a_max
        return [(t_acc, "accel", (start, ea)), (t_cruise, "cruise", (start + 0.5 * ea * t_acc**2, e * v_max)),
                (t_acc, "brake", (target, ea))]
    # Triangle. When a cruise of < 1 ns would be needed, the segment is flown as a triangle
    # peaking at v_max with the slightly lower acceleration v_max²/L, so that neither limit
    # is exceeded (the time then differs from the closed form by < 1 ns).
    a_seg = a_max if t_cruise < 0.0 else v_max**2 / length
    t_acc = math.sqrt(length / a_seg)
    ea = e * a_seg
    return [(t_acc, "accel", (start, ea)), (t_acc, "brake", (target, ea))]


def _phase_polynomial(kind: str, data: tuple, h: float) -> np.ndarray:
    """The 3×1 polynomial of one phase of duration h (local time τ ∈ [0, h])."""
    zero = np.zeros(3)
    if kind == "hold":
        return _poly_piece(data[0], zero, zero)
    if kind == "accel":  # from rest at p0: p0 + ½·a·e·τ²
        p0, ea = data
        return _poly_piece(p0, zero, 0.5 * ea)
    if kind == "cruise":  # at exactly v_max from pa: pa + v·e·τ
        # (not (p_brake_start − pa)/h: for a short cruise, h = diff(breaks) carries the
        # rounding of the cumulative times, which would then show up in the speed)
        pa, velocity = data
        return _poly_piece(pa, velocity, zero)
    p1, ea = data  # brake to rest at p1 at τ = h: p1 − ½·a·e·(h − τ)²
    return _poly_piece(p1 - 0.5 * ea * h**2, ea * h, -0.5 * ea)


def _spline_extrema(traj: PiecewisePolynomial) -> tuple[float, float]:
    """Exact max speed and max acceleration norm of a piecewise cubic, 3×1.

    Per piece, v(τ) = c1 + 2c2τ + 3c3τ², a(τ) = 2c2 + 6c3τ. |a| is the norm of an
    affine function, convex in τ, so its maximum is at an end of the piece. |v|²
    is a quartic whose interior extrema are the real roots of v·a, a cubic.
    """
    v_best, a_best = 0.0, 0.0
    for i in range(traj.get_number_of_segments()):
        h = traj.duration(i)
        mat = traj.getPolynomialMatrix(i)
        c = np.zeros((3, 4))
        for j in range(3):
            coeffs = np.asarray(mat[j, 0].GetCoefficients(), dtype=float)
            c[j, : len(coeffs)] = coeffs[:4]
        c1, c2, c3 = c[:, 1], c[:, 2], c[:, 3]
        a_best = max(a_best, np.linalg.norm(2 * c2), np.linalg.norm(2 * c2 + 6 * c3 * h))
        cubic = [18 * c3 @ c3, 18 * c2 @ c3, 6 * c1 @ c3 + 4 * c2 @ c2, 2 * c1 @ c2]
        taus = [0.0, h]
        if np.any(np.abs(cubic) > 0.0):
            roots = np.roots(np.trim_zeros(np.array(cubic), "f"))
            taus += [r.real for r in roots if abs(r.imag) <= 1e-9 * max(1.0, h) and 0.0 < r.real < h]
        for tau in taus:
            vel = c1 + 2 * c2 * tau + 3 * c3 * tau**2
            v_best = max(v_best, float(np.linalg.norm(vel)))
    return v_best, a_best


def smooth_profile(waypoints, *, v_max: float, a_max: float, start_time: float = 0.0,
                   hold_start: float = 0.0) -> ReferenceTrajectory:
    """A smooth (C²) reference through every waypoint that does not stop at them.

    Method:
      1. Drop repeated consecutive waypoints (closer than 1e-9 m).
      2. Plan a speed at each waypoint (``speed_plan.knot_speeds``): zero at the two ends,
         ≤ v_max, ≤ sqrt(a_n/κ) at a bend of curvature κ, and changing by at most
         a_t along each chord, with a_t = a_n = a_max/√2 (so that the tangential and
         centripetal parts together stay within a_max). Knot times follow from a
         constant acceleration along each chord: Δt_i = 2Δs_i/(v_i + v_{i+1}).
      3. Fit a clamped cubic spline through (t_i, w_i) with zero velocity at both
         ends (``PiecewisePolynomial.CubicWithContinuousSecondDerivatives``): the
         reference starts and ends at rest and passes w_i at t_i.
      4. The spline only approximates the plan, so compute its exact maximum
         speed V and acceleration norm A (``_spline_extrema``: the acceleration is
         affine on each piece, the speed's extrema are the roots of a cubic) and, if
         either limit is exceeded, slow the whole spline down uniformly by
         α = max(V/v_max, sqrt(A/a_max)) (``ScaleTime``: speed scales by 1/α,
         acceleration by 1/α², and a clamped spline with zero end velocities stays
         the same clamped spline of the scaled knots).

    After step 4 both limits hold everywhere (up to rounding). A cubic spline
    rounds and slightly overshoots sharp corners (e.g. the zigzag's 90° turns);
    it stays a spline *through* every waypoint.

    Args: as ``bang_bang_profile``; v_max (m/s) and a_max (m/s²) bound the norm
    of the 3-D velocity and acceleration.
    """
    w = v.points("waypoints", waypoints, min_rows=2)
    v_max, a_max, start_time, hold_start = profile_args(v_max, a_max, start_time, hold_start)

    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    keep = np.concatenate([[True], seg >= _MIN_SEGMENT_LENGTH])
    distinct = w[keep]
    if len(distinct) < 2:
        raise ValueError("waypoints: all waypoints coincide; use constant_reference for a fixed target")
    ds = np.linalg.norm(np.diff(distinct, axis=0), axis=1)
    a_part = a_max / math.sqrt(2.0)
    speed = knot_speeds(distinct, v_max=v_max, a_tangential=a_part, a_normal=a_part)
    mean_speed = 0.5 * (speed[:-1] + speed[1:])
    with np.errstate(divide="ignore"):
        # Two zero-speed ends with nothing in between (M = 2): a triangle at a_t.
        dt = np.where(mean_speed > 0.0, ds / mean_speed, 2.0 * np.sqrt(ds / a_part))
    dt = np.maximum(dt, _MIN_PIECE_DURATION)
    knots = np.concatenate([[0.0], np.cumsum(dt)])
    spline = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        knots.tolist(), distinct.T, np.zeros((3, 1)), np.zeros((3, 1))
    )
    v1, a1 = _spline_extrema(spline)
    alpha = max(v1 / v_max, math.sqrt(a1 / a_max))
    if alpha > 1.0:
        spline.ScaleTime(alpha)  # about t = 0, where the knots start
        knots = knots * alpha
    spline.shiftRight(start_time + hold_start)
    if hold_start > 0.0:
        # A constant piece at waypoint 0 first (ConcatenateInTime needs the hold to
        # end where the spline starts, which it does).
        position = PiecewisePolynomial.FirstOrderHold(
            [start_time, start_time + hold_start], np.column_stack([distinct[0], distinct[0]])
        )
        position.ConcatenateInTime(spline)
    else:
        position = spline

    # Passing time of each original waypoint: its knot, shared by repeated ones.
    knot_of = np.cumsum(keep) - 1
    waypoint_times = start_time + hold_start + knots[knot_of]
    waypoint_times = snap_to_breaks(waypoint_times, np.asarray(position.get_segment_times()))
    return ReferenceTrajectory(
        position_trajectory=position,
        velocity_trajectory=position.derivative(1),
        waypoints=w,
        waypoint_times=waypoint_times,
        start_time=position.start_time(),
        end_time=position.end_time(),
        profile="smooth",
    )


def constant_reference(point, duration: float, *, start_time: float = 0.0, yaw: float = 0.0) -> ReferenceTrajectory:
    """A fixed target y_ref(t) = point (3,) m on [start_time, start_time + duration]
    (and held beyond), for point-to-point runs, with a constant yaw (rad). Velocity zero."""
    p = np.array(v.finite_vector("point", point, 3))
    duration = v.positive_finite("duration", duration)
    start_time = v.real_scalar("start_time", start_time)
    position = PiecewisePolynomial.FirstOrderHold(
        [start_time, start_time + duration], np.column_stack([p, p])
    )
    return ReferenceTrajectory(
        position_trajectory=position,
        velocity_trajectory=position.derivative(1),
        waypoints=p[None, :],
        waypoint_times=np.array([start_time]),
        start_time=start_time,
        end_time=start_time + duration,
        profile="constant",
    ).with_yaw(yaw)


def time_parametrize(
    waypoints,
    *,
    profile: str = "bang_bang",
    v_max: float,
    a_max: float,
    start_time: float = 0.0,
    hold_start: float = 0.0,
    yaw: float = 0.0,
) -> ReferenceTrajectory:
    """``bang_bang_profile``, ``smooth_profile`` or ``min_snap.min_snap_profile`` by name
    (``profile`` in ``PROFILES``), with the constant ``yaw`` (rad) as the fourth flat output."""
    v.one_of("profile", profile, PROFILES)
    yaw = v.real_scalar("yaw", yaw)
    fn = {"bang_bang": bang_bang_profile, "smooth": smooth_profile, "min_snap": min_snap_profile}[profile]
    return fn(waypoints, v_max=v_max, a_max=a_max, start_time=start_time, hold_start=hold_start).with_yaw(yaw)

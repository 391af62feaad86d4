"""Time-parametrisation of reference paths as Drake ``PiecewisePolynomial``\\ s.

A profile turns a path (an M×3 waypoint array from ``paths``) into a
``ReferenceTrajectory``: an exact position trajectory y_ref(t) (a
``PiecewisePolynomial``, 3×1) and its derivative.

- ``bang_bang_profile``: the paper's rest-to-rest motion; every straight segment
  between consecutive waypoints is flown with a trapezoidal (or, when v_max is
  not reached, triangular) speed profile at ±a_max. Piecewise quadratic and exact.
- ``smooth_profile``: a C² cubic spline through the waypoints that does not stop
  at them, slowed down uniformly until its speed and acceleration limits hold.
- ``min_snap.min_snap_profile``: the minimum-snap piecewise polynomial (degree 7,
  C⁶ at interior waypoints, at rest at both ends), the profile whose derivatives up
  to snap exist and are continuous, so the flat reference (attitude, body rates,
  torques; see ``flatness``) is dynamically consistent.

Every reference carries the fourth flat output, a yaw ψ(t) (rad): a constant
``yaw`` (default 0) unless a yaw trajectory is given.

Time outside [start_time, end_time] is *held*: the position is the first (before)
or the final (after) waypoint and the velocity is zero. ``PiecewisePolynomial``
already clamps its *value* to the end of its time range (Drake evaluates it "at
the closest point of the valid range"), but its derivatives do not vanish there;
``ReferenceTrajectory.velocity`` and ``reference.ReferenceSource`` (via
``TrajectorySource(zero_derivatives_beyond_limits=True)``) zero them. Every
profile ends at rest, so the held state is consistent.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.io import validation as v
from drake_quad.reference.piecewise_eval import DerivativeTable

__all__ = [
    "PROFILES",
    "ReferenceTrajectory",
    "bang_bang_profile",
    "bang_bang_segment_duration",
    "constant_reference",
    "smooth_profile",
    "time_parametrize",
]

PROFILES = ("bang_bang", "smooth", "min_snap")
FLAT_ORDER = 4  # derivatives of the position the flat reference needs (snap)
YAW_ORDER = 2  # derivatives of the yaw it needs

# Drake's PiecewiseTrajectory wants strictly increasing breaks; pieces shorter than
# this (s) are not worth a polynomial and are folded into their neighbours.
_MIN_PIECE_DURATION = 1e-9
# Consecutive waypoints closer than this (m) are treated as one repeated waypoint.
_MIN_SEGMENT_LENGTH = 1e-9


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ReferenceTrajectory:
    """A time-parametrised position reference y_ref(t) and its velocity.

    Fields:
        position_trajectory: ``PiecewisePolynomial`` 3×1, m, on [start_time, end_time].
        velocity_trajectory: its exact time derivative, 3×1, m/s.
        waypoints: M×3, m: the path it was built from (read-only).
        waypoint_times: (M,), s: when each waypoint is passed. For the bang-bang
            profile the reference is at rest there; a repeated waypoint shares the
            time of the one before it; waypoint 0's time is when the motion starts
            (start_time + hold_start).
        start_time, end_time: s.
        profile: "bang_bang", "smooth", "min_snap" or "constant".
        yaw_trajectory: the yaw ψ(t), ``PiecewisePolynomial`` 1×1, rad; None means ψ ≡ 0.
            Use ``with_yaw`` for a constant yaw.

    Outside [start_time, end_time] the reference is held: ``position`` gives the
    first/final point, ``velocity`` and every higher derivative zero, and the yaw its
    value at the nearest end with zero rates.
    """

    position_trajectory: PiecewisePolynomial
    velocity_trajectory: PiecewisePolynomial
    waypoints: np.ndarray
    waypoint_times: np.ndarray
    start_time: float
    end_time: float
    profile: str
    yaw_trajectory: PiecewisePolynomial | None = None

    def __post_init__(self):
        object.__setattr__(self, "waypoints", _readonly(self.waypoints))
        object.__setattr__(self, "waypoint_times", _readonly(self.waypoint_times))
        yaw = self.yaw_trajectory
        if yaw is not None and (not isinstance(yaw, PiecewisePolynomial) or yaw.rows() != 1 or yaw.cols() != 1):
            raise ValueError("yaw_trajectory: must be a 1×1 PiecewisePolynomial (rad) or None")

    def with_yaw(self, yaw: float) -> ReferenceTrajectory:
        """A copy whose yaw is the constant ``yaw`` (rad, finite) over the whole time."""
        yaw = v.real_scalar("yaw", yaw)
        traj = PiecewisePolynomial.ZeroOrderHold([self.start_time, self.end_time], [[yaw, yaw]])
        return dataclasses.replace(self, yaw_trajectory=traj)

    @cached_property
    def _position_table(self) -> DerivativeTable:
        return DerivativeTable(self.position_trajectory, max_order=FLAT_ORDER)

    @cached_property
    def _yaw_table(self) -> DerivativeTable | None:
        return None if self.yaw_trajectory is None else DerivativeTable(self.yaw_trajectory, max_order=YAW_ORDER)

    def yaw(self, t) -> np.ndarray:
        """ψ at time(s) t (s): a float array of t's shape, rad."""
        return self.flat_outputs(t)[1][0]

    def flat_outputs(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The flat outputs and their derivatives at time(s) t (s), held outside the time range.

        Returns (position_derivatives, yaw_derivatives): (5, ..., 3) = p, ṗ, p̈, p⃛, p⁗
        (m, m/s, …, m/s⁴) and (3, ...) = ψ, ψ̇, ψ̈ (rad, rad/s, rad/s²), ``...`` the shape
        of t. These are the arguments of ``flatness.flat_state_input``. The derivatives
        are those of the pieces (one-sided at a break where the profile is not smooth
        enough: the bang-bang profile's acceleration jumps, the smooth one's jerk).
        """
        t_arr = np.asarray(t, dtype=float)
        flat = t_arr.ravel()
        pos = self._position_table.evaluate(flat).reshape((FLAT_ORDER + 1,) + t_arr.shape + (3,))
        if self._yaw_table is None:
            yaw = np.zeros((YAW_ORDER + 1,) + t_arr.shape)
        else:
            yaw = self._yaw_table.evaluate(flat)[:, :, 0].reshape((YAW_ORDER + 1,) + t_arr.shape)
        return pos, yaw

    @property
    def duration(self) -> float:
        """end_time − start_time, s."""
        return self.end_time - self.start_time

    @property
    def final_point(self) -> np.ndarray:
        """The held end position (3,), m."""
        return self.position(self.end_time)

    def _eval(self, traj: PiecewisePolynomial, t) -> tuple[np.ndarray, np.ndarray, tuple]:
        t_arr = np.asarray(t, dtype=float)
        flat = t_arr.ravel()
        clipped = np.clip(flat, self.start_time, self.end_time)
        values = traj.vector_values(clipped).T  # (T, 3)
        return values, flat, t_arr.shape

    def position(self, t) -> np.ndarray:
        """y_ref at time(s) t (s): (3,) for a scalar t, else t.shape + (3,), m."""
        values, _, shape = self._eval(self.position_trajectory, t)
        return values.reshape(shape + (3,))

    def velocity(self, t) -> np.ndarray:
        """dy_ref/dt at time(s) t: (3,) for a scalar t, else t.shape + (3,), m/s.
        Zero outside [start_time, end_time]."""
        values, flat, shape = self._eval(self.velocity_trajectory, t)
        outside = (flat < self.start_time) | (flat > self.end_time)
        values[outside] = 0.0
        return values.reshape(shape + (3,))

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, position, velocity) on the grid t_k = start_time + k·dt, k = 0…K,
        where t_K is the first grid time ≥ end_time (so the held final point is the
        last sample). Shapes (K+1,), (K+1)×3, (K+1)×3."""
        dt = v.positive_finite("dt", dt)
        k_last = max(0, math.ceil(self.duration / dt - 1e-9))
        t = self.start_time + dt * np.arange(k_last + 1)
        return t, self.position(t), self.velocity(t)


def _start_args(start_time, hold_start) -> tuple[float, float]:
    return v.real_scalar("start_time", start_time), v.nonnegative_finite("hold_start", hold_start)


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


def bang_bang_profile(
    waypoints,
    *,
    v_max: float,
    a_max: float,
    start_time: float = 0.0,
    hold_start: float = 0.0,
) -> ReferenceTrajectory:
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
    v_max = v.positive_finite("v_max", v_max)
    a_max = v.positive_finite("a_max", a_max)
    start_time, hold_start = _start_args(start_time, hold_start)

    # Phases as (duration, kind, data); the polynomials are built once the break
    # times are known, from the durations Drake will actually use (diff of the
    # cumulative breaks), so that each phase lands exactly on its anchor.
    pieces: list[tuple[float, str, tuple]] = []
    if hold_start > 0.0:
        pieces.append((hold_start, "hold", (w[0],)))
    seg_durations = np.zeros(len(w) - 1)
    current = w[0]  # where the reference actually is (skipped points are not moved to)
    for i in range(len(w) - 1):
        target = w[i + 1]
        delta = target - current
        length = float(np.linalg.norm(delta))
        if length < _MIN_SEGMENT_LENGTH:
            continue  # a repeated waypoint: no motion, passed now
        if 2.0 * math.sqrt(length / a_max) < _MIN_PIECE_DURATION:
            raise ValueError(f"a_max: at {a_max:g} m/s² the {length:.3g} m segment to waypoint {i + 1} takes "
                             f"{2.0 * math.sqrt(length / a_max):.2g} s, below the {_MIN_PIECE_DURATION:g} s "
                             "resolution of the reference; use a smaller a_max")
        e = delta / length
        t_cruise = (length - v_max**2 / a_max) / v_max
        if t_cruise >= _MIN_PIECE_DURATION:  # trapezoid
            t_acc = v_max / a_max
            ea = e * a_max
            p_acc_end = current + 0.5 * ea * t_acc**2
            pieces.append((t_acc, "accel", (current, ea)))
            pieces.append((t_cruise, "cruise", (p_acc_end, e * v_max)))
            pieces.append((t_acc, "brake", (target, ea)))
            seg_durations[i] = 2.0 * t_acc + t_cruise
        else:
            # Triangle. When a cruise of < 1 ns would be needed, the segment is flown
            # as a triangle peaking at v_max with the slightly lower acceleration
            # v_max²/L, so that neither limit is exceeded (the time then differs
            # from the closed form by < 1 ns).
            a_seg = a_max if t_cruise < 0.0 else v_max**2 / length
            t_acc = math.sqrt(length / a_seg)
            ea = e * a_seg
            pieces.append((t_acc, "accel", (current, ea)))
            pieces.append((t_acc, "brake", (target, ea)))
            seg_durations[i] = 2.0 * t_acc
        current = target
    if not any(kind != "hold" for _, kind, _ in pieces):
        raise ValueError("waypoints: all waypoints coincide; use constant_reference for a fixed target")

    breaks = start_time + np.concatenate([[0.0], np.cumsum([p[0] for p in pieces])])
    zero = np.zeros(3)
    polys = []
    for (_, kind, data), h in zip(pieces, np.diff(breaks)):
        if kind == "hold":
            polys.append(_poly_piece(data[0], zero, zero))
        elif kind == "accel":  # from rest at p0: p0 + ½·a·e·τ²
            p0, ea = data
            polys.append(_poly_piece(p0, zero, 0.5 * ea))
        elif kind == "cruise":  # at exactly v_max from pa: pa + v·e·τ
            # (not (p_brake_start − pa)/h: for a short cruise, h = diff(breaks) carries
            # the rounding of the cumulative times, which would then show up in the speed)
            pa, velocity = data
            polys.append(_poly_piece(pa, velocity, zero))
        else:  # brake to rest at p1 at τ = h: p1 − ½·a·e·(h − τ)²
            p1, ea = data
            polys.append(_poly_piece(p1 - 0.5 * ea * h**2, ea * h, -0.5 * ea))
    position = PiecewisePolynomial(polys, breaks.tolist())

    waypoint_times = start_time + hold_start + np.concatenate([[0.0], np.cumsum(seg_durations)])
    # Use the exact break times for the passing times, so y_ref(waypoint_times[i]) = w[i].
    waypoint_times = _snap_to_breaks(waypoint_times, breaks)
    return ReferenceTrajectory(
        position_trajectory=position,
        velocity_trajectory=position.derivative(1),
        waypoints=w,
        waypoint_times=waypoint_times,
        start_time=float(breaks[0]),
        end_time=float(breaks[-1]),
        profile="bang_bang",
    )


def _snap_to_breaks(times: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Replace each time by the nearest break (they differ only by rounding)."""
    idx = np.clip(np.searchsorted(breaks, times), 1, len(breaks) - 1)
    lo, hi = breaks[idx - 1], breaks[idx]
    return np.where(np.abs(times - lo) <= np.abs(hi - times), lo, hi)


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


def _knot_speeds(points: np.ndarray, *, v_max: float, a_tangential: float, a_normal: float) -> np.ndarray:
    """Planned speed at each waypoint (m/s) for ``smooth_profile``.

    Zero at both ends; at interior waypoints at most v_max and at most
    sqrt(a_normal/κ_i), with κ_i the Menger curvature of (w_{i−1}, w_i, w_{i+1})
    (1/radius of the circle through them), so that the centripetal acceleration
    v²κ stays within a_normal; then a forward and a backward pass bound the change
    of v² along each chord by 2·a_tangential·Δs (the usual velocity planning of CNC
    and driving: reachable from the start and able to stop by the end).
    """
    d = np.diff(points, axis=0)
    ds = np.linalg.norm(d, axis=1)
    cap = np.full(len(points), v_max)
    cap[0] = cap[-1] = 0.0
    if len(points) > 2:
        a, b = d[:-1], d[1:]
        chord = np.linalg.norm(points[2:] - points[:-2], axis=1)
        # κ = 2·sin(turning angle)/|w_{i+1} − w_{i−1}| = 2|a×b| / (|a||b||a+b|)
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = np.where(chord > 0.0, 2.0 * cross / (ds[:-1] * ds[1:] * chord), np.inf)
            cap[1:-1] = np.minimum(v_max, np.sqrt(a_normal / kappa))
    speed = cap.copy()
    for i in range(len(points) - 1):  # forward: reachable from rest
        speed[i + 1] = min(speed[i + 1], math.sqrt(speed[i] ** 2 + 2.0 * a_tangential * ds[i]))
    for i in range(len(points) - 2, -1, -1):  # backward: can stop by the end
        speed[i] = min(speed[i], math.sqrt(speed[i + 1] ** 2 + 2.0 * a_tangential * ds[i]))
    return speed


def smooth_profile(
    waypoints,
    *,
    v_max: float,
    a_max: float,
    start_time: float = 0.0,
    hold_start: float = 0.0,
) -> ReferenceTrajectory:
    """A smooth (C²) reference through every waypoint that does not stop at them.

    Method:
      1. Drop repeated consecutive waypoints (closer than 1e-9 m).
      2. Plan a speed at each waypoint (``_knot_speeds``): zero at the two ends,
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
    v_max = v.positive_finite("v_max", v_max)
    a_max = v.positive_finite("a_max", a_max)
    start_time, hold_start = _start_args(start_time, hold_start)

    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    keep = np.concatenate([[True], seg >= _MIN_SEGMENT_LENGTH])
    distinct = w[keep]
    if len(distinct) < 2:
        raise ValueError("waypoints: all waypoints coincide; use constant_reference for a fixed target")
    ds = np.linalg.norm(np.diff(distinct, axis=0), axis=1)
    a_part = a_max / math.sqrt(2.0)
    speed = _knot_speeds(distinct, v_max=v_max, a_tangential=a_part, a_normal=a_part)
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
    waypoint_times = _snap_to_breaks(waypoint_times, np.asarray(position.get_segment_times()))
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
    if profile == "min_snap":
        from drake_quad.reference.min_snap import min_snap_profile  # noqa: PLC0415  (min_snap imports this module)
        fn = min_snap_profile
    else:
        fn = bang_bang_profile if profile == "bang_bang" else smooth_profile
    return fn(waypoints, v_max=v_max, a_max=a_max, start_time=start_time, hold_start=hold_start).with_yaw(yaw)

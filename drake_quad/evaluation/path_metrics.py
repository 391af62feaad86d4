"""How well a flown path follows its reference: small functions on arrays.

Two kinds of error:

* **tracking** (time-aligned): e_k = p(t_k) − y_ref(t_k), i.e. being late counts
  as an error;
* **contour** (geometric): the distance from p(t_k) to the reference's curve,
  whatever the time; being late on the right path costs nothing. The curve is the
  reference trajectory itself, densely sampled (``reference_curve``), where it is
  known; the waypoint polyline only where it is not (``path_metrics``).

The **tracking window** (``tracking_window``): a flight is judged from
``TRACKING_WINDOW_START`` after its start (the settling of the observer and of the
loop from the start) to the reference's end (after it the reference is held at its
end point, which the arrival check judges). ``tracking_numbers`` gives the
time-aligned numbers over it.

Errors are Euclidean norms in metres. Non-finite positions (a diverged run) are
not an error: they propagate as NaN/inf into the numbers. Shapes are checked and
a bad one raises ``ValueError`` naming the argument.
"""

from __future__ import annotations

import math

import numpy as np

from drake_quad.io import validation as v

__all__ = [
    "CURVE_MAX_STEP",
    "CURVE_SPACING",
    "TRACKING_WINDOW_START",
    "contour_error",
    "contour_max_error",
    "contour_rmse",
    "path_metrics",
    "reference_curve",
    "reference_end_time",
    "time_to_reach_end",
    "tracking_max_error",
    "tracking_numbers",
    "tracking_rmse",
    "tracking_window",
    "tracking_window_text",
]

TRACKING_WINDOW_START = 2.0
"""s after the flight's start: where the tracking window begins (docs/choices.md, "Trust":
two time constants of the paper's force observer, L = 0.1 per 0.1 s tick; the window of
the tracking study and of README.md)."""

CURVE_SPACING = 0.005
"""m: the largest distance between consecutive samples of ``reference_curve`` (a chord
of 5 mm on a bend of radius 0.5 m is 6 µm from the curve)."""

CURVE_MAX_STEP = 0.01
"""s: the largest time step between them (slow references)."""

# contour_error works on blocks of samples so that its temporaries stay below a few
# tens of MB; it searches segments in chunks of _CHUNK_SEGMENTS on longer polylines.
_BLOCK_ELEMENTS = 1_000_000
_CHUNK_SEGMENTS = 32


def _points(field: str, value, *, min_rows: int = 1) -> np.ndarray:
    # Non-finite positions (a diverged flight) pass through into the numbers.
    return v.points(field, value, min_rows=min_rows, finite=False)


def _tracking_errors(position, reference) -> np.ndarray:
    p = _points("position", position)
    r = _points("reference", reference)
    if p.shape != r.shape:
        raise ValueError(f"reference: must have the shape of position {p.shape}, got {r.shape}")
    return np.linalg.norm(p - r, axis=1)


def tracking_rmse(position, reference) -> float:
    """sqrt(mean_k ‖p_k − r_k‖²), m, for time-aligned position and reference (T×3 each)."""
    e = _tracking_errors(position, reference)
    return float(np.sqrt(np.mean(e**2)))


def tracking_max_error(position, reference) -> float:
    """max_k ‖p_k − r_k‖, m, for time-aligned position and reference (T×3 each)."""
    return float(np.max(_tracking_errors(position, reference)))


def contour_error(position, waypoints) -> np.ndarray:
    """Distance (m) from each flown point to the reference polyline.

    Args:
        position: T×3 (m), or a single point (3,).
        waypoints: M×3 (m), M ≥ 1: the polyline w_0 → w_1 → … → w_{M−1}. A single
            waypoint is a point; zero-length segments are points too.

    Returns:
        (T,) (or a scalar array for a single point): min over segments of the
        distance to the closest point of the segment, i.e. the projection onto
        the segment's line clamped to its ends. Exact on long, dense polylines
        too (e.g. a curve sampled every millisecond): groups of segments that
        cannot hold the nearest point are skipped, none that can.
    """
    single = np.ndim(position) == 1
    p = _points("position", np.atleast_2d(position) if single else position)
    w = _points("waypoints", waypoints, min_rows=1)
    if len(w) == 1:
        out = np.linalg.norm(p - w[0], axis=1)
        return out[0] if single else out
    segments = _Segments(w)
    out = np.empty(len(p))
    finite = np.all(np.isfinite(p), axis=1)
    out[~finite] = segments.brute_force(p[~finite])  # NaN and inf propagate
    out[finite] = segments.pruned(p[finite]) if segments.count > _CHUNK_SEGMENTS else segments.brute_force(p[finite])
    return out[0] if single else out


class _Segments:
    """The segments of a polyline, and the distance from points to the nearest one."""

    def __init__(self, waypoints: np.ndarray):
        self.start = waypoints[:-1]  # (S, 3)
        self.step = np.diff(waypoints, axis=0)  # (S, 3)
        dd = np.einsum("ij,ij->i", self.step, self.step)
        self.inverse_length2 = np.divide(1.0, dd, out=np.zeros_like(dd), where=dd > 0.0)  # zero-length → s = 0
        self.count = len(self.start)

    @staticmethod
    def _nearest(q, start, step, inverse_length2) -> np.ndarray:
        """min over the last segment axis of the distance from q (..., 1, 3) to the
        segments (..., K, 3), broadcast."""
        rel = q - start
        s = np.clip(np.einsum("...j,...j->...", rel, step) * inverse_length2, 0.0, 1.0)
        diff = rel - s[..., None] * step
        return np.sqrt(np.min(np.einsum("...j,...j->...", diff, diff), axis=-1))

    def brute_force(self, p: np.ndarray) -> np.ndarray:
        """Every point against every segment, in blocks."""
        out = np.empty(len(p))
        block = max(1, _BLOCK_ELEMENTS // (3 * self.count))
        for first in range(0, len(p), block):
            q = p[first:first + block, None, :]  # (B, 1, 3)
            out[first:first + block] = self._nearest(q, self.start[None], self.step[None], self.inverse_length2[None])
        return out

    def pruned(self, p: np.ndarray) -> np.ndarray:
        """Segments in chunks of _CHUNK_SEGMENTS, each inside a ball (centre c, radius r):
        a chunk at ‖p − c‖ − r farther than some chunk's ‖p − c‖ + r cannot hold the
        nearest segment; the others are searched exactly."""
        k = _CHUNK_SEGMENTS
        chunks = -(-self.count // k)
        index = np.minimum(np.arange(chunks * k), self.count - 1).reshape(chunks, k)  # the last chunk repeats
        start, step, inverse = self.start[index], self.step[index], self.inverse_length2[index]
        ends = np.concatenate([start, start + step], axis=1)  # (C, 2K, 3)
        centre = 0.5 * (ends.min(axis=1) + ends.max(axis=1))
        radius = np.max(np.linalg.norm(ends - centre[:, None, :], axis=2), axis=1)
        out = np.empty(len(p))
        block = max(1, _BLOCK_ELEMENTS // (3 * chunks * k))
        for first in range(0, len(p), block):
            q = p[first:first + block]
            to_centre = np.linalg.norm(q[:, None, :] - centre[None], axis=2)  # (B, C)
            reach = np.min(to_centre + radius, axis=1)
            rows, cols = np.nonzero(to_centre - radius <= (reach + 1e-12 * (1.0 + reach))[:, None])
            nearest = self._nearest(q[rows][:, None, :], start[cols], step[cols], inverse[cols])
            found = np.full(len(q), np.inf)
            np.minimum.at(found, rows, nearest)
            out[first:first + block] = found
        return out


def contour_rmse(position, waypoints) -> float:
    """RMS over samples of ``contour_error``, m."""
    return float(np.sqrt(np.mean(contour_error(position, waypoints) ** 2)))


def contour_max_error(position, waypoints) -> float:
    """Largest ``contour_error`` over samples, m."""
    return float(np.max(contour_error(position, waypoints)))


def time_to_reach_end(t, position, end_point, *, tolerance: float = 0.1) -> float:
    """The first sample time from which the position stays within ``tolerance`` of the end.

    Args:
        t: sample times (T,), s, increasing.
        position: T×3, m.
        end_point: (3,), m.
        tolerance: m (> 0); "within" means ‖p_k − end_point‖ ≤ tolerance.

    Returns:
        t_k for the smallest k such that every sample k, k+1, …, T−1 is within
        the tolerance, in s; ``math.inf`` if the last sample is not within it
        (never settled: inf compares larger than any time and sorts last; results
        files store it as "inf").
    """
    times = np.asarray(t, dtype=float)
    p = _points("position", position)
    if times.shape != (len(p),):
        raise ValueError(f"t: must have shape ({len(p)},) like position's rows, got {times.shape}")
    e = np.asarray(end_point, dtype=float)
    if e.shape != (3,):
        raise ValueError(f"end_point: must have 3 entries, got shape {e.shape}")
    tol = float(tolerance)
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tolerance: must be finite and > 0, got {tolerance!r}")
    within = np.linalg.norm(p - e, axis=1) <= tol  # NaN compares False: not within
    if len(within) == 0 or not within[-1]:
        return math.inf
    outside = np.flatnonzero(~within)
    k = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(times[k])


def reference_curve(trajectory, *, spacing: float = CURVE_SPACING) -> np.ndarray:
    """The curve a reference trajectory runs along, densely sampled: K×3 positions (m).

    ``trajectory``: anything with ``start_time``, ``end_time`` (s), ``position(t)`` and
    ``velocity(t)`` (a ``ReferenceTrajectory``). Samples at a uniform time step, at most
    ``CURVE_MAX_STEP`` and small enough that consecutive samples are at most ``spacing``
    (m, > 0) apart at the reference's peak speed, from start_time to end_time (both
    included).
    """
    spacing = v.positive_finite("spacing", spacing)
    start, end = float(trajectory.start_time), float(trajectory.end_time)
    if not end > start:
        return np.atleast_2d(np.asarray(trajectory.position(start), float))
    coarse = np.append(np.arange(start, end, CURVE_MAX_STEP), end)
    peak = float(np.max(np.linalg.norm(trajectory.velocity(coarse), axis=1)))
    step = CURVE_MAX_STEP if peak <= 0.0 else min(CURVE_MAX_STEP, spacing / peak)
    times = np.linspace(start, end, max(2, math.ceil((end - start) / step) + 1))
    return np.asarray(trajectory.position(times), float)


def reference_end_time(t, reference_position) -> float:
    """When a logged reference stops moving (s): the time of the last tick whose
    reference differs from the tick before (the reference is held after its end);
    ``t[0]`` for a reference that never moves, ``t[-1]`` for one still moving."""
    times = np.asarray(t, dtype=float)
    r = _points("reference_position", reference_position)
    if times.shape != (len(r),):
        raise ValueError(f"t: must have shape ({len(r)},) like reference_position's rows, got {times.shape}")
    moved = np.flatnonzero(np.any(np.diff(r, axis=0) != 0.0, axis=1))
    return float(times[moved[-1] + 1]) if moved.size else float(times[0])


def tracking_window(t, *, reference_end: float, start: float = TRACKING_WINDOW_START) -> np.ndarray:
    """The ticks of the tracking window, a boolean mask (T,): from ``start`` s after the
    first tick (t[0]) to ``reference_end`` (s), both included. Empty when the reference
    ends before the window starts."""
    times = np.asarray(t, dtype=float)
    start = v.nonnegative_finite("tracking_window_start", start)
    end = v.real_scalar("reference_end", reference_end)
    if not len(times):
        return np.zeros(0, dtype=bool)
    return (times >= times[0] + start - 1e-9) & (times <= end + 1e-9)


def tracking_numbers(t, position, reference_position, *, reference_end: float | None = None,
                     reference_velocity=None, start: float = TRACKING_WINDOW_START) -> dict:
    """The time-aligned numbers of a path flight over its tracking window (plain floats).

    Args:
        t: (T,), s. position, reference_position: T×3, m (time-aligned; the reference is
            where the position should be at each tick).
        reference_end: s, when the reference ends (default: ``reference_end_time``).
        reference_velocity: T×3, m/s, the reference's velocity at the ticks (default:
            the finite differences of reference_position, ``numpy.gradient``).
        start: s after t[0] where the window begins.

    Returns tracking_rmse, tracking_max_error (m), tracking_window_start and
    tracking_window_end (s: its first and last tick), tracking_reference_end (s, the
    reference's end), tracking_window_ticks,
    tracking_reference_speed (m/s: the RMS speed of the reference over the window) and
    tracking_equivalent_lag (s: tracking_rmse / tracking_reference_speed, the delay
    whose error a reference moving at that speed would show). NaN for an empty window
    (and the lag for a reference at rest).
    """
    times = np.asarray(t, dtype=float)
    p = _points("position", position)
    r = _points("reference_position", reference_position)
    if p.shape != r.shape or times.shape != (len(p),):
        raise ValueError(f"reference_position: must have the shape of position {p.shape}, with t of shape "
                         f"({len(p)},); got {r.shape} and {times.shape}")
    end = reference_end_time(times, r) if reference_end is None else reference_end
    window = tracking_window(times, reference_end=end, start=start)
    if reference_velocity is None:
        velocity = np.gradient(r, times, axis=0) if len(times) > 1 else np.zeros_like(r)
    else:
        velocity = _points("reference_velocity", reference_velocity)
        if velocity.shape != r.shape:
            raise ValueError(f"reference_velocity: must have the shape of position {p.shape}, got {velocity.shape}")
    nan = math.nan
    if not window.any():
        return {"tracking_rmse": nan, "tracking_max_error": nan, "tracking_window_start": nan,
                "tracking_window_end": nan, "tracking_reference_end": float(end), "tracking_window_ticks": 0,
                "tracking_reference_speed": nan, "tracking_equivalent_lag": nan}
    e = np.linalg.norm(p[window] - r[window], axis=1)
    rms = float(np.sqrt(np.mean(e**2)))
    speed = float(np.sqrt(np.mean(np.sum(velocity[window] ** 2, axis=1))))
    return {
        "tracking_rmse": rms, "tracking_max_error": float(np.max(e)),
        "tracking_window_start": float(times[window][0]), "tracking_window_end": float(times[window][-1]),
        "tracking_reference_end": float(end), "tracking_window_ticks": int(window.sum()),
        "tracking_reference_speed": speed, "tracking_equivalent_lag": rms / speed if speed > 0.0 else nan,
    }


def tracking_window_text(numbers: dict) -> str:
    """The window of ``tracking_numbers`` in words: "from 2.0 s to the reference's end
    (23.4 s)", "from 2.0 s to the flight's end (8.0 s; the reference ends at 23.4 s)",
    or "no tracking window (the reference ends at 1.5 s, before 2.0 s)"."""
    start, end = numbers.get("tracking_window_start", math.nan), numbers.get("tracking_window_end", math.nan)
    reference_end = numbers.get("tracking_reference_end", math.nan)
    ticks = int(numbers.get("tracking_window_ticks") or 0)
    if not ticks:
        return f"no tracking window (the reference ends at {reference_end:.1f} s)"
    step = (end - start) / (ticks - 1) if ticks > 1 else 0.0
    if math.isfinite(reference_end) and end + step < reference_end - 1e-9:  # a next tick would be inside
        return f"from {start:.1f} s to the flight's end ({end:.1f} s; the reference ends at {reference_end:.1f} s)"
    return f"from {start:.1f} s to the reference's end ({end:.1f} s)"


def path_metrics(t, position, reference_position, waypoints=None, *, tolerance: float = 0.1, curve=None,
                 window=None) -> dict:
    """Every path-following number of one run, as plain floats.

    Args:
        t: (T,), s. position, reference_position: T×3, m (time-aligned).
        waypoints: M×3, m: the reference path's polyline; its last point is the end point.
        tolerance: m, for ``time_to_reach_end``.
        curve: K×3, m: the reference trajectory's own curve, densely sampled
            (``reference_curve``). Contour errors are measured to it when given (then
            never more than the time-aligned error: the reference at the flown time lies
            on the curve), to the waypoint polyline only when not. Its last point is the
            end point when no waypoints are given. One of waypoints and curve is needed.
        window: boolean mask (T,) of the ticks the tracking and contour numbers are taken
            over (e.g. ``tracking_window``); default every tick.

    Returns a dict with keys: tracking_rmse, tracking_max_error, contour_rmse,
    contour_max_error (m), time_to_reach_end (s, inf if never), final_error (m,
    distance from the last flown point to the end point); the last two over every tick.
    """
    if waypoints is None and curve is None:
        raise ValueError("waypoints: needed when no curve is given (the path to measure contour errors to)")
    p = _points("position", position, min_rows=1)
    r = _points("reference_position", reference_position, min_rows=1)
    if r.shape != p.shape:
        raise ValueError(f"reference_position: must have the shape of position {p.shape}, got {r.shape}")
    line = _points("curve" if curve is not None else "waypoints", curve if curve is not None else waypoints)
    end_point = _points("waypoints", waypoints)[-1] if waypoints is not None else line[-1]
    mask = np.ones(len(p), dtype=bool) if window is None else np.asarray(window, dtype=bool)
    if mask.shape != (len(p),):
        raise ValueError(f"window: must be a boolean mask of shape ({len(p)},), got {mask.shape}")
    if not mask.any():
        raise ValueError("window: selects no tick")
    contour = contour_error(p[mask], line)
    if curve is not None:
        contour = np.minimum(contour, np.linalg.norm(p[mask] - r[mask], axis=1))
    return {
        "tracking_rmse": tracking_rmse(p[mask], r[mask]),
        "tracking_max_error": tracking_max_error(p[mask], r[mask]),
        "contour_rmse": float(np.sqrt(np.mean(contour**2))),
        "contour_max_error": float(np.max(contour)),
        "time_to_reach_end": time_to_reach_end(t, p, end_point, tolerance=tolerance),
        "final_error": float(np.linalg.norm(p[-1] - end_point)),
    }

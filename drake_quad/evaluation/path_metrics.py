"""How well a flown path follows its reference: small functions on arrays.

Two kinds of error:

* **tracking** (time-aligned): e_k = p(t_k) − y_ref(t_k), i.e. being late counts
  as an error;
* **contour** (geometric): the distance from p(t_k) to the reference polyline,
  whatever the time; being late on the right path costs nothing.

Errors are Euclidean norms in metres. Non-finite positions (a diverged run) are
not an error: they propagate as NaN/inf into the numbers. Shapes are checked and
a bad one raises ``ValueError`` naming the argument.
"""

from __future__ import annotations

import math

import numpy as np

from drake_quad.io import validation as v

__all__ = [
    "contour_error",
    "contour_max_error",
    "contour_rmse",
    "path_metrics",
    "time_to_reach_end",
    "tracking_max_error",
    "tracking_rmse",
]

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


def path_metrics(t, position, reference_position, waypoints, *, tolerance: float = 0.1) -> dict:
    """Every path-following number of one run, as plain floats.

    Args:
        t: (T,), s. position, reference_position: T×3, m (time-aligned).
        waypoints: M×3, m: the reference path; its last point is the end point.
        tolerance: m, for ``time_to_reach_end``.

    Returns a dict with keys: tracking_rmse, tracking_max_error, contour_rmse,
    contour_max_error (m), time_to_reach_end (s, inf if never), final_error (m,
    distance from the last flown point to the end point).
    """
    w = _points("waypoints", waypoints, min_rows=1)
    p = _points("position", position, min_rows=1)
    contour = contour_error(p, w)
    return {
        "tracking_rmse": tracking_rmse(p, reference_position),
        "tracking_max_error": tracking_max_error(p, reference_position),
        "contour_rmse": float(np.sqrt(np.mean(contour**2))),
        "contour_max_error": float(np.max(contour)),
        "time_to_reach_end": time_to_reach_end(t, p, w[-1], tolerance=tolerance),
        "final_error": float(np.linalg.norm(p[-1] - w[-1])),
    }

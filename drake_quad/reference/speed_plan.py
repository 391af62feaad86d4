"""The speed plan at a path's waypoints: how fast a profile that does not stop may pass them.

Used by ``trajectories.smooth_profile`` (its knot times) and ``min_snap`` (its initial
segment durations).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["knot_speeds"]


def knot_speeds(points: np.ndarray, *, v_max: float, a_tangential: float, a_normal: float) -> np.ndarray:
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

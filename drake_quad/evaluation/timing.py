"""Summary statistics of measured durations (solve times, per-tick costs, benchmarks)."""

from __future__ import annotations

import numpy as np

__all__ = ["timing_stats"]

_UNIT_SCALES = {"s": 1.0, "ms": 1e3, "us": 1e6}


def timing_stats(seconds, *, unit: str = "ms") -> dict:
    """median, p95, max, mean and min of durations given in s, in ``unit`` ("s", "ms" or
    "us"), keyed ``median_<unit>`` …, and ``samples`` (their count; at least one)."""
    if unit not in _UNIT_SCALES:
        raise ValueError(f"unit: must be one of {sorted(_UNIT_SCALES)}, got {unit!r}")
    t = np.asarray(seconds, float).ravel() * _UNIT_SCALES[unit]
    if t.size == 0:
        raise ValueError("seconds: no durations to summarize")
    return {f"median_{unit}": float(np.median(t)), f"p95_{unit}": float(np.percentile(t, 95)),
            f"max_{unit}": float(np.max(t)), f"mean_{unit}": float(np.mean(t)), f"min_{unit}": float(np.min(t)),
            "samples": int(t.size)}

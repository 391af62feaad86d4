"""One campaign's results in memory: a record per flight, and the CampaignRun that holds them.

A record (a plain dict, one JSON line of the journal, one row of flights.csv): ``index``,
every FLIGHT_METRICS value, ``verdict`` (drake_quad.evaluation.verdict's ok, degraded or
failed), ``reasons`` (codes) and ``reason_texts`` (sentences), ``error`` ("" or why the
flight did not end normally) and ``wall_time`` (s).

A flight that did not end normally is "failed" with one of these reasons:

* ``raised``: the flight raised an exception (any: ``SystemExit`` from a Drake assertion too);
* ``killed``: its process died (a signal, the out-of-memory killer, an exit);
* ``time_limit``: it ran longer than the per-flight time limit (work_limits.MAX_FLIGHT_SECONDS);
* ``lost``: the executor lost it (a Dask worker died under it more often than the scheduler
  retries, or no result came back at all).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from drake_quad.campaign.spec import CampaignSpec, Flight
from drake_quad.evaluation.verdict import VERDICTS  # best first

__all__ = [
    "CampaignRun",
    "FAILURE_REASONS",
    "FLIGHT_METRICS",
    "TIMING_FIELDS",
    "VERDICTS",
    "failed_record",
    "flight_record",
]

# The metrics of drake_quad.evaluation.metrics.summarize kept per flight (m, s, rad, counts).
FLIGHT_METRICS = (
    "final_error", "final_output_error", "rmse", "max_error", "settling_time", "max_tilt",
    "max_angle_violation", "max_input_violation", "solver_failures", "fallback_count",
    "solve_time_median", "solve_time_p99",
)
TIMING_FIELDS = ("solve_time_median", "solve_time_p99", "wall_time")  # measurements of the machine, s
FAILURE_REASONS = {
    "raised": "the flight raised",
    "killed": "the flight's process died",
    "time_limit": "the flight ran out of time",
    "lost": "the executor lost the flight",
}
_ERROR_CHARS = 500  # of a flight's error message kept in the records


def _number(value):
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _code(reason) -> str:
    """A reason's short code (drake_quad.evaluation.verdict gives {code, severity, text})."""
    return str(reason.get("code", reason)) if isinstance(reason, dict) else str(reason)


def _text(reason) -> str:
    return str(reason.get("text", reason.get("code", ""))) if isinstance(reason, dict) else str(reason)


def flight_record(metrics: dict) -> dict:
    """The record of a flight that ended normally, from its metrics (without index and wall_time)."""
    record = {name: _number(metrics.get(name, math.nan)) for name in FLIGHT_METRICS}
    reasons = metrics.get("reasons", ())
    record.update(verdict=str(metrics["verdict"]), reasons=[_code(r) for r in reasons],
                  reason_texts=[_text(r) for r in reasons], error="")
    return record


def failed_record(error: str, *, reason: str = "raised", index: int | None = None,
                  wall_time: float = math.nan) -> dict:
    """The record of a flight that did not end normally (``reason`` in FAILURE_REASONS)."""
    if reason not in FAILURE_REASONS:
        raise ValueError(f"reason: must be one of {', '.join(FAILURE_REASONS)}, got {reason!r}")
    error = " ".join(str(error).split())
    error = error if len(error) <= _ERROR_CHARS else error[:_ERROR_CHARS] + "…"
    record = {name: math.nan for name in FLIGHT_METRICS}
    record.update(verdict="failed", reasons=[reason], reason_texts=[f"{FAILURE_REASONS[reason]}: {error}"],
                  error=error, wall_time=wall_time)
    if index is not None:
        record["index"] = int(index)
    return record


@dataclass
class CampaignRun:
    """A finished campaign.

    spec: the CampaignSpec. records: one dict per flight, by index (see the module docstring).
    flights: the Flight of each record (its Scenario and varied values).
    seconds: wall time of this run, s (flights reused from a journal excluded).
    resumed: how many flights came from the journal of an earlier run.
    executor: describe_executor's facts. out: the output folder. files: what was written
    (or, for a campaign already complete in ``out``, what is there).
    summary: report.summarize's numbers.
    """

    spec: CampaignSpec
    records: list[dict]
    flights: list[Flight]
    seconds: float
    resumed: int = 0
    executor: dict = field(default_factory=dict)
    out: Path | None = None
    files: list[Path] = field(default_factory=list)
    summary: dict = field(default_factory=dict)

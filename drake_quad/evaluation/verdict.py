"""A verdict on every flight: "ok", "degraded" or "failed", with the reasons.

``judge(result)`` reads a SimulationResult (its arrays, the metrics of
``metrics.flight_metrics``) and what the flight was asked to do (a
:class:`~drake_quad.evaluation.flight_task.FlightTask`, by default read from the
result's scenario), and answers:

* **failed**: the watchdog of ``closed_loop.simulate_loop`` stopped the simulation (code as
  the watchdog gives it), the state became non-finite (``non_finite_state``), the
  vehicle tumbled (|φ| or |θ| reached ``TUMBLE_ANGLE``: ``tumbled``), it
  ``diverged``: it ended farther from where it should be than the whole task spans,
  or, on a path, its time-aligned RMSE over the tracking window exceeded the task's
  span (``tracking_error``: no lag along the path explains that, it left the task).
* **degraded**: it ended more than ``TARGET_TOLERANCE`` from a fixed target
  (``target_not_reached``; ``no_progress`` when it got no closer than it started),
  more than ``PATH_END_TOLERANCE`` from a path's end (``path_end_not_reached``), its
  time-aligned RMSE over the tracking window exceeded ``TRACKING_TOLERANCE`` with
  the reference's state fed forward, or, with hover targets, the error of a lag of
  ``HOVER_TARGET_LAG`` at the reference's speed (``tracking_error``), it left the
  angle or input bounds (``left_angle_bounds``, ``left_input_bounds``), or the
  fallback law flew more than ``FALLBACK_SHARE_LIMIT`` of its ticks
  (``fallback_share``).
* **ok**: none of the above.

The tracking window (``path_metrics.tracking_window``) runs from
``TRACKING_WINDOW_START`` after the flight's start to the reference's end. Hover
targets (``tracking: target`` or ``preview``, the paper's method) lag the reference
by the closed loop's time constant by design: an RMSE above ``TRACKING_TOLERANCE``
but within that lag is a note (``tracking_lag``), not a reason.

"Where it should be": y_ref − d with the output disturbance model (d: the sensor's
offset, logged), else y_ref. Counts expected by design are notes, not reasons
(``terminal_set_out_of_reach``, ``fallback_ticks``, ``angle_bound_overshoot``). A force
that the output disturbance model cannot reject (a wind, a mass error) is a note
(``force_with_output_model``) naming the force model. The
Lyapunov decrease is reported where it is meaningful (see
:func:`~drake_quad.evaluation.lyapunov.lyapunov_check`). Every threshold is a named
constant below; docs/choices.md ("Trust") gives the reasons for their values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.evaluation.flight_task import FlightTask, flight_task, output_model_hint
from drake_quad.evaluation.lyapunov import lyapunov_check
from drake_quad.evaluation.path_metrics import TRACKING_WINDOW_START, tracking_numbers, tracking_window_text
from drake_quad.model.state import PITCH, POSITION, ROLL

__all__ = [
    "ANGLE_TOLERANCE",
    "DIVERGENCE_MIN_SCALE",
    "DIVERGENCE_RATIO",
    "FALLBACK_SHARE_LIMIT",
    "HOVER_TARGET_LAG",
    "INPUT_TOLERANCE",
    "MIN_PROGRESS",
    "PATH_END_TOLERANCE",
    "SETTLE_WINDOW",
    "TARGET_TOLERANCE",
    "TRACKING_TOLERANCE",
    "TRACKING_WINDOW_START",
    "TUMBLE_ANGLE",
    "VERDICTS",
    "Reason",
    "Verdict",
    "goal_positions",
    "judge",
    "reason_codes",
    "task_span",
]

VERDICTS = ("ok", "degraded", "failed")

# -- thresholds (SI units) -------------------------------------------------------------------
SETTLE_WINDOW = 1.0
"""s: where the flight ended is judged over its last SETTLE_WINDOW (the worst tick in it)."""

TARGET_TOLERANCE = 0.05
"""m: a fixed target counts as reached when the position stays within this distance of
where it should be over the last ``SETTLE_WINDOW``."""

PATH_END_TOLERANCE = 0.1
"""m: a path's end counts as reached within this distance."""

MIN_PROGRESS = 0.1
"""A fixed-target flight that ends no closer than (1 − MIN_PROGRESS) × its initial
distance made no progress."""

DIVERGENCE_RATIO = 1.0
DIVERGENCE_MIN_SCALE = 1.0
"""A flight diverged when it ends farther from where it should be than
DIVERGENCE_RATIO × the task's scale: the largest distance between the start and any
point of the reference, but at least DIVERGENCE_MIN_SCALE (m)."""

ANGLE_TOLERANCE = 0.1 * math.pi / 9
"""rad (2°, 10 % of the paper's ±20° bound): an overshoot of the angle bounds up to
this is a note, beyond it a reason (``left_angle_bounds``)."""

INPUT_TOLERANCE = 1e-6
"""Largest admissible violation of the input set by an applied input (units of the
violated row, N or N·m)."""

FALLBACK_SHARE_LIMIT = 0.15
"""Largest share of the ticks that the fallback law may fly."""

TUMBLE_ANGLE = math.pi / 2
"""rad: |φ| or |θ| at this angle means the vehicle is on its side: control is lost."""

TRACKING_TOLERANCE = 0.10
"""m: the largest time-aligned RMSE over the tracking window of a path flight that is
``ok`` (with the reference's state fed forward; hover targets: ``HOVER_TARGET_LAG``)."""

HOVER_TARGET_LAG = 2.0
"""s: with hover targets a path flight may lag the reference by up to this (its RMSE up
to HOVER_TARGET_LAG × the reference's RMS speed over the window, and at least
TRACKING_TOLERANCE); the LQR of the paper's weights lags a ramp by 1.46 s (ZOH; 1.61 s
Euler) and the §V flights that the report calls good by 0.6–1.6 s."""


@dataclass(frozen=True)
class Reason:
    """Why a flight is not "ok" (or, as a note, a count that is expected by design).

    code: short, stable, machine-readable (e.g. "diverged", "fallback_share").
    severity: "failed", "degraded" or "note".
    text: one human sentence with the numbers.
    """

    code: str
    severity: str
    text: str

    def as_dict(self) -> dict:
        return {"code": self.code, "severity": self.severity, "text": self.text}


@dataclass(frozen=True)
class Verdict:
    """The outcome of ``judge``: verdict ∈ VERDICTS, the reasons behind it, notes on
    expected-by-design counts, and the Lyapunov check (None where not meaningful,
    with ``lyapunov_skipped`` saying why)."""

    verdict: str
    reasons: tuple[Reason, ...] = ()
    notes: tuple[Reason, ...] = ()
    lyapunov: dict | None = None
    lyapunov_skipped: str = ""

    def as_metrics(self) -> dict:
        """The entries that ``flight_metrics`` adds to a flight's metrics (JSON-ready):
        verdict, reasons and notes (lists of {code, severity, text}), lyapunov."""
        return {
            "verdict": self.verdict,
            "reasons": [r.as_dict() for r in self.reasons],
            "notes": [r.as_dict() for r in self.notes],
            "lyapunov": self.lyapunov if self.lyapunov is not None else {"skipped": self.lyapunov_skipped},
        }


def reason_codes(metrics: dict) -> list[str]:
    """The reason codes of a flight's metrics (as written by ``flight_metrics``), in order."""
    return [r["code"] if isinstance(r, dict) else str(r) for r in metrics.get("reasons", [])]


def goal_positions(result, task: FlightTask) -> np.ndarray:
    """Where the position should be at each tick (T×3), m: y_ref − d with the output
    disturbance model, else y_ref (see the module docstring)."""
    goal = np.asarray(result.y_ref, float)
    if task.disturbance_model == "output":
        goal = goal - np.asarray(result.d, float)
    return goal


_goal = goal_positions


def task_span(goal, start) -> float:
    """The task's span, m: the diagonal of the box that holds every goal position (T×3)
    and the start (3,), at least DIVERGENCE_MIN_SCALE. No two points of the task are
    farther apart, so no lag along the path gives a larger error."""
    points = np.vstack([np.asarray(goal, float), np.asarray(start, float)[None, :]])
    points = points[np.all(np.isfinite(points), axis=1)]
    extent = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0
    return max(extent, DIVERGENCE_MIN_SCALE)


# -- the checks --------------------------------------------------------------------------------

def _watchdog(result, stop) -> list[Reason]:
    stop = stop if stop is not None else result.metrics.get("watchdog")
    if not stop:
        return []
    return [Reason(str(stop.get("code", "stopped")), "failed", str(stop.get("text", "the simulation was stopped")))]


def _finite_and_attitude(result) -> list[Reason]:
    state = np.asarray(result.state, float)
    bad = ~np.all(np.isfinite(state), axis=1) | ~np.all(np.isfinite(np.asarray(result.u, float)), axis=1)
    if np.any(bad):
        k = int(np.argmax(bad))
        return [Reason("non_finite_state", "failed", f"the state or input is not finite from t = {result.t[k]:.2f} s")]
    tilt = np.max(np.abs(state[:, [ROLL, PITCH]]), axis=1)
    if np.any(tilt >= TUMBLE_ANGLE):
        k = int(np.argmax(tilt >= TUMBLE_ANGLE))
        return [Reason("tumbled", "failed", f"roll or pitch reached {math.degrees(tilt[k]):.0f}° at t = "
                       f"{result.t[k]:.2f} s (limit {math.degrees(TUMBLE_ANGLE):.0f}°): control was lost")]
    return []


def _last_window(t) -> np.ndarray:
    t = np.asarray(t, float)
    return t >= t[-1] - SETTLE_WINDOW + 1e-9


def _arrival(result, task: FlightTask) -> list[Reason]:
    position = np.asarray(result.state, float)[:, POSITION]
    goal = _goal(result, task)
    err = np.linalg.norm(position - goal, axis=1)
    end = float(np.max(err[_last_window(result.t)]))
    start = float(err[0])
    scale = max(float(np.max(np.linalg.norm(goal - position[0], axis=1))), DIVERGENCE_MIN_SCALE)
    if end > DIVERGENCE_RATIO * scale:
        return [Reason("diverged", "failed", f"ended {end:.3g} m from where it should be, farther than the task "
                       f"spans ({scale:.3g} m; it started {start:.3g} m away)")]
    if not task.follows_path:
        if end <= TARGET_TOLERANCE:
            return []
        if start > TARGET_TOLERANCE and end >= (1.0 - MIN_PROGRESS) * start:
            return [Reason("no_progress", "degraded", f"ended {end:.3g} m from the target, no closer than it "
                           f"started ({start:.3g} m)")]
        return [Reason("target_not_reached", "degraded", f"ended {end:.3g} m from the target (started {start:.3g} m "
                       f"away; tolerance {TARGET_TOLERANCE:g} m over the last {SETTLE_WINDOW:g} s)")]
    if end <= PATH_END_TOLERANCE:
        return []
    y_ref = np.asarray(result.y_ref, float)
    moving = len(y_ref) > 1 and np.linalg.norm(y_ref[-1] - y_ref[-2]) > 1e-12
    why = " (the reference had not reached its end when the flight stopped)" if moving else ""
    return [Reason("path_end_not_reached", "degraded", f"ended {end:.3g} m from the path's end "
                   f"(tolerance {PATH_END_TOLERANCE:g} m){why}")]


def _tracking(result, task: FlightTask, metrics: dict) -> tuple[list[Reason], list[Reason]]:
    """(reasons, notes) about the time-aligned error of a path flight over its tracking
    window (the numbers of ``flight_metrics``, else computed here)."""
    if not task.follows_path:
        return [], []
    position = np.asarray(result.state, float)[:, POSITION]
    goal = goal_positions(result, task)
    numbers = metrics if "tracking_rmse" in metrics else tracking_numbers(
        result.t, position, goal, reference_end=metrics.get("tracking_reference_end"))
    rmse = float(numbers["tracking_rmse"])
    if not numbers["tracking_window_ticks"] or not math.isfinite(rmse):
        return [], []
    where = f"time-aligned RMSE {_length(rmse)} {tracking_window_text(numbers)}"
    span = DIVERGENCE_RATIO * task_span(goal, position[0])
    if rmse > span:
        return [Reason("tracking_error", "failed", f"{where}: more than the task spans ({span:.3g} m), so no lag "
                       "along the path explains it: the flight left the task")], []
    if task.tracks_in_time:
        if rmse > TRACKING_TOLERANCE:
            return [Reason("tracking_error", "degraded", f"{where} (tolerance {_length(TRACKING_TOLERANCE)})")], []
        return [], []
    speed = float(numbers["tracking_reference_speed"])
    allowed = max(TRACKING_TOLERANCE, HOVER_TARGET_LAG * speed)
    lag = float(numbers["tracking_equivalent_lag"])
    lag_text = (f"a lag of {lag:.2g} s at the reference's RMS speed {speed:.3g} m/s" if math.isfinite(lag)
                else "with the reference at rest")
    if rmse > allowed:
        return [Reason("tracking_error", "degraded", f"{where}, {lag_text}: more than hover targets (tracking: "
                       f"{task.tracking}) lag by design (tolerance {HOVER_TARGET_LAG:g} s, {_length(allowed)})")], []
    if rmse > TRACKING_TOLERANCE:
        return [], [Reason("tracking_lag", "note", f"{where}, {lag_text}: hover targets (tracking: {task.tracking}) "
                           "lag the reference by design; tracking: feedforward follows it in time")]
    return [], []


def _length(metres: float) -> str:
    """A length in the unit that reads best: cm below 1 m, else m."""
    return f"{100.0 * metres:.3g} cm" if abs(metres) < 1.0 else f"{metres:.3g} m"


def _bounds(metrics: dict) -> tuple[list[Reason], list[Reason]]:
    """(reasons, notes) about the angle and input bounds."""
    reasons, notes = [], []
    angle = metrics.get("max_angle_violation", 0.0)
    text = (f"roll or pitch exceeded its bound by {angle:.3g} rad ({math.degrees(angle):.2g}°; tolerance "
            f"{math.degrees(ANGLE_TOLERANCE):.2g}°)")
    if angle > ANGLE_TOLERANCE:
        reasons.append(Reason("left_angle_bounds", "degraded", text))
    elif angle > 0:
        notes.append(Reason("angle_bound_overshoot", "note", text))
    inputs = metrics.get("max_input_violation", 0.0)
    if inputs > INPUT_TOLERANCE:
        reasons.append(Reason("left_input_bounds", "degraded", f"an applied input exceeded its bound by {inputs:.3g}"))
    return reasons, notes


def _fallbacks(result, task: FlightTask) -> tuple[list[Reason], list[Reason]]:
    """(reasons, notes) about the ticks flown by a fallback."""
    fallback = np.asarray(result.fallback).astype(int) != Fallback.NONE
    status = np.asarray(result.status).astype(int)
    total, n = len(fallback), int(fallback.sum())
    if n == 0:
        return [], []
    notes = []
    # An unbroken run of infeasible solves from tick 0, with a terminal set, after which
    # the MPC is feasible: the set is out of reach from the start (README, Known
    # limits), expected at small N.
    initial = int(np.argmin(fallback)) if not fallback.all() else total
    infeasible = status[:initial] == MpcStatus.INFEASIBLE
    dt = float(result.t[1] - result.t[0]) if total > 1 else 0.0
    if task.terminal_set and 0 < initial < total and np.all(infeasible):
        kinds = np.unique(np.asarray(result.fallback).astype(int)[:initial])
        law = "clipped-LQR fallback" if set(kinds) == {Fallback.CLIPPED_LQR} else "fallback"
        notes.append(Reason("terminal_set_out_of_reach", "note",
                            f"terminal set out of reach from the start, {law}: {initial} ticks "
                            f"({initial * dt:.3g} s; expected by design at small N)"))
        rest = n - initial
    else:
        rest = n
    if rest:
        failed = int(np.sum(fallback & (status == MpcStatus.SOLVER_FAILED)))
        notes.append(Reason("fallback_ticks", "note", f"fallback on {rest} {'other ' if rest < n else ''}ticks "
                            f"({failed} solver failures, {rest - failed} infeasible solves)"))
    share = n / total
    reasons = []
    if share > FALLBACK_SHARE_LIMIT:
        reasons.append(Reason("fallback_share", "degraded", f"{n} of {total} ticks ({100 * share:.0f} %) flown by the "
                              f"fallback law (limit {100 * FALLBACK_SHARE_LIMIT:.0f} %)"))
    return reasons, notes


def judge(result, *, task: FlightTask | None = None, metrics: dict | None = None, stop: dict | None = None,
          Q=None, R=None) -> Verdict:
    """The verdict on one flight (see the module docstring for every rule).

    Args:
        result: a SimulationResult.
        task: what the flight was asked to do; default ``flight_task(result.scenario)``
            (a Scenario, its dict, or None for the default Scenario).
        metrics: the flight's standard metrics (``metrics.flight_metrics``; default
            ``result.metrics``): max_angle_violation, max_input_violation and the
            tracking_* numbers are read (the latter computed here when absent).
        stop: the watchdog's record if ``closed_loop.simulate_loop`` stopped the flight early
            ({"code", "text", "time"}; default ``result.metrics.get("watchdog")``).
        Q, R: the stage weights for the Lyapunov check (default the paper's).
    """
    metrics = result.metrics if metrics is None else metrics
    if len(result.t) == 0:
        return Verdict("failed", (Reason("no_ticks", "failed", "the flight has no ticks"),))
    task = flight_task(result.scenario) if task is None else task
    reasons = _watchdog(result, stop)
    if not reasons:
        reasons = _finite_and_attitude(result)
    notes = []
    if not any(r.code == "non_finite_state" for r in reasons):
        bound_reasons, notes = _bounds(metrics)
        tracking_reasons, tracking_notes = _tracking(result, task, metrics)
        reasons += _arrival(result, task) + tracking_reasons + bound_reasons
        notes += tracking_notes
    fallback_reasons, fallback_notes = _fallbacks(result, task)
    reasons += fallback_reasons
    notes += fallback_notes
    hint = output_model_hint(task)
    if hint is not None:
        notes.append(Reason("force_with_output_model", "note", hint))
    # One stopping reason is enough: a stopped or tumbled flight has not arrived either.
    if reasons and reasons[0].severity == "failed":
        reasons = [r for r in reasons if r.code not in ("target_not_reached", "no_progress", "path_end_not_reached")
                   and not (r.code == "tracking_error" and r.severity == "degraded")]
    lyapunov, skipped = lyapunov_check(result, task, Q=Q, R=R)
    if any(r.severity == "failed" for r in reasons):
        verdict = "failed"
    elif reasons:
        verdict = "degraded"
    else:
        verdict = "ok"
    order = {"failed": 0, "degraded": 1}
    reasons = sorted(reasons, key=lambda r: order[r.severity])
    return Verdict(verdict, tuple(reasons), tuple(notes), lyapunov, skipped)

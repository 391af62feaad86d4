"""The numbers of a flight, each a small function of logged arrays.

Conventions: arrays have one row per control tick; distances in m, angles in rad,
times in s. "Never" is ``math.inf``.
"""

from __future__ import annotations

import math

import numpy as np

from drake_quad.control.constraints import input_polytope
from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.control.weights import default_weights
from drake_quad.evaluation.flight_task import FlightTask, flight_task
from drake_quad.evaluation.lyapunov import lyapunov_decrease, stage_costs
from drake_quad.evaluation.path_metrics import (
    TRACKING_WINDOW_START,
    path_metrics,
    reference_curve,
    tracking_numbers,
    tracking_window,
    tracking_window_text,
)
from drake_quad.evaluation.verdict import goal_positions, judge
from drake_quad.model.linear_model import LinearModel
from drake_quad.model.state import PITCH, ROLL

__all__ = [
    "angle_violation",
    "input_violation",
    "max_tilt",
    "position_errors",
    "rmse",
    "settling_time",
    "flight_metrics",
    "path_flight_metrics",
    "tracking_rmse_text",
]


def position_errors(position, reference) -> np.ndarray:
    """‖p_k − r_k‖ per tick (T,), m, for T×3 arrays."""
    return np.linalg.norm(np.asarray(position, float) - np.asarray(reference, float), axis=1)


def rmse(errors) -> float:
    """Root mean square of per-tick error norms."""
    e = np.asarray(errors, float)
    return float(np.sqrt(np.mean(e**2))) if len(e) else math.nan


def settling_time(t, errors, tolerance: float) -> float:
    """First time after which every error stays ≤ tolerance (inf if the last one is above)."""
    e = np.asarray(errors, float)
    above = np.flatnonzero(e > tolerance)
    if not len(above):
        return float(t[0])
    if above[-1] == len(e) - 1:
        return math.inf
    return float(t[above[-1] + 1])


def angle_violation(state, model: LinearModel) -> float:
    """Largest excess of a bounded state over its bound over all ticks (0 = none), rad."""
    x = np.asarray(state, float)
    idx = model.bounded_states
    over = np.maximum(x[:, idx] - model.x_upper[idx], model.x_lower[idx] - x[:, idx])
    return float(max(0.0, over.max())) if len(x) else 0.0


def max_tilt(state) -> float:
    """Largest tilt of the body's z axis from the vertical over all ticks, rad:
    acos(cos φ · cos θ) (the angle between R·e3 and e3 for ZYX Euler angles; yaw
    does not tilt). 0 for no ticks."""
    x = np.asarray(state, float)
    if not len(x):
        return 0.0
    cos_tilt = np.clip(np.cos(x[:, ROLL]) * np.cos(x[:, PITCH]), -1.0, 1.0)
    return float(np.max(np.arccos(cos_tilt)))


def input_violation(u, model: LinearModel, kind: str = "box") -> float:
    """Largest violation of 𝕌 by the applied inputs (units of the violated row)."""
    return float(input_polytope(model, kind).violation_many(u).max()) if len(u) else 0.0


def path_flight_metrics(result, task: FlightTask, *, trajectory=None, waypoints=None,
                        tracking_window_start: float = TRACKING_WINDOW_START) -> dict:
    """The path-following numbers of a path flight (see ``flight_metrics``): the
    tracking_* numbers of ``path_metrics.tracking_numbers`` against where the position
    should be (``verdict.goal_positions``), and contour_rmse / contour_max_error over
    the same window, to the trajectory's curve (``reference_curve``) if ``trajectory`` is
    given, else to the polyline of ``waypoints`` if given, else none;
    contour_reference says which ("curve" or "polyline")."""
    t = np.asarray(result.t, float)
    position = np.asarray(result.position, float)
    goal = goal_positions(result, task)
    end = None if trajectory is None else float(trajectory.end_time)
    velocity = None if trajectory is None else trajectory.velocity(t)
    out = tracking_numbers(t, position, goal, reference_end=end, reference_velocity=velocity,
                           start=tracking_window_start)
    if out["tracking_window_ticks"] and (trajectory is not None or waypoints is not None):
        window = tracking_window(t, reference_end=out["tracking_reference_end"], start=tracking_window_start)
        curve = None if trajectory is None else reference_curve(trajectory)
        path = path_metrics(t, position, result.y_ref, waypoints, curve=curve, window=window)
        out.update(contour_rmse=path["contour_rmse"], contour_max_error=path["contour_max_error"],
                   contour_reference="curve" if curve is not None else "polyline")
    return out


def tracking_rmse_text(metrics: dict) -> str | None:
    """The time-aligned RMSE of a path flight with its window, for a summary line:
    "0.41 cm (from 2.0 s to the reference's end (23.4 s))"; None when the metrics have
    no tracking numbers (a fixed target)."""
    if "tracking_rmse" not in metrics:
        return None
    rmse = metrics["tracking_rmse"]
    window = tracking_window_text(metrics)
    if not math.isfinite(rmse):
        return window
    value = f"{100.0 * rmse:.3g} cm" if rmse < 1.0 else f"{rmse:.3g} m"
    return f"{value} ({window})"


def flight_metrics(result, model: LinearModel, *, Q=None, R=None, input_constraints: str = "box",
                   tolerance: float = 0.01, disturbance_model: str | None = None, stop: dict | None = None,
                   task: FlightTask | None = None, trajectory=None, waypoints=None,
                   tracking_window_start: float = TRACKING_WINDOW_START) -> dict:
    """The standard metrics of a SimulationResult (plain floats and ints).

    ``task`` is what the flight was asked to do (default ``flight_task(result.scenario)``);
    ``disturbance_model`` defaults to the task's. ``trajectory`` (a ReferenceTrajectory)
    is the path flight's reference: its end and velocity set the tracking window and
    speed exactly, and contour errors are measured to its curve; without it the end is
    where the logged y_ref stops moving, and contour errors are measured to the polyline
    of ``waypoints`` (M×3, m) if given, else not at all. ``tracking_window_start``: s
    after the flight's start where the tracking window begins.

    final_error: ‖p − y_ref‖ at the last tick (true position), m.
    final_output_error: ‖ȳ − y_ref‖ with ȳ the mean measured output over the last
        second (averages the noise), m: the error offset-free control drives to zero
        under an offset d on the measurement (the true position settles at y_ref − d,
        and final_error at ‖d‖).
    settling_time: first time after which ‖p − y_ref‖ stays ≤ ``tolerance``, s
        (true position; see final_output_error for the offset case).
    rmse: RMS of ‖p − y_ref‖ over the flight, m.
    max_angle_violation (rad), max_input_violation.
    max_tilt: largest tilt of the body from the vertical, acos(cos φ cos θ), rad.
    solver_failures: ticks whose status was INFEASIBLE or SOLVER_FAILED.
    fallback_count: ticks that applied a fallback input.
    lyapunov_checked / lyapunov_violations / lyapunov_max_excess: see
        ``lyapunov.lyapunov_decrease`` (over every tick, each cost for its own target).
    final_disturbance_error: ‖d − d̂‖ at the last tick, m (output model; NaN for
        the force model, whose d̂ is in N).
    solve_time_median / _p95 / _p99 / _max: s.
    Path flights only (``path_flight_metrics``), over the tracking window (from
    ``tracking_window_start`` to the reference's end; ``path_metrics.tracking_window``):
    tracking_rmse and tracking_max_error (m, time-aligned: ‖p(t) − goal(t)‖, goal =
    y_ref − d with the output model, else y_ref), tracking_window_start,
    tracking_window_end (s, its first and last tick), tracking_reference_end (s),
    tracking_window_ticks, tracking_reference_speed (m/s, RMS), tracking_equivalent_lag
    (s); contour_rmse, contour_max_error (m) and contour_reference ("curve" or
    "polyline") when a trajectory or waypoints are given. NaN where the window is empty.
    verdict ("ok", "degraded" or "failed"), reasons and notes (lists of {code,
        severity, text}), lyapunov (the decrease where it is meaningful, or
        {"skipped": why}): see ``verdict.judge``; ``stop`` is the watchdog's record
        when ``closed_loop.simulate_loop`` stopped the flight early (also kept as "watchdog").
    """
    task = flight_task(result.scenario) if task is None else task
    disturbance_model = task.disturbance_model if disturbance_model is None else disturbance_model
    Q0, R0 = default_weights()
    Q = Q0 if Q is None else np.asarray(Q)
    R = R0 if R is None else np.asarray(R)
    t = result.t
    err = position_errors(result.position, result.y_ref)
    last_second = t >= t[-1] - 1.0 + 1e-9
    ybar = result.y[last_second].mean(axis=0)
    status = result.status.astype(int)
    lyap = lyapunov_decrease(result.cost, stage_costs(result.state, result.u, result.x_ref, result.u_ref, Q, R))
    metrics = {
        "final_error": float(err[-1]),
        "final_output_error": float(np.linalg.norm(ybar - result.y_ref[-1])),
        "settling_time": settling_time(t, err, tolerance),
        "settling_tolerance": tolerance,
        "rmse": rmse(err),
        "max_error": float(err.max()),
        "max_angle_violation": angle_violation(result.state, model),
        "max_input_violation": input_violation(result.u, model, input_constraints),
        "max_tilt": max_tilt(result.state),
        "solver_failures": int(np.sum((status == MpcStatus.INFEASIBLE) | (status == MpcStatus.SOLVER_FAILED))),
        "fallback_count": int(np.sum(result.fallback.astype(int) != Fallback.NONE)),
        "lyapunov_checked": lyap["checked"],
        "lyapunov_violations": lyap["violations"],
        "lyapunov_max_excess": lyap["max_excess"],
        "final_disturbance_error": (float(np.linalg.norm(result.d[-1] - result.d_hat[-1]))
                                    if disturbance_model == "output" else math.nan),
        "solve_time_median": float(np.median(result.solve_time)),
        "solve_time_p95": float(np.percentile(result.solve_time, 95)),
        "solve_time_p99": float(np.percentile(result.solve_time, 99)),
        "solve_time_max": float(np.max(result.solve_time)),
        "num_ticks": int(len(t)),
    }
    if task.follows_path:
        metrics.update(path_flight_metrics(result, task, trajectory=trajectory, waypoints=waypoints,
                                           tracking_window_start=tracking_window_start))
    if stop is not None:
        metrics["watchdog"] = dict(stop)
    metrics.update(judge(result, task=task, metrics=metrics, stop=stop, Q=Q, R=R).as_metrics())
    return metrics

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
from drake_quad.evaluation.verdict import judge
from drake_quad.model.dynamics import PITCH, ROLL
from drake_quad.model.linear_model import LinearModel

__all__ = [
    "angle_violation",
    "input_violation",
    "lyapunov_decrease",
    "max_tilt",
    "position_errors",
    "rmse",
    "settling_time",
    "stage_costs",
    "summarize",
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


def stage_costs(state, u, x_ref, u_ref, Q, R) -> np.ndarray:
    """ℓ_k = (x_k − x_ref,k)ᵀQ(·) + (u_k − u_ref,k)ᵀR(·) per tick."""
    e, du = np.asarray(state) - np.asarray(x_ref), np.asarray(u) - np.asarray(u_ref)
    return np.einsum("ij,jk,ik->i", e, Q, e) + np.einsum("ij,jk,ik->i", du, R, du)


def lyapunov_decrease(cost, stage_cost, *, rel_tol: float = 1e-6, abs_tol: float = 1e-9) -> dict:
    """Check V_{k+1} − V_k ≤ −ℓ_k on consecutive ticks where both costs are finite.

    Returns checked (pairs), violations (count), max_excess (max of V_{k+1} − V_k + ℓ_k).
    """
    V, ell = np.asarray(cost, float), np.asarray(stage_cost, float)
    ok = np.isfinite(V[:-1]) & np.isfinite(V[1:])
    if not np.any(ok):
        return {"checked": 0, "violations": 0, "max_excess": math.nan}
    excess = (V[1:] - V[:-1] + ell[:-1])[ok]
    tol = rel_tol * np.abs(V[:-1][ok]) + abs_tol
    return {"checked": int(ok.sum()), "violations": int(np.sum(excess > tol)), "max_excess": float(excess.max())}


def summarize(result, model: LinearModel, *, Q=None, R=None, input_constraints: str = "box",
              tolerance: float = 0.01, disturbance_model: str = "output", stop: dict | None = None) -> dict:
    """The standard metrics of a SimulationResult (plain floats and ints).

    final_error: ‖p − y_ref‖ at the last tick (true position), m.
    final_output_error: ‖ȳ − y_ref‖ with ȳ the mean measured output over the last
        second (averages the noise), m. With an offset d on the measurement (the
        paper's disturbance case) offset-free control brings the *measured* output
        to y_ref, so this is the error that goes to zero; the true position settles
        at y_ref − d and final_error stays ‖d‖.
    settling_time: first time after which ‖p − y_ref‖ stays ≤ ``tolerance``, s
        (true position; see final_output_error for the offset case).
    rmse: RMS of ‖p − y_ref‖ over the flight, m.
    max_angle_violation (rad), max_input_violation.
    max_tilt: largest tilt of the body from the vertical, acos(cos φ cos θ), rad.
    solver_failures: ticks whose status was INFEASIBLE or SOLVER_FAILED.
    fallback_count: ticks that applied a fallback input.
    lyapunov_checked / lyapunov_violations / lyapunov_max_excess: see lyapunov_decrease;
        each tick's cost is for its own target, so with a moving target (a path, or
        a noisy d̂) the decrease need not hold even for a perfect model.
    final_disturbance_error: ‖d − d̂‖ at the last tick, m (output model; NaN for
        the force model, whose d̂ is in N).
    solve_time_median / _p95 / _p99 / _max: s.
    verdict ("ok", "degraded" or "failed"), reasons and notes (lists of {code,
        severity, text}), lyapunov (the decrease where it is meaningful, or
        {"skipped": why}): see ``verdict.judge``; ``stop`` is the watchdog's record
        when ``closed_loop.simulate_loop`` stopped the flight early (also kept as "watchdog").
    """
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
    if stop is not None:
        metrics["watchdog"] = dict(stop)
    metrics.update(judge(result, metrics=metrics, stop=stop, Q=Q, R=R).as_metrics())
    return metrics

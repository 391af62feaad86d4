"""The closed-loop decrease of the MPC's optimal cost: V*(x_{k+1}) − V*(x_k) ≤ −ℓ(x_k, u_k).

:func:`stage_costs` gives ℓ per tick; :func:`lyapunov_decrease` checks the decrease
over every pair of ticks with finite costs; :func:`lyapunov_check` checks it only
where it is meaningful for a flight (a fixed target, a nominal flight, after the
target settled).
"""

from __future__ import annotations

import math

import numpy as np

from drake_quad.control.weights import default_weights
from drake_quad.evaluation.flight_task import FlightTask

__all__ = ["LYAPUNOV_ROUNDOFF", "lyapunov_check", "lyapunov_decrease", "stage_costs"]

LYAPUNOV_ROUNDOFF = 1e-9
"""Ticks whose optimal cost is below this share of the flight's largest cost are
left out of :func:`lyapunov_check`."""

# A pair of ticks violates the decrease when V⁺ − V + ℓ > REL_TOL·|V| + ABS_TOL.
_REL_TOL, _ABS_TOL = 1e-6, 1e-9


def stage_costs(state, u, x_ref, u_ref, Q, R) -> np.ndarray:
    """ℓ_k = (x_k − x_ref,k)ᵀQ(·) + (u_k − u_ref,k)ᵀR(·) per tick."""
    e, du = np.asarray(state) - np.asarray(x_ref), np.asarray(u) - np.asarray(u_ref)
    return np.einsum("ij,jk,ik->i", e, Q, e) + np.einsum("ij,jk,ik->i", du, R, du)


def _excess(V: np.ndarray, ell: np.ndarray, pairs: np.ndarray, *, rel_tol: float, abs_tol: float) -> dict:
    """checked, violations and max_excess of V_{k+1} − V_k + ℓ_k over the ``pairs`` (mask of k)."""
    excess = (V[1:] - V[:-1] + ell[:-1])[pairs]
    tol = rel_tol * np.abs(V[:-1][pairs]) + abs_tol
    return {"checked": int(pairs.sum()), "violations": int(np.sum(excess > tol)), "max_excess": float(excess.max())}


def lyapunov_decrease(cost, stage_cost, *, rel_tol: float = _REL_TOL, abs_tol: float = _ABS_TOL) -> dict:
    """Check V_{k+1} − V_k ≤ −ℓ_k on consecutive ticks where both costs are finite.

    Returns checked (pairs), violations (count), max_excess (max of V_{k+1} − V_k + ℓ_k).
    """
    V, ell = np.asarray(cost, float), np.asarray(stage_cost, float)
    pairs = np.isfinite(V[:-1]) & np.isfinite(V[1:])
    if not np.any(pairs):
        return {"checked": 0, "violations": 0, "max_excess": math.nan}
    return _excess(V, ell, pairs, rel_tol=rel_tol, abs_tol=abs_tol)


def _settled_from(x_ref, u_ref) -> int:
    """The first tick after which the target (x_ref, u_ref) no longer changes."""
    ref = np.hstack([np.asarray(x_ref, float), np.asarray(u_ref, float)])
    changed = np.flatnonzero(np.any(np.abs(np.diff(ref, axis=0)) > 1e-12 * (1.0 + np.abs(ref[1:])), axis=1))
    return int(changed[-1]) + 1 if len(changed) else 0


def lyapunov_check(result, task: FlightTask, *, Q=None, R=None) -> tuple[dict | None, str]:
    """The decrease V*(x_{k+1}) − V*(x_k) ≤ −ℓ(x_k, u_k) of one flight where it is meaningful.

    Meaningful: a fixed target, a nominal flight (``task.nominal``), and only over the
    ticks after the target (x_ref, u_ref) stopped moving, both costs finite and above
    round-off (``LYAPUNOV_ROUNDOFF``).

    Args:
        result: a SimulationResult (t, state, u, x_ref, u_ref, cost).
        task: what the flight was asked to do (:func:`~drake_quad.evaluation.flight_task.flight_task`).
        Q, R: the stage weights (default the paper's).

    Returns (check, "") with check = {from_time (s), checked, violations (ticks with
    V⁺ − V + ℓ > 1e-6·V + 1e-9), max_excess, min_decrease_ratio: the smallest
    (V − V⁺)/ℓ (≥ 1: the exact decrease everywhere; 0.95: V falls by at least 95 % of ℓ)},
    or (None, why it is not meaningful).
    """
    if task.follows_path:
        return None, "the target moves (a path)"
    if not task.nominal:
        return None, f"not a nominal flight ({' and '.join(task.departures)})"
    Q0, R0 = default_weights()
    Q = Q0 if Q is None else np.asarray(Q)
    R = R0 if R is None else np.asarray(R)
    first = _settled_from(result.x_ref, result.u_ref)
    V = np.asarray(result.cost, float)[first:]
    ell = stage_costs(result.state, result.u, result.x_ref, result.u_ref, Q, R)[first:]
    finite = np.isfinite(V)
    if not np.any(finite):
        return None, "no finite optimal cost after the target settled"
    floor = LYAPUNOV_ROUNDOFF * float(np.max(V[finite]))
    pairs = finite[:-1] & finite[1:] & (V[:-1] > floor) & (V[1:] > floor) & (ell[:-1] > 0)
    if not np.any(pairs):
        return None, "no pair of ticks above round-off after the target settled"
    check = {"from_time": float(result.t[first])}
    check.update(_excess(V, ell, pairs, rel_tol=_REL_TOL, abs_tol=_ABS_TOL))
    check["min_decrease_ratio"] = float(((V[:-1] - V[1:]) / ell[:-1])[pairs].min())
    return check, ""

"""A verdict on every flight: "ok", "degraded" or "failed", with the reasons.

``judge(result)`` reads a SimulationResult (its arrays, its scenario and the
metrics of ``metrics.summarize``) and answers three questions:

* **failed**: the flight cannot be trusted at all. The simulation was stopped by
  the watchdog of ``closed_loop.simulate_loop`` (a stalled integrator, a non-finite or
  runaway state, a tumble; code as the watchdog gives it), the state became
  non-finite, the vehicle tumbled (|φ| or |θ| reached ``TUMBLE_ANGLE``), or it
  ``diverged``: it ended farther from its reference than the whole task spans.
* **degraded**: the flight is sound but missed what it was asked to do: it ended
  more than ``TARGET_TOLERANCE`` from a fixed target (``target_not_reached``; or
  ``no_progress`` when it got no closer than it started), or more than
  ``PATH_END_TOLERANCE`` from a path's end (``path_end_not_reached``), it left the
  angle or input bounds (``left_angle_bounds``, ``left_input_bounds``), or the
  fallback law flew more than ``FALLBACK_SHARE_LIMIT`` of its ticks
  (``fallback_share``).
* **ok**: none of the above.

"Where it should be" is the position the controller is designed to reach: with
the paper's output-disturbance model, offset-free control brings the *measured*
output to y_ref, so the true position settles at y_ref − d (d: the sensor's
offset, logged); with the force model or no observer it is y_ref itself.

Counts that are expected by design are returned as notes, not reasons: e.g. with
a terminal set at small N the set is out of reach from the start, the first
solves are infeasible and the clipped-LQR fallback flies them (README, Known
limits). The closed-loop Lyapunov decrease V*(x⁺) − V*(x) ≤ −ℓ(x, u) is reported
(``lyapunov``) only where it means something: a fixed target, after the target
has settled, in a nominal flight (no offset, wind, noise or plant error); on the
nonlinear plant it holds only approximately, so its margin is given as the
smallest ratio (V*(x) − V*(x⁺))/ℓ (1 = the exact decrease), not as an alarm.

Every threshold is a named constant below; none is tuned per flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.control.weights import default_weights
from drake_quad.model.dynamics import PITCH, POSITION, ROLL

__all__ = [
    "ANGLE_TOLERANCE",
    "DIVERGENCE_MIN_SCALE",
    "DIVERGENCE_RATIO",
    "FALLBACK_SHARE_LIMIT",
    "INPUT_TOLERANCE",
    "LYAPUNOV_ROUNDOFF",
    "MIN_PROGRESS",
    "PATH_END_TOLERANCE",
    "SETTLE_WINDOW",
    "TARGET_TOLERANCE",
    "TUMBLE_ANGLE",
    "VERDICTS",
    "Reason",
    "Verdict",
    "judge",
    "lyapunov_check",
    "reason_codes",
]

VERDICTS = ("ok", "degraded", "failed")

# -- thresholds (SI units) -------------------------------------------------------------------
SETTLE_WINDOW = 1.0
"""s: "where the flight ended" is judged over its last second (the worst tick in it),
so that one lucky tick of an oscillation does not count as arrival."""

TARGET_TOLERANCE = 0.05
"""m: a fixed target counts as reached when the position stays within 5 cm of where it
should be over the last ``SETTLE_WINDOW``. Looser than the 1 cm of the settling-time
metric on purpose: the verdict asks "did it get there", the metric "how precisely"."""

PATH_END_TOLERANCE = 0.1
"""m: a path's end counts as reached within 10 cm (the criterion of the path study in
results/REPORT.md, claim 6)."""

MIN_PROGRESS = 0.1
"""A fixed-target flight that ends no closer than 90 % of its initial distance made no
progress (e.g. N = 1 without terminal cost, which never moves)."""

DIVERGENCE_RATIO = 1.0
DIVERGENCE_MIN_SCALE = 1.0
"""A flight diverged when it ends farther from where it should be than
DIVERGENCE_RATIO × the task's scale: the largest distance between the start and any
point of the reference, but at least DIVERGENCE_MIN_SCALE (m), so that a hover task
(scale 0) is not failed for a few centimetres."""

ANGLE_TOLERANCE = 0.1 * math.pi / 9
"""rad (2°, 10 % of the paper's ±20° bound): the MPC bounds φ and θ on its linear
prediction (and a fallback input not at all), so the nonlinear plant may overshoot an
active bound by a little (0.6° in the horizon study at N = 8): that is a note; beyond
10 % of the bound the flight has left its envelope."""

INPUT_TOLERANCE = 1e-6
"""Largest admissible violation of the input set by an applied input (units of the
violated row, N or N·m): the MPC projects every input, the unconstrained LQR does not."""

FALLBACK_SHARE_LIMIT = 0.15
"""Share of ticks: a fallback is a safety net for a few ticks; a flight that spends more
than 15 % of its ticks on it is flown by the fallback law, not by the MPC."""

TUMBLE_ANGLE = math.pi / 2
"""rad: |φ| or |θ| at 90° means the vehicle is on its side (and the ZYX Euler-angle
state is singular at θ = ±90°): control is lost."""

LYAPUNOV_ROUNDOFF = 1e-9
"""Ticks whose optimal cost is below this share of the flight's largest cost are
round-off, not evidence, and are left out of the Lyapunov check."""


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
        """The entries that ``summarize`` adds to a flight's metrics (JSON-ready):
        verdict, reasons and notes (lists of {code, severity, text}), lyapunov."""
        return {
            "verdict": self.verdict,
            "reasons": [r.as_dict() for r in self.reasons],
            "notes": [r.as_dict() for r in self.notes],
            "lyapunov": self.lyapunov if self.lyapunov is not None else {"skipped": self.lyapunov_skipped},
        }

    def line(self) -> str:
        """One line for a terminal: "verdict: ok" or "verdict: failed (diverged: ...; ...)"."""
        if not self.reasons:
            return f"verdict: {self.verdict}"
        return f"verdict: {self.verdict} ({'; '.join(f'{r.code}: {r.text}' for r in self.reasons)})"


def reason_codes(metrics: dict) -> list[str]:
    """The reason codes of a flight's metrics (as written by ``summarize``), in order."""
    return [r["code"] if isinstance(r, dict) else str(r) for r in metrics.get("reasons", [])]


# -- what the flight was asked to do ---------------------------------------------------------

@dataclass(frozen=True)
class _Task:
    is_path: bool
    output_model: bool
    nominal: bool
    why_not_nominal: str
    terminal_set: bool
    controller: str


def _task(result) -> _Task:
    """The parts of the scenario the verdict needs, from a Scenario or its dict (or
    defaults when the result carries none)."""
    from drake_quad.simulation.scenario import Scenario
    sc = result.scenario
    if sc is None:
        sc = Scenario()
    elif not isinstance(sc, Scenario):
        sc = Scenario.from_dict(sc)
    sc = sc.resolved()
    dist, errors = sc.disturbance, sc.plant_errors
    why = []
    if any(dist.output_offset):
        why.append("a measurement offset")
    if any(dist.wind_force):
        why.append("wind")
    if sc.noise_std > 0:
        why.append("measurement noise")
    if errors.mass_scale != 1.0 or errors.inertia_scale != 1.0:
        why.append("plant errors")
    if sc.controller.mpc.fault_injection_period:
        why.append("injected solver faults")
    return _Task(is_path=sc.path is not None, output_model=dist.model == "output", nominal=not why,
                 why_not_nominal=" and ".join(why), terminal_set=sc.controller.mpc.has_terminal_set,
                 controller=sc.controller.kind)


def _goal(result, task: _Task) -> np.ndarray:
    """Where the position should be at each tick (T×3), m (see the module docstring)."""
    goal = np.asarray(result.y_ref, float)
    if task.output_model:
        goal = goal - np.asarray(result.d, float)
    return goal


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


def _arrival(result, task: _Task) -> list[Reason]:
    position = np.asarray(result.state, float)[:, POSITION]
    goal = _goal(result, task)
    err = np.linalg.norm(position - goal, axis=1)
    end = float(np.max(err[_last_window(result.t)]))
    start = float(err[0])
    scale = max(float(np.max(np.linalg.norm(goal - position[0], axis=1))), DIVERGENCE_MIN_SCALE)
    if end > DIVERGENCE_RATIO * scale:
        return [Reason("diverged", "failed", f"ended {end:.3g} m from where it should be, farther than the task "
                       f"spans ({scale:.3g} m; it started {start:.3g} m away)")]
    if not task.is_path:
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


def _fallbacks(result, task: _Task) -> tuple[list[Reason], list[Reason]]:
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


def lyapunov_check(result, *, Q=None, R=None) -> tuple[dict | None, str]:
    """The closed-loop decrease V*(x_{k+1}) − V*(x_k) ≤ −ℓ(x_k, u_k) where it is meaningful.

    Meaningful: a fixed target, a nominal flight (no offset, wind, noise, plant error
    or injected fault), and only over the ticks after the target (x_ref, u_ref) stopped
    moving, both costs finite and above round-off (``LYAPUNOV_ROUNDOFF``).

    Returns (check, "") with check = {from_time (s), checked, violations (ticks with
    V⁺ − V + ℓ > 1e-6·V + 1e-9), max_excess, min_decrease_ratio: the smallest
    (V − V⁺)/ℓ (≥ 1: the exact decrease everywhere; 0.95: V falls by at least 95 % of ℓ)},
    or (None, why it is not meaningful).
    """
    from drake_quad.evaluation.metrics import stage_costs
    task = _task(result)
    if task.is_path:
        return None, "the target moves (a path)"
    if not task.nominal:
        return None, f"not a nominal flight ({task.why_not_nominal})"
    Q0, R0 = default_weights()
    Q = Q0 if Q is None else np.asarray(Q)
    R = R0 if R is None else np.asarray(R)
    ref = np.hstack([np.asarray(result.x_ref, float), np.asarray(result.u_ref, float)])
    changed = np.flatnonzero(np.any(np.abs(np.diff(ref, axis=0)) > 1e-12 * (1.0 + np.abs(ref[1:])), axis=1))
    first = int(changed[-1]) + 1 if len(changed) else 0
    V = np.asarray(result.cost, float)[first:]
    ell = stage_costs(result.state, result.u, result.x_ref, result.u_ref, Q, R)[first:]
    finite = np.isfinite(V)
    if not np.any(finite):
        return None, "no finite optimal cost after the target settled"
    floor = LYAPUNOV_ROUNDOFF * float(np.max(V[finite]))
    ok = finite[:-1] & finite[1:] & (V[:-1] > floor) & (V[1:] > floor) & (ell[:-1] > 0)
    if not np.any(ok):
        return None, "no pair of ticks above round-off after the target settled"
    excess = (V[1:] - V[:-1] + ell[:-1])[ok]
    ratio = ((V[:-1] - V[1:]) / ell[:-1])[ok]
    tol = 1e-6 * np.abs(V[:-1][ok]) + 1e-9
    return {"from_time": float(result.t[first]), "checked": int(ok.sum()), "violations": int(np.sum(excess > tol)),
            "max_excess": float(excess.max()), "min_decrease_ratio": float(ratio.min())}, ""


def judge(result, *, metrics: dict | None = None, stop: dict | None = None, Q=None, R=None) -> Verdict:
    """The verdict on one flight (see the module docstring for every rule).

    Args:
        result: a SimulationResult (its ``scenario`` says what was asked; None is
            taken as the default Scenario).
        metrics: the flight's standard metrics (``metrics.summarize``; default
            ``result.metrics``): max_angle_violation and max_input_violation are read.
        stop: the watchdog's record if ``closed_loop.simulate_loop`` stopped the flight early
            ({"code", "text", "time"}; default ``result.metrics.get("watchdog")``).
        Q, R: the stage weights for the Lyapunov check (default the paper's).
    """
    metrics = result.metrics if metrics is None else metrics
    if len(result.t) == 0:
        return Verdict("failed", (Reason("no_ticks", "failed", "the flight has no ticks"),))
    task = _task(result)
    reasons = _watchdog(result, stop)
    if not reasons:
        reasons = _finite_and_attitude(result)
    notes = []
    if not any(r.code == "non_finite_state" for r in reasons):
        bound_reasons, notes = _bounds(metrics)
        reasons += _arrival(result, task) + bound_reasons
    fallback_reasons, fallback_notes = _fallbacks(result, task)
    reasons += fallback_reasons
    notes += fallback_notes
    # One stopping reason is enough: a stopped or tumbled flight has not arrived either.
    if reasons and reasons[0].severity == "failed":
        reasons = [r for r in reasons if r.code not in ("target_not_reached", "no_progress", "path_end_not_reached")]
    lyapunov, skipped = lyapunov_check(result, Q=Q, R=R)
    if any(r.severity == "failed" for r in reasons):
        verdict = "failed"
    elif reasons:
        verdict = "degraded"
    else:
        verdict = "ok"
    order = {"failed": 0, "degraded": 1}
    reasons = sorted(reasons, key=lambda r: order[r.severity])
    return Verdict(verdict, tuple(reasons), tuple(notes), lyapunov, skipped)

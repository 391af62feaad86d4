"""Beyond the paper: tracking a trajectory without lag (issue 12, items 7 and 8).

The paper's three paths (Lissajous, helix, zigzag), the 12 m × 4 m figure-eight and the
radius-3 m circle, each as a minimum-snap trajectory (``profile: min_snap``) at three
speeds, flown by the MPC on the nonlinear plant (dt = 0.1 s, N = 10, terminal cost,
DAQP on the condensed QP, the exact ZOH model) in four modes:

* ``target``: the paper's hover target from y_ref(t) (eq. (8));
* ``preview``: a hover target per stage from y_ref(t + k·dt);
* ``feedforward, hover model``: the flat full-state reference per stage
  (``TrackingReference``), predicted with the hover model;
* ``feedforward, along the reference``: the same, predicted with the plant linearized
  by Drake at every stage's flat reference (``controller.model: along_reference``);

under two conditions: ``nominal`` (nothing disturbs the flight; no observer) and
``wind + mass``: a constant wind [0.5, −0.3, 0] N and a plant 10 % heavier than the
controller's model, with the force observer (``disturbance.model: input``, L = 0.1); the
feed-forward along the reference also flies wind + mass with the force observer's thrust
offset (``disturbance.thrust_offset``: a horizontal world force and a thrust offset
estimated). With the hover model a thrust offset is a vertical force (B·e_u1 ∥ B_force·e_z at
hover), so it changes nothing there (measured once on the twelve feasible path-speeds: the
same numbers to 1.3e-13 m), and it is not flown with it.

Speeds (v_max, a_max, max_tilt), one a_max per speed:

* 1 m/s: a_max = 1 m/s² (the paper's), max_tilt = π/9 (the paper's);
* 2 m/s: a_max = 3 m/s², max_tilt = π/9: |a| ≤ 3 m/s² needs at most asin(3/g) = 0.31 rad
  of tilt whatever its direction, so the tilt limit cannot be broken;
* 5 m/s: a_max = 9 m/s², max_tilt = 0.8 rad: the circle needs v²/r = 8.3 m/s² to reach
  5 m/s (it reaches 4.9); horizontally 9 m/s² needs 0.74 rad of tilt, but with vertical
  acceleration or fast rotations a reference can need more: those references are
  infeasible, and the feasibility checker's message is reported in their place (the
  feed-forward modes cannot fly them; target and preview, which have no reference to
  check, still fly).

Every reference's extremes (duration, peak speed, acceleration, tilt) are reported, and
at 5 m/s also which paths a smaller a_max (7, 8 m/s²) would have made feasible.

Each flight lasts the reference's duration + 2 s (it starts in hover at the first
point). Per flight, over the window from 2 s to the reference's end ("moving"):
time-aligned RMSE and max of ‖p(t) − y_ref(t)‖; the RMSE over the window's second half
("late", after the observer's transient); the lag (the time shift τ of the reference
that minimises the RMS of p(t) − y_ref(t − τ), searched in [−1, 5] s to 1 ms); the
contour error (distance to the reference's curve, whatever the time); median and p95
of the controller's solve time per tick; the flight's verdict (``metrics["verdict"]``).

Two side tables:

* Euler: the feed-forward modes on the figure-eight with ``discretization: euler``. The
  plant's true one-step map under a held input is the ZOH flow, not an Euler step, so a
  model along the reference that is Euler-discretised mispredicts by O(dt²) per step
  exactly where the reference is tilted and turning.
* The hard case: the circle at 5 m/s along the reference with the force model, split
  into wind only, mass only and both, at observer gains L = 0.1 (the default), 0.3 and 1.
  A mass error on a tilted, turning vehicle is a force −(1 − 1/1.1)·u1·R·e3 that turns
  with the thrust (once per lap), while the observer models a constant world-frame force;
  a larger gain follows it more closely, a heavier position weight in Q (1 and 10 instead
  of 0.1, the other nine entries unchanged) makes the loop stiffer against what is left.
  These are studied parameters, shown beside the headline, not instead of it.

Issue 12's targets (reported met or missed with the number): figure-eight at 1 m/s
≤ 1 cm RMSE, at 2 m/s ≤ 2 cm (the feed-forward along the reference, nominal); the circle
at 5 m/s with wind and mass error, along the reference with the force model, ≤ 3 cm;
median solve ≤ 1 ms per tick in every flight.

    python -m drake_quad_experiments.tracking [--out results] [--smoke] [--workers N]
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.weights import DEFAULT_Q_WEIGHT
from drake_quad.evaluation.path_metrics import contour_error
from drake_quad.model.params import QuadrotorParams
from drake_quad.reference.feasibility import ReferenceInfeasibleError, check_reference, reference_extremes
from drake_quad.reference.min_snap import peak_speed_and_acceleration
from drake_quad.reference.paths import path_from_spec
from drake_quad.simulation.closed_loop import build_closed_loop, simulate_loop
from drake_quad.simulation.flight_setup import build_trajectory, controller_model
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_tasks, study_main

NAME = "tracking"
PATHS = ("lissajous", "helix", "zigzag", "figure_eight", "circle")
# v_max (m/s) → (a_max m/s², max_tilt rad); see the module docstring for why.
SPEEDS = {1.0: (1.0, math.pi / 9), 2.0: (3.0, math.pi / 9), 5.0: (9.0, 0.8)}
ALTERNATIVE_A_MAX = {5.0: (7.0, 8.0)}  # feasibility only: which paths a smaller a_max would admit
# mode → (controller.tracking, controller.model, label)
MODES = {
    "target": ("target", "hover", "target (paper)"),
    "preview": ("preview", "hover", "preview"),
    "feedforward_hover": ("feedforward", "hover", "feedforward, hover model"),
    "feedforward_along": ("feedforward", "along_reference", "feedforward, along the reference"),
}
FEEDFORWARD = ("feedforward_hover", "feedforward_along")
WIND = (0.5, -0.3, 0.0)  # N, world frame
MASS_SCALE = 1.1  # true mass / the controller's
# condition → (wind N, mass scale, disturbance.model, label)
CONDITIONS = {
    "nominal": ((0.0, 0.0, 0.0), 1.0, "none", "nominal"),
    "wind_mass": (WIND, MASS_SCALE, "input", "wind + 10 % mass, force model"),
}
# the hard case's split (circle at 5 m/s, along the reference, force model)
SPLIT = {
    "wind": (WIND, 1.0, "input", "wind only"),
    "mass": ((0.0, 0.0, 0.0), MASS_SCALE, "input", "+10 % mass only"),
    "wind_mass": CONDITIONS["wind_mass"],
}
# wind + mass with the force observer's thrust offset (disturbance.thrust_offset: it estimates
# a horizontal world force and a thrust offset): flown along the reference only (see the docstring)
THRUST = "wind_mass_thrust"
ALL_CONDITIONS = {**CONDITIONS, **SPLIT,
                  THRUST: (WIND, MASS_SCALE, "input", "wind + 10 % mass, force model with thrust offset")}
OBSERVER_GAINS = (0.1, 0.3, 1.0)
DEFAULT_GAIN = 0.1
DEFAULT_Q = DEFAULT_Q_WEIGHT  # the default state weight (every diagonal entry of Q)
POSITION_WEIGHTS = (1.0, 10.0)  # Q's position entries studied in the hard case (the other nine stay 0.1)
HARD_CASE = ("circle", 5.0)

DT, HORIZON, TERMINAL = 0.1, 10, "cost"
DISCRETIZATION = "zoh"
SETTLE = 2.0  # s flown after the reference's end
WINDOW_START = 2.0  # s: errors are measured from here to the reference's end
LAG_RANGE = (-1.0, 5.0)  # s, the shifts searched; a lag at an end means "at least"
LAG_COARSE, LAG_FINE = 0.05, 0.001  # s
CONTOUR_FINE = 0.001  # s between the samples of the reference's curve that contour errors are measured to
TARGET_CM = {("figure_eight", 1.0): 1.0, ("figure_eight", 2.0): 2.0}  # issue 12, nominal, along the reference
HARD_TARGET_CM = 3.0
SOLVE_TARGET_MS = 1.0
NO_LAG = DT  # s: "without lag" = |lag| ≤ one control period
ALONG_GAIN = 2.0  # "along the reference pays off" = at least 2× lower RMSE than the hover model

SMOKE_PATHS = ("figure_eight", "lissajous")
SMOKE_SPEEDS = (5.0,)
SMOKE_DURATION = 2.5  # s, every smoke flight (cut)
SMOKE_EULER_CONDITIONS = ("nominal",)
# (condition, observer gain, Q's position weight) of the hard case's flights
HARD_CASE_RUNS = ([(c, g, DEFAULT_Q) for c in (*SPLIT, THRUST) for g in OBSERVER_GAINS]
                  + [("wind_mass", g, q) for q in POSITION_WEIGHTS for g in OBSERVER_GAINS]
                  + [("nominal", DEFAULT_GAIN, q) for q in POSITION_WEIGHTS])
SMOKE_HARD_CASE_RUNS = [("mass", 1.0, DEFAULT_Q), (THRUST, 0.3, DEFAULT_Q), ("wind_mass", 1.0, 10.0)]


# ----------------------------------------------------------------------------
# Cases
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One flight of the study: what it is, and the Scenario that flies it."""

    group: str  # "main", "euler" or "hard_case"
    path: str
    speed: float  # v_max, m/s
    mode: str
    condition: str
    observer_gain: float
    discretization: str
    q_position: float  # Q's position entries (the other nine: DEFAULT_Q)
    scenario: Scenario
    replay: bool = False  # return the whole result (with the plan) for the replay

    @property
    def key(self) -> tuple:
        return (self.group, self.path, self.speed, self.mode, self.condition, self.observer_gain,
                self.discretization, self.q_position)


def path_spec(shape: str, speed: float, a_max: float | None = None) -> PathSpec:
    return PathSpec(shape=shape, profile="min_snap", v_max=speed, a_max=SPEEDS[speed][0] if a_max is None else a_max)


def scenario_for(shape: str, speed: float, mode: str, condition: str, *, observer_gain: float = DEFAULT_GAIN,
                 discretization: str = DISCRETIZATION, q_position: float = DEFAULT_Q,
                 duration: float | None = None) -> Scenario:
    """The flight (duration: the reference's + SETTLE unless given)."""
    a_max, max_tilt = SPEEDS[speed]
    tracking, model, _ = MODES[mode]
    wind, mass, disturbance_model, _ = ALL_CONDITIONS[condition]
    path = path_spec(shape, speed)
    if duration is None:
        duration = build_trajectory(Scenario(path=path)).end_time + SETTLE
    q_weight = DEFAULT_Q if q_position == DEFAULT_Q else (q_position,) * 3 + (DEFAULT_Q,) * 9
    return Scenario(plant="nonlinear", dt=DT, duration=duration, discretization=discretization, path=path,
                    controller=ControllerSpec(tracking=tracking, model=model, max_tilt=max_tilt,
                                              mpc=MpcConfig(horizon=HORIZON, terminal=TERMINAL, Q=q_weight)),
                    disturbance=DisturbanceSpec(wind_force=wind, model=disturbance_model,
                                                thrust_offset=condition == THRUST),
                    plant_errors=PlantErrors(mass_scale=mass), observer_gain=observer_gain, noise_std=0.0)


def cases(references: dict, *, smoke: bool) -> list[Case]:
    """Every flight, in order. ``references[(path, speed)]`` is that reference's row of
    ``feasibility``: its "end_time" sets the flight's duration (+ SETTLE; SMOKE_DURATION
    in smoke mode), and a reference that is not "feasible" is not flown by the
    feed-forward modes (it is reported with the checker's message)."""
    paths, speeds = (SMOKE_PATHS, SMOKE_SPEEDS) if smoke else (PATHS, tuple(SPEEDS))
    out = []

    def add(group, shape, speed, mode, condition, gain=DEFAULT_GAIN, discretization=DISCRETIZATION, q=DEFAULT_Q,
            replay=False):
        reference = references[(shape, speed)]
        if mode in FEEDFORWARD and not reference["feasible"]:
            return
        duration = SMOKE_DURATION if smoke else reference["end_time"] + SETTLE
        s = scenario_for(shape, speed, mode, condition, observer_gain=gain, discretization=discretization,
                         q_position=q, duration=duration)
        out.append(Case(group, shape, speed, mode, condition, gain, discretization, q, s, replay))

    hard_path, hard_speed = (SMOKE_PATHS[0], SMOKE_SPEEDS[0]) if smoke else HARD_CASE
    for shape in paths:
        for speed in speeds:
            for mode in MODES:
                for condition in CONDITIONS:
                    add("main", shape, speed, mode, condition,
                        replay=(shape, speed, mode, condition) == (hard_path, hard_speed, "feedforward_along",
                                                                   "wind_mass"))
            add("main", shape, speed, "feedforward_along", THRUST)
    euler_path = "figure_eight"
    for speed in speeds:
        for mode in FEEDFORWARD:
            for condition in SMOKE_EULER_CONDITIONS if smoke else CONDITIONS:
                add("euler", euler_path, speed, mode, condition, discretization="euler")
    for condition, gain, q in SMOKE_HARD_CASE_RUNS if smoke else HARD_CASE_RUNS:
        add("hard_case", hard_path, hard_speed, "feedforward_along", condition, gain=gain, q=q)
    return out


# ----------------------------------------------------------------------------
# Feasibility of the references
# ----------------------------------------------------------------------------


def feasibility(args: tuple[str, float, float]) -> dict:
    """The min-snap reference of (path, v_max, a_max) at the speed's max_tilt: its
    duration and extremes, and the feasibility checker's verdict (message if not)."""
    shape, speed, a_max = args
    params = QuadrotorParams()
    spec = path_spec(shape, speed, a_max)
    max_tilt = SPEEDS[speed][1]
    scenario = Scenario(path=spec, dt=DT, discretization=DISCRETIZATION,
                        controller=ControllerSpec(tracking="feedforward", max_tilt=max_tilt,
                                                  mpc=MpcConfig(horizon=HORIZON, terminal=TERMINAL)))
    trajectory = build_trajectory(scenario)
    model = controller_model(scenario, params)
    v_peak, a_peak = peak_speed_and_acceleration(trajectory.position_trajectory)
    row = {"path": shape, "v_max": speed, "a_max": a_max, "max_tilt": max_tilt, "duration": trajectory.duration,
           "end_time": trajectory.end_time,
           "waypoints": int(len(trajectory.waypoints)), "peak_speed": v_peak, "peak_acceleration": a_peak}
    try:
        extremes = check_reference(trajectory, params, max_tilt=max_tilt, u_lower=model.u_lower,
                                   u_upper=model.u_upper)
        row.update(feasible=True, message="")
    except ReferenceInfeasibleError as e:
        extremes = reference_extremes(trajectory, params)
        row.update(feasible=False, message=str(e))
    row.update(peak_tilt=extremes.max_tilt, peak_tilt_time=extremes.max_tilt_time,
               thrust_max=extremes.u_max[0], rotor_speed_squared_min=extremes.rotor_speed_squared_min)
    return row


# ----------------------------------------------------------------------------
# Metrics of one flight
# ----------------------------------------------------------------------------


def window(t, trajectory, flight_end: float) -> np.ndarray:
    """The ticks from WINDOW_START to the reference's end (or the flight's, if shorter)."""
    return (t >= WINDOW_START - 1e-9) & (t <= min(trajectory.end_time, flight_end) + 1e-9)


def lag(trajectory, t, position) -> tuple[float, float, bool]:
    """(τ, RMS of p(t) − y_ref(t − τ) at τ, τ at an end of LAG_RANGE): the shift of the
    reference that best explains the flown positions, s (positive: the vehicle is late)."""
    def rms(taus):
        ref = trajectory.position(t[None, :] - taus[:, None])  # (τ, T, 3)
        return np.sqrt(np.mean(np.sum((position[None] - ref) ** 2, axis=2), axis=1))

    lo, hi = LAG_RANGE
    coarse = np.arange(lo, hi + 1e-9, LAG_COARSE)
    k = int(np.argmin(rms(coarse)))
    fine = np.clip(np.arange(coarse[k] - LAG_COARSE, coarse[k] + LAG_COARSE + 1e-9, LAG_FINE), lo, hi)
    values = rms(fine)
    j = int(np.argmin(values))
    tau = float(fine[j])
    return tau, float(values[j]), bool(tau <= lo + 1e-9 or tau >= hi - 1e-9)


def contour_errors(trajectory, position, t=None) -> np.ndarray:
    """Distance (m) from each flown point to the reference's curve, whatever the time:
    to the curve sampled every CONTOUR_FINE s (``path_metrics.contour_error``; chords at
    most 5 mm long at 5 m/s, whose sagitta on these curves is below 1e-6 m). With the
    flown points' times t (s), never more than the time-aligned error ‖p(t) − y_ref(t)‖.
    """
    position = np.asarray(position, dtype=float)
    fine_t = np.append(np.arange(trajectory.start_time, trajectory.end_time, CONTOUR_FINE), trajectory.end_time)
    out = contour_error(position, trajectory.position(fine_t))
    if t is not None:
        out = np.minimum(out, np.linalg.norm(position - trajectory.position(np.asarray(t)), axis=1))
    return out


def flight_numbers(case: Case, result, trajectory) -> dict:
    t, p = result.t, result.position
    ref = trajectory.position(t)
    error = np.linalg.norm(p - ref, axis=1)
    moving = window(t, trajectory, t[-1])
    e = error[moving]
    late = moving & (t >= 0.5 * (WINDOW_START + min(trajectory.end_time, t[-1])))
    tau, tau_rms, at_bound = lag(trajectory, t[moving], p[moving])
    contour = contour_errors(trajectory, p[moving], t[moving])
    m = result.metrics
    solve = np.asarray(result.solve_time)
    d_hat = np.asarray(result.d_hat)[late]
    d_mean = d_hat.mean(axis=0)
    return {
        "group": case.group, "path": case.path, "speed": case.speed, "mode": case.mode,
        "condition": case.condition, "observer_gain": case.observer_gain, "discretization": case.discretization,
        "q_position": case.q_position,
        "a_max": case.scenario.path.a_max, "max_tilt": case.scenario.controller.max_tilt,
        "duration": float(t[-1]), "reference_end_time": trajectory.end_time,
        "window": [float(t[moving][0]), float(t[moving][-1])], "window_ticks": int(moving.sum()),
        "rmse": float(np.sqrt(np.mean(e**2))), "max_error": float(e.max()),
        "late_rmse": float(np.sqrt(np.mean(error[late] ** 2))),
        "lag": tau, "lag_rmse": tau_rms, "lag_at_bound": at_bound,
        "contour_rmse": float(np.sqrt(np.mean(contour**2))), "contour_max": float(contour.max()),
        "final_error": float(error[-1]),
        # the force estimate over the late window (N): its mean, and how far its horizontal
        # part swings about that mean (mean distance): a constant force does not swing
        "d_hat_late_mean": [float(x) for x in d_mean],
        "d_hat_late_swing": float(np.mean(np.linalg.norm(d_hat[:, :2] - d_mean[:2], axis=1))),
        "solve_time_median": float(np.median(solve)), "solve_time_p95": float(np.percentile(solve, 95)),
        "solve_time_max": float(solve.max()),
        "verdict": m["verdict"], "reasons": [r["code"] for r in m.get("reasons", [])],
        "fallback_count": int(m["fallback_count"]), "solver_failures": int(m["solver_failures"]),
        "max_angle_violation": float(m["max_angle_violation"]),
        "num_ticks": int(m["num_ticks"]),
    }


def fly(case: Case) -> dict:
    """Fly one case (in a worker) and return its numbers, the series the figures draw,
    and, for the replay case, the whole result."""
    start = time.perf_counter()
    loop = build_closed_loop(case.scenario, log_plan=case.replay)
    result = simulate_loop(loop)
    numbers = flight_numbers(case, result, loop.trajectory)
    numbers["wall_seconds"] = time.perf_counter() - start
    series = {"t": result.t, "error": np.linalg.norm(result.position - loop.trajectory.position(result.t), axis=1),
              "position": result.position}
    return {"numbers": numbers, "series": series, "result": result if case.replay else None}


# ----------------------------------------------------------------------------
# The study
# ----------------------------------------------------------------------------


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    start = time.perf_counter()
    paths, speeds = (SMOKE_PATHS, SMOKE_SPEEDS) if smoke else (PATHS, tuple(SPEEDS))
    checks = [(p, s, SPEEDS[s][0]) for p in paths for s in speeds]
    if not smoke:
        checks += [(p, s, a) for s, alternatives in ALTERNATIVE_A_MAX.items() for a in alternatives for p in paths]
    references = run_tasks(feasibility, checks, executor=executor, label="tracking references")
    chosen = {(r["path"], r["v_max"]): r for r in references if r["a_max"] == SPEEDS[r["v_max"]][0]}
    todo = cases(chosen, smoke=smoke)
    flights = run_tasks(fly, todo, executor=executor, label="tracking flights")
    rows = [f["numbers"] for f in flights]
    numbers = {
        "paths": list(paths), "speeds": {f"{s:g}": {"v_max": s, "a_max": SPEEDS[s][0], "max_tilt": SPEEDS[s][1]}
                                         for s in speeds},
        "modes": {k: v[2] for k, v in MODES.items()}, "conditions": {k: v[3] for k, v in ALL_CONDITIONS.items()},
        "settings": {"dt": DT, "horizon": HORIZON, "terminal": TERMINAL, "discretization": DISCRETIZATION,
                     "solver": "auto (DAQP, condensed QP)", "plant": "nonlinear", "wind": WIND,
                     "mass_scale": MASS_SCALE, "observer_gain": DEFAULT_GAIN, "settle": SETTLE,
                     "window_start": WINDOW_START, "lag_range": LAG_RANGE, "smoke_duration": SMOKE_DURATION
                     if smoke else None},
        "targets": {"figure_eight_cm": {f"{s:g}": v for (_, s), v in TARGET_CM.items()},
                    "hard_case_cm": HARD_TARGET_CM, "solve_median_ms": SOLVE_TARGET_MS},
        "references": references, "runs": rows, "flights": len(rows),
        "simulated_seconds": float(sum(r["duration"] for r in rows)),
    }
    numbers["summary"] = summary(numbers, smoke=smoke)
    numbers["report_tables"] = report_tables(numbers)
    figures(output, numbers, todo, flights)
    replay = next((f["result"] for f in flights if f["result"] is not None), None)
    if replay is not None:
        c = next(c for c in todo if c.replay)
        output.replay(replay, f"tracking_{c.path}_{c.speed:g}ms_along_reference_wind_mass.html",
                      reference_path=build_trajectory(c.scenario).sample(0.05)[1])
    numbers["wall_seconds"] = time.perf_counter() - start
    output.json(numbers)
    return StudyResult(NAME, numbers, claims=claims(numbers, smoke=smoke))


def _rows(numbers, **match) -> list[dict]:
    return [r for r in numbers["runs"] if all(r[k] == v for k, v in match.items())]


def _one(numbers, **match) -> dict | None:
    found = _rows(numbers, **match)
    return found[0] if found else None


def _main(numbers, path, speed, mode, condition) -> dict | None:
    return _one(numbers, group="main", path=path, speed=speed, mode=mode, condition=condition)


def _reference(numbers, path, speed) -> dict:
    return next(r for r in numbers["references"] if r["path"] == path and r["v_max"] == speed
                and r["a_max"] == SPEEDS[speed][0])


def summary(numbers: dict, *, smoke: bool) -> dict:
    """The numbers the claims, the README and the report read."""
    main = _rows(numbers, group="main")
    out = {"verdicts": {}, "solve": {}, "lag": {}}
    for mode in MODES:
        mine = [r for r in main if r["mode"] == mode]
        out["verdicts"][mode] = {v: sum(r["verdict"] == v for r in mine) for v in ("ok", "degraded", "failed")}
        if mine:
            worst = max(mine, key=lambda r: r["solve_time_median"])
            out["solve"][mode] = {"max_median": worst["solve_time_median"],
                                  "max_p95": max(r["solve_time_p95"] for r in mine),
                                  "worst": f"{worst['path']} {worst['speed']:g} m/s {worst['condition']}"}
            lags = [r["lag"] for r in mine]
            out["lag"][mode] = {"min": min(lags), "max": max(lags)}
    every = numbers["runs"]
    worst = max(every, key=lambda r: r["solve_time_median"])
    out["solve"]["all"] = {"max_median": worst["solve_time_median"], "max_p95": max(r["solve_time_p95"]
                                                                                    for r in every),
                           "worst": f"{worst['group']}: {worst['path']} {worst['speed']:g} m/s {worst['mode']} "
                                    f"{worst['condition']}"}
    out["infeasible"] = [{"path": r["path"], "v_max": r["v_max"], "a_max": r["a_max"], "message": r["message"]}
                         for r in numbers["references"] if not r["feasible"] and r["a_max"] == SPEEDS[r["v_max"]][0]]
    return out


# ----------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------


def _cm(x: float | None, digits: int = 2) -> str:
    if x is None:
        return "—"
    if not math.isfinite(x):
        return "∞"
    value = 100.0 * x
    return f"{value:.{digits}f}" if value >= 10 ** -digits else f"{value:.1e}"


def _sig(x: float | None) -> str:
    """m → cm with three significant digits."""
    if x is None:
        return "—"
    return "∞" if not math.isfinite(x) else f"{100.0 * x:.3g}"


def _lag(r: dict) -> str:
    text = f"{r['lag']:.2f}"
    return ("≥ " if r["lag"] > 0 else "≤ ") + text if r["lag_at_bound"] else text


def report_tables(numbers: dict) -> list[dict]:
    tables = [main_table(numbers), reference_table(numbers)]
    euler = euler_table(numbers)
    if euler["rows"]:
        tables.append(euler)
    hard = hard_case_table(numbers)
    if hard["rows"]:
        tables.append(hard)
    return tables


def main_table(numbers: dict) -> dict:
    rows = []
    for shape in numbers["paths"]:
        for speed in (s["v_max"] for s in numbers["speeds"].values()):
            ref = _reference(numbers, shape, speed)
            for condition in (*CONDITIONS, THRUST):
                present = [r for r in (_main(numbers, shape, speed, m, condition) for m in MODES) if r]
                if not present:
                    continue  # the thrust offset is flown by the feed-forward modes only
                cells = []
                for mode in MODES:
                    r = _main(numbers, shape, speed, mode, condition)
                    if r is None:
                        cells.append("infeasible" if mode in FEEDFORWARD and not ref["feasible"] else "—")
                    else:
                        cells.append(f"{_sig(r['rmse'])} / {_sig(r['max_error'])}")
                along = _main(numbers, shape, speed, "feedforward_along", condition)
                late = [_main(numbers, shape, speed, m, condition) for m in FEEDFORWARD]
                lags = " / ".join(_lag(r) for r in present)
                solve = max(r["solve_time_median"] for r in present)
                p95 = max(r["solve_time_p95"] for r in present)
                verdicts = "/".join(r["verdict"] for r in present)
                rows.append([shape, f"{speed:g} ({ref['peak_speed']:.2f})", ALL_CONDITIONS[condition][3], *cells,
                             " / ".join(_sig(r["late_rmse"]) if r else "—" for r in late),
                             _sig(along["contour_rmse"]) if along else "—", lags,
                             f"{1e3 * solve:.3f} / {1e3 * p95:.3f}", verdicts])
    return {
        "title": ("Tracking (beyond the paper): min-snap references, nonlinear plant, dt = 0.1 s, N = 10, terminal "
                  "cost, ZOH model, DAQP. Time-aligned RMSE / max error from 2 s to the reference's end, cm; late: "
                  "the RMSE over that window's second half (after the observer's transient); lag s and verdicts "
                  "in the order of the modes flown (target / preview / feedforward hover / feedforward along; the "
                  "thrust offset is flown along the reference only); solve ms per tick: the largest median / p95 "
                  "over the modes"),
        "columns": ["path", "v_max m/s (peak)", "condition", *(MODES[m][2] for m in MODES),
                    "late RMSE cm (ff hover / along)", "contour RMSE cm (along)", "lag s", "solve ms", "verdicts"],
        "rows": rows,
    }


def reference_table(numbers: dict) -> dict:
    rows = []
    for r in numbers["references"]:
        rows.append([r["path"], f"{r['v_max']:g}", f"{r['a_max']:g}", f"{r['max_tilt']:.3f}", f"{r['duration']:.1f}",
                     f"{r['peak_speed']:.2f}", f"{r['peak_acceleration']:.2f}", f"{r['peak_tilt']:.3f}",
                     "feasible" if r["feasible"] else r["message"]])
    return {"title": "Tracking: the min-snap references and the feasibility check (rows with another a_max at 5 m/s "
                     "only show which paths it would admit; they are not flown)",
            "columns": ["path", "v_max m/s", "a_max m/s²", "max_tilt rad", "duration s", "peak speed m/s",
                        "peak accel. m/s²", "peak tilt rad", "feasibility check"],
            "rows": rows}


def euler_table(numbers: dict) -> dict:
    rows = []
    for speed in (s["v_max"] for s in numbers["speeds"].values()):
        for condition in CONDITIONS:
            cells = []
            for mode in FEEDFORWARD:
                zoh = _main(numbers, "figure_eight", speed, mode, condition)
                euler = _one(numbers, group="euler", path="figure_eight", speed=speed, mode=mode,
                             condition=condition)
                cells += [_sig(euler["rmse"]) if euler else "—", _sig(zoh["rmse"]) if zoh else "—"]
            if any(c != "—" for c in cells):
                rows.append([f"{speed:g}", CONDITIONS[condition][3], *cells])
    return {"title": "Tracking: the discretization of the controller's model (figure-eight, feed-forward): RMSE cm",
            "columns": ["v_max m/s", "condition", "hover model, Euler", "hover model, ZOH",
                        "along the reference, Euler", "along the reference, ZOH"],
            "rows": rows}


def hard_case_table(numbers: dict) -> dict:
    rows = []
    for r in _rows(numbers, group="hard_case"):
        label = ALL_CONDITIONS[r["condition"]][3]
        gain = f"{r['observer_gain']:g}" if r["condition"] != "nominal" else "— (no observer)"
        rows.append([f"{r['path']} {r['speed']:g} m/s", label, gain, f"{r['q_position']:g}", _cm(r["rmse"]),
                     _cm(r["max_error"]), _cm(r["late_rmse"]),
                     f"{r['d_hat_late_swing']:.3f}" if r["condition"] != "nominal" else "—", r["verdict"]])
    return {"title": ("Tracking, the hard case: along the reference, force model; the disturbance split, the observer "
                      "gain L and Q's position weight (the other nine entries 0.1) as studied parameters, not the "
                      "headline (the main table's row is L = 0.1, weight 0.1). RMSE, max and RMSE over the window's "
                      "second half (late), cm; the horizontal swing of d̂ over the late window, N"),
            "columns": ["case", "disturbance", "L", "Q position", "RMSE cm", "max cm", "late RMSE cm",
                        "d̂ swing N", "verdict"],
            "rows": rows}


def readme_tables(numbers: dict) -> str:
    """The README's tables (markdown), from the study's numbers: RMSE per path, speed and
    mode (nominal; and the feed-forward modes under wind + mass, with the late RMSE; and
    along the reference with the thrust offset), and
    Euler vs ZOH on the figure-eight. tests/test_experiment_tracking.py checks that README.md
    carries exactly these for results/tracking/numbers.json."""
    lines = ["| path | v_max m/s (peak) | target | preview | feedforward, hover model | feedforward, along the "
             "reference | wind + mass: hover model (late) | wind + mass: along the reference (late) | wind + mass, "
             "thrust offset: along the reference (late) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for shape in numbers["paths"]:
        for speed in (s["v_max"] for s in numbers["speeds"].values()):
            ref = _reference(numbers, shape, speed)
            cells = []
            for mode in MODES:
                r = _main(numbers, shape, speed, mode, "nominal")
                cells.append(_sig(r["rmse"]) if r else "infeasible")
            for mode, condition in (*((m, "wind_mass") for m in FEEDFORWARD), ("feedforward_along", THRUST)):
                r = _main(numbers, shape, speed, mode, condition)
                cells.append(f"{_sig(r['rmse'])} ({_sig(r['late_rmse'])})" if r else "infeasible")
            lines.append(f"| {shape} | {speed:g} ({ref['peak_speed']:.2f}) | " + " | ".join(cells) + " |")
    lines += ["", "| figure-eight, nominal | hover model, Euler | hover model, ZOH | along the reference, Euler | "
              "along the reference, ZOH |", "|---|---|---|---|---|"]
    for speed in (s["v_max"] for s in numbers["speeds"].values()):
        cells = []
        for mode in FEEDFORWARD:
            for group in ("euler", "main"):
                r = _one(numbers, group=group, path="figure_eight", speed=speed, mode=mode, condition="nominal")
                cells.append(_sig(r["rmse"]) if r else "—")
        lines.append(f"| {speed:g} m/s | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------
# Figures
# ----------------------------------------------------------------------------

_COLORS = {"target": "tab:red", "preview": "tab:orange", "feedforward_hover": "tab:blue",
           "feedforward_along": "tab:green"}
_STYLES = {"nominal": "-", "wind_mass": "--", "wind": ":", "mass": "-.", THRUST: (0, (8, 2, 1, 2, 1, 2))}


def figures(output: StudyOutput, numbers: dict, todo: list[Case], flights: list[dict]) -> None:
    by = {c.key: f for c, f in zip(todo, flights)}
    for s in numbers["speeds"].values():
        _error_figure(output, numbers, by, s["v_max"])
    _bars_figure(output, numbers)
    _hardest_figure(output, numbers, by, todo)
    _hard_case_figure(output, by, todo)


def _figure_legend(fig, axes, *, ncol: int) -> None:
    """One legend under the figure with every label of the panels (each once, in order)."""
    entries = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    fig.legend(list(entries.values()), list(entries), loc="outside lower center", ncol=ncol, fontsize=8,
               frameon=False)


def _main_key(shape, speed, mode, condition):
    return ("main", shape, speed, mode, condition, DEFAULT_GAIN, DISCRETIZATION, DEFAULT_Q)


def _error_figure(output, numbers, by, speed):
    paths = numbers["paths"]
    fig, axes = new_figure(len(paths), 1, width=10.0, row_height=2.6)
    for ax, shape in zip(axes[:, 0], paths):
        for mode in MODES:
            for condition in (*CONDITIONS, THRUST):
                f = by.get(_main_key(shape, speed, mode, condition))
                if f is None:
                    continue
                s = f["series"]
                ax.semilogy(s["t"], np.maximum(s["error"], 1e-6), linestyle=_STYLES[condition], color=_COLORS[mode],
                            lw=1.0, label=f"{MODES[mode][2]}, {ALL_CONDITIONS[condition][3]}")
        ref = _reference(numbers, shape, speed)
        ax.axvline(WINDOW_START, color="gray", lw=0.6)
        ax.axvline(ref["duration"], color="gray", lw=0.6)
        note = "" if ref["feasible"] else " (reference infeasible: no feed-forward)"
        ax.set(ylabel="‖p − y_ref‖ (m)", title=f"{shape} at v_max = {speed:g} m/s{note}")
        ax.grid(alpha=0.3, which="both")
    axes[-1][0].set_xlabel("time (s); gray lines: the measured window (2 s to the reference's end)")
    _figure_legend(fig, axes[:, 0], ncol=2)
    fig.suptitle(f"Tracking error over time at {speed:g} m/s (nonlinear plant, N = 10, ZOH; log scale)")
    output.figure(fig, f"error_over_time_{speed:g}ms.png", dpi=90)


def _bars_figure(output, numbers):
    paths, speeds = numbers["paths"], [s["v_max"] for s in numbers["speeds"].values()]
    fig, axes = new_figure(len(CONDITIONS), len(speeds), width=5.0 * len(speeds), row_height=3.4, sharey=True)
    for i, condition in enumerate(CONDITIONS):
        # (mode, condition flown, label, hatch): under wind + mass also the thrust offset
        series = [(m, condition, MODES[m][2], "") for m in MODES]
        if condition == "wind_mass":
            series.append(("feedforward_along", THRUST, f"{MODES['feedforward_along'][2]}, with thrust offset", "///"))
        width = 0.8 / len(series)
        for j, speed in enumerate(speeds):
            ax = axes[i][j]
            for k, (mode, flown, label, hatch) in enumerate(series):
                x = np.arange(len(paths)) + (k - (len(series) - 1) / 2) * width
                values = []
                for shape in paths:
                    r = _main(numbers, shape, speed, mode, flown)
                    values.append(r["rmse"] if r else np.nan)
                ax.bar(x, values, width, color=_COLORS[mode], label=label, edgecolor="black", lw=0.3, hatch=hatch)
                for xi, value in zip(x, values):
                    if np.isnan(value) and mode in FEEDFORWARD:
                        ax.text(xi, 1e-3, "infeasible", rotation=90, fontsize=6, ha="center", va="bottom")
            for (shape, s), cm in TARGET_CM.items():
                if s == speed and shape in paths and condition == "nominal":
                    xi = paths.index(shape)
                    ax.hlines(cm / 100.0, xi - 0.45, xi + 0.45, color="black", ls="--", lw=1.0)
            if speed == HARD_CASE[1] and condition == "wind_mass" and HARD_CASE[0] in paths:
                xi = paths.index(HARD_CASE[0])
                ax.hlines(HARD_TARGET_CM / 100.0, xi - 0.45, xi + 0.45, color="black", ls="--", lw=1.0)
            ax.set_yscale("log")
            ax.set_xticks(np.arange(len(paths)), paths, fontsize=8)
            ax.set_title(f"{speed:g} m/s, {CONDITIONS[condition][3]}", fontsize=9)
            ax.grid(alpha=0.3, axis="y")
        axes[i][0].set_ylabel("RMSE (m)")
    _figure_legend(fig, axes.ravel(), ncol=3)
    fig.suptitle("Time-aligned RMSE per mode, path and speed (log scale; dashed: issue 12's targets)")
    output.figure(fig, "rmse_bars.png", dpi=90)


def _hardest(numbers) -> tuple[str, float] | None:
    """The feasible (path, speed) whose feed-forward along the reference has the largest
    RMSE under wind and mass error."""
    candidates = _rows(numbers, group="main", mode="feedforward_along", condition="wind_mass")
    if not candidates:
        return None
    worst = max(candidates, key=lambda r: (r["rmse"], r["speed"]))
    return worst["path"], worst["speed"]


def _hardest_figure(output, numbers, by, todo):
    hard = _hardest(numbers)
    if hard is None:
        return
    shape, speed = hard
    trajectory = build_trajectory(next(c.scenario for c in todo if c.path == shape and c.speed == speed))
    curve = trajectory.sample(0.02)[1]
    fig, ((ax3, axy),) = new_figure(1, 2, width=14.0, row_height=5.5, column_projections=("3d", None))
    ax3.plot(*curve.T, ":", color="black", lw=1.5, label="reference")
    axy.plot(curve[:, 0], curve[:, 1], ":", color="black", lw=1.5, label="reference")
    for mode, condition in (*((m, "wind_mass") for m in MODES), ("feedforward_along", THRUST)):
        f = by.get(_main_key(shape, speed, mode, condition))
        if f is None:
            continue
        p = f["series"]["position"]
        r = f["numbers"]
        style = dict(color=_COLORS[mode], lw=1.0, linestyle=_STYLES[condition] if condition == THRUST else "-")
        ax3.plot(*p.T, **style)
        label = MODES[mode][2] + (", with thrust offset" if condition == THRUST else "")
        axy.plot(p[:, 0], p[:, 1], **style, label=f"{label}: RMSE {_cm(r['rmse'])} cm, lag {_lag(r)} s")
    ax3.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="3-D")
    axy.set(xlabel="x (m)", ylabel="y (m)", title="top view")
    axy.set_aspect("equal", adjustable="datalim")
    axy.grid(alpha=0.3)
    axy.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False)
    fig.suptitle(f"The hardest case: {shape} at v_max = {speed:g} m/s with wind and +10 % mass (force model), "
                 "flown vs the reference")
    output.figure(fig, "paths_3d_hardest.png", dpi=90)


def _hard_case_figure(output, by, todo):
    mine = [c for c in todo if c.group == "hard_case"]
    if not mine:
        return
    fig, axes = new_figure(2, 1, width=10.0, row_height=4.6)
    gains = sorted({c.observer_gain for c in mine})
    colors = {g: f"C{i}" for i, g in enumerate(gains)}
    widths = {DEFAULT_Q: 0.8, **{q: 0.8 + 0.6 * (i + 1) for i, q in enumerate(POSITION_WEIGHTS)}}
    for c in mine:
        f = by[c.key]
        ax = axes[0][0] if c.q_position == DEFAULT_Q else axes[1][0]
        label = ALL_CONDITIONS[c.condition][3]
        label += f", L = {c.observer_gain:g}" if c.condition != "nominal" else ""
        label += f", Q position {c.q_position:g}: RMSE {_cm(f['numbers']['rmse'])} cm"
        ax.semilogy(f["series"]["t"], np.maximum(f["series"]["error"], 1e-6), linestyle=_STYLES[c.condition],
                    color="black" if c.condition == "nominal" else colors[c.observer_gain],
                    lw=widths.get(c.q_position, 0.8), label=label)
    c = mine[0]
    nominal = by.get(_main_key(c.path, c.speed, "feedforward_along", "nominal"))
    if nominal is not None:
        label = f"nominal, Q position {DEFAULT_Q:g}: RMSE {_cm(nominal['numbers']['rmse'])} cm"
        axes[1][0].semilogy(nominal["series"]["t"], np.maximum(nominal["series"]["error"], 1e-6), "-", color="black",
                            lw=0.5, label=label)
    axes[0][0].set_title(f"{c.path} at {c.speed:g} m/s, along the reference, force model: what the error comes from "
                         f"(Q = {DEFAULT_Q:g}·I)")
    axes[1][0].set_title("a heavier position weight in Q (wind + 10 % mass; nominal without observer)")
    for ax in axes[:, 0]:
        ax.axhline(HARD_TARGET_CM / 100.0, color="gray", ls="--", lw=0.8, label=f"target {HARD_TARGET_CM:g} cm")
        ax.set(xlabel="time (s)", ylabel="‖p − y_ref‖ (m)", ylim=(1e-5, 1.0))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.14), frameon=False)
    output.figure(fig, "hard_case.png", dpi=90)


# ----------------------------------------------------------------------------
# Claims
# ----------------------------------------------------------------------------


def _mode_text(numbers, path, speed, condition) -> str:
    parts = []
    for mode in MODES:
        r = _main(numbers, path, speed, mode, condition)
        if r is not None:
            parts.append(f"{MODES[mode][2]} {_cm(r['rmse'], 3)} cm (lag {_lag(r)} s)")
    return ", ".join(parts)


def claims(numbers: dict, *, smoke: bool) -> list[Claim]:
    out = []
    for (shape, speed), target in TARGET_CM.items():
        r = _main(numbers, shape, speed, "feedforward_along", "nominal")
        if r is None:
            continue
        disturbed = _main(numbers, shape, speed, "feedforward_along", "wind_mass")
        measured = _mode_text(numbers, shape, speed, "nominal")
        if disturbed:
            measured += (f"; with wind and +10 % mass (force model) along the reference {_cm(disturbed['rmse'], 3)} cm "
                         f"({_cm(disturbed['late_rmse'], 3)} cm over the window's second half)")
        holds = r["rmse"] * 100.0 <= target
        out.append(Claim(0, f"Issue 12's target: the figure-eight at {speed:g} m/s within {target:g} cm RMSE "
                            "(feed-forward along the reference, nominal).", "nonlinear", measured + ".", holds,
                         f"{'met' if holds else 'missed'}: {_cm(r['rmse'], 3)} cm vs ≤ {target:g} cm (time-aligned, "
                         "2 s to the reference's end)."))
    out += _hard_case_claims(numbers)
    solve = numbers["summary"]["solve"]["all"]
    holds = solve["max_median"] * 1e3 <= SOLVE_TARGET_MS
    out.append(Claim(0, f"Issue 12's target: median solve ≤ {SOLVE_TARGET_MS:g} ms per tick in every flight.",
                     "nonlinear", f"largest median {1e3 * solve['max_median']:.3f} ms ({solve['worst']}); largest "
                                  f"p95 {1e3 * solve['max_p95']:.3f} ms, over {numbers['flights']} flights.", holds,
                     f"{'met' if holds else 'missed'} (wall-clock, on a shared machine, while other flights ran: the "
                     "p95 carries the machine's load)."))
    lags = numbers["summary"]["lag"]
    if all(m in lags for m in MODES):
        worst = max(max(abs(lags[m]["min"]), abs(lags[m]["max"])) for m in FEEDFORWARD)
        holds = worst <= NO_LAG
        out.append(Claim(0, "The flat feed-forward removes the lag of the hover targets.", "nonlinear",
                         "; ".join(f"{MODES[m][2]}: lag {lags[m]['min']:.2f}…{lags[m]['max']:.2f} s" for m in MODES)
                         + " (every path and speed flown, both conditions).", holds,
                         f"'removes' = |lag| ≤ {NO_LAG:g} s (one control period) in every feed-forward flight."))
    euler = _euler_claim(numbers)
    if euler is not None:
        out.append(euler)
    mass = _mass_claim(numbers)
    if mass is not None:
        out.append(mass)
    return out


def _hard_case_claims(numbers) -> list[Claim]:
    hard_path, hard_speed = HARD_CASE
    r = _main(numbers, hard_path, hard_speed, "feedforward_along", "wind_mass")
    if r is None:
        return []
    nominal = _main(numbers, hard_path, hard_speed, "feedforward_along", "nominal")
    runs = {(x["condition"], x["observer_gain"], x["q_position"]): x for x in _rows(numbers, group="hard_case")}
    split = "; ".join(f"{SPLIT[c][3]}: " + ", ".join(
        f"L = {g:g} {_cm(runs[(c, g, DEFAULT_Q)]['rmse'])} cm (late {_cm(runs[(c, g, DEFAULT_Q)]['late_rmse'])})"
        for g in OBSERVER_GAINS if (c, g, DEFAULT_Q) in runs) for c in SPLIT)
    holds = r["rmse"] * 100.0 <= HARD_TARGET_CM
    ref = _reference(numbers, hard_path, hard_speed)
    force = (MASS_SCALE - 1.0) * ref["thrust_max"]  # = (1 − 1/s)·u1 with the heavier vehicle's thrust s·u1
    radius = float(np.linalg.norm(path_from_spec(hard_path)[0][:2]))
    lap = 2.0 * math.pi * radius / ref["peak_speed"]
    headline = Claim(
        0, f"Issue 12's target: the circle at 5 m/s with wind [0.5, −0.3, 0] N and +10 % mass, along the reference "
           f"with the force model, within {HARD_TARGET_CM:g} cm RMSE.", "nonlinear",
        f"{_cm(r['rmse'])} cm (max {_cm(r['max_error'])} cm, late {_cm(r['late_rmse'])} cm); nominal "
        f"{_cm(nominal['rmse']) if nominal else '—'} cm. Split (Q = 0.1·I): {split}.", holds,
        f"{'met' if holds else 'missed'}: {_cm(r['rmse'])} cm vs ≤ {HARD_TARGET_CM:g} cm. The wind is a constant "
        "world-frame force, which the force observer models: its error is the observer's transient and decays. The "
        f"mass error is not: along the reference's model it is a force −(1 − 1/{MASS_SCALE:g})·u1·R·e3 (up to "
        f"{force:.2f} N here) that turns with the thrust once per lap ({lap:.1f} s at the peak speed), and an observer "
        "of a constant force follows it late and attenuated (the horizontal d̂ swings by "
        f"{r['d_hat_late_swing']:.2f} N). What removes it is a disturbance that scales with the thrust: the force "
        "model's thrust offset (disturbance.thrust_offset), a separate row below.")
    remedies = [x for (c, _, q), x in runs.items() if c == "wind_mass" and (q != DEFAULT_Q or x is not r)]
    if not remedies:
        return [headline]
    best = min(remedies, key=lambda x: x["rmse"])
    nominal_q = {q: runs[("nominal", DEFAULT_GAIN, q)] for q in POSITION_WEIGHTS
                 if ("nominal", DEFAULT_GAIN, q) in runs}
    holds = best["rmse"] * 100.0 <= HARD_TARGET_CM
    remedy = Claim(
        0, "The hard case with the studied parameters: a faster observer (L) and a heavier position weight in Q "
           "(a separate row, not the headline).", "nonlinear",
        "wind + 10 % mass: " + "; ".join(
            f"Q position {q:g}: " + ", ".join(f"L = {g:g} {_cm(runs[('wind_mass', g, q)]['rmse'])} cm"
                                             for g in OBSERVER_GAINS if ("wind_mass", g, q) in runs)
            for q in (DEFAULT_Q, *POSITION_WEIGHTS))
        + (". Nominal with the heavier weights: " + ", ".join(f"Q position {q:g} {_cm(x['rmse'])} cm"
                                                              for q, x in nominal_q.items()) if nominal_q else "")
        + f". Best: L = {best['observer_gain']:g}, Q position {best['q_position']:g}: {_cm(best['rmse'])} cm.",
        holds,
        f"{'within' if holds else 'still above'} the {HARD_TARGET_CM:g} cm target at the best studied setting. Both "
        "act on the residual of a force that the observer models as constant: a larger L follows the turning force "
        "with less lag (with a noisy state, L near 1 would pass the noise into d̂; this study has no noise), a "
        "stiffer position loop shrinks the error a given residual force makes. Neither removes the cause.")
    return [headline, remedy, *_thrust_offset_claims(numbers, runs)]


def _thrust_offset_claims(numbers, runs) -> list[Claim]:
    hard_path, hard_speed = HARD_CASE
    r = _main(numbers, hard_path, hard_speed, "feedforward_along", THRUST)
    if r is None:
        return []
    holds = r["rmse"] * 100.0 <= HARD_TARGET_CM
    rows = [runs[(THRUST, g, DEFAULT_Q)] for g in OBSERVER_GAINS if (THRUST, g, DEFAULT_Q) in runs]
    gains = ", ".join(f"L = {x['observer_gain']:g} {_cm(x['rmse'])} cm (late {_cm(x['late_rmse'])}, max "
                      f"{_cm(x['max_error'])})" for x in rows)
    return [Claim(
        0, f"The same target with the force model's thrust offset (disturbance.thrust_offset: the observer estimates a "
           f"horizontal world force and a thrust offset; a separate row, not the headline), at L = {DEFAULT_GAIN:g}.",
        "nonlinear",
        f"{_cm(r['rmse'])} cm (max {_cm(r['max_error'])} cm, late {_cm(r['late_rmse'])} cm), against "
        f"{_cm(_main(numbers, hard_path, hard_speed, 'feedforward_along', 'wind_mass')['rmse'])} cm without it. "
        f"Observer gain: {gains}.", holds,
        f"{'met' if holds else 'missed'} at the default gain: {_cm(r['rmse'])} cm vs ≤ {HARD_TARGET_CM:g} cm. A mass "
        "error is a thrust offset, which the observer now estimates (it does not turn with the thrust), so what is "
        "left is the observer's transient from the start (compare the late RMSE), which a larger gain shortens.")]


def _euler_claim(numbers) -> Claim | None:
    pairs = {}
    for group in ("main", "euler"):
        for r in _rows(numbers, group=group, path="figure_eight", mode="feedforward_along", condition="nominal"):
            hover = _one(numbers, group=group, path="figure_eight", speed=r["speed"], mode="feedforward_hover",
                         condition="nominal")
            if hover is not None:
                pairs.setdefault(group, []).append((r["speed"], hover["rmse"], r["rmse"]))
    if not pairs.get("main") or not pairs.get("euler"):
        return None
    pays = {g: [h >= ALONG_GAIN * a for _, h, a in v] for g, v in pairs.items()}
    text = {g: "; ".join(f"{s:g} m/s {_cm(h, 3)} → {_cm(a, 3)} cm ({h / a:.1f}×)" for s, h, a in v)
            for g, v in pairs.items()}
    if not all(pays["main"]):
        holds = False
    elif not any(pays["euler"]):
        holds = True
    else:
        holds = None
    reason = (f"'pays off' = at least {ALONG_GAIN:g}× lower RMSE than the hover model. The plant's one-step map under "
              "a held input is its ZOH flow; an Euler-discretised model along the reference mispredicts that map by "
              "O(dt²) per step exactly where the reference tilts and turns, an error as large as what the model along "
              "the reference removes at low speed.")
    if holds is None:
        reason += (" With Euler it pays off at some speeds (where the hover model's own error is much larger), but "
                   "far less than with ZOH.")
    return Claim(0, "The model along the reference pays off only with the exact (ZOH) discretization (figure-eight, "
                    "feed-forward, nominal: hover model → along the reference).", "nonlinear",
                 f"ZOH: {text['main']}. Euler: {text['euler']}.", holds, reason)


def _mass_claim(numbers) -> Claim | None:
    """Under wind + mass error, at 1 and 2 m/s: the late error along the reference vs with the hover model."""
    pairs = []
    for r in _rows(numbers, group="main", mode="feedforward_along", condition="wind_mass"):
        hover = _main(numbers, r["path"], r["speed"], "feedforward_hover", "wind_mass")
        if hover is not None and r["speed"] < HARD_CASE[1]:
            pairs.append((r, hover))
    if not pairs:
        return None
    worse = [a["late_rmse"] > h["late_rmse"] for a, h in pairs]
    holds = True if all(worse) else (False if not any(worse) else None)
    def thrust(a):
        t = _main(numbers, a["path"], a["speed"], "feedforward_along", THRUST)
        return f"; along with the thrust offset {_cm(t['late_rmse'])} cm" if t else ""

    measured = "; ".join(f"{a['path']} {a['speed']:g} m/s: hover {_cm(h['late_rmse'])} cm, d̂ swing "
                         f"{h['d_hat_late_swing']:.3f} N; along {_cm(a['late_rmse'])} cm, swing "
                         f"{a['d_hat_late_swing']:.3f} N{thrust(a)}" for a, h in pairs)
    return Claim(0, "With the force model and a mass error, the feed-forward along the reference ends with a larger "
                    "error than with the hover model at 1 and 2 m/s (late RMSE, wind + 10 % mass).", "nonlinear",
                 measured + ".", holds,
                 "In the hover model's terms the horizontal acceleration depends on the attitude only (ẍ ≈ g·θ), so a "
                 "heavier vehicle looks like a constant vertical force, which the observer estimates exactly (its "
                 "horizontal d̂ hardly swings). Along the reference the model's acceleration is u1·R·e3/m, so the "
                 "same mass error is a force along the tilted, turning thrust, which the constant-force observer "
                 "follows late (its d̂ swings). At 5 m/s the hover model's own error dominates and along the "
                 "reference is better again (see the main table). The force model's thrust offset estimates the "
                 "mass error as what it is.")


def main(argv=None) -> int:
    return study_main(run, NAME, __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

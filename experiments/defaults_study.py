"""Which settings a scenario gets when it leaves them out: the measurements behind the defaults.

Two parts, each flown on the nonlinear plant at dt = 0.1 s with the scenario's default
integrator:

* ``target``: a fixed target (two targets from the origin, 10 s) under each ``CONDITIONS``
  entry (nominal, wind, a 10 % heavier vehicle, both, noise on the measured output or on
  the state, all together), flown by each ``TARGET_CANDIDATES`` entry: the paper's
  configuration (``preset: paper``) and the changes a default could make to it one or two
  at a time — the ZOH discretization, the force disturbance model, the fixed gain L = 0.1
  against the designed Kalman gain, the terminal cost with and without the terminal set,
  the constant reference fed forward. Each flight is judged by its distance from where it
  should be over the last 2 s (``final_rms``: RMS of ‖p − goal‖, the goal y_ref, or
  y_ref − d for the output model), its settling time to 1 cm, the verdict and the median
  solve time.
* ``path``: the defaults (``Scenario(path=...)`` and nothing else) on the figure-eight at
  3 m/s (a_max 4) and the circle at 2 m/s (a_max 3), nominal and under wind + 10 % mass
  (+ state noise), against the defaults with one setting put back to another value at a
  time (``PATH_ABLATIONS``): each measured by the time-aligned RMSE from 2 s to the
  reference's end (``tracking_rmse``), the verdict and the median solve time.

* ``issue``: issue 19's targets with defaults only (``Scenario(path=PathSpec(shape, v_max,
  a_max))`` and nothing else, what ``drake-quad fly --path SHAPE --v-max V --a-max A`` flies):
  the figure-eight at 3 m/s (a_max 4) within 1 cm, and every path of the tracking study
  (``experiments/tracking.py``) at 1 m/s (a_max 1) and 2 m/s (a_max 3) within 1 cm; a path
  the feasibility check refuses is reported with the refusal, not flown. Median solve
  time per tick ≤ 1 ms in each flight.

docs/choices.md ("Defaults that fly best") has the tables and the choices.

    python -m drake_quad_experiments.defaults_study [--smoke] [--part target|path|issue] [--out numbers.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys

import numpy as np

from drake_quad.campaign.executors import make_executor
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.result_files import atomic_write_bytes, jsonable
from drake_quad.simulation.flight_setup import check_scenario
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario
from drake_quad_experiments.common import run_many

TARGETS = ((1.0, 1.0, 1.0), (2.0, -1.0, 0.5))  # m, from hover at the origin
TARGET_DURATION = 10.0  # s
TAIL = 2.0  # s: final_rms is over the flight's last TAIL seconds
WIND = (0.5, -0.3, 0.0)  # N
MASS = 1.1
OUTPUT_NOISE = 0.01  # m
STATE_NOISE = (0.005, 0.02, 0.005, 0.01)  # m, m/s, rad, rad/s
# name → the scenario fields of the condition
CONDITIONS = {
    "nominal": {},
    "wind": {"wind": WIND},
    "mass +10 %": {"mass": MASS},
    "wind + mass": {"wind": WIND, "mass": MASS},
    "output noise": {"noise_std": OUTPUT_NOISE},
    "state noise": {"state_noise_std": STATE_NOISE},
    "wind + mass + noise": {"wind": WIND, "mass": MASS, "noise_std": OUTPUT_NOISE, "state_noise_std": STATE_NOISE},
}
SMOKE_CONDITIONS = ("nominal", "wind + mass")
# name → the scenario fields a candidate gives (the rest left out: the defaults of the branch
# this study measured, or the paper's under "preset")
TARGET_CANDIDATES = {
    "paper (euler, output, L 0.1, cost+set)": {"preset": "paper"},
    "zoh, output, L 0.1, cost+set": {"preset": "paper", "discretization": "zoh"},
    "euler, force, L 0.1, cost+set": {"preset": "paper", "model": "input"},
    "zoh, force, L 0.1, cost+set": {"preset": "paper", "discretization": "zoh", "model": "input"},
    "zoh, force, designed, cost+set": {"discretization": "zoh", "model": "input", "designed": True,
                                       "terminal": "cost+set"},
    "zoh, force, designed, cost": {"discretization": "zoh", "model": "input", "designed": True, "terminal": "cost"},
    "zoh, output, L 0.1, cost": {"preset": "paper", "discretization": "zoh", "terminal": "cost"},
    "zoh, force, designed, cost, feedforward": {"discretization": "zoh", "model": "input", "designed": True,
                                                "terminal": "cost", "tracking": "feedforward"},
}
SMOKE_TARGET_CANDIDATES = ("paper (euler, output, L 0.1, cost+set)", "zoh, force, designed, cost")

PATHS = {"figure_eight 3 m/s": ("figure_eight", 3.0, 4.0), "circle 2 m/s": ("circle", 2.0, 3.0)}
PATH_CONDITIONS = ("nominal", "wind + mass", "wind + mass + noise")
# name → the one change to the defaults
PATH_ABLATIONS = {
    "defaults": {},
    "profile bang_bang": {"profile": "bang_bang"},
    "profile smooth": {"profile": "smooth"},
    "tracking target": {"tracking": "target"},
    "tracking preview": {"tracking": "preview"},
    "model hover": {"controller_model": "hover"},
    "discretization euler": {"discretization": "euler"},
    "disturbance model output": {"model": "output"},
    "no thrust offset": {"thrust_offset": False},
    "observer gain 0.1": {"observer_gain": 0.1},
    "observer gain 0.5": {"observer_gain": 0.5},
    "horizon 10": {"horizon": 10},
    "preset paper": {"preset": "paper"},
}
SMOKE_PATH_ABLATIONS = ("defaults", "model hover")
# issue 19's targets: (shape, v_max m/s, a_max m/s²) flown with defaults only, and the bounds
ISSUE_FLIGHTS = (("figure_eight", 3.0, 4.0),) + tuple(
    (shape, v, a) for v, a in ((1.0, 1.0), (2.0, 3.0))
    for shape in ("lissajous", "helix", "zigzag", "figure_eight", "circle"))  # tracking.PATHS, SPEEDS
SMOKE_ISSUE_FLIGHTS = (("figure_eight", 3.0, 4.0),)
ISSUE_RMSE_TARGET = 0.01  # m
ISSUE_SOLVE_TARGET = 1e-3  # s, median per tick
SMOKE_DURATION = 3.0


def _disturbed(scenario: Scenario, condition: str) -> Scenario:
    c = CONDITIONS[condition]
    changes = {}
    if "wind" in c:
        changes["disturbance"] = dataclasses.replace(scenario.disturbance, wind_force=c["wind"])
    if "mass" in c:
        changes["plant_errors"] = PlantErrors(mass_scale=c["mass"])
    for key in ("noise_std", "state_noise_std"):
        if key in c:
            changes[key] = c[key]
    return scenario.replace(**changes) if changes else scenario


def target_scenario(target, candidate: str, condition: str, *, duration: float = TARGET_DURATION) -> Scenario:
    """The flight of one candidate to ``target`` under ``condition``."""
    c = TARGET_CANDIDATES[candidate]
    mpc = MpcConfig(terminal=c["terminal"]) if "terminal" in c else None
    controller = ControllerSpec(tracking=c.get("tracking"), mpc=mpc)
    disturbance = DisturbanceSpec(model=c.get("model"))
    s = Scenario(preset=c.get("preset"), target=target, duration=duration, discretization=c.get("discretization"),
                 controller=controller, disturbance=disturbance,
                 observer_gain=None if c.get("designed") or c.get("preset") is None else 0.1)
    return _disturbed(s, condition)


def path_scenario(path: str, ablation: str, condition: str, *, duration: float | None = None) -> Scenario:
    """The defaults on ``path`` with one change (``PATH_ABLATIONS``) under ``condition``."""
    shape, v_max, a_max = PATHS[path]
    a = PATH_ABLATIONS[ablation]
    spec = PathSpec(shape=shape, v_max=v_max, a_max=a_max, profile=a.get("profile"))
    mpc = MpcConfig(horizon=a["horizon"], terminal="cost") if "horizon" in a else None
    controller = ControllerSpec(tracking=a.get("tracking"), model=a.get("controller_model"), mpc=mpc)
    disturbance = DisturbanceSpec(model=a.get("model"), thrust_offset=a.get("thrust_offset"))
    s = Scenario(preset=a.get("preset"), path=spec, duration=duration, discretization=a.get("discretization"),
                 controller=controller, disturbance=disturbance, observer_gain=a.get("observer_gain"))
    return _disturbed(s, condition)


def _final_rms(result, tail: float = TAIL) -> float:
    """RMS of ‖p − goal‖ over the last ``tail`` s (goal: y_ref − d with the output model, else y_ref)."""
    goal = result.y_ref - (result.d if result.scenario.disturbance.model == "output" else 0.0)
    late = result.t >= result.t[-1] - tail + 1e-9
    return float(np.sqrt(np.mean(np.sum((result.position - goal)[late] ** 2, axis=1))))


def _row(result, **keys) -> dict:
    m = result.metrics
    return {**keys, "verdict": m["verdict"], "reasons": [r["code"] for r in m.get("reasons", [])],
            "final_rms": _final_rms(result), "settling_time": m["settling_time"], "rmse": m["rmse"],
            "tracking_rmse": m.get("tracking_rmse", math.nan), "tracking_max_error": m.get("tracking_max_error",
                                                                                          math.nan),
            "solve_time_median": m["solve_time_median"], "fallback_count": m["fallback_count"]}


def target_rows(*, smoke: bool = False, executor=None) -> list[dict]:
    candidates = SMOKE_TARGET_CANDIDATES if smoke else tuple(TARGET_CANDIDATES)
    conditions = SMOKE_CONDITIONS if smoke else tuple(CONDITIONS)
    targets = TARGETS[:1] if smoke else TARGETS
    duration = SMOKE_DURATION if smoke else TARGET_DURATION
    jobs = [(target, c, k) for target in targets for k in conditions for c in candidates]
    results = run_many([target_scenario(t, c, k, duration=duration) for t, c, k in jobs], executor=executor,
                       label="defaults study: fixed targets")
    return [_row(r, part="target", target=list(t), candidate=c, condition=k) for (t, c, k), r in zip(jobs, results)]


def _feasible(part: str, candidates) -> tuple[list, list]:
    """(jobs, refused) of ``candidates`` (key, row fields, scenario): a reference the feasibility
    check refuses is a row with its message, not a flight."""
    jobs, refused = [], []
    for key, fields, scenario in candidates:
        try:
            check_scenario(scenario)
        except ValueError as e:
            refused.append({"part": part, **fields, "verdict": "refused", "message": str(e),
                            "tracking_rmse": math.nan, "solve_time_median": math.nan})
            continue
        jobs.append((key, scenario))
    return jobs, refused


def path_rows(*, smoke: bool = False, executor=None) -> list[dict]:
    ablations = SMOKE_PATH_ABLATIONS if smoke else tuple(PATH_ABLATIONS)
    conditions = PATH_CONDITIONS[:1] if smoke else PATH_CONDITIONS
    paths = tuple(PATHS)[:1] if smoke else tuple(PATHS)
    jobs, refused = _feasible("path", [
        ((p, a, k), {"path": p, "ablation": a, "condition": k},
         path_scenario(p, a, k, duration=SMOKE_DURATION if smoke else None))
        for p in paths for k in conditions for a in ablations])
    results = run_many([s for _, s in jobs], executor=executor, label="defaults study: paths")
    return [_row(r, part="path", path=p, ablation=a, condition=k) for ((p, a, k), _), r in zip(jobs, results)] \
        + refused


def issue_rows(*, smoke: bool = False, executor=None) -> list[dict]:
    """Issue 19's targets: each ``ISSUE_FLIGHTS`` path with defaults only."""
    flights = SMOKE_ISSUE_FLIGHTS if smoke else ISSUE_FLIGHTS
    jobs, refused = _feasible("issue", [
        ((shape, v, a), {"path": shape, "v_max": v, "a_max": a},
         Scenario(path=PathSpec(shape=shape, v_max=v, a_max=a), duration=SMOKE_DURATION if smoke else None))
        for shape, v, a in flights])
    results = run_many([s for _, s in jobs], executor=executor, label="defaults study: issue targets")
    rows = []
    for ((shape, v, a), _), r in zip(jobs, results):
        m = r.metrics
        rows.append(_row(r, part="issue", path=shape, v_max=v, a_max=a)
                    | {"peak_speed": m.get("reference_peak_speed", math.nan),
                       "peak_acceleration": m.get("reference_peak_acceleration", math.nan)})
    return rows + refused


def _issue_lines(rows: list[dict]) -> list[str]:
    lines = ["issue 19's targets, defaults only (time-aligned tracking RMSE from 2 s to the reference's end, "
             f"target ≤ {100 * ISSUE_RMSE_TARGET:g} cm; median solve per tick, target ≤ "
             f"{1e3 * ISSUE_SOLVE_TARGET:g} ms):"]
    for r in rows:
        head = f"  {r['path']} v_max {r['v_max']:g} a_max {r['a_max']:g}: "
        if r["verdict"] == "refused":
            lines.append(head + f"refused by the feasibility check ({r['message'][:160]})")
            continue
        met = r["tracking_rmse"] <= ISSUE_RMSE_TARGET and r["solve_time_median"] <= ISSUE_SOLVE_TARGET
        lines.append(head + f"{100 * r['tracking_rmse']:.3g} cm RMSE, max {100 * r['tracking_max_error']:.3g} cm, "
                     f"peak speed {r['peak_speed']:.2f} m/s, median solve {1e3 * r['solve_time_median']:.2f} ms, "
                     f"verdict {r['verdict']}: {'met' if met else 'MISSED'}")
    return lines


def summary(rows: list[dict]) -> list[str]:
    """One line per candidate (fixed targets: mean final_rms per condition, cm) or ablation
    (paths: tracking RMSE per path and condition, cm)."""
    lines = []
    target = [r for r in rows if r["part"] == "target"]
    if target:
        conditions = list(dict.fromkeys(r["condition"] for r in target))
        lines.append("fixed targets, mean over the targets of the RMS distance to the goal over the last 2 s, cm "
                     "(settling time s; verdicts not ok):")
        lines.append("  " + " | ".join(["candidate"] + conditions))
        for c in dict.fromkeys(r["candidate"] for r in target):
            cells = []
            for k in conditions:
                mine = [r for r in target if r["candidate"] == c and r["condition"] == k]
                bad = sum(r["verdict"] != "ok" for r in mine)
                cells.append(f"{100 * np.mean([r['final_rms'] for r in mine]):.3g} "
                             f"({np.mean([r['settling_time'] for r in mine]):.1f} s" + (f"; {bad} not ok)" if bad
                                                                                          else ")"))
            median = 1e3 * np.median([r["solve_time_median"] for r in target if r["candidate"] == c])
            lines.append("  " + " | ".join([c] + cells + [f"{median:.2f} ms"]))
    path = [r for r in rows if r["part"] == "path"]
    if path:
        columns = list(dict.fromkeys((r["path"], r["condition"]) for r in path))
        lines.append("paths, time-aligned tracking RMSE from 2 s, cm:")
        lines.append("  " + " | ".join(["setting"] + [f"{p}, {k}" for p, k in columns]))
        for a in dict.fromkeys(r["ablation"] for r in path):
            cells = []
            for p, k in columns:
                (r,) = [r for r in path if r["ablation"] == a and r["path"] == p and r["condition"] == k]
                cells.append("refused" if r["verdict"] == "refused" else f"{100 * r['tracking_rmse']:.3g}"
                             + ("" if r["verdict"] == "ok" else f" ({r['verdict']})"))
            median = 1e3 * np.nanmedian([r["solve_time_median"] for r in path if r["ablation"] == a])
            lines.append("  " + " | ".join([a] + cells + [f"{median:.2f} ms"]))
    issue = [r for r in rows if r["part"] == "issue"]
    if issue:
        lines += _issue_lines(issue)
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--smoke", action="store_true", help="a tiny configuration, seconds")
    p.add_argument("--part", choices=("target", "path", "issue"), help="one part only (default: both)")
    p.add_argument("--out", help="write the rows as JSON here")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: the CPU count)")
    a = p.parse_args(argv)
    executor = make_executor(a.workers, None)
    try:
        rows = []
        if a.part in (None, "target"):
            rows += target_rows(smoke=a.smoke, executor=executor)
        if a.part in (None, "path"):
            rows += path_rows(smoke=a.smoke, executor=executor)
        if a.part in (None, "issue"):
            rows += issue_rows(smoke=a.smoke, executor=executor)
    finally:
        executor.shutdown()
    print("\n".join(summary(rows)))
    if a.out:
        atomic_write_bytes(a.out, json.dumps(jsonable({"rows": rows}), indent=2).encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())

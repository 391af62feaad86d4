"""Beyond the paper: robust tracking on a vehicle that is not the model (issue 19, item 7).

Modelled on the simulation protocol of Sun et al. 2022 (T-RO, Table V: ellipses flown
nominal and under mass, drag and latency errors): ``REFERENCES`` are 12 references, an
ellipse (semi-axes 1.25·b × b) and a lemniscate of Bernoulli (half-length a), one lap each,
at v_max = 2, 3, 4, 5, 6 and 8 m/s, as min-snap references with a_max = ``A_MAX``. Each is
sized for its speed but lasts at least a few seconds: the ellipse's b = max(1.25·v²/a_max,
0.8·v s), so that its smallest radius of curvature b²/a is v²/a_max (it reaches v_max all
round); Bernoulli's lemniscate's a = max(1.5·v²/a_max, 1.1·v s), whose smallest radius a/3
(at the tips) is 0.5·v²/a_max, so that it slows there (the references' exact peaks are
reported). The waypoints are committed beside the campaign spec
(``experiments/campaigns/references/``; ``write_reference_files`` writes them, a test
checks them). Every reference is checked with the project's feasibility check
(``flight_setup.check_scenario``) against the vehicle's tilt limit ``MAX_TILT`` (0.7 rad,
40°; the same in every column: the fastest laps need about 31° of tilt, beyond the paper's
20°) and its rotor limits before anything flies; a refused one is reported, not flown.

Each reference is flown on the nonlinear plant (dt = 0.1 s) under ``CONDITIONS``: nominal,
each mismatch alone, unknown to the controller (``plant_errors.mass_scale`` 1.3; rotor drag
[0.4, 0.4, 0.1] 1/s; a motor time constant of 30 ms; an input delay of 20 ms and of 50 ms; a
constant horizontal world force of 30 % of the weight, ``disturbance.wind_force``; state
noise ``STATE_NOISE`` on what the controller and observers read), and all of them combined
(with the 50 ms delay). Columns (``COLUMNS``):

* ``defaults``: a Scenario with only the path given (and the vehicle's tilt limit, the
  flight's duration and the mismatch): the project's defaults (simulation/presets.py);
* ``hover feed-forward``: the same with ``controller.tracking: feedforward``,
  ``controller.model: hover``;
* ``preset paper``: ``preset: paper`` with ``path.profile: min_snap`` given, so that every
  column flies the same reference (the preset's bang-bang profile would rest at every
  waypoint): Euler's hover model, hover targets, the output disturbance model, N = 20.

Every flight lasts the reference's duration + ``SETTLE`` s. Per flight: the time-aligned
RMSE and max of ‖p − y_ref‖ over the verdict's tracking window (``metrics.tracking_rmse``,
2 s to the reference's end) and the verdict (``failed`` = a crash). Per condition and
column: the mean RMSE over the references that have one (a flight stopped before the
window has none; it is a crash), the largest max error and the crash share.

The campaign (``experiments/campaigns/robust_tracking.yaml``, the library's campaign engine)
draws the same mismatches at random on the 4 m/s ellipse with the defaults; the failure
boundary (``campaign.report.boundary``) is given along the drawn delay and mass, and a
figure shows the verdicts over (delay, mass) and the failure share per delay band.

Issue 19's targets (mean RMSE over the set, defaults): nominal ≤ 1 cm; each single mismatch
≤ 5 cm (the 50 ms delay ≤ 10 cm); all combined ≤ 10 cm; no crashes.

    python -m drake_quad_experiments.robust_tracking [--out results] [--smoke] [--workers N]
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from drake_quad.campaign import isolation
from drake_quad.campaign.executors import SerialExecutor
from drake_quad.campaign.report import boundary
from drake_quad.campaign.run import fly_campaign
from drake_quad.campaign.spec import CampaignSpec
from drake_quad.model.params import QuadrotorParams
from drake_quad.simulation.flight_setup import build_trajectory, check_scenario, reference_peaks
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_tasks, study_main

NAME = "robust_tracking"
HERE = Path(__file__).resolve().parent
REFERENCE_FOLDER = HERE / "campaigns" / "references"
SPEC = HERE / "campaigns" / "robust_tracking.yaml"
SPEC_NAME = "experiments/campaigns/robust_tracking.yaml"
SHAPES = ("ellipse", "lemniscate")
SPEEDS = (2.0, 3.0, 4.0, 5.0, 6.0, 8.0)  # v_max, m/s
A_MAX = 6.0  # m/s²
MAX_TILT = 0.7  # rad: the vehicle's tilt limit, every column
SETTLE = 0.5  # s flown after the reference's end
WEIGHT = QuadrotorParams().mass * QuadrotorParams().gravity  # N
FORCE = (0.3 * WEIGHT, 0.0, 0.0)  # N, world frame: 30 % of the weight
# σ of position (m), velocity (m/s), attitude (rad), body rate (rad/s): a motion-capture-grade
# state estimate (as experiments/estimator_speed.py's NOISE)
STATE_NOISE = (0.005, 0.02, 0.005, 0.01)
DRAG = (0.4, 0.4, 0.1)  # 1/s
# condition → (label, PlantErrors fields, wind force N, state noise)
_NONE = (0.0, 0.0, 0.0)
CONDITIONS = {
    "nominal": ("nominal", {}, _NONE, (0.0,) * 4),
    "mass": ("mass +30 %", {"mass_scale": 1.3}, _NONE, (0.0,) * 4),
    "drag": ("rotor drag [0.4, 0.4, 0.1] 1/s", {"rotor_drag": DRAG}, _NONE, (0.0,) * 4),
    "motor_lag": ("motor time constant 30 ms", {"motor_time_constant": 0.03}, _NONE, (0.0,) * 4),
    "delay_20": ("input delay 20 ms", {"input_delay": 0.02}, _NONE, (0.0,) * 4),
    "delay_50": ("input delay 50 ms", {"input_delay": 0.05}, _NONE, (0.0,) * 4),
    "force": ("force 30 % of the weight", {}, FORCE, (0.0,) * 4),
    "noise": ("state noise", {}, _NONE, STATE_NOISE),
    "combined": ("all combined (50 ms delay)", {"mass_scale": 1.3, "rotor_drag": DRAG, "motor_time_constant": 0.03,
                                                "input_delay": 0.05}, FORCE, STATE_NOISE),
}
SINGLE = ("mass", "drag", "motor_lag", "delay_20", "force", "noise")  # ≤ 5 cm each; delay_50 ≤ 10 cm
COLUMNS = {"defaults": "defaults", "hover_ff": "hover feed-forward", "paper": "preset paper"}
TARGET_CM = {"nominal": 1.0, **{c: 5.0 for c in SINGLE}, "delay_50": 10.0, "combined": 10.0}

SMOKE_REFERENCES = (("ellipse", 2.0),)
SMOKE_CONDITIONS = ("nominal", "delay_50")
SMOKE_COLUMNS = ("defaults",)
SMOKE_DURATION = 2.5  # s, every smoke flight (cut)
SMOKE_CAMPAIGN = 1  # flight


# -- references ---------------------------------------------------------------------------------

def reference_waypoints(shape: str, speed: float) -> np.ndarray:
    """One lap of the study's ``shape`` sized for ``speed`` (m/s), (M+1)×3, m; starts at the origin."""
    if shape == "ellipse":
        b = max(1.25 * speed**2 / A_MAX, 0.8 * speed)
        a = 1.25 * b
        s = np.linspace(0.0, 2.0 * math.pi, 49)
        return np.column_stack([a * np.cos(s) - a, b * np.sin(s), np.zeros_like(s)])
    if shape == "lemniscate":
        a = max(1.5 * speed**2 / A_MAX, 1.1 * speed)
        s = np.linspace(0.5 * math.pi, 2.5 * math.pi, 65)  # Bernoulli's, from its crossing at the origin
        d = 1.0 + np.sin(s) ** 2
        return np.column_stack([a * np.cos(s) / d, a * np.sin(s) * np.cos(s) / d, np.zeros_like(s)])
    raise ValueError(f"shape: one of {SHAPES}, got {shape!r}")


def reference_file(shape: str, speed: float) -> Path:
    return REFERENCE_FOLDER / f"{shape}_{speed:g}.csv"


def write_reference_files(folder: Path = REFERENCE_FOLDER) -> list[Path]:
    """Write every reference's waypoints (CSV, m) into ``folder`` (the committed ones)."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for shape in SHAPES:
        for speed in SPEEDS:
            path = folder / reference_file(shape, speed).name
            np.savetxt(path, reference_waypoints(shape, speed), delimiter=",", fmt="%.9f", header="x,y,z",
                       comments="")
            out.append(path)
    return out


def path_spec(shape: str, speed: float) -> PathSpec:
    return PathSpec(shape="file", file=str(reference_file(shape, speed)), v_max=speed, a_max=A_MAX)


# -- flights ------------------------------------------------------------------------------------

def scenario_for(shape: str, speed: float, column: str, condition: str, *, duration: float) -> Scenario:
    """The flight of one reference, column and condition (module docstring)."""
    _, errors, wind, noise = CONDITIONS[condition]
    path = path_spec(shape, speed)
    common = {"duration": duration, "plant_errors": PlantErrors(**errors), "state_noise_std": noise,
              "disturbance": DisturbanceSpec(wind_force=wind)}
    if column == "defaults":
        return Scenario(path=path, controller=ControllerSpec(max_tilt=MAX_TILT), **common)
    if column == "hover_ff":
        return Scenario(path=path, controller=ControllerSpec(max_tilt=MAX_TILT, tracking="feedforward", model="hover"),
                        **common)
    if column == "paper":
        return Scenario(preset="paper", path=dataclasses.replace(path, profile="min_snap"),
                        controller=ControllerSpec(max_tilt=MAX_TILT), **common)
    raise ValueError(f"column: one of {tuple(COLUMNS)}, got {column!r}")


def reference_info(shape: str, speed: float) -> dict:
    """The reference's duration and exact peaks, and the feasibility check's answer (None: passes)."""
    scenario = Scenario(path=path_spec(shape, speed), controller=ControllerSpec(max_tilt=MAX_TILT))
    trajectory = build_trajectory(scenario.resolved())
    peak_speed, peak_acceleration = reference_peaks(trajectory)
    try:
        check_scenario(scenario)
        refused = None
    except ValueError as e:
        refused = str(e)
    return {"shape": shape, "v_max": speed, "duration": float(trajectory.end_time), "peak_speed": peak_speed,
            "peak_acceleration": peak_acceleration, "refused": refused}


def fly_case(scenario: Scenario) -> dict:
    """One flight's numbers (module-level: it runs in the executor's workers)."""
    from drake_quad.simulation.closed_loop import simulate

    m = simulate(scenario, log_plan=False).metrics
    return {"tracking_rmse": m["tracking_rmse"], "tracking_max_error": m["tracking_max_error"],
            "verdict": m["verdict"], "reasons": [r["code"] for r in m.get("reasons", ())],
            "max_tilt": m["max_tilt"]}


def _row(flights: list[dict]) -> dict:
    rmse = [f["tracking_rmse"] for f in flights if math.isfinite(f["tracking_rmse"])]
    peaks = [f["tracking_max_error"] for f in flights if math.isfinite(f["tracking_max_error"])]
    crashed = sum(f["verdict"] == "failed" for f in flights)
    return {"flights": len(flights), "with_rmse": len(rmse), "mean_rmse": float(np.mean(rmse)) if rmse else math.nan,
            "max_error": float(max(peaks)) if peaks else math.nan, "crashed": crashed,
            "crash_share": crashed / len(flights) if flights else math.nan}


def run_table(*, smoke: bool, executor=None) -> dict:
    """Fly the reference set; returns references, flights and rows (per condition and column)."""
    refs = SMOKE_REFERENCES if smoke else tuple((s, v) for s in SHAPES for v in SPEEDS)
    conditions = SMOKE_CONDITIONS if smoke else tuple(CONDITIONS)
    columns = SMOKE_COLUMNS if smoke else tuple(COLUMNS)
    infos = [reference_info(s, v) for s, v in refs]
    flown = [i for i in infos if i["refused"] is None]
    cases = [(i["shape"], i["v_max"], col, cond) for i in flown for cond in conditions for col in columns]
    scenarios = [scenario_for(s, v, col, cond, duration=SMOKE_DURATION if smoke else
                              next(i for i in flown if (i["shape"], i["v_max"]) == (s, v))["duration"] + SETTLE)
                 for s, v, col, cond in cases]
    results = run_tasks(fly_case, scenarios, executor=executor, label="robust tracking flights")
    flights = [{"shape": s, "v_max": v, "column": col, "condition": cond, **r}
               for (s, v, col, cond), r in zip(cases, results)]
    rows = {cond: {col: _row([f for f in flights if f["condition"] == cond and f["column"] == col])
                   for col in columns} for cond in conditions}
    return {"references": infos, "flights": flights, "rows": rows, "columns": list(columns),
            "conditions": list(conditions)}


# -- campaign -----------------------------------------------------------------------------------

def load_spec(*, smoke: bool) -> CampaignSpec:
    spec = dataclasses.replace(CampaignSpec.load(SPEC), source=SPEC_NAME)
    return dataclasses.replace(spec, count=SMOKE_CAMPAIGN, base=spec.base.replace(duration=SMOKE_DURATION)) \
        if smoke else spec


def run_campaign(output: StudyOutput, *, smoke: bool, executor=None) -> dict:
    """The random campaign: verdicts, the failure boundary along delay and mass, a figure."""
    spec = load_spec(smoke=smoke)
    executor = executor or SerialExecutor()
    flights = spec.check_flights(spec.flights())
    try:
        run = fly_campaign(spec, executor, flights=flights)
    finally:
        isolation.shutdown_flight_processes()
    verdicts = [r["verdict"] for r in run.records]
    fields = {"plant_errors.input_delay": 0.0, "plant_errors.mass_scale": 1.0,
              "plant_errors.motor_time_constant": 0.0}
    values = {f: [float(_get(fl.scenario, f)) for fl in run.flights] for f in fields}
    bounds = {f: {k: boundary(values[f], verdicts, nominal, bad) for k, bad in
                  (("failed", ("failed",)), ("not_ok", ("failed", "degraded")))} for f, nominal in fields.items()}
    _campaign_figure(output, values, verdicts)
    return {"spec": SPEC_NAME, "count": spec.count, "seed": spec.seed, "seconds": run.seconds,
            "verdicts": {v: verdicts.count(v) for v in ("ok", "degraded", "failed")}, "boundary": bounds,
            "failure_share_by_delay": _share_by_band(values["plant_errors.input_delay"], verdicts)}


def _get(obj, dotted: str):
    for name in dotted.split("."):
        obj = getattr(obj, name)
    return obj


DELAY_BANDS = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05)  # s


def _share_by_band(delay, verdicts) -> list[dict]:
    d, bad = np.asarray(delay), np.asarray(verdicts) == "failed"
    out = []
    for lo, hi in zip(DELAY_BANDS[:-1], DELAY_BANDS[1:]):
        sel = (d >= lo) & (d < hi + (1e-12 if hi == DELAY_BANDS[-1] else 0.0))
        out.append({"from": lo, "to": hi, "flights": int(sel.sum()),
                    "failed_share": float(bad[sel].mean()) if sel.any() else math.nan})
    return out


def _campaign_figure(output: StudyOutput, values: dict, verdicts: list[str]) -> None:
    colors = {"ok": "tab:green", "degraded": "tab:orange", "failed": "tab:red"}
    fig, axes = new_figure(1, 2, width=10.0, row_height=3.6)
    delay = 1e3 * np.asarray(values["plant_errors.input_delay"])
    mass = np.asarray(values["plant_errors.mass_scale"])
    v = np.asarray(verdicts)
    ax = axes[0][0]
    for verdict, c in colors.items():
        sel = v == verdict
        if sel.any():
            ax.scatter(delay[sel], mass[sel], s=16, color=c, label=f"{verdict} ({sel.sum()})", linewidths=0)
    ax.set(xlabel="input delay (ms)", ylabel="mass scale (true / model)", title="verdict of each flight")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    bands = _share_by_band(values["plant_errors.input_delay"], verdicts)
    ax = axes[0][1]
    centres = [1e3 * (b["from"] + b["to"]) / 2 for b in bands]
    ax.bar(centres, [100 * b["failed_share"] if b["flights"] else 0.0 for b in bands], width=8.0, color="tab:red")
    for x, b in zip(centres, bands):
        ax.annotate(f"n={b['flights']}", (x, 1), ha="center", fontsize=7)
    ax.set(xlabel="input delay (ms)", ylabel="failed flights (%)", ylim=(0, 105), title="failure share per delay band")
    ax.grid(alpha=0.3)
    fig.suptitle(f"Robust-tracking campaign ({len(verdicts)} flights, defaults, 4 m/s ellipse)", fontsize=10)
    output.figure(fig, "robust_tracking_campaign.png")


# -- outputs ------------------------------------------------------------------------------------

def _cm(x) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{100 * x:.3g}"


def _cell(row: dict) -> str:
    note = "" if row["with_rmse"] == row["flights"] else f" ({row['with_rmse']} of {row['flights']})"
    return f"{_cm(row['mean_rmse'])}{note} / {_cm(row['max_error'])} / {100 * row['crash_share']:.0f} %"


def tables(table: dict, campaign: dict) -> list[dict]:
    flown = [r for r in table["references"] if r["refused"] is None]
    main = {"title": f"Robust tracking: {len(flown)} ellipse and lemniscate references (one lap, "
                     f"{min(r['peak_speed'] for r in flown):.2g}–{max(r['peak_speed'] for r in flown):.2g} m/s peak), "
                     "mean time-aligned RMSE (cm) / max error (cm) / crash share, per condition and column",
            "columns": ["condition", "target (defaults)", *(COLUMNS[c] for c in table["columns"])],
            "rows": [[CONDITIONS[cond][0], f"≤ {TARGET_CM[cond]:g} cm, no crash",
                      *(_cell(table["rows"][cond][c]) for c in table["columns"])] for cond in table["conditions"]]}
    b = campaign["boundary"]
    camp = {"title": f"Robust-tracking campaign ({campaign['count']} random flights, {SPEC_NAME}): verdicts "
                     f"{campaign['verdicts']}; failure boundary (≥ half of the neighbouring flights failed / not ok)",
            "columns": ["field", "failed", "not ok"],
            "rows": [[f, _where(b[f]["failed"]), _where(b[f]["not_ok"])] for f in b]}
    return [main, camp]


def _where(b: dict) -> str:
    if b.get("from_nominal"):
        return "from the nominal value on"
    parts = [f"< {b['below']:.3g}" if b.get("below") is not None else "",
             f"> {b['above']:.3g}" if b.get("above") is not None else ""]
    lo, hi = b.get("sampled") or (math.nan, math.nan)
    return (" and ".join(p for p in parts if p) or "none") + f" (sampled {lo:.3g}–{hi:.3g})"


def claims(table: dict, *, smoke: bool) -> list[Claim]:
    """Issue 19's robust-study targets for the defaults, each met or missed with the number."""
    note = " Smoke run: one short flight per condition." if smoke else ""
    out = []
    if "defaults" not in table["columns"]:
        return out
    for cond in table["conditions"]:
        row = table["rows"][cond]["defaults"]
        target = TARGET_CM[cond]
        met = row["crashed"] == 0 and row["with_rmse"] == row["flights"] and 100 * row["mean_rmse"] <= target
        out.append(Claim(
            0, f"Robust tracking with the defaults, {CONDITIONS[cond][0]}: mean time-aligned RMSE over the set "
               f"≤ {target:g} cm, no crash (issue 19).", "nonlinear",
            f"mean RMSE {_cm(row['mean_rmse'])} cm over {row['with_rmse']} of {row['flights']} references, max error "
            f"{_cm(row['max_error'])} cm, {row['crashed']} crashed.", met,
            ("target met." if met else "target missed: see the robust-tracking table; the verdict's reasons are in "
             "numbers.json.") + note))
    return out


# the replayed flight (smoke: the first case's reference, the last condition)
REPLAY = ("ellipse", 5.0, "defaults", "combined")


def _replay(output: StudyOutput, table: dict, *, smoke: bool) -> None:
    """One flight as a Meshcat replay: the defaults under every mismatch combined."""
    from drake_quad.simulation.closed_loop import simulate

    shape, speed, column, condition = (*SMOKE_REFERENCES[0], "defaults", SMOKE_CONDITIONS[-1]) if smoke else REPLAY
    info = next(i for i in table["references"] if (i["shape"], i["v_max"]) == (shape, speed))
    duration = SMOKE_DURATION if smoke else info["duration"] + SETTLE
    result = simulate(scenario_for(shape, speed, column, condition, duration=duration))
    output.replay(result, "robust_tracking_defaults_combined.html", reference_path=reference_waypoints(shape, speed))


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    t0 = time.perf_counter()
    table = run_table(smoke=smoke, executor=executor)
    t1 = time.perf_counter()
    campaign = run_campaign(output, smoke=smoke, executor=executor)
    t2 = time.perf_counter()
    _replay(output, table, smoke=smoke)
    table["seconds"] = {"table": t1 - t0, "campaign": t2 - t1, "replay": time.perf_counter() - t2}
    numbers = {"settings": {"a_max": A_MAX, "max_tilt": MAX_TILT, "settle": SETTLE, "state_noise": STATE_NOISE,
                            "force": FORCE, "smoke": smoke},
               **table, "campaign": campaign, "report_tables": tables(table, campaign)}
    output.json(numbers)
    return StudyResult(NAME, numbers, claims=claims(table, smoke=smoke))


def main(argv=None) -> int:
    return study_main(run, NAME, __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

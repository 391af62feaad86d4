"""Beyond the paper: a Monte-Carlo robustness campaign, and where the controller breaks.

The campaign is experiments/campaigns/robustness.yaml (240 flights, seed 2026), flown
with the library's campaign engine (drake_quad.campaign.spec / run / report; every
flight in a flight process of its worker) on the study's executor: point-to-point from a random start to
[1, 1, 1] m in 10 s on the nonlinear plant, N = 10, terminal cost β = 4, noise
σ = 1 cm, with random, unknown to the controller:

* mass ×0.7–1.3 and inertia ×0.5–2.0 of the nominal quadrotor;
* a constant wind, uniform in [−1, 1] N on x and y (world frame);
* the start (hover at t = 0) anywhere in [−1, 3] × [−1, 3] × [0, 2] m;
* the noise seed;

and, as a grid (every other flight), the paper's output-disturbance model or the
force model. Each flight gets the library's verdict (drake_quad.evaluation.verdict): ok,
degraded (e.g. ended more than 5 cm from the target, left the ±20° tilt bound) or
failed (e.g. tumbled, diverged).

The failure boundary along a field is drake_quad.campaign.report.boundary's: walking outward
from the base's value, the first run of neighbouring flights (in that field) of
which at least half are bad; it is computed per disturbance model.

    python -m drake_quad_experiments.robustness_campaign [--out results] [--smoke]
    drake-quad campaign --spec experiments/campaigns/robustness.yaml --out out/robustness
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from drake_quad.campaign import isolation
from drake_quad.campaign.executors import SerialExecutor, describe_executor
from drake_quad.campaign.report import summarize, write_outputs
from drake_quad.campaign.run import CampaignRun, fly_campaign
from drake_quad.campaign.spec import CampaignSpec
from drake_quad.viz.figures import new_figure
from drake_quad.viz.progress import ProgressBar

from .common import Claim, StudyOutput, StudyResult, study_main

SPEC = Path(__file__).resolve().parent / "campaigns" / "robustness.yaml"
SPEC_NAME = "experiments/campaigns/robustness.yaml"  # as the committed outputs name it, on any machine
SMOKE_COUNT = 8  # flights 0…7 of the same campaign (4 per model)
MODELS = {"input": "force model", "output": "output model (paper)"}
TARGET = np.array([1.0, 1.0, 1.0])
FIELDS = {  # analysis column → label, for the report's boundary table
    "plant_errors.mass_scale": "mass scale",
    "plant_errors.inertia_scale": "inertia scale",
    "|disturbance.wind_force|": "|wind| (N)",
    "start_distance": "start distance to the target (m)",
}
BAD = {"failed": "failed", "not_ok": "not ok"}


def load_spec(*, smoke: bool) -> CampaignSpec:
    spec = dataclasses.replace(CampaignSpec.load(SPEC), source=SPEC_NAME)
    return dataclasses.replace(spec, count=SMOKE_COUNT) if smoke else spec


def _subset(run: CampaignRun, model: str) -> CampaignRun:
    keep = [i for i, f in enumerate(run.flights) if f.scenario.disturbance.model == model]
    return dataclasses.replace(run, records=[run.records[i] for i in keep], flights=[run.flights[i] for i in keep])


def start_distance(run: CampaignRun) -> np.ndarray:
    """Distance from each flight's start to the target, m."""
    return np.array([np.linalg.norm(np.asarray(f.scenario.initial_position) - TARGET) for f in run.flights])


def _quantiles(values) -> dict:
    x = np.asarray(values, float)
    if not len(x):
        return {"flights": 0}
    return {"flights": int(len(x)), "median": float(np.median(x)), "max": float(x.max())}


def _model_numbers(run: CampaignRun) -> dict:
    from drake_quad.campaign.report import boundary

    s = summarize(run)
    verdicts = [r["verdict"] for r in run.records]
    bounds = {k: v for k, v in s["boundary"].items() if k in FIELDS}
    d = start_distance(run)
    nominal = float(np.linalg.norm(TARGET))  # the base starts at the origin
    bounds["start_distance"] = {key: boundary(d, verdicts, nominal, tuple(bad))
                                for key, bad in (("failed", ("failed",)), ("not_ok", ("failed", "degraded")))}
    flown = [r for r in run.records if r["verdict"] != "failed"]
    ok = [r for r in run.records if r["verdict"] == "ok"]
    return {
        "flights": s["flights"], "ok": s["ok"], "degraded": s["degraded"], "failed": s["failed"],
        "success_rate": s["success_rate"], "degraded_rate": s["degraded_rate"], "failure_rate": s["failure_rate"],
        "reasons": s["reasons"], "metrics": s["metrics"], "boundary": bounds,
        "ok_final_error": _quantiles([r["final_error"] for r in ok]),
        "ok_settling_time": _quantiles([r["settling_time"] for r in ok]),
        "missed_target": [{"index": r["index"], "reasons": r["reasons"], "final_error": r["final_error"],
                           "max_tilt": r["max_tilt"], "values": f.values}
                          for r, f in zip(run.records, run.flights) if r["verdict"] != "failed"
                          and any(c in r["reasons"] for c in ("target_not_reached", "no_progress"))][:20],
        "not_failed_missing_target": sum(any(c in r["reasons"] for c in ("target_not_reached", "no_progress"))
                                         for r in flown),
        "not_failed": len(flown),
    }


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    spec = load_spec(smoke=smoke)
    bar = ProgressBar("robustness campaign")
    executor = executor or SerialExecutor()
    flights = spec.check_flights(spec.flights())  # set up once before any flight, as drake-quad campaign does
    try:
        campaign = fly_campaign(spec, executor, flights=flights, progress=lambda done, total, failed: bar.count(
            done, total, f"flights, {failed} failed"))
    finally:
        isolation.shutdown_flight_processes()  # this process's, if the flights ran here
    files = write_outputs(output.folder, campaign, figures="summary" if smoke else "all")
    output.files += files
    by_model = {m: _model_numbers(_subset(campaign, m)) for m in MODELS}
    overall = campaign.summary
    numbers = {
        "settings": {"spec": SPEC_NAME, "count": spec.count, "seed": spec.seed,
                     "fingerprint": spec.fingerprint(), "smoke": smoke, "duration": spec.base.duration,
                     "horizon": spec.base.controller.mpc.horizon, "beta": spec.base.controller.mpc.beta,
                     "noise_std": spec.base.noise_std, "vary": spec.to_dict()["vary"]},
        "overall": {k: overall[k] for k in ("flights", "ok", "degraded", "failed", "success_rate", "degraded_rate",
                                             "failure_rate", "reasons")},
        "models": by_model,
        "timing": {"flights_seconds": campaign.seconds, "executor": describe_executor(executor),
                   "flights_per_second": spec.count / campaign.seconds if campaign.seconds > 0 else None},
        "report_tables": _tables(by_model, spec.count),
    }
    _map_figure(output, campaign)
    _replay_worst(output, campaign)
    output.json(numbers)
    return StudyResult("robustness_campaign", numbers, claims=claims(numbers, smoke=smoke))


# -- report -----------------------------------------------------------------------------------

def _pct(x) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f} %"


def _where(b: dict) -> str:
    """'< 0.80, > 1.6' from a boundary; 'none' where no side is mostly bad."""
    if b.get("from_nominal"):
        return f"everywhere sampled ({b['sampled'][0]:.3g}–{b['sampled'][1]:.3g})"
    parts = []
    if b.get("below") is not None:
        parts.append(f"< {b['below']:.3g}")
    if b.get("above") is not None:
        parts.append(f"> {b['above']:.3g}")
    lo, hi = b.get("sampled") or (math.nan, math.nan)
    return (" and ".join(parts) if parts else "none") + f" (sampled {lo:.3g}–{hi:.3g})"


def _tables(by_model: dict, count: int) -> list[dict]:
    rates = {
        "title": f"Robustness campaign: {count} random flights ({SPEC_NAME}), verdicts "
                 "per disturbance model",
        "columns": ["disturbance model", "flights", "ok", "degraded", "failed", "most frequent reasons",
                    "final error of ok flights, median / max (m)", "settling to 1 cm of ok flights, median (s)"],
        "rows": [],
    }
    for m, n in by_model.items():
        top = ", ".join(f"{k} {v}" for k, v in list(n["reasons"].items())[:4]) or "–"
        fe, st = n["ok_final_error"], n["ok_settling_time"]
        rates["rows"].append([MODELS[m], n["flights"], _pct(n["success_rate"]), _pct(n["degraded_rate"]),
                              _pct(n["failure_rate"]), top,
                              f"{fe['median']:.2g} / {fe['max']:.2g}" if fe["flights"] else "–",
                              f"{st['median']:.3g}" if st["flights"] else "–"])
    bounds = {
        "title": "Failure boundary of the robustness campaign: where along a field at least half of the "
                 "neighbouring flights are failed (or not ok), walking outward from the nominal value",
        "columns": ["field", *(f"{MODELS[m]}: {BAD[k]}" for m in by_model for k in BAD)],
        "rows": [[label, *(_where(by_model[m]["boundary"][field][k]) if field in by_model[m]["boundary"] else "–"
                           for m in by_model for k in BAD)] for field, label in FIELDS.items()],
    }
    return [rates, bounds]


def _replay_worst(output: StudyOutput, campaign: CampaignRun) -> None:
    """The worst flight (drake_quad.campaign.report.worst_index), flown again here with its plan
    logged, as a Meshcat replay."""
    from drake_quad.simulation.closed_loop import simulate

    position = campaign.summary["worst"]["position"]
    result = simulate(campaign.flights[position].scenario)
    output.replay(result, "robustness_campaign_worst.html")


def _map_figure(output: StudyOutput, campaign: CampaignRun) -> None:
    """Verdicts over (inertia, start distance) and (mass, |wind|), one column per model."""
    colors = {"ok": "tab:green", "degraded": "tab:orange", "failed": "tab:red"}
    fig, axes = new_figure(2, 2, width=11.0, row_height=3.6)
    for j, m in enumerate(MODELS):
        sub = _subset(campaign, m)
        verdicts = np.array([r["verdict"] for r in sub.records])
        inertia = np.array([f.scenario.plant_errors.inertia_scale for f in sub.flights])
        mass = np.array([f.scenario.plant_errors.mass_scale for f in sub.flights])
        wind = np.array([np.linalg.norm(f.scenario.disturbance.wind_force) for f in sub.flights])
        for i, (x, y, xl, yl) in enumerate(((inertia, start_distance(sub), "inertia scale (true / model)",
                                             "start distance to the target (m)"),
                                            (mass, wind, "mass scale (true / model)", "|wind| (N)"))):
            ax = axes[i][j]
            for v, c in colors.items():
                sel = verdicts == v
                if sel.any():
                    ax.scatter(x[sel], y[sel], s=14, color=c, label=f"{v} ({sel.sum()})", linewidths=0)
            ax.set(xlabel=xl, ylabel=yl, title=MODELS[m])
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Robustness campaign ({len(campaign.records)} flights): verdict of each flight", fontsize=10)
    output.figure(fig, "robustness_campaign_map.png")


# -- claims -------------------------------------------------------------------------------------

def claims(numbers: dict, *, smoke: bool) -> list[Claim]:
    note = " Smoke run: 8 flights." if smoke else ""
    force, paper = numbers["models"]["input"], numbers["models"]["output"]
    out = []
    ok = force["not_failed"] > 0 and force["not_failed_missing_target"] == 0
    out.append(Claim(
        0, "With the force model, every flight of the random campaign that keeps attitude control reaches its "
           "target (within 5 cm): mass ×0.7–1.3, wind up to 1.4 N and starts up to 3 m away are rejected.",
        "nonlinear",
        f"force model: {force['ok']} of {force['flights']} flights ok ({_pct(force['success_rate'])}), "
        f"{force['failed']} failed; of the {force['not_failed']} not failed, {force['not_failed_missing_target']} "
        "missed the target" + "".join(
            f"{'; ' if k else ': '}flight {f['index']} ({f['final_error']:.3g} m off, inertia "
            f"{f['values']['plant_errors.inertia_scale']:.3g}, tilt up to {math.degrees(f['max_tilt']):.0f}°)"
            for k, f in enumerate(force["missed_target"][:3])) + ".",
        ok,
        ("the force observer attributes every unmodelled acceleration (mass error, wind) to a force that the MPC "
         "and the target selection compensate; the flights it does not save lose attitude control (below)."
         if ok else "not met: some force-model flights ended more than 5 cm from the target without failing.")
        + note))
    missed = paper["not_failed"] > 0 and paper["not_failed_missing_target"] == paper["not_failed"]
    out.append(Claim(
        0, "The paper's output-disturbance model cannot reject a force: with the campaign's mass errors and wind "
           "no flight reaches its target.", "nonlinear",
        f"output model: {paper['ok']} of {paper['flights']} flights ok; all {paper['not_failed_missing_target']} of "
        f"the {paper['not_failed']} not failed ended more than 5 cm from the target."
        if missed else f"output model: {paper['ok']} of {paper['flights']} ok; {paper['not_failed_missing_target']}"
                       f" of {paper['not_failed']} not failed missed the target.",
        missed,
        ("the state is measured, so y − C·x = noise: the observer's d̂ stays near 0 whatever force acts, and the "
         "MPC's proportional action leaves a steady offset (0.5–1 m for 20 % mass error, robustness study)."
         if missed else "not met: some output-model flights reached the target despite a force error.") + note))
    b = force["boundary"].get("plant_errors.inertia_scale", {}).get("failed", {})
    b_out = paper["boundary"].get("plant_errors.inertia_scale", {}).get("failed", {})
    far = force["boundary"].get("start_distance", {}).get("failed", {})
    benign = b.get("below") is None and b.get("above") is None and b_out.get("below") is None \
        and b_out.get("above") is None
    out.append(Claim(
        0, "An inertia error alone does not destabilise the loop (the robustness study's +30 % case, "
           "generalised to ×0.5–2).", "nonlinear",
        f"failure boundary in the inertia scale: force model {_where(b)}, output model {_where(b_out)}; "
        f"in the start distance (force model): {_where(far)}.",
        benign,
        ("no majority of failed flights anywhere along the inertia scale." if benign else
         "the 10 Hz MPC commands the torques directly from a model with the nominal inertia: a lighter body "
         "turns farther per tick than predicted and the attitude loop overshoots until it tumbles (the watchdog "
         "stops it at 90°); robustness_campaign_map.png shows the verdicts over inertia and start distance. "
         "Real vehicles close an inner attitude loop at a higher rate.") + note))
    return out


def main(argv=None) -> int:
    return study_main(run, "robustness_campaign", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

"""Beyond the paper: plant errors that the controller does not know.

The controller's linear model is always the nominal quadrotor's; the simulated
nonlinear plant has a wrong mass (×0.8, ×1.2), a wrong inertia (×1.3), a constant
wind force F = [0.5, −0.3, 0] N in the world frame, or combinations. Each is flown
point-to-point from hover at the origin to y_ref = [1, 1, 1] m for 20 s, N = 20,
terminal cost β = 4 (the paper's disturbance-run settings), with the two disturbance
models of the library:

* ``output``: the paper's observer of an offset on the measured position,
  d̂⁺ = d̂ + L(y − C·x − d̂);
* ``input``: a force observer, ŵ⁺ = ŵ + L·B_force⁺(x_t − A x_{t−1} − B u_{t−1} − B_force ŵ)
  (in deviations), whose estimate the MPC and the target selection compensate.

No measurement offset and no noise: the state is measured exactly, so the output
model's y − C·x is 0 and its d̂ stays 0 whatever the plant does; noise would only blur
the offsets measured here. L = 0.1·I for both.

For a mass scale s and wind F, the force that makes the nominal model explain a
steady hover is, to first order in the tilt, ŵ = (F_x/s, F_y/s, (1 − s)·m·g): checked.

    python -m drake_quad_experiments.robustness [--out results] [--smoke]
"""

from __future__ import annotations

import math
import sys

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import PITCH, ROLL
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PlantErrors, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_many, study_main, tracking_error

TILT_ANGLES = [ROLL, PITCH]

HORIZON = 20
BETA = 4.0
TERMINAL = "cost"
DURATION, SMOKE_DURATION = 20.0, 5.0  # s
OBSERVER_GAIN = 0.1
WIND = (0.5, -0.3, 0.0)  # N, world frame
# name → (label, mass_scale, inertia_scale, wind)
CONDITIONS = {
    "nominal": ("nominal plant", 1.0, 1.0, (0.0, 0.0, 0.0)),
    "mass_0.8": ("mass −20 %", 0.8, 1.0, (0.0, 0.0, 0.0)),
    "mass_1.2": ("mass +20 %", 1.2, 1.0, (0.0, 0.0, 0.0)),
    "inertia_1.3": ("inertia +30 %", 1.0, 1.3, (0.0, 0.0, 0.0)),
    "wind": ("wind [0.5, −0.3, 0] N", 1.0, 1.0, WIND),
    "mass_1.2_wind": ("mass +20 % and wind", 1.2, 1.0, WIND),
    "all": ("mass −20 %, inertia +30 % and wind", 0.8, 1.3, WIND),
}
SMOKE_CONDITIONS = ("nominal", "mass_1.2", "inertia_1.3", "wind")
MODELS = {"output": "output model (paper)", "input": "force model"}
HEADLINE = ("all", "input")
SETTLE_TOL = 0.01  # m, settling time to 1 cm (metrics.flight_metrics' default)
STEADY_WINDOW = 2.0  # s: the steady offset is the mean error over the last 2 s
OFFSET_FREE = 0.01  # m: no steady offset = final error below 1 cm
OFFSET_VISIBLE = 0.05  # m: a steady offset = final error above 5 cm
SETTLE_SLACK = 1.0  # s: "barely changes the transient": settling within 1 s of the nominal plant's
RMSE_SLACK = 0.10  # and RMSE within 10 %
FORCE_REL_TOL, FORCE_ABS_TOL = 0.03, 0.05  # ŵ vs its first-order expectation: 3 % + 0.05 N


def scenario(condition: str, model: str, *, duration: float) -> Scenario:
    _, mass, inertia, wind = CONDITIONS[condition]
    return Scenario(plant="nonlinear", duration=duration, target=(1.0, 1.0, 1.0),
                    controller=ControllerSpec(mpc=MpcConfig(horizon=HORIZON, terminal=TERMINAL, beta=BETA)),
                    disturbance=DisturbanceSpec(wind_force=wind, model=model), noise_std=0.0,
                    observer_gain=OBSERVER_GAIN, plant_errors=PlantErrors(mass_scale=mass, inertia_scale=inertia))


def expected_force(condition: str) -> np.ndarray:
    """The world-frame force, in the nominal model's terms, that explains a steady hover
    of the erroneous plant (to first order in the tilt), N."""
    _, s, _, wind = CONDITIONS[condition]
    p = QuadrotorParams()
    return np.array([wind[0] / s, wind[1] / s, (1.0 - s) * p.mass * p.gravity])


def _fmt(x: float, digits: int = 3) -> str:
    if not math.isfinite(x):
        return "never"
    return f"{x:.{digits}g}"


def _secs(x: float) -> str:
    return "never" if not math.isfinite(x) else f"{x:.3g} s"


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    duration = SMOKE_DURATION if smoke else DURATION
    names = SMOKE_CONDITIONS if smoke else tuple(CONDITIONS)
    keys = [(c, m) for c in names for m in MODELS]
    results = run_many([scenario(c, m, duration=duration) for c, m in keys], executor=executor,
                       label="robustness flights", log_plan=True)
    numbers = {"settings": {"horizon": HORIZON, "beta": BETA, "terminal": TERMINAL, "duration": duration,
                            "observer_gain": OBSERVER_GAIN, "noise_std": 0.0, "target": [1.0, 1.0, 1.0],
                            "plant": "nonlinear"},
               "conditions": {c: {"label": CONDITIONS[c][0], "mass_scale": CONDITIONS[c][1],
                                  "inertia_scale": CONDITIONS[c][2], "wind_force": CONDITIONS[c][3]} for c in names},
               "runs": []}
    by_key = {}
    for (c, m), r in zip(keys, results):
        e = tracking_error(r)
        steady = r.t >= r.t[-1] - STEADY_WINDOW + 1e-9
        row = {
            "condition": c, "model": m, "final_error": float(e[-1]), "steady_offset": float(np.mean(e[steady])),
            "rmse": r.metrics["rmse"], "settling_time": r.metrics["settling_time"],
            "final_position": r.position[-1], "final_d_hat": r.d_hat[-1],
            "d_hat_unit": "N" if m == "input" else "m",
            "max_tilt_deg": float(np.degrees(np.max(np.abs(r.state[:, TILT_ANGLES])))),
            "max_angle_violation": r.metrics["max_angle_violation"],
            "max_input_violation": r.metrics["max_input_violation"],
            "fallback_count": r.metrics["fallback_count"], "solver_failures": r.metrics["solver_failures"],
        }
        if m == "input":
            expected = expected_force(c)
            row["expected_force"] = expected
            row["force_estimate_error"] = float(np.linalg.norm(r.d_hat[-1] - expected))
            row["force_estimate_tolerance"] = FORCE_REL_TOL * float(np.linalg.norm(expected)) + FORCE_ABS_TOL
        numbers["runs"].append(row)
        by_key[(c, m)] = (r, e, row)
    numbers["report_table"] = {
        "title": f"Robustness to unknown plant errors (nonlinear plant, N = {HORIZON}, terminal cost β = {BETA:g}, "
                 f"to [1, 1, 1] m in {duration:g} s, no noise)",
        "columns": ["plant error", "disturbance model", "final error (m)", f"mean error, last {STEADY_WINDOW:g} s (m)",
                    "RMSE (m)", f"settling to {SETTLE_TOL * 100:g} cm (s)", "final estimate d̂", "max tilt (°)"],
        "rows": [[CONDITIONS[row["condition"]][0], MODELS[row["model"]], _fmt(row["final_error"]),
                  _fmt(row["steady_offset"]), _fmt(row["rmse"]), _fmt(row["settling_time"]),
                  "[" + ", ".join(f"{v:.3g}" for v in row["final_d_hat"]) + f"] {row['d_hat_unit']}",
                  f"{row['max_tilt_deg']:.1f}"] for row in numbers["runs"]],
    }
    _figure(output, names, by_key, duration)
    output.json(numbers)
    headline = by_key[HEADLINE][0] if HEADLINE in by_key else results[-1]  # smoke: the last flight
    output.replay(headline, "robustness_all_errors_force_model.html")
    return StudyResult("robustness", numbers, claims=claims(numbers, smoke=smoke))


def _figure(output: StudyOutput, names, by_key, duration: float) -> None:
    fig, axes = new_figure(2, 2, width=12.0, row_height=3.6)
    x = np.arange(len(names))
    width = 0.38
    colors = {"output": "tab:orange", "input": "tab:blue"}
    floor = 1e-10
    for j, (field, title, log) in enumerate((("final_error", "final position error ‖p − y_ref‖ (m)", True),
                                            ("rmse", "RMSE of ‖p − y_ref‖ over the flight (m)", False))):
        ax = axes[0][j]
        for i, m in enumerate(MODELS):
            vals = np.array([by_key[(c, m)][2][field] for c in names])
            ax.bar(x + (i - 0.5) * width, np.maximum(vals, floor) if log else vals, width, color=colors[m],
                   label=MODELS[m])
        if log:
            ax.set_yscale("log")
            ax.set_ylim(floor, 100.0)  # room for the legend above the bars
            ax.axhline(OFFSET_FREE, color="black", ls="--", lw=0.8, label=f"{OFFSET_FREE * 100:g} cm")
        ax.set_xticks(x, [CONDITIONS[c][0] for c in names], rotation=20, ha="right", fontsize=7)
        ax.set(title=title, ylabel=title.split(" (")[0].split(" over")[0] + " (m)")
        ax.grid(alpha=0.3, axis="y", which="both")
        ax.legend(fontsize=7, loc="upper left", ncol=3 if log else 1)
    for j, m in enumerate(MODELS):
        ax = axes[1][j]
        for c in names:
            r, e, _ = by_key[(c, m)]
            ax.plot(r.t, e, lw=1.0, label=CONDITIONS[c][0])
        ax.set_yscale("log")
        ax.set_ylim(1e-9, 3.0)
        ax.set(title=f"tracking error over time, {MODELS[m]}", xlabel="time (s)", ylabel="‖p − y_ref‖ (m)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6, loc="lower left")
    fig.suptitle(f"Robustness to unknown plant errors: nonlinear plant, N = {HORIZON}, terminal cost β = {BETA:g}, "
                 f"{duration:g} s to [1, 1, 1] m (final errors below 10⁻¹⁰ m drawn at 10⁻¹⁰)", fontsize=9)
    output.figure(fig, "robustness.png")


def claims(numbers: dict, *, smoke: bool) -> list[Claim]:
    rows = {(r["condition"], r["model"]): r for r in numbers["runs"]}
    conds = list(numbers["conditions"])
    forced = [c for c in conds if numbers["conditions"][c]["mass_scale"] != 1.0
              or any(numbers["conditions"][c]["wind_force"])]
    note = " Smoke run: short flights." if smoke else ""
    out = []
    if forced:
        inp = max(rows[(c, "input")]["final_error"] for c in forced)
        outp = min(rows[(c, "output")]["final_error"] for c in forced)
        worst = max(forced, key=lambda c: rows[(c, "output")]["final_error"])
        d_hat_out = max(float(np.max(np.abs(rows[(c, "output")]["final_d_hat"]))) for c in forced)
        holds = inp < OFFSET_FREE and outp > OFFSET_VISIBLE
        out.append(Claim(
            0, "The force (input) disturbance model removes the steady offset caused by mass errors and wind; the "
               "paper's output model does not.", "nonlinear",
            f"final error over the {len(forced)} conditions with a mass error or wind: force model ≤ {inp:.2g} m; "
            f"output model ≥ {outp:.2g} m (up to {rows[(worst, 'output')]['final_error']:.2f} m, "
            f"{CONDITIONS[worst][0]}), its d̂ "
            + ("stays exactly 0." if d_hat_out == 0 else f"at most {d_hat_out:.1g} m."),
            holds,
            ("the output observer sees only y − C·x, which a force does not change (the state is measured): "
             "its d̂ stays 0 and the MPC's proportional action leaves a steady offset; the force observer "
             "attributes the unmodelled acceleration to a force that the MPC and the target compensate."
             if holds else f"not met: force model ≤ {OFFSET_FREE} m: {inp < OFFSET_FREE}, output model ≥ "
                           f"{OFFSET_VISIBLE} m: {outp > OFFSET_VISIBLE}.") + note))
    if "inertia_1.3" in conds:
        nom = {m: rows[("nominal", m)] for m in MODELS}
        ine = {m: rows[("inertia_1.3", m)] for m in MODELS}
        ok = all(ine[m]["final_error"] < OFFSET_FREE
                 and abs(ine[m]["settling_time"] - nom[m]["settling_time"]) <= SETTLE_SLACK
                 and abs(ine[m]["rmse"] - nom[m]["rmse"]) <= RMSE_SLACK * nom[m]["rmse"] for m in MODELS)
        out.append(Claim(
            0, "A 30 % inertia error leaves no steady offset with either model and barely changes the transient.",
            "nonlinear",
            "; ".join(f"{MODELS[m]}: final {ine[m]['final_error']:.1g} m, settling {_secs(ine[m]['settling_time'])} "
                      f"(nominal {_secs(nom[m]['settling_time'])}), RMSE {ine[m]['rmse']:.3f} m "
                      f"(nominal {nom[m]['rmse']:.3f} m)" for m in MODELS) + ".",
            ok,
            ("an inertia error scales the attitude loop's gain but adds no steady force: at hover the torques are "
             "zero whatever the inertia." if ok else
             f"not met: final error < {OFFSET_FREE} m, settling within {SETTLE_SLACK:g} s and RMSE within "
             f"{RMSE_SLACK:.0%} of the nominal plant's.") + note))
    est = [c for c in conds if c != "nominal"]
    if est:
        errs = {c: rows[(c, "input")]["force_estimate_error"] for c in est}
        ok = all(errs[c] <= rows[(c, "input")]["force_estimate_tolerance"] for c in est)
        worst = max(est, key=errs.get)
        out.append(Claim(
            0, "The force estimate is physically consistent: ŵ → (F_x/s, F_y/s, (1 − s)·m·g) for mass scale s and "
               "wind F.", "nonlinear",
            f"largest ‖ŵ − expected‖ at the end: {errs[worst]:.2g} N ({CONDITIONS[worst][0]}: ŵ = "
            f"[{', '.join(f'{v:.3f}' for v in rows[(worst, 'input')]['final_d_hat'])}] N, expected "
            f"[{', '.join(f'{v:.3f}' for v in rows[(worst, 'input')]['expected_force'])}] N).",
            ok,
            ("the estimate is the force the nominal model needs to explain the motion; the small remainder in z is "
             "the thrust lost to the tilt that holds against the wind (second order in the tilt)." if ok else
             f"not met: tolerance {FORCE_REL_TOL:.0%} of ‖expected‖ + {FORCE_ABS_TOL} N.") + note))
    worst_angle = max(r["max_angle_violation"] for r in numbers["runs"])
    worst_input = max(r["max_input_violation"] for r in numbers["runs"])
    fallbacks = sum(r["fallback_count"] for r in numbers["runs"])
    tilt = max(r["max_tilt_deg"] for r in numbers["runs"])
    ok = worst_angle <= 1e-9 and worst_input <= 1e-9 and fallbacks == 0
    out.append(Claim(
        0, "Under every plant error the constraints hold and every step is solved.", "nonlinear",
        f"{len(numbers['runs'])} flights: largest angle-bound violation {worst_angle:.1g} rad (largest tilt "
        f"{tilt:.1f}° of 20°), input-bound violation {worst_input:.1g}, {fallbacks} fallbacks.",
        ok,
        ("the bounds are enforced on the prediction; with these errors the true attitude stays well inside them."
         if ok else "not met: a bound was violated or a step fell back.") + note))
    return out


def main(argv=None) -> int:
    return study_main(run, "robustness", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

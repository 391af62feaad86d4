"""Figs. 4–5: the effect of the horizon N with and without the terminal ingredients.

Point-to-point flights from hover at the origin to y_ref = [1, 1, 1] m, 10 s
(100 steps of 0.1 s, the paper's), for N in {5, 8, 10, 15, 20}, once without
terminal cost and set (Fig. 4) and once with both (Fig. 5), on the nonlinear and
on the linear plant. Claim 1 (ERRATA.md): with the terminal ingredients N = 5
already converges; without them the error at small N stays large and only N ≈ 20
comes close.

    python -m drake_quad_experiments.fig04_05_horizon [--out results] [--smoke]
"""

from __future__ import annotations

import sys

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.simulation.scenario import ControllerSpec, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_many, study_main, tracking_error

HORIZONS = (5, 8, 10, 15, 20)
SMOKE_HORIZONS = (5, 20)
MODES = {"none": "no terminal cost or set (Fig. 4)", "cost+set": "terminal cost and set (Fig. 5)"}
PLANTS = ("nonlinear", "linear")
CONVERGED = 0.01  # m: "converges" = final error below 1 cm
LARGE = 0.1  # m: "stays large" = final error above 10 cm
CLOSE = 1.25  # "comes close": integrated error within 25 % of the terminal-ingredient run at the same N


def scenarios(*, smoke: bool) -> list[Scenario]:
    duration = 3.0 if smoke else 10.0
    horizons = SMOKE_HORIZONS if smoke else HORIZONS
    return [Scenario(plant=plant, duration=duration, controller=ControllerSpec(mpc=MpcConfig(horizon=N, terminal=mode)))
            for plant in PLANTS for mode in MODES for N in horizons]


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    runs = scenarios(smoke=smoke)
    results = run_many(runs, executor=executor, label="horizon sweep")
    numbers = {"horizons": sorted({s.controller.mpc.horizon for s in runs}), "runs": []}
    by_key = {}
    for s, r in zip(runs, results):
        e = tracking_error(r)
        key = (s.plant, s.controller.mpc.terminal, s.controller.mpc.horizon)
        by_key[key] = (r, e)
        numbers["runs"].append({
            "plant": s.plant, "terminal": s.controller.mpc.terminal, "horizon": s.controller.mpc.horizon,
            "final_error": float(e[-1]), "iae": float(np.sum(e) * s.dt), "error_at_2s": float(np.interp(2.0, r.t, e)),
            "fallback_count": r.metrics["fallback_count"], "first_feasible_tick": int(np.argmax(r.status == 0)),
            "max_angle_violation": r.metrics["max_angle_violation"],
        })
    for mode, title in MODES.items():
        fig, axes = new_figure(1, 2, width=10.0, row_height=3.4)
        for ax, plant in zip(axes[0], PLANTS):
            for N in numbers["horizons"]:
                r, e = by_key[(plant, mode, N)]
                ax.plot(r.t, e, label=f"N = {N}")
            ax.set(title=f"{plant} plant", xlabel="time (s)", ylabel="tracking error ‖p − y_ref‖ (m)")
            ax.grid(alpha=0.3)
            ax.legend()
        fig.suptitle(f"Effect of the horizon N: {title}")
        output.figure(fig, f"horizon_{mode.replace('+', '_')}.png")
    output.json(numbers)
    headline = by_key[("nonlinear", "cost+set", min(numbers["horizons"]))][0]
    output.replay(headline, "fig05_horizon_N5_terminal_set.html")
    return StudyResult("fig04_05_horizon", numbers, files=output.files, claims=claims(numbers, smoke=smoke))


def claims(numbers: dict, *, smoke: bool) -> list[Claim]:
    rows = {(r["plant"], r["terminal"], r["horizon"]): r for r in numbers["runs"]}
    n_small, n_big = min(numbers["horizons"]), max(numbers["horizons"])
    out = []
    for plant in PLANTS:
        with_set = rows[(plant, "cost+set", n_small)]
        without_small = rows[(plant, "none", n_small)]
        without_big, with_big = rows[(plant, "none", n_big)], rows[(plant, "cost+set", n_big)]
        converges = with_set["final_error"] < CONVERGED
        stays_large = without_small["final_error"] > LARGE
        close = without_big["iae"] <= CLOSE * with_big["iae"] and without_big["final_error"] < CONVERGED
        measured = (f"final error after {'3' if smoke else '10'} s: with cost+set N = {n_small}: "
                    f"{with_set['final_error']:.2g} m; without, N = {n_small}: {without_small['final_error']:.2g} m, "
                    f"N = {n_big}: {without_big['final_error']:.2g} m. Integrated error ∫‖e‖dt without/with at "
                    f"N = {n_big}: {without_big['iae']:.2f}/{with_big['iae']:.2f} m·s.")
        reason = ("the terminal set is out of reach from the origin for small N, so the first "
                  f"{with_set['first_feasible_tick']} solves at N = {n_small} are infeasible and the clipped LQR "
                  "fallback flies them; from then on the MPC is feasible and converges.")
        if not (converges and stays_large and close):
            failed = [name for name, ok in (("N = 5 converges", converges), ("small N stays large", stays_large),
                                            ("N = 20 comes close", close)) if not ok]
            reason = "not met: " + ", ".join(failed) + ". " + reason
        out.append(Claim(1, "", plant, measured, converges and stays_large and close, reason))
    return out


def main(argv=None) -> int:
    return study_main(run, "fig04_05_horizon", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

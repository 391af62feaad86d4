"""Fig. 10: what the terminal ingredients cost per control step.

Algorithm 1 of the paper recomputes the target (OTS) and the terminal set every
step when d ≠ 0. This study flies the paper's disturbance case — d = [0, 0.5, 0] m
on the measured position, σ = 0.01 m, L = 0.1·I, seed 0, N = 20, β = 4, nonlinear
plant — so that the noisy d̂, and with it x_ref, change at every tick, with four
controllers that differ only in the terminal ingredient:

* ``cost``: β·V_f, no set: a QP, drake_quad's default QP back end (DAQP on the condensed
  QP, hot-started; the paper's "scaling the terminal cost by β");
* ``cost_clarabel``: the same QP solved by Clarabel (separates the solver from the cone);
* ``set_exact``: β·V_f and X_f = {(x − x_ref)ᵀP(x − x_ref) ≤ c} (a Lorentz cone,
  Clarabel), c by the closed form (ERRATA.md), recomputed whenever the target moves;
* ``set_vertices``: the same with c by the paper's Algorithm 2 (2¹² vertices,
  c ← c/1.01 from 1), recomputed whenever the target moves (the paper's Fig. 10 "level set").

All four use the same β = 4, so the set is the only difference. Per-step wall time is
``result.solve_time`` (the controller's whole step: the level c when the target moved,
the solve, the unpacking; the OTS is a separate system, the same for all). Separately,
``terminal_level_set`` (the public "computeTSet", with the LQR precomputed via
``lqr_design=``) is timed per call for both methods on the targets the flight produced.

Timing: the flights run one after the other in this process (never through the
executor, so that they do not compete with each other for the cores), after a warm-up
flight of each method; the fast methods fly ``REPEATS`` times in an order rotated each
repetition, Algorithm 2 once (it takes ≈ 0.2–0.5 s per step, so its flight is
``VERTICES_DURATION`` long); level computations are interleaved. Medians and p95 over
all pooled steps. On a shared machine the numbers are indicative only: Algorithm 2's
time in particular depends on whether OpenBLAS's threads find free cores (measured on
2 cores: ≈ 40 ms per call when idle or with OPENBLAS_NUM_THREADS=1, 0.3–0.6 s when other
processes load the machine); the load average is recorded with the numbers.

Claim 4 (ERRATA.md): scaling the terminal cost by β is much cheaper than building the
level-set terminal set. "Much cheaper" = a median per-step time at least
``MUCH_CHEAPER`` times lower.

    python -m drake_quad_experiments.fig10_compute_time [--out results] [--smoke]
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.terminal import lqr, terminal_level_set
from drake_quad.evaluation.timing import timing_stats
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, study_main

HORIZON = 20
BETA = 4.0
OFFSET = (0.0, 0.5, 0.0)  # m, the paper's measured-position disturbance d
NOISE_STD = 0.01  # m
OBSERVER_GAIN = 0.1
SEED = 0
DURATION = 10.0  # s per flight of the fast methods
VERTICES_DURATION = 2.0  # s: Algorithm 2 costs ≈ 0.2–0.5 s per step
REPEATS = 3  # flights per fast method (pooled)
WARMUP_DURATION = 0.3  # s, one untimed flight per fast method first
LEVEL_CALLS = {"exact": 200, "vertices": 5}  # isolated terminal_level_set calls
SMOKE = dict(duration=0.5, vertices_duration=0.1, repeats=1, level_calls={"exact": 20, "vertices": 1})
MUCH_CHEAPER = 10.0  # "much cheaper": median per-step time ≥ 10× lower
CHEAPER = 1.5  # below this ratio the β-cost is not meaningfully cheaper

METHODS = {
    "cost": dict(terminal="cost", solver="auto", level_method="exact", label="β·V_f, no set (DAQP)"),
    "cost_clarabel": dict(terminal="cost", solver="clarabel", level_method="exact", label="β·V_f, no set (Clarabel)"),
    "set_exact": dict(terminal="cost+set", solver="auto", level_method="exact",
                      label="β·V_f + X_f, exact c (Clarabel)"),
    "set_vertices": dict(terminal="cost+set", solver="auto", level_method="vertices",
                         label="β·V_f + X_f, c by Algorithm 2 (Clarabel)"),
}
FAST = ("cost", "cost_clarabel", "set_exact")
COLORS = {"cost": "tab:green", "cost_clarabel": "tab:olive", "set_exact": "tab:blue", "set_vertices": "tab:red"}


def scenario(method: str, *, duration: float) -> Scenario:
    m = METHODS[method]
    return Scenario(
        plant="nonlinear", duration=duration,
        controller=ControllerSpec(mpc=MpcConfig(horizon=HORIZON, terminal=m["terminal"], beta=BETA, solver=m["solver"],
                                                level_method=m["level_method"])),
        disturbance=DisturbanceSpec(output_offset=OFFSET), noise_std=NOISE_STD, observer_gain=OBSERVER_GAIN,
        seed=SEED)


def timed_flights(*, smoke: bool) -> dict[str, list]:
    """Every method's flights, in this process, interleaved (see the module docstring)."""
    cfg = SMOKE if smoke else dict(duration=DURATION, vertices_duration=VERTICES_DURATION, repeats=REPEATS)
    for m in FAST:  # warm-up: imports, first solver calls, caches (set_exact warms the cone for set_vertices)
        simulate(scenario(m, duration=WARMUP_DURATION), log_plan=False)
    flights: dict[str, list] = {m: [] for m in METHODS}
    vertices_rep = cfg["repeats"] // 2  # Algorithm 2 flies once, in the middle repetition
    for rep in range(cfg["repeats"]):
        order = list(METHODS) if rep == vertices_rep else list(FAST)
        order = order[rep % len(order):] + order[:rep % len(order)]
        for m in order:
            duration = cfg["vertices_duration"] if m == "set_vertices" else cfg["duration"]
            flights[m].append(simulate(scenario(m, duration=duration), log_plan=(m == "cost" and rep == 0)))
    return flights


def level_timings(targets: list[tuple[np.ndarray, np.ndarray]], calls: dict) -> dict:
    """Per-call wall time and value of terminal_level_set (exact and vertices) on the
    flight's targets, the LQR precomputed; vertices calls interleaved with exact ones."""
    model = hover_linear_model(QuadrotorParams(), dt=0.1, discretization="euler")
    design = lqr(model)
    out = {m: {"times": [], "values": []} for m in ("exact", "vertices")}
    per_vertex = max(1, calls["exact"] // calls["vertices"])
    k = 0
    for _ in range(calls["vertices"]):
        for method, n in (("vertices", 1), ("exact", per_vertex)):
            for _ in range(n):
                x_ref, u_ref = targets[k % len(targets)]
                k += 1
                t0 = time.perf_counter()
                c = terminal_level_set(model, x_ref, u_ref, method=method, lqr_design=design)
                out[method]["times"].append(time.perf_counter() - t0)
                out[method]["values"].append(c)
    return out


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    # ``executor`` is deliberately unused: timed flights must not run concurrently.
    load_before = os.getloadavg()
    flights = timed_flights(smoke=smoke)
    numbers: dict = {"settings": {
        "horizon": HORIZON, "beta": BETA, "output_offset": OFFSET, "noise_std": NOISE_STD,
        "observer_gain": OBSERVER_GAIN, "seed": SEED, "plant": "nonlinear",
        "duration": flights["cost"][0].metrics["duration"],
        "vertices_duration": flights["set_vertices"][0].metrics["duration"],
        "repeats": len(flights["cost"]), "much_cheaper_ratio": MUCH_CHEAPER,
        # Context for the noise: the machine's load, and OpenBLAS's thread setting (Algorithm 2's
        # 4096×12 products run on OpenBLAS threads, which slow it down several times when other
        # processes occupy the cores).
        "load_average_1min_before": load_before[0],
        "blas_threads_env": os.environ.get("OPENBLAS_NUM_THREADS") or os.environ.get("OMP_NUM_THREADS") or "default",
        "cpu_count": os.cpu_count()}, "methods": {}}
    reference = flights["cost"][0]
    window = len(flights["set_vertices"][0].t)  # ticks of the Algorithm 2 flight
    for m, runs in flights.items():
        times = np.concatenate([r.solve_time for r in runs])
        first = np.concatenate([r.solve_time[:window] for r in runs])
        r0 = runs[0]
        n = min(len(r0.t), len(reference.t))
        numbers["methods"][m] = {
            "label": METHODS[m]["label"], "terminal": METHODS[m]["terminal"], "solver": METHODS[m]["solver"],
            "level_method": METHODS[m]["level_method"], "flights": len(runs),
            "per_step": timing_stats(times), "per_step_first_window": timing_stats(first),
            "non_optimal_steps": int(sum(np.sum(r.status != 0) for r in runs)),
            "fallback_count": int(sum(r.metrics["fallback_count"] for r in runs)),
            # The set never binds here: the methods fly the same flight (up to solver tolerance).
            "max_position_difference_vs_cost": float(np.max(np.abs(r0.position[:n] - reference.position[:n]))),
        }
    # Algorithm 1 recomputes the set whenever the target moves: it does so at every tick.
    moved = np.any(np.diff(reference.x_ref, axis=0) != 0, axis=1)
    numbers["target_moved_fraction"] = float(np.mean(moved)) if len(moved) else 0.0
    targets = list(zip(reference.x_ref, reference.u_ref))
    lv = level_timings(targets, SMOKE["level_calls"] if smoke else LEVEL_CALLS)
    numbers["level"] = {}
    for method, data in lv.items():
        values = np.array(data["values"])
        numbers["level"][method] = {**timing_stats(data["times"]), "c_min": float(values.min()),
                                    "c_max": float(values.max())}
    # The output model moves x_ref only in position, which no constraint involves: c is
    # the same at every tick, so recomputing it is (here) wasted work.
    exact_c = numbers["level"]["exact"]
    numbers["level"]["exact_c_spread_over_flight"] = exact_c["c_max"] - exact_c["c_min"]
    med = {m: numbers["methods"][m]["per_step"]["median_ms"] for m in METHODS}
    numbers["ratios"] = {
        "set_vertices_over_cost": med["set_vertices"] / med["cost"],
        "set_exact_over_cost": med["set_exact"] / med["cost"],
        "set_exact_over_cost_clarabel": med["set_exact"] / med["cost_clarabel"],
        "cost_clarabel_over_cost": med["cost_clarabel"] / med["cost"],
        "level_vertices_over_exact": numbers["level"]["vertices"]["median_ms"] / numbers["level"]["exact"]["median_ms"],
    }
    numbers["settings"]["load_average_1min_after"] = os.getloadavg()[0]
    _figure(output, flights, numbers)
    output.json(numbers)
    output.replay(reference, "fig10_beta_cost_disturbance.html")
    return StudyResult("fig10_compute_time", numbers, claims=claims(numbers, smoke=smoke))


def _figure(output: StudyOutput, flights: dict, numbers: dict) -> None:
    fig, axes = new_figure(1, 2, width=12.0, row_height=4.2)
    ax = axes[0][0]
    for m, runs in flights.items():
        r = runs[0]
        ax.plot(r.t, r.solve_time * 1e3, color=COLORS[m], lw=1.0, label=METHODS[m]["label"])
    for method, style in (("vertices", ":"), ("exact", "--")):
        ax.axhline(numbers["level"][method]["median_ms"], color="grey", ls=style, lw=1.0,
                   label=f"c alone, {'Algorithm 2' if method == 'vertices' else 'exact'} (median)")
    ax.set_yscale("log")
    ax.set(title="Wall time of each control step (first flight of each method)", xlabel="time (s)",
           ylabel="time per step (ms)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    ax = axes[0][1]
    rows = [(METHODS[m]["label"], numbers["methods"][m]["per_step"], COLORS[m]) for m in METHODS]
    rows += [("c alone: exact (closed form)", numbers["level"]["exact"], "lightsteelblue"),
             ("c alone: Algorithm 2 (vertices)", numbers["level"]["vertices"], "salmon")]
    med = np.array([s["median_ms"] for _, s, _ in rows])
    p95 = np.array([s["p95_ms"] for _, s, _ in rows])
    y = np.arange(len(rows))
    ax.barh(y, med, xerr=[np.zeros_like(med), np.maximum(p95 - med, 0)], color=[c for *_, c in rows],
            capsize=3)
    for yi, v, hi in zip(y, med, p95):
        ax.text(max(v, hi) * 1.3, yi, f"{v:.3g} ms", va="center", fontsize=7)
    ax.set_yticks(y, [name for name, *_ in rows], fontsize=7)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlim(med.min() / 5, p95.max() * 20)
    ax.set(title="Median per step (bar) and p95 (whisker)", xlabel="time (ms)")
    ax.grid(alpha=0.3, axis="x", which="both")
    fig.suptitle(f"Fig. 10: cost of the terminal ingredients, disturbance case (N = {HORIZON}, β = {BETA:g}, "
                 "target moves every tick; indicative timings on a shared machine)", fontsize=9)
    output.figure(fig, "fig10_compute_time.png")


def claims(numbers: dict, *, smoke: bool) -> list[Claim]:
    m, lv, ratio = numbers["methods"], numbers["level"], numbers["ratios"]
    cost, exact, vert = m["cost"]["per_step"], m["set_exact"]["per_step"], m["set_vertices"]["per_step"]
    clar = m["cost_clarabel"]["per_step"]
    base = (f"median (p95) per step: β·V_f with DAQP {cost['median_ms']:.2g} ms ({cost['p95_ms']:.2g}); "
            f"β·V_f + X_f with c by Algorithm 2 {vert['median_ms']:.3g} ms ({vert['p95_ms']:.3g}), "
            f"with exact c {exact['median_ms']:.2g} ms ({exact['p95_ms']:.2g})")
    out = []
    r = ratio["set_vertices_over_cost"]
    holds = r >= MUCH_CHEAPER
    out.append(Claim(4, "", "nonlinear",
                     f"Against the paper's Algorithm 2: {base}; ratio {r:.0f}×. Computing c alone: Algorithm 2 "
                     f"{lv['vertices']['median_ms']:.3g} ms, closed form {lv['exact']['median_ms'] * 1e3:.3g} µs "
                     f"per call ({ratio['level_vertices_over_exact']:.0f}×). Machine load average "
                     f"{numbers['settings']['load_average_1min_before']:.1f} on {numbers['settings']['cpu_count']} "
                     "cores (timings indicative).",
                     holds,
                     ("Algorithm 2 re-checks 2¹² vertices for every c ← c/1.01 from 1 (≈ 240 rounds) and, as in "
                      f"Algorithm 1, runs whenever the target moves: here at {numbers['target_moved_fraction']:.0%} "
                      "of the ticks (the noisy d̂ moves x_ref). Yet c never changes in this case "
                      f"(spread of the exact c over the flight: {lv['exact_c_spread_over_flight']:.1e}): the output "
                      "model moves x_ref only in position, which no constraint involves."
                      if holds else f"not met: ratio {r:.2g} < {MUCH_CHEAPER:g}.")
                     + (" Smoke run: a few steps only." if smoke else "")))
    r = ratio["set_exact_over_cost"]
    verdict = True if r >= MUCH_CHEAPER else (None if r >= CHEAPER else False)
    out.append(Claim(4, "", "nonlinear",
                     f"Against the exact closed-form c: β·V_f {cost['median_ms']:.2g} ms vs β·V_f + X_f "
                     f"{exact['median_ms']:.2g} ms per step ({r:.1f}×); the same QP with Clarabel "
                     f"{clar['median_ms']:.2g} ms, so the cone itself adds "
                     f"{ratio['set_exact_over_cost_clarabel']:.2f}× "
                     f"and the solver choice {ratio['cost_clarabel_over_cost']:.1f}×.",
                     verdict,
                     ("with the closed form, c costs microseconds and the remaining gap is the conic solve: "
                      "mostly the QP back end (a hot-started active-set DAQP) vs an interior-point solver, little "
                      "the cone itself; "
                      f"cheaper, but below the {MUCH_CHEAPER:g}× that 'much cheaper' requires here."
                      if verdict is None else
                      "the set is cheap with the closed form: the β-cost's advantage is small." if verdict is False else
                      "even with the closed form the set costs ≥ 10× more per step: mostly the solver (DAQP, "
                      "hot-started, against Clarabel's interior point), little the cone itself.")
                     + (" Smoke run: a few steps only." if smoke else "")))
    return out


def main(argv=None) -> int:
    return study_main(run, "fig10_compute_time", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

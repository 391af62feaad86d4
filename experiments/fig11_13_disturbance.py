"""Figs. 11–13: offset-free tracking with a constant offset on the measured position.

The paper's disturbance case (§V.D, ERRATA.md's numbers): from hover at the origin to
y_ref = [1, 1, 1] m with d = [0, 0.5, 0] m added to the measured position, noise
v ~ N(0, σ²) per axis with σ = 0.01 m, observer d̂⁺ = d̂ + L(y − C·x − d̂) with L = 0.1·I,
seed 0, N = 20, β = 4, 30 s, on the nonlinear and on the linear plant.

Terminal ingredient: the headline run uses the terminal cost β·V_f without a set
(``terminal="cost"``): β = 4 is the published code's setting for this run, and the
β-scaled cost is what the paper proposes in place of the set (§IV.B, eq. (11)). The
same flight with the set added (``"cost+set"``, exact c) is flown too: the set never
binds here, so both give the same flight (the difference is reported).

Measured:
* Fig. 11: the measured output y against y_ref, and the true position against
  y_ref − d. Offset-free means the *measured* output reaches y_ref; the true
  position then settles at y_ref − d = [1, 0.5, 1] m.
* Fig. 12: ‖d − d̂‖ over time. Since the state is measured, y − C·x = d + v exactly
  and the estimation error obeys e⁺ = (1 − L) e − L v, whatever the plant or the
  controller: without noise e_k = (1 − L)^{k+1} d (the diagram uses y_0 at once);
  with noise its steady standard deviation per axis is σ·sqrt(L/(2 − L)).
* Fig. 13: the optimal cost V*(x_t) and the decrease V*(x_{t+1}) − V*(x_t) ≤ −ℓ(x_t, u_t)
  as the paper checks it (each V* with its own tick's target), and with the target
  held fixed (V*(x_{t+1}) re-solved with tick t's target), which separates the
  moving target from the plant.
Also the same flights without noise (both errors → 0).

    python -m drake_quad_experiments.fig11_13_disturbance [--out results] [--smoke]
"""

from __future__ import annotations

import math
import sys

import numpy as np

from drake_quad.control.mpc import MpcController
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation.lyapunov import stage_costs
from drake_quad.evaluation.metrics import settling_time
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_many, run_tasks, study_main

HORIZON = 20
BETA = 4.0
OFFSET = (0.0, 0.5, 0.0)  # m, d on the measured position
NOISE_STD = 0.01  # m
OBSERVER_GAIN = 0.1  # L = 0.1·I
SEED = 0
DURATION, SMOKE_DURATION = 30.0, 3.0  # s
STEADY_FROM = 10.0  # s: the estimate's transient (time constant ≈ 1 s) is over
OFFSET_TOL = 0.01  # m: "reaches": the mean over the steady window within 1 cm
SETTLE_TOL = 0.02  # m: settling of the true position to y_ref − d
FLOOR_FACTOR = 1.5  # steady std of d − d̂ within [1/1.5, 1.5] × the theoretical floor
EXACT_TOL = 1e-6  # m: without noise, ‖d − d̂‖ at the end
REL_TOL, ABS_TOL = 1e-6, 1e-9  # a decrease is violated when the excess is above REL_TOL·V + ABS_TOL
REL_FLOOR = 1e-6  # costs below this are round-off for the relative excess
PLANTS = ("nonlinear", "linear")
# (plant, noisy, terminal): the flights
FLIGHTS = (("nonlinear", True, "cost"), ("nonlinear", True, "cost+set"), ("linear", True, "cost"),
           ("nonlinear", False, "cost"), ("linear", False, "cost"))
HEADLINE = ("nonlinear", True, "cost")


def scenario(plant: str, noisy: bool, terminal: str, *, duration: float) -> Scenario:
    return Scenario(plant=plant, duration=duration,
                    controller=ControllerSpec(mpc=MpcConfig(horizon=HORIZON, terminal=terminal, beta=BETA)),
                    disturbance=DisturbanceSpec(output_offset=OFFSET, model="output"),
                    noise_std=NOISE_STD if noisy else 0.0, observer_gain=OBSERVER_GAIN, seed=SEED)


def noise_floor(sigma: float = NOISE_STD, gain: float = OBSERVER_GAIN) -> float:
    """Steady std per axis of d − d̂ for d̂⁺ = (1 − L)d̂ + L(d + v), v ~ N(0, σ²): σ·sqrt(L/(2 − L))."""
    return sigma * math.sqrt(gain / (2.0 - gain))


def _weights(s: Scenario):
    return s.controller.mpc.Q, s.controller.mpc.R


def same_target_values(args) -> np.ndarray:
    """V*(x_{t+1}) re-solved with tick t's target (x_ref_t, u_ref_t), t = 0 … T−2 (NaN
    where that solve fell back). Module-level so that an executor can run it."""
    s, state, x_ref, u_ref = args
    s = s.resolved()  # the defaults of the fields it leaves unset (discretization, tracking, ...)
    model = hover_linear_model(dt=s.dt, discretization=s.discretization)
    mpc = MpcController(model, s.controller.mpc_config())
    return np.array([mpc.solve(state[k + 1], x_ref[k], u_ref[k]).cost for k in range(len(state) - 1)])


def _violations(excess, V) -> dict:
    ok = np.isfinite(excess) & np.isfinite(V)
    tol = REL_TOL * np.abs(V) + ABS_TOL
    bad = ok & (excess > tol)
    if not np.any(ok):
        return {"checked": 0, "violations": 0, "max_excess": math.nan, "max_relative_excess": math.nan}
    return {"checked": int(ok.sum()), "violations": int(bad.sum()), "max_excess": float(np.max(excess[ok])),
            # the excess relative to the cost at that tick (how much of V the violation is), over
            # the ticks whose cost is not round-off (V > REL_FLOOR)
            "max_relative_excess": (float(np.max(excess[big] / V[big])) if np.any(big := ok & (V > REL_FLOOR))
                                    else math.nan)}


def analyse(s: Scenario, r, V_next_same: np.ndarray) -> dict:
    s = s.resolved()
    t = r.t
    steady = t >= STEADY_FROM - 1e-9
    if not np.any(steady):
        steady = t >= t[-1] / 2
    e_vec = r.d - r.d_hat
    e = np.linalg.norm(e_vec, axis=1)
    y_ref, d = r.y_ref[-1], r.d[-1]
    ybar, pbar = r.y[steady].mean(axis=0), r.position[steady].mean(axis=0)
    std_axes = e_vec[steady].std(axis=0)
    floor = noise_floor(s.noise_std, s.observer_gain)
    k = np.arange(len(t))
    transient = np.linalg.norm(np.array(OFFSET)) * (1.0 - s.observer_gain) ** (k + 1)
    Q, R = _weights(s)
    ell = stage_costs(r.state, r.u, r.x_ref, r.u_ref, Q, R)
    V = r.cost
    moving = V[1:] - V[:-1] + ell[:-1]
    same = V_next_same - V[:-1] + ell[:-1]
    after = steady[:-1]
    return {
        "plant": s.plant, "noise_std": s.noise_std, "terminal": s.controller.mpc.terminal,
        "steady_from": float(t[steady][0]),
        "final_disturbance_error": float(e[-1]),
        "steady_disturbance_error_rms": float(np.sqrt(np.mean(e[steady] ** 2))),
        "steady_std_per_axis": std_axes, "steady_std_pooled": float(np.sqrt(np.mean(std_axes ** 2))),
        "theoretical_std_per_axis": floor, "theoretical_rms_norm": math.sqrt(3) * floor,
        "steady_std_ratio": float(np.sqrt(np.mean(std_axes ** 2)) / floor) if floor > 0 else math.nan,
        "max_deviation_from_noiseless_transient": float(np.max(np.abs(e - transient))),
        "y_ref_minus_d": y_ref - d, "mean_output_steady": ybar,
        "mean_output_error": float(np.linalg.norm(ybar - y_ref)),
        "mean_position_steady": pbar, "mean_position_error_vs_yref_minus_d": float(np.linalg.norm(pbar - (y_ref - d))),
        "mean_position_distance_to_yref": float(np.linalg.norm(pbar - y_ref)),
        "final_position": r.position[-1],
        "settling_time_to_yref_minus_d": settling_time(t, np.linalg.norm(r.position - (r.y_ref - r.d), axis=1),
                                                       SETTLE_TOL),
        "lyapunov_moving_target": _violations(moving, V[:-1]),
        "lyapunov_moving_target_after_steady": _violations(moving[after], V[:-1][after]),
        "lyapunov_fixed_target": _violations(same, V[:-1]),
        "fallback_count": r.metrics["fallback_count"], "max_angle_violation": r.metrics["max_angle_violation"],
        "max_input_violation": r.metrics["max_input_violation"],
        "_series": {"e": e, "e_vec": e_vec, "transient": transient, "V": V, "ell": ell, "moving": moving,
                    "same": same},
    }


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    duration = SMOKE_DURATION if smoke else DURATION
    runs = [scenario(*key, duration=duration) for key in FLIGHTS]
    results = run_many(runs, executor=executor, label="disturbance flights", log_plan=True)
    V_same = run_tasks(same_target_values, [(s, r.state, r.x_ref, r.u_ref) for s, r in zip(runs, results)],
                       executor=executor, label="fixed-target decrease")
    by_key = {key: (s, r, analyse(s, r, v)) for key, s, r, v in zip(FLIGHTS, runs, results, V_same)}
    numbers = {"settings": {"horizon": HORIZON, "beta": BETA, "output_offset": OFFSET, "noise_std": NOISE_STD,
                            "observer_gain": OBSERVER_GAIN, "seed": SEED, "duration": duration,
                            "steady_from": STEADY_FROM, "offset_tolerance": OFFSET_TOL,
                            "theoretical_std_per_axis": noise_floor()},
               "runs": [{k: v for k, v in a.items() if k != "_series"} for _, _, a in by_key.values()]}
    head = by_key[HEADLINE][1]
    with_set = by_key[("nonlinear", True, "cost+set")][1]
    numbers["cost_vs_cost_set_max_position_difference"] = float(np.max(np.abs(head.position - with_set.position)))
    _fig11(output, by_key)
    _fig12(output, by_key)
    _fig13(output, by_key)
    output.json(numbers)
    output.replay(head, "fig11_disturbance_rejection.html")
    return StudyResult("fig11_13_disturbance", numbers, claims=claims(numbers, smoke=smoke))


def _fig11(output, by_key):
    fig, axes = new_figure(3, 2, width=11.0, row_height=2.3, sharex=True)
    for col, plant in enumerate(PLANTS):
        _, r, _ = by_key[(plant, True, "cost")]
        for i, name in enumerate("xyz"):
            ax = axes[i][col]
            ax.plot(r.t, r.y[:, i], color="0.6", lw=0.7, label="measured y = p + d + v")
            ax.plot(r.t, r.position[:, i], color="tab:blue", lw=1.3, label="true position p")
            ax.plot(r.t, r.y_ref[:, i], color="black", ls="--", lw=1.1, label="y_ref")
            ax.plot(r.t, r.y_ref[:, i] - r.d[:, i], color="tab:red", ls=":", lw=1.3, label="y_ref − d")
            ax.set(ylabel=f"{name} (m)")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"{plant} plant")
            if i == 2:
                ax.set_xlabel("time (s)")
        axes[0][col].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Fig. 11: offset-free tracking, d = {list(OFFSET)} m on the measured position, σ = {NOISE_STD} m, "
                 f"N = {HORIZON}, β = {BETA:g} (terminal cost)", fontsize=9)
    output.figure(fig, "fig11_tracking.png")


def _fig12(output, by_key):
    fig, axes = new_figure(1, 2, width=11.0, row_height=3.6)
    ax = axes[0][0]
    styles = {("nonlinear", True, "cost"): ("tab:blue", "-", "nonlinear, σ = 0.01 m"),
              ("linear", True, "cost"): ("tab:orange", "--", "linear, σ = 0.01 m"),
              ("linear", False, "cost"): ("tab:green", "-", "linear, no noise")}
    for key, (color, ls, label) in styles.items():
        s, r, a = by_key[key]
        ax.plot(r.t, a["_series"]["e"], color=color, ls=ls, lw=1.1, label=label)
    a = by_key[HEADLINE][2]
    r = by_key[HEADLINE][1]
    ax.plot(r.t, a["_series"]["transient"], color="black", ls=":", lw=1.2, label="‖d‖·(1 − L)^(k+1) (theory, no noise)")
    ax.axhline(a["theoretical_rms_norm"], color="tab:red", ls="-.", lw=1.0,
               label=f"noise floor √3·σ·√(L/(2−L)) = {a['theoretical_rms_norm'] * 1e3:.2f} mm")
    ax.set_yscale("log")
    ax.set_ylim(1e-6, 1.0)
    ax.set(title="Estimation error ‖d − d̂‖", xlabel="time (s)", ylabel="‖d − d̂‖ (m)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[0][1]
    floor = a["theoretical_std_per_axis"]
    for i, (name, color) in enumerate(zip("xyz", ("tab:blue", "tab:orange", "tab:green"))):
        ax.plot(r.t, a["_series"]["e_vec"][:, i] * 1e3, color=color, lw=0.9,
                label=f"{name}: steady std {a['steady_std_per_axis'][i] * 1e3:.2f} mm")
    ax.axhspan(-2e3 * floor, 2e3 * floor, color="tab:red", alpha=0.12, label=f"±2σ·√(L/(2−L)) = ±{2e3 * floor:.2f} mm")
    ax.set_ylim(-12 * floor * 1e3, 12 * floor * 1e3)
    ax.set(title="Per axis, nonlinear plant with noise (zoomed)", xlabel="time (s)", ylabel="d − d̂ (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Fig. 12: disturbance estimate, L = {OBSERVER_GAIN}·I (the estimate sees only y − C·x = d + v, "
                 "so it is the same on both plants)", fontsize=9)
    output.figure(fig, "fig12_disturbance_error.png")


def _fig13(output, by_key):
    fig, axes = new_figure(1, 2, width=11.0, row_height=3.8)
    costs, decrease = axes[0]
    for key, color, label in ((HEADLINE, "tab:blue", "nonlinear, σ = 0.01 m"),
                              (("linear", False, "cost"), "tab:green", "linear, no noise")):
        _, r, a = by_key[key]
        series = a["_series"]
        costs.plot(r.t, np.maximum(series["V"], 1e-16), color=color, lw=1.3, label=f"V*(x_t), {label}")
        costs.plot(r.t, np.maximum(series["ell"], 1e-16), color=color, ls=":", lw=1.0, label=f"ℓ(x_t, u_t), {label}")
        decrease.plot(r.t[:-1], series["moving"], color=color, lw=1.0, label=f"target of each tick, {label}")
        decrease.plot(r.t[:-1], series["same"], color=color, ls="--", lw=1.0, label=f"target held fixed, {label}")
    costs.set_yscale("log")
    costs.set_ylim(1e-12, 20)
    costs.set(title="Optimal cost and stage cost", xlabel="time (s)", ylabel="cost (–)")
    costs.grid(alpha=0.3, which="both")
    costs.legend(fontsize=7, loc="upper right")
    decrease.axhline(0.0, color="black", lw=0.8)
    decrease.set_yscale("symlog", linthresh=1e-6)
    decrease.set(title="Decrease: V*(x⁺) − V*(x) + ℓ(x, u) ≤ 0 ? (symlog)", xlabel="time (s)",
                 ylabel="excess (–; > 0 violates)")
    decrease.grid(alpha=0.3)
    decrease.legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 13: Lyapunov decrease of the offset-free MPC (Q = 0.1·I, R = 0.01·I, β = 4)", fontsize=9)
    output.figure(fig, "fig13_lyapunov.png")


def claims(numbers: dict, *, smoke: bool) -> list[Claim]:
    rows = {(r["plant"], r["noise_std"] > 0, r["terminal"]): r for r in numbers["runs"]}
    out = []
    for plant in PLANTS:
        noisy, clean = rows[(plant, True, "cost")], rows[(plant, False, "cost")]
        ratio = noisy["steady_std_ratio"]
        estimate_ok = (1 / FLOOR_FACTOR <= ratio <= FLOOR_FACTOR) and clean["final_disturbance_error"] < EXACT_TOL
        offset_free = (noisy["mean_output_error"] < OFFSET_TOL
                       and noisy["mean_position_error_vs_yref_minus_d"] < OFFSET_TOL
                       and clean["mean_output_error"] < OFFSET_TOL)
        lm, lf = noisy["lyapunov_moving_target"], noisy["lyapunov_fixed_target"]
        cm, cf = clean["lyapunov_moving_target"], clean["lyapunov_fixed_target"]
        decrease = lm["violations"] == 0
        measured = (
            f"σ = {NOISE_STD} m: steady std of d − d̂ {noisy['steady_std_pooled'] * 1e3:.2f} mm per axis vs "
            f"σ·√(L/(2−L)) = {noisy['theoretical_std_per_axis'] * 1e3:.2f} mm ({ratio:.2f}×); mean measured output "
            f"over t ≥ {noisy['steady_from']:g} s {noisy['mean_output_error'] * 1e3:.1f} mm from y_ref, true position "
            f"{noisy['mean_position_error_vs_yref_minus_d'] * 1e3:.1f} mm from y_ref − d "
            f"({noisy['mean_position_distance_to_yref']:.2f} m from y_ref). Decrease V*(x⁺) − V*(x) ≤ −ℓ violated "
            f"at {lm['violations']}/{lm['checked']} ticks (max excess {lm['max_excess']:.2g}), with the target held "
            f"fixed at {lf['violations']}/{lf['checked']}. No noise: final ‖d − d̂‖ = "
            f"{clean['final_disturbance_error']:.1e} m, output error {clean['mean_output_error']:.1e} m; decrease "
            f"violated at {cm['violations']}/{cm['checked']} ticks "
            f"({cm['violations'] - clean['lyapunov_moving_target_after_steady']['violations']} of them before "
            f"{clean['steady_from']:g} s), with the target fixed at {cf['violations']}/{cf['checked']}.")
        why = [
            "d̂ converges as e_k = (1−L)^(k+1)·d to the noise floor "
            f"(max deviation from that law without noise {clean['max_deviation_from_noiseless_transient']:.1e} m)"
            if estimate_ok else
            f"not met: estimate (ratio {ratio:.2f}, noiseless {clean['final_disturbance_error']:.1e} m)",
            "offset-free in the measured output y (the paper's sense); the true position settles at y_ref − d "
            f"= {[round(float(v), 3) for v in noisy['y_ref_minus_d']]} m, as it must when d is an offset of the sensor"
            if offset_free else "not met: the output does not reach y_ref",
        ]
        if decrease:
            why.append("the decrease holds at every tick")
        else:
            why.append(
                "the decrease as the paper checks it fails: every tick's noisy d̂ moves x_ref, so V*(x⁺) is measured "
                "against another target than V*(x); it holds only once d̂ has settled without noise"
                + (" and, with the target held fixed, at every tick on the linear plant (the model is exact)"
                   if plant == "linear" and lf["violations"] == 0 and cf["violations"] == 0 else
                   f"; with the target held fixed it still fails at some ticks here (plant–model mismatch, up to "
                   f"{lf['max_relative_excess']:.1%} of V*)" if plant == "nonlinear" else ""))
        verdict = (True if (estimate_ok and offset_free and decrease)
                   else None if (estimate_ok and offset_free) else False)
        reason = "; ".join(why) + "." + (" Smoke run: 3 s only." if smoke else "")
        out.append(Claim(5, "", plant, measured, verdict, reason))
    return out


def main(argv=None) -> int:
    return study_main(run, "fig11_13_disturbance", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

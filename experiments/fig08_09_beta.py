"""Figs. 8–9: scaling the terminal cost by β at a short horizon (N = 3).

Point-to-point flights from hover at the origin to y_ref = [1, 1, 1] m, 20 s, on the
nonlinear and on the linear plant, with N = 3 and terminal cost βV_f (V_f = eᵀPe, no
terminal set) for β in {0.01, 0.1, 0.5, 1, 2, 4, 10}: the paper's sweep
{0.01, 0.1, 1, 2, 4, 10} plus 0.5 (between "breaks the decrease" and "keeps it").

Measured:
* the tracking error ‖p − y_ref‖ per β (Fig. 8); "unstable" = the flight diverged
  (a non-finite state, |φ| or |θ| ≥ π/2, or an error above 100 m) or its final error is
  above its initial one; "converges" = final error below 1 cm;
* the Lyapunov decrease per ERRATA.md (Fig. 9), the quantity that matters, not the
  published code's plot of βV_f(x_N) next to a stage cost:
  (a) closed loop: V_N*(x_{k+1}) − V_N*(x_k) + ℓ(x_k, u_k) ≤ 0 per step (the nominal test
      is the linear plant; the nonlinear plant is reported too);
  (b) terminal law: βV_f(A_K e) − βV_f(e) ≤ −ℓ(e, Ke) at sample states e of the terminal
      set (A_K = A + BK, K and P from the DARE). Since A_KᵀPA_K − P = −(Q + KᵀRK), the
      left side is −β·ℓ(e, Ke): the inequality holds iff β ≥ 1. Checked numerically.
Claim 3 (ERRATA.md): with N = 3, β = 0.01 is unstable and β ≥ 1 converges; β = 0.1
breaks the Lyapunov decrease.

A diverging flight must not take the study down: each flight runs through ``fly``,
which retries with half the duration when the simulation raises, and the analysis
stops at the first diverged tick.

    python -m drake_quad_experiments.fig08_09_beta [--out results] [--smoke] [--workers N]
"""

from __future__ import annotations

import math
import sys

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.target_selection import TargetSelector
from drake_quad.control.terminal import terminal_set
from drake_quad.evaluation.lyapunov import lyapunov_decrease, stage_costs
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import PITCH, ROLL
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import ControllerSpec, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_tasks, study_main, tracking_error

TILT_ANGLES = [ROLL, PITCH]

PLANTS = ("nonlinear", "linear")
HORIZON = 3
BETAS = (0.01, 0.1, 0.5, 1.0, 2.0, 4.0, 10.0)
SMOKE_BETAS = (0.01, 1.0)
DURATION = 20.0  # s: long enough to see the β = 0.01 flight grow
SMOKE_DURATION = 4.0
LATE_WINDOW = 5.0  # s: the error's growth factor e(T)/e(T − 5 s) (T/4 in smoke runs)
TARGET = (1.0, 1.0, 1.0)  # m
CONVERGED = 0.01  # m: "converges" = final error below 1 cm
DIVERGED_ANGLE = math.pi / 2  # rad: the Euler angles are singular there
DIVERGED_ERROR = 100.0  # m
MIN_RETRY_DURATION = 1.0  # s: a failing flight is retried with half the duration down to this
LYAP_REL_TOL = 1e-5  # V_{k+1} − V_k + ℓ_k ≤ 1e-5·V_k + 1e-6 counts as ≤ 0: the optimal costs are only as
# accurate as OSQP's eps_abs = eps_rel = 1e-6 (measured: β = 1 on the linear plant, V_N* is off xᵀPx by ≤ 4.3e-7)
LYAP_ABS_TOL = 1e-6
LAW_SAMPLES = 2000  # sample states of the terminal set for check (b)
SMOKE_LAW_SAMPLES = 200
SAMPLE_SEED = 0
LAW_TOL = 1e-9  # relative to ℓ(e, Ke)
Q_WEIGHT, R_WEIGHT = 0.1, 0.01  # the scenario's defaults (ControllerSpec)


def scenarios(*, smoke: bool) -> list[Scenario]:
    duration = SMOKE_DURATION if smoke else DURATION
    betas = SMOKE_BETAS if smoke else BETAS
    return [Scenario(plant=plant, duration=duration, target=TARGET,
                     controller=ControllerSpec(mpc=MpcConfig(horizon=HORIZON, terminal="cost", beta=beta)))
            for plant in PLANTS for beta in betas]


def fly(scenario: Scenario):
    """(SimulationResult or None, [error messages]): simulate, retrying with half the
    duration (down to MIN_RETRY_DURATION) when the simulation raises."""
    errors, duration = [], scenario.duration
    while duration >= MIN_RETRY_DURATION:
        try:
            return simulate(scenario.replace(duration=duration), log_plan=True), errors
        except Exception as e:  # a diverging plant: integrator failure, non-finite port values, ...
            errors.append(f"{duration:g} s: {type(e).__name__}: {str(e)[:200]}")
            duration /= 2
    return None, errors


def diverged_tick(result) -> int | None:
    """First tick whose state is non-finite, |φ| or |θ| ≥ π/2, or error > DIVERGED_ERROR (None if none)."""
    x = result.state
    bad = ~np.all(np.isfinite(x), axis=1)
    with np.errstate(invalid="ignore"):
        bad |= np.max(np.abs(x[:, TILT_ANGLES]), axis=1) >= DIVERGED_ANGLE
        bad |= tracking_error(result) > DIVERGED_ERROR
    idx = np.flatnonzero(bad)
    return int(idx[0]) if len(idx) else None


def analyse(scenario: Scenario, result, errors, ts, late_window: float) -> dict:
    """Numbers of one flight (see the module docstring); arrays prefixed '_' are for the figures."""
    row = {"plant": scenario.plant, "beta": scenario.controller.mpc.beta, "errors": errors,
           "flown_duration": None if result is None else float(result.t[-1] + scenario.dt)}
    if result is None:
        return {**row, "verdict": "unstable", "diverged_at": 0.0, "final_error": math.inf,
                "lyapunov": {"checked": 0, "violations": 0, "max_excess": math.nan}}
    k_div = diverged_tick(result)
    end = len(result.t) if k_div is None else k_div
    t, e = result.t[:end], tracking_error(result)[:end]
    Q, R = Q_WEIGHT * np.eye(12), R_WEIGHT * np.eye(4)
    ell = stage_costs(result.state[:end], result.u[:end], result.x_ref[:end], result.u_ref[:end], Q, R)
    V = result.cost[:end]
    lyap = lyapunov_decrease(V, ell, rel_tol=LYAP_REL_TOL, abs_tol=LYAP_ABS_TOL)
    excess = V[1:] - V[:-1] + ell[:-1]  # ≤ 0 is the decrease
    # Predicted terminal states x_N: inside X_f? and the terminal-law inequality there.
    eN = result.plan[:end, -1, :] - result.x_ref[:end]
    P, K, A_K = ts.lqr.P, ts.lqr.K, ts.lqr.A_K
    vN = np.einsum("ij,jk,ik->i", eN, P, eN)
    inside = vN <= ts.c
    after = np.flatnonzero(~inside)
    k_late = int(round(late_window / scenario.dt))
    final = float(e[-1])
    diverged = k_div is not None or bool(errors)
    if diverged or final > e[0]:
        verdict = "unstable"
    elif final < CONVERGED:
        verdict = "converges"
    else:
        verdict = "slow"  # decreasing but not within CONVERGED by the end
    law_excess_N = scenario.controller.mpc.beta * (np.einsum("ij,jk,ik->i", eN @ A_K.T, P, eN @ A_K.T) - vN) \
        + np.einsum("ij,jk,ik->i", eN, Q, eN) + np.einsum("ij,jk,ik->i", eN @ K.T, R, eN @ K.T)
    return {
        **row, "verdict": verdict, "diverged_at": None if k_div is None else float(result.t[k_div]),
        "initial_error": float(e[0]), "final_error": final, "max_error": float(e.max()),
        "error_at": {f"{s:g}": float(np.interp(s, t, e)) for s in (2.0, 5.0, 10.0, 15.0, 20.0) if s <= t[-1]},
        "late_growth": float(e[-1] / e[-1 - k_late]) if len(e) > k_late and e[-1 - k_late] > 0 else math.nan,
        "max_abs_angle": float(np.max(np.abs(result.state[:end, TILT_ANGLES]))),
        "fallback_count": int(np.sum(result.fallback[:end] != 0)),
        "lyapunov": lyap,
        "terminal_state_in_Xf_fraction": float(np.mean(inside)),
        "terminal_state_in_Xf_from": (float(t[after[-1] + 1]) if len(after) and after[-1] + 1 < len(t)
                                      else (float(t[0]) if not len(after) else None)),
        "terminal_law_max_relative_excess_at_xN": float(np.max(law_excess_N / np.maximum(
            np.einsum("ij,jk,ik->i", eN, Q, eN) + np.einsum("ij,jk,ik->i", eN @ K.T, R, eN @ K.T), 1e-300))),
        "_t": t, "_e": e, "_excess": excess,
    }


def terminal_law_check(ts, betas, num_samples: int) -> dict:
    """Check (b): βV_f(A_K e) − βV_f(e) vs −ℓ(e, Ke) at sample states e of X_f."""
    rng = np.random.default_rng(SAMPLE_SEED)
    boundary = ts.boundary_samples(num_samples, SAMPLE_SEED)
    radius = 10.0 ** rng.uniform(-3.0, 0.0, size=(num_samples, 1))  # log-uniform: ℓ spreads over 6 decades
    e = np.vstack([boundary * radius, ts.extreme_points()])
    P, K, A_K = ts.lqr.P, ts.lqr.K, ts.lqr.A_K
    Q, R = Q_WEIGHT * np.eye(12), R_WEIGHT * np.eye(4)
    Vf = np.einsum("ij,jk,ik->i", e, P, e)
    Vf_next = np.einsum("ij,jk,ik->i", e @ A_K.T, P, e @ A_K.T)
    ell = np.einsum("ij,jk,ik->i", e, Q, e) + np.einsum("ij,jk,ik->i", e @ K.T, R, e @ K.T)
    identity = A_K.T @ P @ A_K - P + Q + K.T @ R @ K
    per_beta = {}
    for beta in betas:
        rel = (beta * (Vf_next - Vf) + ell) / ell  # ≤ 0 ⇔ the decrease holds at that state
        per_beta[f"{beta:g}"] = {"beta": beta, "max_relative_excess": float(rel.max()),
                                 "min_relative_excess": float(rel.min()), "expected": 1.0 - beta,
                                 "holds": bool(rel.max() <= LAW_TOL)}
    return {"num_states": len(e), "c": ts.c, "dare_identity_residual": float(np.abs(identity).max() / np.abs(P).max()),
            "per_beta": per_beta, "_ell": ell, "_dVf": Vf_next - Vf}


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    runs = scenarios(smoke=smoke)
    flights = run_tasks(fly, runs, executor=executor, label="beta sweep")
    model = hover_linear_model(QuadrotorParams(), dt=runs[0].dt)
    target = TargetSelector(model).select(np.array(TARGET))
    ts = terminal_set(model, target.x_ref, target.u_ref, Q=Q_WEIGHT * np.eye(12), R=R_WEIGHT * np.eye(4))
    betas = SMOKE_BETAS if smoke else BETAS
    late = runs[0].duration / 4 if smoke else LATE_WINDOW
    rows = [analyse(s, r, err, ts, late) for s, (r, err) in zip(runs, flights)]
    law = terminal_law_check(ts, betas, SMOKE_LAW_SAMPLES if smoke else LAW_SAMPLES)
    figures(output, rows, law, betas)
    strip = lambda d: {k: v for k, v in d.items() if not k.startswith("_")}  # noqa: E731
    numbers = {"horizon": HORIZON, "betas": list(betas), "duration": runs[0].duration, "target": TARGET,
               "converged": CONVERGED, "lyapunov_tolerance": {"rel": LYAP_REL_TOL, "abs": LYAP_ABS_TOL},
               "runs": [strip(r) for r in rows], "terminal_law": strip(law)}
    output.json(numbers)
    by = {(s.plant, s.controller.mpc.beta): r for s, (r, _) in zip(runs, flights)}
    headline = by.get(("nonlinear", betas[0])) or by.get(("nonlinear", 1.0))
    if headline is not None:
        output.replay(headline, f"fig08_beta_{betas[0]:g}_N{HORIZON}.html")
    return StudyResult("fig08_09_beta", numbers, claims=claims(numbers))


def figures(output, rows, law, betas):
    colors = {b: f"C{i}" for i, b in enumerate(betas)}
    fig, axes = new_figure(1, 2, width=12.0, row_height=3.8, sharey=True)
    for ax, plant in zip(axes[0], PLANTS):
        for r in rows:
            if r["plant"] == plant and "_t" in r:
                ax.semilogy(r["_t"], np.maximum(r["_e"], 1e-12), color=colors[r["beta"]],
                            label=f"β = {r['beta']:g} ({r['verdict']})")
        ax.axhline(CONVERGED, color="k", lw=0.8, ls="-.", label=f"{100 * CONVERGED:.0f} cm")
        ax.set(title=f"{plant} plant", xlabel="time (s)", ylabel="tracking error ‖p − y_ref‖ (m)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"Fig. 8: effect of the terminal-cost scale β, N = {HORIZON}, terminal cost βV_f, no terminal set")
    output.figure(fig, "fig08_tracking_error.png")

    fig, axes = new_figure(1, 2, width=12.0, row_height=3.8, sharey=True)
    for ax, plant in zip(axes[0], PLANTS):
        for r in rows:
            if r["plant"] == plant and "_excess" in r and len(r["_excess"]):
                ax.plot(r["_t"][:-1], r["_excess"], color=colors[r["beta"]], drawstyle="steps-post",
                        label=f"β = {r['beta']:g}: {r['lyapunov']['violations']}/{r['lyapunov']['checked']} > 0")
        ax.axhline(0.0, color="k", lw=1.0)
        ax.set_yscale("symlog", linthresh=1e-6)
        ax.set(title=f"{plant} plant (decrease holds where ≤ 0)", xlabel="time t_k (s)",
               ylabel=r"$V_N^*(x_{k+1}) - V_N^*(x_k) + \ell(x_k, u_k)$")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, title="steps violating", title_fontsize=7)
    fig.suptitle(f"Fig. 9: closed-loop Lyapunov decrease of the optimal cost per step, N = {HORIZON} "
                 f"(symlog, linear within ±1e-6; a step violates when > {LYAP_REL_TOL:g}·V + {LYAP_ABS_TOL:g})")
    output.figure(fig, "fig09_lyapunov_decrease.png")

    fig, axes = new_figure(1, 1, width=7.5, row_height=4.6)
    ax = axes[0][0]
    order = np.argsort(law["_ell"])
    ell, dVf = law["_ell"][order], law["_dVf"][order]
    for b in betas:
        verdict = "holds" if law["per_beta"][f"{b:g}"]["holds"] else "violates"
        ax.loglog(ell, -b * dVf, color=colors[b], label=f"β = {b:g} ({verdict})")
    ax.loglog(ell, ell, "k--", lw=1.5, label="ℓ(e, Ke): the decrease needed")
    from matplotlib.ticker import NullFormatter
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set(xlabel="stage cost ℓ(e, Ke) of the LQR law at the sample state e (−)",
           ylabel="decrease of βV_f: β(V_f(e) − V_f(A_K e)) (−)")
    ax.set_title(f"Fig. 9 (terminal law): {law['num_states']} states e of X_f (c = {law['c']:.3g}); the decrease "
                 "βV_f(A_K e) − βV_f(e) ≤ −ℓ(e, Ke)\nholds where a line is on or above the dashed one", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    output.figure(fig, "fig09_terminal_law.png")


def claims(numbers: dict) -> list[Claim]:
    rows = {(r["plant"], r["beta"]): r for r in numbers["runs"]}
    betas = numbers["betas"]
    law = numbers["terminal_law"]["per_beta"]
    out = []
    for plant in PLANTS:
        low = rows.get((plant, 0.01))
        b01 = rows.get((plant, 0.1))
        high = [rows[(plant, b)] for b in betas if b >= 1.0]
        unstable = low is not None and low["verdict"] == "unstable"
        converges = bool(high) and all(r["verdict"] == "converges" for r in high)
        breaks = b01 is not None and b01["lyapunov"]["violations"] > 0 and not law["0.1"]["holds"]
        parts = [f"β = {r['beta']:g}: {r['final_error']:.2g} m" for r in (rows[(plant, b)] for b in betas)]
        lyap = [f"β = {r['beta']:g}: {r['lyapunov']['violations']}/{r['lyapunov']['checked']} "
                f"(max {r['lyapunov']['max_excess']:.2g})" for r in (rows[(plant, b)] for b in betas)]
        measured = (f"N = {HORIZON}, final error after {numbers['duration']:g} s (initial 1.73 m): {'; '.join(parts)}. "
                    f"Steps with V_N*(x⁺) − V_N*(x) + ℓ > 0: {'; '.join(lyap)}.")
        if low is not None:
            measured += (f" β = 0.01: {low['verdict']}"
                         + (f", diverged at {low['diverged_at']:g} s" if low.get("diverged_at") is not None else "")
                         + (f", error growth ×{low['late_growth']:.2f} over the last window"
                            if "late_growth" in low else "")
                         + ".")
        checks = [("β = 0.01 unstable", unstable), ("β ≥ 1 converges", converges),
                  ("β = 0.1 breaks the decrease", breaks)]
        ok = [c for _, c in checks]
        holds = True if all(ok) else (False if not any(ok) else None)
        failed = [n for n, c in checks if not c]
        ge1_ok = [f"{r['beta']:g}" for r in high if r["lyapunov"]["violations"] == 0]
        reason = ("" if not failed else "not met: " + ", ".join(failed) + ". ")
        slow = (f" (β = 0.1 still approaches the target, slowly: final error {b01['final_error']:.2g} m, "
                f"×{b01['late_growth']:.2f} over the last window; the decrease is sufficient, not necessary)"
                if b01 is not None and "late_growth" in b01 else "")
        reason += (f"The closed-loop decrease holds at every step for β ∈ {{{', '.join(ge1_ok)}}}; "
                   f"for β < 1 βV_f underestimates the cost-to-go, so V_N* does not decrease by ℓ{slow}. ")
        if plant == "nonlinear":
            b1 = rows.get((plant, 1.0))
            if b1 is not None and b1["lyapunov"]["violations"]:
                reason += ("At β = 1 the MPC is the LQR (V_N* = eᵀPe, the decrease is an equality on the model), "
                           "so the "
                           f"model mismatch of the nonlinear plant tips {b1['lyapunov']['violations']} steps above 0 "
                           f"(max {b1['lyapunov']['max_excess']:.2g}); β ≥ 2 leaves a margin. ")
        else:
            reason += "The linear plant is the nominal test: the model is the plant, no disturbance, no noise. "
        out.append(Claim(3, "", plant, measured, holds, reason.strip()))
    # Check (b): the terminal law, a property of the model only.
    tl = numbers["terminal_law"]
    pattern = all(v["holds"] == (v["beta"] >= 1.0) for v in law.values())
    exact = all(abs(v["max_relative_excess"] - v["expected"]) <= 1e-6 * max(1.0, abs(v["expected"]))
                for v in law.values())
    measured = (f"at {tl['num_states']} states of X_f (c = {tl['c']:.3g}): max over states of "
                "(β·ΔV_f + ℓ)/ℓ = "
                + ", ".join(f"{v['max_relative_excess']:.6g} (β = {v['beta']:g})" for v in law.values())
                + "; the DARE identity A_KᵀPA_K − P + Q + KᵀRK = 0 holds to "
                f"{tl['dare_identity_residual']:.1g}·max|P|.")
    reason = ("βV_f(A_K e) − βV_f(e) = −β·ℓ(e, Ke), so the terminal decrease holds exactly for β ≥ 1 and fails at "
              "every state for β < 1 (0.01, 0.1 and 0.5 alike): it does not single out β = 0.1."
              if pattern and exact else "not met: the measured sign pattern or the values 1 − β do not match.")
    out.append(Claim(0, "beyond the paper: the terminal-law decrease βV_f(A_K x) − βV_f(x) ≤ −ℓ(x, Kx) holds "
                        "iff β ≥ 1.",
                     "linear", measured, pattern and exact, reason))
    return out


def main(argv=None) -> int:
    return study_main(run, "fig08_09_beta", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

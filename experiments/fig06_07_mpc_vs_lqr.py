"""Figs. 6–7: MPC against the unconstrained LQR, as the horizon N grows.

Point-to-point flights from hover at the origin to y_ref = [1, 1, 1] m, 10 s, on the
nonlinear and on the linear plant: the LQR (u = u_ref + K(x − x_ref), K from the DARE,
not clipped) and the MPC for N in {5, 10, 20} with terminal mode "none" (no terminal
ingredient) and "cost+set" (the paper's MPC), plus terminal "cost" for N in {1, 5, 20}.

A finding to keep in mind: with terminal cost P (β = 1) and no constraint active, the
MPC's optimum *is* the LQR law for every N (P is the cost-to-go of the LQR, so the
horizon adds nothing); the study checks that the LQR flight keeps every input and
angle bound strictly (so nothing is active) and that the "cost" runs match the LQR to
solver precision. The comparison as N grows is meaningful only for "none" and
"cost+set" (where the terminal set is active or out of reach at small N).

Measured per MPC run against the LQR flight on the same plant: ‖u_MPC − u_LQR‖₂ and
‖p_MPC − p_LQR‖ per tick; the time after which both stay below U_TOL (1 % of the hover
thrust m·g) and P_TOL (1 cm, 1 % of the 1 m step per axis) ("coincide"; read "after 2–4 s"
as "by 4 s"); the integrated position difference
∫‖p_MPC − p_LQR‖dt (is it monotone in N?). Claim 2 (ERRATA.md): MPC approaches LQR as
N grows, and both coincide after 2–4 s.

    python -m drake_quad_experiments.fig06_07_mpc_vs_lqr [--out results] [--smoke] [--workers N]
"""

from __future__ import annotations

import math
import sys

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation.metrics import settling_time
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.simulation.scenario import ControllerSpec, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_many, study_main, tracking_error

PLANTS = ("nonlinear", "linear")
HORIZONS = (5, 10, 20)
SMOKE_HORIZONS = (5, 10)
COMPARED = {"none": "no terminal cost or set", "cost+set": "terminal cost and set"}
EQUALITY_MODE = "cost"  # terminal cost P alone: MPC = LQR for any N while no constraint is active
EQUALITY_HORIZONS = (1, 5, 20)
SMOKE_EQUALITY_HORIZONS = (1, 5)
DURATION = 10.0  # s, the paper's 100 steps
SMOKE_DURATION = 3.0
SMOKE_FIGURE_PLANTS = ("nonlinear",)  # smoke runs draw Figs. 6–7 for one plant (a PNG costs ~0.5–1 s here)
HOVER_THRUST = QuadrotorParams().mass * QuadrotorParams().gravity  # N
U_TOL = 0.01 * HOVER_THRUST  # N: inputs "coincide" when ‖u_MPC − u_LQR‖₂ ≤ 1 % of the hover thrust
P_TOL = 0.01  # m: positions "coincide" when ‖p_MPC − p_LQR‖ ≤ 1 cm
COINCIDE_BY = 4.0  # s: the claim's "after 2–4 s" read as "coincide by 4 s at the latest"
EQUAL_TOL = 1e-6  # N: "MPC equals LQR" = max ‖Δu‖₂ below the solver's precision (OSQP eps 1e-6)
MONOTONE_SLACK = 1e-6  # m·s: differences of ∫‖Δp‖dt below this count as equal


def scenarios(*, smoke: bool) -> list[Scenario]:
    duration = SMOKE_DURATION if smoke else DURATION
    horizons = SMOKE_HORIZONS if smoke else HORIZONS
    eq_horizons = SMOKE_EQUALITY_HORIZONS if smoke else EQUALITY_HORIZONS
    out = []
    for plant in PLANTS:
        out.append(Scenario(plant=plant, duration=duration, controller=ControllerSpec(kind="lqr")))
        for mode in COMPARED:
            out += [Scenario(plant=plant, duration=duration,
                             controller=ControllerSpec(mpc=MpcConfig(horizon=N, terminal=mode)))
                    for N in horizons]
        out += [Scenario(plant=plant, duration=duration,
                         controller=ControllerSpec(mpc=MpcConfig(horizon=N, terminal=EQUALITY_MODE)))
                for N in eq_horizons]
    return out


def _key(s: Scenario):
    c = s.controller
    return (s.plant, "lqr", 0) if c.kind == "lqr" else (s.plant, c.mpc.terminal, c.mpc.horizon)


def constraint_margins(result, model) -> dict:
    """How far a flight stays from the bounds (positive = strictly inside)."""
    angle = np.abs(result.state[:, list(model.bounded_states)]).max()
    lower = (result.u - model.u_lower).min(axis=0)
    upper = (model.u_upper - result.u).min(axis=0)
    return {"max_abs_angle": float(angle), "angle_bound": float(model.x_upper[model.bounded_states[0]]),
            "min_input_margin_lower": lower, "min_input_margin_upper": upper,
            "min_input_margin": float(min(lower.min(), upper.min())),
            "inactive": bool(angle < model.x_upper[model.bounded_states[0]] and min(lower.min(), upper.min()) > 0)}


def compare(r, lqr, dt: float) -> dict:
    du = np.linalg.norm(r.u - lqr.u, axis=1)
    dp = np.linalg.norm(r.position - lqr.position, axis=1)
    both = np.maximum(du / U_TOL, dp / P_TOL)
    return {
        "max_du": float(du.max()), "max_dp": float(dp.max()), "iae_dp": float(np.sum(dp) * dt),
        "time_inputs_coincide": settling_time(r.t, du, U_TOL),
        "time_positions_coincide": settling_time(r.t, dp, P_TOL),
        "time_coincide": settling_time(r.t, both, 1.0),
        "final_du": float(du[-1]), "final_dp": float(dp[-1]),
        "_du": du, "_dp": dp,
    }


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    runs = scenarios(smoke=smoke)
    results = run_many(runs, executor=executor, label="MPC vs LQR")
    model = hover_linear_model(QuadrotorParams(), dt=runs[0].dt)
    by_key = {_key(s): r for s, r in zip(runs, results)}
    dt = runs[0].dt
    horizons = SMOKE_HORIZONS if smoke else HORIZONS
    eq_horizons = SMOKE_EQUALITY_HORIZONS if smoke else EQUALITY_HORIZONS
    numbers = {"horizons": list(horizons), "equality_horizons": list(eq_horizons), "duration": runs[0].duration,
               "u_tol": U_TOL, "p_tol": P_TOL, "coincide_by": COINCIDE_BY, "equal_tol": EQUAL_TOL,
               "lqr": {}, "runs": []}
    traces = {}
    for plant in PLANTS:
        lqr = by_key[(plant, "lqr", 0)]
        e = tracking_error(lqr)
        numbers["lqr"][plant] = {"final_error": float(e[-1]), "constraints": constraint_margins(lqr, model)}
        for s, r in zip(runs, results):
            key = _key(s)
            if key[0] != plant or key[1] == "lqr":
                continue
            cmp = compare(r, lqr, dt)
            traces[key] = (r, cmp.pop("_du"), cmp.pop("_dp"))
            numbers["runs"].append({
                "plant": plant, "terminal": key[1], "horizon": key[2], **cmp,
                "final_error": float(tracking_error(r)[-1]), "fallback_count": r.metrics["fallback_count"],
                "first_feasible_tick": int(np.argmax(r.status == 0)) if np.any(r.status == 0) else None,
                "constraints": constraint_margins(r, model),
            })
    figures(output, by_key, traces, horizons, eq_horizons, SMOKE_FIGURE_PLANTS if smoke else PLANTS)
    output.json(numbers)
    # The LQR flight (fig04_05's replay already shows the terminal-set MPC at N = 5).
    output.replay(by_key[("nonlinear", "lqr", 0)], "fig06_lqr_baseline.html")
    return StudyResult("fig06_07_mpc_vs_lqr", numbers, claims=claims(numbers))


def figures(output, by_key, traces, horizons, eq_horizons, figure_plants=PLANTS):
    colors = {N: f"C{i}" for i, N in enumerate(sorted(set(horizons) | set(eq_horizons)))}
    names = {"position": ("x (m)", "y (m)", "z (m)"), "input": ("u1 thrust (N)", "u2 (N)", "u3 (N)", "u4 (N·m)")}
    for plant in figure_plants:
        lqr = by_key[(plant, "lqr", 0)]
        for kind, ncols, fig_name in (("position", 3, "fig06_positions"), ("input", 4, "fig07_inputs")):
            fig, axes = new_figure(len(COMPARED), ncols, width=4.0 * ncols, row_height=3.0, sharex=True)
            style = "default" if kind == "position" else "steps-post"  # inputs are held over each period
            for row, mode in zip(axes, COMPARED):
                for j, ax in enumerate(row):
                    for N in horizons:
                        r = by_key[(plant, mode, N)]
                        y = r.position[:, j] if kind == "position" else r.u[:, j]
                        ax.plot(r.t, y, color=colors[N], label=f"MPC N = {N}", drawstyle=style)
                    y = lqr.position[:, j] if kind == "position" else lqr.u[:, j]
                    ax.plot(lqr.t, y, "k--", lw=1.3, label="LQR (unconstrained)", drawstyle=style)
                    ax.set(title=f"{names[kind][j].split(' (')[0]}: terminal {mode}", ylabel=names[kind][j])
                    ax.grid(alpha=0.3)
                row[0].legend(fontsize=8)
            for ax in axes[-1]:
                ax.set_xlabel("time (s)")
            what = "positions" if kind == "position" else "inputs (absolute)"
            fig.suptitle(f"{'Fig. 6' if kind == 'position' else 'Fig. 7'}: MPC vs LQR, {what}, {plant} plant, "
                         f"origin → [1, 1, 1] m")
            output.figure(fig, f"{fig_name}_{plant}.png")
    fig, axes = new_figure(len(PLANTS), 2, width=12.0, row_height=3.4, sharex=True)
    styles = {"none": "-", "cost+set": "--", EQUALITY_MODE: ":"}
    for row, plant in zip(axes, PLANTS):
        for key, (r, du, dp) in sorted(traces.items()):
            if key[0] != plant:
                continue
            label = f"{key[1]}, N = {key[2]}"
            for ax, d in zip(row, (du, dp)):
                ax.semilogy(r.t, np.maximum(d, 1e-12), styles[key[1]], color=colors[key[2]], label=label)
        for ax, tol, what in zip(row, (U_TOL, P_TOL), ("‖u_MPC − u_LQR‖₂ (N, N·m)", "‖p_MPC − p_LQR‖ (m)")):
            ax.axhline(tol, color="k", lw=0.8, ls="-.", label=f"tolerance {tol:.3g}")
            ax.set(title=f"{plant} plant: {what.split(' (')[0]}", ylabel=what, ylim=(1e-11, None))
            ax.grid(alpha=0.3, which="both")
        row[1].legend(fontsize=7, ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle("Difference between MPC and LQR flights (dotted: terminal cost P only = LQR to solver precision)")
    output.figure(fig, "mpc_lqr_difference.png")


def _is_decreasing(values) -> bool:
    return all(b < a + MONOTONE_SLACK for a, b in zip(values, values[1:]))


def claims(numbers: dict) -> list[Claim]:
    rows = {(r["plant"], r["terminal"], r["horizon"]): r for r in numbers["runs"]}
    Ns = numbers["horizons"]
    out = []
    for plant in PLANTS:
        lqr = numbers["lqr"][plant]
        for mode in COMPARED:
            rs = [rows[(plant, mode, N)] for N in Ns]
            iae = [r["iae_dp"] for r in rs]
            t_c = [r["time_coincide"] for r in rs]
            t_u = [r["time_inputs_coincide"] for r in rs]
            approaches = _is_decreasing(iae)
            coincide_all = all(t <= COINCIDE_BY for t in t_c)
            coincide_big = t_c[-1] <= COINCIDE_BY
            fmt = lambda t: "never" if math.isinf(t) else f"{t:.1f} s"  # noqa: E731
            du_text = ", ".join(f"{r['max_du']:.3g}" for r in rs)
            err_text = ", ".join(f"{r['final_error']:.2g}" for r in rs)
            measured = (
                f"terminal {mode}: ∫‖p_MPC − p_LQR‖dt for N = {', '.join(map(str, Ns))}: "
                f"{', '.join(f'{v:.3g}' for v in iae)} m·s; max ‖Δu‖₂ {du_text} N; "
                f"coincide (‖Δu‖₂ ≤ {U_TOL:.3g} N and ‖Δp‖ ≤ {P_TOL * 100:.0f} cm from then on) after "
                f"{', '.join(fmt(t) for t in t_c)} (inputs alone: {', '.join(fmt(t) for t in t_u)}); "
                f"final tracking error MPC {err_text} m "
                f"vs LQR {lqr['final_error']:.2g} m.")
            if approaches and coincide_all:
                holds = True
            elif approaches or coincide_big:
                holds = None
            else:
                holds = False
            notes = []
            if not approaches:
                notes.append("the distance to the LQR flight is not monotone in N")
            if not coincide_all:
                late = [str(N) for N, t in zip(Ns, t_c) if t > COINCIDE_BY]
                verb = "does" if len(late) == 1 else "do"
                notes.append(f"N = {', '.join(late)} {verb} not coincide with the LQR by {COINCIDE_BY:.0f} s")
            if mode == "none":
                big = rs[-1]
                why = ("without a terminal cost the MPC does not see the cost-to-go beyond N steps and flies slower "
                       f"than the LQR: at N = {Ns[0]} it ends {rs[0]['final_error']:.2g} m short of the target "
                       "although "
                       f"its inputs are back at hover; at N = {Ns[-1]} it trails the LQR by up to "
                       f"{100 * big['max_dp']:.1f} cm and is within {100 * P_TOL:.0f} cm of it after "
                       f"{fmt(big['time_coincide'])}")
            else:
                fb = [f"N = {r['horizon']}: {r['fallback_count']}" for r in rs if r["fallback_count"]]
                why = ("with the terminal set the small horizons cannot reach X_f from the origin: the first "
                       f"solves are infeasible and the clipped-LQR fallback flies them ({'; '.join(fb) or 'none'} "
                       "fallback ticks), which is the LQR itself (its inputs never touch the bounds); once feasible, "
                       "the active terminal "
                       "constraint pulls the MPC away from the LQR, more for a mid-size N that is feasible at once; "
                       "at N = 20 the set is inactive and the MPC is the LQR")
            first_upper = lambda text: text[:1].upper() + text[1:]  # noqa: E731
            reason = (first_upper("; ".join(notes)) + ". " if notes else "") + first_upper(why) + "."
            out.append(Claim(2, "", plant, measured, holds, reason))
        eq = [rows[(plant, EQUALITY_MODE, N)] for N in numbers["equality_horizons"]]
        max_du = max(r["max_du"] for r in eq)
        cons = lqr["constraints"]
        holds = max_du <= EQUAL_TOL and cons["inactive"]
        measured = (
            f"terminal cost P (β = 1), no set, N = {', '.join(str(r['horizon']) for r in eq)}: max ‖u_MPC − u_LQR‖₂ = "
            f"{max_du:.2g} N, max ‖p_MPC − p_LQR‖ = {max(r['max_dp'] for r in eq):.2g} m. The LQR flight keeps "
            f"|φ|, |θ| ≤ {cons['max_abs_angle']:.3f} rad (bound {cons['angle_bound']:.3f}) and every input at least "
            f"{cons['min_input_margin']:.3g} from its bound: no constraint is active.")
        reason = ("P is the LQR's cost-to-go, so with no active constraint eq. (6) with V_f = xᵀPx is minimized by the "
                  "LQR law for any N; on this flight the MPC-vs-LQR comparison of Figs. 6–7 is meaningful only "
                  "without terminal cost (or with an active terminal set)." if holds else
                  f"not met: max ‖Δu‖₂ above {EQUAL_TOL:g} N or a constraint active on the LQR flight.")
        out.append(Claim(0, "beyond the paper: with terminal cost P and no active constraint, MPC equals LQR for "
                            "any N.", plant, measured, holds, reason))
    return out


def main(argv=None) -> int:
    return study_main(run, "fig06_07_mpc_vs_lqr", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

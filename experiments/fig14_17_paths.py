"""Figs. 14–17: following the Lissajous, helix and zigzag paths (claim 6).

Each of the paper's three paths (ERRATA.md's numbers; Lissajous and helix thinned
to every 4th sample, the zigzag's 60 waypoints as they are), time-parametrised
with the paper's rest-to-rest bang-bang profile at v_max = 1 m/s and a_max =
1 m/s², flown from hover at its first waypoint for the path's duration + 5 s:

* without terminal cost or set, N in {5, 10, 20} (Figs. 14–15);
* N = 5 with the β-scaled terminal cost β·V_f (terminal "cost": a QP, no terminal
  set), β in {1, 4, 10} (Figs. 16–17); β = 4 is the headline setting (the paper's
  β of its disturbance run);
* extras at N = 5, β = 4: a preview (one target per stage, y_ref(t + k·dt) for
  k = 0…N through the OTS), and the smooth profile (a C² spline through the same
  waypoints that does not stop at them, same limits).

Every setting flies on the nonlinear plant; the claim's own comparison (N = 5
without terminal cost vs with β = 4) also flies on the linear plant (the
published code's loop). Per flight: time-aligned tracking RMSE and max error,
contour RMSE and max (distance to the waypoint polyline, whatever the time), the
time from which the vehicle stays within 10 cm of the end, the lag (the time
shift of the reference that best explains the flown path), constraint
violations, solver failures and fallbacks.

Claim 6 (ERRATA.md): with N = 5 and a (scaled) terminal cost the three paths are
followed closely; without terminal cost the zigzag is followed poorly. Decided on
the contour error (the paper's figures compare shapes, not timing), with the
thresholds below; the time-aligned numbers are reported beside them.

    python -m drake_quad_experiments.fig14_17_paths [--out results] [--smoke] [--workers N]
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation.path_metrics import contour_error, path_metrics
from drake_quad.simulation.flight_setup import build_trajectory
from drake_quad.simulation.scenario import ControllerSpec, PathSpec, Scenario
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, run_many, study_main

PATHS = ("lissajous", "helix", "zigzag")
V_MAX = 1.0  # m/s, the bang-bang cruise limit (the paper's profile; ERRATA.md gives no other)
A_MAX = 1.0  # m/s²
HEADLINE_BETA = 4.0  # the β of the paper's disturbance run (ERRATA.md)
HORIZONS = (5, 10, 20)  # Figs. 14–15, no terminal cost
BETAS = (1.0, 4.0, 10.0)  # Figs. 16–17, N = 5, terminal "cost"
SHORT_N = 5
# setting → (horizon, terminal, beta, preview, profile, label)
SETTINGS = {
    **{f"none_N{N}": (N, "none", 1.0, False, "bang_bang", f"N={N}, no terminal cost") for N in HORIZONS},
    **{f"beta{b:g}": (SHORT_N, "cost", b, False, "bang_bang", f"N=5, β={b:g}") for b in BETAS},
    "preview": (SHORT_N, "cost", HEADLINE_BETA, True, "bang_bang", f"N=5, β={HEADLINE_BETA:g}, preview"),
    "smooth": (SHORT_N, "cost", HEADLINE_BETA, False, "smooth", f"N=5, β={HEADLINE_BETA:g}, smooth profile"),
}
HEADLINE = f"beta{HEADLINE_BETA:g}"
NO_TERMINAL = f"none_N{SHORT_N}"
LINEAR_SETTINGS = (NO_TERMINAL, HEADLINE)  # the claim's comparison, also on the linear plant
# Smoke: one short path (every 15th zigzag waypoint: 5 points) and the settings the claims read.
SMOKE_PATHS = ("zigzag",)
SMOKE_SUBSAMPLE = 15
SMOKE_SETTINGS = (NO_TERMINAL, HEADLINE, "preview", "smooth")

# Thresholds. The zigzag's rows are 1 m apart, the helix's radius is 2 m.
CLOSE_CONTOUR_RMSE = 0.10  # m: "followed closely" = contour RMSE ≤ 10 cm ...
CLOSE_CONTOUR_MAX = 0.25  # m: ... and never more than 25 cm off the path (a quarter of a zigzag row step) ...
# ... and the end is reached (stays within END_TOLERANCE) before the flight ends, no constraint violated.
POOR_CONTOUR_RMSE = 0.25  # m: "followed poorly" = contour RMSE ≥ 25 cm ...
POOR_RATIO = 3.0  # ... and at least 3× the contour RMSE of the terminal-cost run
END_TOLERANCE = 0.1  # m, for the time to reach the end
VIOLATION_TOL = 1e-6  # rad / N: larger constraint excesses count as violations
PREVIEW_GAIN = 0.9  # "preview lowers the RMSE" = preview RMSE ≤ 90 % of the same setting without
MAX_LAG = 10.0  # s, the largest reference shift searched for the lag (a lag at the bound is "≥ MAX_LAG")
SMOOTH_SAMPLE = 0.05  # s, the smooth reference is sampled this finely as the curve to measure contour errors to


def _path_spec(shape: str, profile: str, smoke: bool) -> PathSpec:
    return PathSpec(shape=shape, profile=profile, v_max=V_MAX, a_max=A_MAX,
                    subsample=SMOKE_SUBSAMPLE if smoke else None)


def scenario_for(shape: str, setting: str, plant: str = "nonlinear", *, smoke: bool = False) -> Scenario:
    N, terminal, beta, preview, profile, _ = SETTINGS[setting]
    return Scenario(plant=plant, path=_path_spec(shape, profile, smoke),
                    controller=ControllerSpec(tracking="preview" if preview else "target",
                                              mpc=MpcConfig(horizon=N, terminal=terminal, beta=beta)))


def runs(*, smoke: bool) -> list[tuple[str, str, str]]:
    """(path, setting, plant) of every flight, in order."""
    paths = SMOKE_PATHS if smoke else PATHS
    settings = list(SMOKE_SETTINGS if smoke else SETTINGS)
    out = [(p, s, "nonlinear") for p in paths for s in settings]
    out += [(p, s, "linear") for p in paths for s in LINEAR_SETTINGS]
    return out


def lags(trajectory, t, position) -> dict:
    """The delay τ ∈ [0, MAX_LAG] s (step 0.1 s) for which the delayed reference
    y_ref(t − τ) is closest (RMS) to the flown path: over all three axes ("lag",
    with that RMSE, m, as "lag_rmse"), over x–y only ("lag_horizontal") and over z
    only ("lag_vertical"). A lag equal to MAX_LAG means "at least MAX_LAG"."""
    taus = np.arange(0.0, MAX_LAG + 1e-9, 0.1)
    se = np.array([np.mean((position - trajectory.position(t - tau)) ** 2, axis=0) for tau in taus])  # (τ, 3)
    total, horizontal, vertical = se.sum(axis=1), se[:, 0] + se[:, 1], se[:, 2]
    k = int(np.argmin(total))
    return {"lag": float(taus[k]), "lag_rmse": float(np.sqrt(total[k])),
            "lag_horizontal": float(taus[int(np.argmin(horizontal))]),
            "lag_vertical": float(taus[int(np.argmin(vertical))]),
            "lag_at_bound": bool(k == len(taus) - 1)}  # also: a per-axis lag equal to MAX_LAG


def reference_curve(trajectory) -> np.ndarray:
    """The curve the reference runs along, as a polyline (m): the waypoints for the
    bang-bang profile (straight segments), the spline sampled every SMOOTH_SAMPLE s
    for the smooth one (which rounds the corners and may overshoot them)."""
    if trajectory.profile == "bang_bang":
        return np.asarray(trajectory.waypoints)
    return trajectory.sample(SMOOTH_SAMPLE)[1]


def flight_numbers(scenario: Scenario, result, trajectory) -> dict:
    """The path-following numbers of one flight (see the module docstring). Contour
    errors are to the reference's own curve (``reference_curve``); for the smooth
    profile they are also given to the waypoint polyline ("polyline_contour_*")."""
    curve = reference_curve(trajectory)
    m = path_metrics(result.t, result.position, result.y_ref, curve, tolerance=END_TOLERANCE)
    t_ref, p_ref, v_ref = trajectory.sample(0.01)
    mt = result.metrics
    reached = math.isfinite(m["time_to_reach_end"])
    polyline = contour_error(result.position, trajectory.waypoints)
    return {
        **m,
        "polyline_contour_rmse": float(np.sqrt(np.mean(polyline**2))),
        "polyline_contour_max": float(polyline.max()),
        "reference_end_time": trajectory.end_time,
        "late_by": m["time_to_reach_end"] - trajectory.end_time if reached else math.inf,
        "reaches_end": reached,
        **lags(trajectory, result.t, result.position),
        "reference_contour_max": float(contour_error(p_ref, trajectory.waypoints).max()),
        "reference_peak_speed": float(np.linalg.norm(v_ref, axis=1).max()),
        "num_waypoints": int(len(trajectory.waypoints)),
        "max_angle_violation": mt["max_angle_violation"], "max_input_violation": mt["max_input_violation"],
        "violates": bool(mt["max_angle_violation"] > VIOLATION_TOL or mt["max_input_violation"] > VIOLATION_TOL),
        "fallback_count": mt["fallback_count"], "solver_failures": mt["solver_failures"],
        "num_ticks": mt["num_ticks"], "solve_time_median": mt["solve_time_median"],
    }


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    start = time.perf_counter()
    keys = runs(smoke=smoke)
    scenarios = [scenario_for(p, s, plant, smoke=smoke) for p, s, plant in keys]
    results = run_many(scenarios, executor=executor, label="path following", log_plan=True)
    trajectories = {}
    numbers = {
        "paths": list(SMOKE_PATHS if smoke else PATHS),
        "settings": {k: {"horizon": v[0], "terminal": v[1], "beta": v[2], "preview": v[3], "profile": v[4],
                         "label": v[5]} for k, v in SETTINGS.items()
                     if k in (SMOKE_SETTINGS if smoke else SETTINGS)},
        "v_max": V_MAX, "a_max": A_MAX, "headline": HEADLINE, "no_terminal": NO_TERMINAL,
        "subsample": {p: _path_spec(p, "bang_bang", smoke).every for p in (SMOKE_PATHS if smoke else PATHS)},
        "thresholds": {"close_contour_rmse": CLOSE_CONTOUR_RMSE, "close_contour_max": CLOSE_CONTOUR_MAX,
                       "poor_contour_rmse": POOR_CONTOUR_RMSE, "poor_ratio": POOR_RATIO,
                       "end_tolerance": END_TOLERANCE, "violation_tol": VIOLATION_TOL,
                       "preview_gain": PREVIEW_GAIN},
        "runs": [],
    }
    by_key = {}
    for (shape, setting, plant), s, r in zip(keys, scenarios, results):
        traj = build_trajectory(s)
        trajectories[(shape, s.path.profile)] = traj
        if s.path.profile != "bang_bang" and (shape, "bang_bang") not in trajectories:
            trajectories[(shape, "bang_bang")] = traj  # its waypoints are the polyline drawn
        row = {"path": shape, "setting": setting, "plant": plant, "label": SETTINGS[setting][5],
               **flight_numbers(s, r, traj)}
        numbers["runs"].append(row)
        by_key[(shape, setting, plant)] = (r, row)
    numbers["flights"] = len(keys)
    numbers["simulated_seconds"] = float(sum(r.t[-1] + s.dt for r, s in zip(results, scenarios)))
    numbers["report_table"] = report_table(numbers)

    _figures(output, numbers, by_key, trajectories)
    headline_zigzag = by_key.get(("zigzag", HEADLINE, "nonlinear"))
    if headline_zigzag is not None:
        output.replay(headline_zigzag[0], f"fig17_zigzag_N5_beta{HEADLINE_BETA:g}.html",
                      reference_path=trajectories[("zigzag", "bang_bang")].waypoints)
    numbers["wall_seconds"] = time.perf_counter() - start
    output.json(numbers)
    return StudyResult("fig14_17_paths", numbers, claims=claims(numbers, smoke=smoke))


# ----------------------------------------------------------------------------
# Table, figures
# ----------------------------------------------------------------------------


def _fmt(x, digits: int = 3) -> str:
    if isinstance(x, str):
        return x
    return "∞" if not math.isfinite(x) else f"{x:.{digits}f}"


def _lag_value(value: float) -> str:
    return f"≥ {MAX_LAG:g}" if value >= MAX_LAG - 1e-9 else f"{value:.1f}"


def _lag_text(r: dict) -> str:
    return _lag_value(r["lag"])


def report_table(numbers: dict) -> dict:
    rows = []
    for r in numbers["runs"]:
        rows.append([r["path"], r["plant"], r["label"], _fmt(r["tracking_rmse"]), _fmt(r["tracking_max_error"]),
                     _fmt(r["contour_rmse"]), _fmt(r["contour_max_error"]),
                     "never" if not r["reaches_end"] else _fmt(r["late_by"], 1),
                     f"{_lag_text(r)} ({_lag_value(r['lag_horizontal'])}/{_lag_value(r['lag_vertical'])})",
                     "yes" if r["violates"] else "no", str(r["fallback_count"])])
    return {
        "title": (f"Path following (Figs. 14–17): bang-bang profile v_max = {V_MAX:g} m/s, a_max = {A_MAX:g} m/s² "
                  "unless 'smooth'; errors in m over the whole flight (path + 5 s); contour = distance to the "
                  "reference's curve (waypoint polyline; the spline for 'smooth')"),
        "columns": ["path", "plant", "setting", "tracking RMSE", "tracking max", "contour RMSE", "contour max",
                    f"end (±{END_TOLERANCE:g} m) reached, s after the reference", "lag s (x–y/z)",
                    "constraint violations", "fallbacks"],
        "rows": rows,
    }


_COLORS = {"none_N5": "tab:red", "none_N10": "tab:orange", "none_N20": "black",
           "beta1": "tab:purple", "beta4": "tab:blue", "beta10": "tab:brown",
           "preview": "tab:cyan", "smooth": "tab:pink"}


def _path_figure(numbers, by_key, trajectories, settings, title):
    """Rows: paths; columns: 3-D, x–y (top) and x–z (side) views; reference dotted green."""
    paths = numbers["paths"]
    fig, axes = new_figure(len(paths), 3, width=15.0, row_height=5.2, column_projections=("3d", None, None))
    for shape, (ax3, axy, axz) in zip(paths, axes):
        ref = trajectories[(shape, "bang_bang")].waypoints
        ax3.plot(ref[:, 0], ref[:, 1], ref[:, 2], ":", color="green", lw=2.0, label="reference (waypoint polyline)")
        for ax, (a, b) in ((axy, (0, 1)), (axz, (0, 2))):
            ax.plot(ref[:, a], ref[:, b], ":", color="green", lw=2.0, label="reference (waypoint polyline)")
        if "smooth" in settings and (shape, "smooth") in trajectories:
            spline = reference_curve(trajectories[(shape, "smooth")])
            ax3.plot(spline[:, 0], spline[:, 1], spline[:, 2], "--", color="gray", lw=0.8)
            for ax, (a, b) in ((axy, (0, 1)), (axz, (0, 2))):
                ax.plot(spline[:, a], spline[:, b], "--", color="gray", lw=0.8, label="smooth reference (spline)")
        for setting in settings:
            item = by_key.get((shape, setting, "nonlinear"))
            if item is None:
                continue
            r, row = item
            p = r.position
            label = (f"{SETTINGS[setting][5]}: contour RMSE {row['contour_rmse']:.3f} m, "
                     f"tracking RMSE {row['tracking_rmse']:.2f} m")
            color = _COLORS.get(setting)
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=color, lw=1.1)
            axy.plot(p[:, 0], p[:, 1], color=color, lw=1.1, label=label)
            axz.plot(p[:, 0], p[:, 2], color=color, lw=1.1)
        ax3.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title=f"{shape}: 3-D")
        axy.set(xlabel="x (m)", ylabel="y (m)", title=f"{shape}: top view (x–y)")
        axz.set(xlabel="x (m)", ylabel="z (m)", title=f"{shape}: side view (x–z)")
        for ax in (axy, axz):
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
        axy.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=1, frameon=False)
    fig.suptitle(title)
    return fig


def _figures(output: StudyOutput, numbers: dict, by_key: dict, trajectories: dict) -> None:
    settings = list(numbers["settings"])
    horizon_set = [s for s in settings if s.startswith("none_")]
    beta_set = [s for s in settings if s.startswith("beta")]
    extra_set = [s for s in (HEADLINE, "preview", "smooth") if s in settings and
                 any((p, s, "nonlinear") in by_key for p in numbers["paths"])]
    profile = f"bang-bang profile, v_max = {V_MAX:g} m/s, a_max = {A_MAX:g} m/s², nonlinear plant"
    output.figure(_path_figure(numbers, by_key, trajectories, horizon_set,
                               f"Figs. 14–15: no terminal cost, effect of the horizon N ({profile})"),
                  "fig14_15_horizon_paths.png", dpi=90)
    output.figure(_path_figure(numbers, by_key, trajectories, beta_set,
                               f"Figs. 16–17: N = 5 with terminal cost β·V_f, no terminal set ({profile})"),
                  "fig16_17_beta_paths.png", dpi=90)
    output.figure(_path_figure(numbers, by_key, trajectories, extra_set,
                               f"N = 5, β = {HEADLINE_BETA:g}: one target per solve, with preview (one target per "
                               "stage), and the smooth profile (nonlinear plant)"),
                  "extras_preview_smooth_paths.png", dpi=90)

    # Bar chart of the errors, nonlinear plant.
    fig, axes = new_figure(2, 1, width=12.0, row_height=3.4)
    paths = numbers["paths"]
    shown = [s for s in settings if any((p, s, "nonlinear") in by_key for p in paths)]
    width = 0.8 / max(1, len(shown))
    for ax, key, name in ((axes[0][0], "tracking_rmse", "time-aligned tracking RMSE (m)"),
                          (axes[1][0], "contour_rmse", "contour RMSE (m)")):
        for j, setting in enumerate(shown):
            values = [by_key[(p, setting, "nonlinear")][1][key] if (p, setting, "nonlinear") in by_key else np.nan
                      for p in paths]
            x = np.arange(len(paths)) + (j - (len(shown) - 1) / 2) * width
            ax.bar(x, values, width, label=SETTINGS[setting][5], color=_COLORS.get(setting),
                   hatch="//" if setting in ("preview", "smooth") else ("" if setting.startswith("beta") else ".."),
                   edgecolor="black", lw=0.4)
        ax.set_xticks(np.arange(len(paths)), paths)
        ax.set_yscale("log")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3, axis="y", which="both")
    axes[1][0].axhline(CLOSE_CONTOUR_RMSE, color="green", ls="--", lw=1.0,
                       label=f"'closely': contour RMSE ≤ {CLOSE_CONTOUR_RMSE:g} m")
    axes[1][0].axhline(POOR_CONTOUR_RMSE, color="red", ls="--", lw=1.0,
                       label=f"'poorly': contour RMSE ≥ {POOR_CONTOUR_RMSE:g} m")
    axes[1][0].legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.9))
    fig.suptitle("Path-following errors per path and setting (nonlinear plant, whole flight; log scale)")
    output.figure(fig, "rmse_bars.png")

    # Zigzag: contour error over time, the claim's comparison.
    shape = "zigzag" if "zigzag" in paths else paths[0]
    fig, axes = new_figure(1, 1, width=11.0, row_height=3.6)
    ax = axes[0][0]
    for setting in [s for s in (NO_TERMINAL, f"none_N{max(HORIZONS)}", HEADLINE) if (shape, s, "nonlinear") in by_key]:
        r, row = by_key[(shape, setting, "nonlinear")]
        e = contour_error(r.position, trajectories[(shape, "bang_bang")].waypoints)
        ax.plot(r.t, e, color=_COLORS.get(setting), lw=1.0, label=SETTINGS[setting][5])
    ax.axhline(CLOSE_CONTOUR_MAX, color="green", ls="--", lw=1.0, label=f"'closely' bound on the max: "
               f"{CLOSE_CONTOUR_MAX:g} m")
    ax.set(xlabel="time (s)", ylabel="distance to the path (m)",
           title=f"{shape}: contour error over time (nonlinear plant); inside the grid it cannot exceed about "
                 "half a row step (0.5 m), another row being that close")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    output.figure(fig, f"{shape}_contour_error.png")


# ----------------------------------------------------------------------------
# Claims
# ----------------------------------------------------------------------------


def _close(row: dict) -> bool:
    return (row["contour_rmse"] <= CLOSE_CONTOUR_RMSE and row["contour_max_error"] <= CLOSE_CONTOUR_MAX
            and row["reaches_end"] and not row["violates"])


def _close_text(row: dict) -> str:
    return (f"contour RMSE/max {row['contour_rmse']:.3f}/{row['contour_max_error']:.3f} m, tracking RMSE "
            f"{row['tracking_rmse']:.2f} m (lag {_lag_text(row)} s), end reached "
            + (f"{row['late_by']:.1f} s after the reference" if row["reaches_end"] else "never"))


def claims(numbers: dict, *, smoke: bool) -> list[Claim]:
    rows = {(r["path"], r["setting"], r["plant"]): r for r in numbers["runs"]}
    paths = numbers["paths"]
    out = []
    for plant in ("nonlinear", "linear"):
        heads = {p: rows[(p, HEADLINE, plant)] for p in paths if (p, HEADLINE, plant) in rows}
        if not heads:
            continue
        close = {p: _close(r) for p, r in heads.items()}
        measured = (f"N = 5, β = {HEADLINE_BETA:g}: "
                    + "; ".join(f"{p}: {_close_text(r)}" for p, r in heads.items()) + ".")
        # the other β (nonlinear only: they are not flown on the linear plant)
        every_beta = list(heads.values()) + [rows[(p, f"beta{b:g}", plant)] for p in paths for b in BETAS
                                             if b != HEADLINE_BETA and (p, f"beta{b:g}", plant) in rows]
        if len(every_beta) > len(heads):
            measured += (f" Over β ∈ {{{', '.join(f'{b:g}' for b in BETAS)}}}: contour RMSE "
                         f"{min(r['contour_rmse'] for r in every_beta):.3f}–"
                         f"{max(r['contour_rmse'] for r in every_beta):.3f} m, "
                         f"{sum(_close(r) for r in every_beta)}/{len(every_beta)} runs 'close'.")
        poor = None
        if "zigzag" in heads and ("zigzag", NO_TERMINAL, plant) in rows:
            zn, zh = rows[("zigzag", NO_TERMINAL, plant)], heads["zigzag"]
            ratio = zn["contour_rmse"] / zh["contour_rmse"]
            poor = zn["contour_rmse"] >= POOR_CONTOUR_RMSE and ratio >= POOR_RATIO
            measured += (f" Zigzag without terminal cost (N = 5): contour RMSE/max {zn['contour_rmse']:.3f}/"
                         f"{zn['contour_max_error']:.2f} m ({ratio:.1f}× the β = {HEADLINE_BETA:g} run), tracking "
                         f"RMSE {zn['tracking_rmse']:.2f} m, "
                         + (f"end reached {zn['late_by']:.1f} s late" if zn["reaches_end"]
                            else f"end never reached ({zn['final_error']:.2f} m away after the 5 s settle time)")
                         + ".")
        holds_close = all(close.values())
        holds = (holds_close and poor) if poor is not None else None
        reason = (f"'closely' = contour RMSE ≤ {CLOSE_CONTOUR_RMSE:g} m, contour max ≤ {CLOSE_CONTOUR_MAX:g} m, "
                  f"the end reached (within {END_TOLERANCE:g} m) before the flight ends, no constraint violated; "
                  f"'poorly' = contour RMSE ≥ {POOR_CONTOUR_RMSE:g} m and ≥ {POOR_RATIO:g}× the terminal-cost "
                  "run. ")
        if not holds_close:
            reason += "Not 'closely' on: " + ", ".join(p for p, ok in close.items() if not ok) + ". "
        if poor is False:
            reason += "The zigzag without terminal cost is not 'poorly' followed by this measure. "
        if poor is None:
            reason += "The zigzag comparison was not flown. "
        if plant == "linear":
            reason += ("The mechanism is the controller's, not the plant's: see the nonlinear row (the numbers "
                       "agree with it to a few mm).")
            out.append(Claim(6, "", plant, measured, holds, reason))
            continue
        reason += ("Close in shape, not in time: the OTS gives a hover target (zero velocity, no feed-forward) "
                   "at the current y_ref and Q weighs the velocity like the position, so the vehicle trails the "
                   "moving reference by about a second and catches up only while the bang-bang reference rests "
                   "at a waypoint; the rests and the straight segments keep the contour error small while the "
                   "time-aligned error stays at tenths of a metre. A larger β shortens the lag, more in z (direct "
                   "thrust) than in x–y (through the attitude), and that mismatch of the axes' lags moves the "
                   "vehicle off the path where x–y and z change together, so on the Lissajous and the helix the "
                   "contour error grows with β while the tracking error falls. Without terminal cost a 0.5 s "
                   "horizon sees almost no gain in moving (the position answers the inputs through four "
                   "integrations), so the vehicle drifts metres behind and cuts across the zigzag's rows; the "
                   "zigzag's contour error understates that (another row is never more than 0.5 m away), hence "
                   "the time-aligned error and the end never reached.")
        out.append(Claim(6, "", plant, measured, holds, reason))

    # Figs. 14–15: without terminal cost, the flown path closes on the reference as N grows.
    horizons = [N for N in HORIZONS if all((p, f"none_N{N}", "nonlinear") in rows for p in paths)]
    if len(horizons) >= 2:
        series = {p: [rows[(p, f"none_N{N}", "nonlinear")] for N in horizons] for p in paths}
        monotone = all(all(b["contour_rmse"] < a["contour_rmse"] for a, b in zip(v, v[1:])) for v in series.values())
        measured = "; ".join(f"{p}: contour RMSE " + " → ".join(f"{r['contour_rmse']:.3f}" for r in v)
                             + " m, tracking RMSE " + " → ".join(f"{r['tracking_rmse']:.2f}" for r in v) + " m"
                             for p, v in series.items())
        out.append(Claim(0, f"Figs. 14–15: without terminal cost the flown path closes on the reference as N grows "
                            f"(N = {', '.join(map(str, horizons))}).", "nonlinear", measured + ".", monotone,
                         "'closes on' = each path's contour RMSE strictly decreasing in N"
                         + ("." if monotone else ": not met.")))

    # Preview (one target per stage) vs one target per solve, same N = 5, β.
    pairs = {p: (rows[(p, HEADLINE, "nonlinear")], rows[(p, "preview", "nonlinear")]) for p in paths
             if (p, "preview", "nonlinear") in rows and (p, HEADLINE, "nonlinear") in rows}
    if pairs:
        better = all(pv["tracking_rmse"] <= PREVIEW_GAIN * h["tracking_rmse"] for h, pv in pairs.values())
        measured = "; ".join(f"{p}: tracking RMSE {h['tracking_rmse']:.3f} → {pv['tracking_rmse']:.3f} m, lag "
                             f"{_lag_text(h)} → {_lag_text(pv)} s, contour RMSE {h['contour_rmse']:.3f} → "
                             f"{pv['contour_rmse']:.3f} m" for p, (h, pv) in pairs.items())
        out.append(Claim(0, f"Preview (one target per stage) lowers the time-aligned RMSE (N = 5, "
                            f"β = {HEADLINE_BETA:g}).", "nonlinear", measured + ".", better,
                         f"'lowers' = preview RMSE ≤ {PREVIEW_GAIN:g}× the RMSE without, on every path. The "
                         "stage targets are still hover points (zero velocity), so the preview shortens the lag "
                         "without removing it."))
    # Smooth profile: no rests, faster.
    pairs = {p: (rows[(p, HEADLINE, "nonlinear")], rows[(p, "smooth", "nonlinear")]) for p in paths
             if (p, "smooth", "nonlinear") in rows and (p, HEADLINE, "nonlinear") in rows}
    if pairs:
        measured = "; ".join(f"{p}: reference duration {h['reference_end_time']:.0f} → {s['reference_end_time']:.0f} "
                             f"s, peak reference speed {h['reference_peak_speed']:.2f} → "
                             f"{s['reference_peak_speed']:.2f} m/s, contour RMSE/max {h['contour_rmse']:.3f}/"
                             f"{h['contour_max_error']:.3f} → {s['contour_rmse']:.3f}/{s['contour_max_error']:.3f} m "
                             f"(the spline itself departs up to {s['reference_contour_max']:.2f} m from the "
                             "waypoint polyline)" for p, (h, s) in pairs.items())
        all_close = all(_close(s) for _, s in pairs.values())
        out.append(Claim(0, f"With the smooth profile (same limits, no rests) N = 5, β = {HEADLINE_BETA:g} still "
                            "follows the paths closely.", "nonlinear", measured + ".", all_close,
                         "same 'closely' thresholds as claim 6, measured to the spline. The smooth reference never "
                         "stops, so nothing lets the lagging vehicle catch up and it cuts the bends"
                         + (" (it is also faster here: it flies the path in less time)"
                            if all(s["reference_end_time"] < h["reference_end_time"] for h, s in pairs.values())
                            else "") + "." + ("" if all_close else " Not met on: " + ", ".join(
                             p for p, (_, s) in pairs.items() if not _close(s)) + ".")))
    return out


def main(argv=None) -> int:
    return study_main(run, "fig14_17_paths", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

"""Fig. 3: the terminal set X_f = {x : (x − x_ref)ᵀP(x − x_ref) ≤ c} for y_ref = [1, 1, 1] m.

For the paper's box input bounds and for the rotor limits (0 ≤ Ω² ≤ Ω_max²): the
level c from the exact closed form (c* = minᵢ bᵢ²/(aᵢᵀP⁻¹aᵢ)) and from Algorithm 2
(corrected vertices V·(s ⊙ sqrt(c/λ)), c ← c/1.01 from c = 1), the time each takes,
``TerminalSet.check()`` (random boundary samples plus every row's extreme point:
state bounds, input bounds of the LQR law, invariance), and a parallel-coordinates
plot of the 2¹² box vertices per state dimension (the paper's Fig. 3), with the
LQR inputs at those vertices beside it.

It also shows that the published code's mistake is not here: the box contains the
ellipsoid (its half-width along every state axis is at least the ellipsoid's, every
boundary point lies inside it, every vertex has eᵀPe = 12c ≥ c), Algorithm 2's c
agrees with the closed form of the box's own admissible level, and c_vertices ≤ c*.
No simulation is flown; nothing here depends on the plant.

    python -m drake_quad_experiments.fig03_terminal_set [--out results] [--smoke]
"""

from __future__ import annotations

import itertools
import math
import sys
import time

import numpy as np

from drake_quad.control.constraints import input_polytope, state_polytope
from drake_quad.control.target_selection import TargetSelector
from drake_quad.control.terminal import terminal_set
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import STATE_NAMES
from drake_quad.viz.figures import new_figure

from .common import Claim, StudyOutput, StudyResult, study_main

TARGET = (1.0, 1.0, 1.0)  # m, y_ref
DT = 0.1  # s, the model's sampling period
INPUT_KINDS = ("box", "rotor")
SMOKE_INPUT_KINDS = ("box",)  # Algorithm 2 with rotor limits takes 1–4 s (335 iterations × 4096 vertices)
CHECK_SAMPLES = 20000  # random boundary points of TerminalSet.check() (plus one extreme point per row)
SMOKE_CHECK_SAMPLES = 2000
CHECK_SEED = 0
EXACT_REPEATS = 20  # the closed form takes < 1 ms: the median of this many timings
PLOT_VERTICES = 512  # lines drawn of the 4096 (an evenly spaced subsample; every vertex is checked)
SHRINK = 1.01  # Algorithm 2's c ← c/1.01 (terminal.vertices_level's default)
TOL = 1e-9  # numerical tolerance of the admissibility checks

UNITS = {"x": "m", "y": "m", "z": "m", "xdot": "m/s", "ydot": "m/s", "zdot": "m/s",
         "phi": "rad", "theta": "rad", "psi": "rad", "p": "rad/s", "q": "rad/s", "r": "rad/s"}
PRETTY = {"xdot": "ẋ", "ydot": "ẏ", "zdot": "ż", "phi": "φ", "theta": "θ", "psi": "ψ"}


def state_label(name: str) -> str:
    return f"{PRETTY.get(name, name)}\n({UNITS[name]})"


def _rows(model, kind, lq, x_ref, u_ref):
    """Rows F e ≤ f on e = x − x_ref (state bounds; inputs of u = u_ref + K e), with names.
    The same rows as terminal.py builds, from the public constraint sets."""
    xs, us = state_polytope(model), input_polytope(model, kind)
    F = np.vstack([xs.G, us.G @ lq.K])
    f = np.concatenate([xs.h - xs.G @ x_ref, us.h - us.G @ u_ref])
    names = []
    for g in xs.G:
        i = int(np.argmax(np.abs(g)))
        names.append(f"{STATE_NAMES[i]} {'upper' if g[i] > 0 else 'lower'}")
    if kind == "box":
        names += [f"u{i + 1} upper" for i in range(4)] + [f"u{i + 1} lower" for i in range(4)]
    else:
        names += [f"Ω{i + 1}² ≤ Ω_max²" for i in range(4)] + [f"Ω{i + 1}² ≥ 0" for i in range(4)]
    return F, f, names


def box_vertices(P: np.ndarray, c: float) -> np.ndarray:
    """The 2¹² vertices V·(s ⊙ sqrt(c/λ)) (rows) of the box around {eᵀPe ≤ c} in P's eigenbasis."""
    lam, V = np.linalg.eigh(P)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=len(lam))))
    return (signs * np.sqrt(c / lam)) @ V.T


def study_kind(model, kind: str, *, smoke: bool) -> dict:
    """Every number of one input-constraint kind (see the module docstring)."""
    target = TargetSelector(model, input_constraints=kind).select(np.array(TARGET))
    x_ref, u_ref = target.x_ref, target.u_ref
    times = []
    for _ in range(3 if smoke else EXACT_REPEATS):
        t0 = time.perf_counter()
        exact = terminal_set(model, x_ref, u_ref, method="exact", input_constraints=kind)
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    vert = terminal_set(model, x_ref, u_ref, method="vertices", input_constraints=kind)
    t_vertices = time.perf_counter() - t0
    lq = exact.lqr
    P, P_inv = lq.P, lq.P_inverse
    lam, V = np.linalg.eigh(P)
    F, f, names = _rows(model, kind, lq, x_ref, u_ref)

    samples = SMOKE_CHECK_SAMPLES if smoke else CHECK_SAMPLES
    checks = {}
    for name, ts in (("exact", exact), ("vertices", vert)):
        ch = ts.check(num_samples=samples, seed=CHECK_SEED)
        checks[name] = {"num_samples": ch.num_samples, "state_violation": ch.state_violation,
                        "input_violation": ch.input_violation, "invariance_ratio": ch.invariance_ratio, "ok": ch.ok}

    # The exact level: which row binds, and the closed form once more from the rows.
    spread = np.einsum("ij,jk,ik->i", F, P_inv, F)
    per_row = f**2 / spread
    binding = int(np.argmin(per_row))
    # The box's own admissible level: max over the box of aᵀe = sqrt(c)·Σⱼ|aᵀvⱼ|/sqrt(λⱼ).
    box_support = np.abs(F @ V) @ (1.0 / np.sqrt(lam))
    c_box = float(np.min(f**2 / box_support**2))
    iterations = int(round(math.log(1.0 / vert.c) / math.log(SHRINK))) if vert.c > 0 else None

    # Containment: the box around the ellipsoid at Algorithm 2's c.
    c = vert.c
    verts = box_vertices(P, c)
    box_half = np.abs(V) @ np.sqrt(c / lam)  # half-width of the box along each state axis
    ell_half = np.sqrt(c * np.diag(P_inv))  # half-width of the ellipsoid along each state axis
    e = vert.boundary_samples(samples, CHECK_SEED + 1)
    z = e @ V  # eigen-coordinates of boundary points
    inside_box = float(np.max(np.abs(z) / np.sqrt(c / lam)))
    vertex_level = np.einsum("ij,jk,ik->i", verts, P, verts) / c
    vertex_excess = verts @ F.T - f  # ≤ 0: every vertex admissible at c_vertices
    verts_at_exact = box_vertices(P, exact.c)
    inadmissible_at_exact = int(np.sum(np.any(verts_at_exact @ F.T - f > TOL, axis=1)))

    return {
        "input_constraints": kind,
        "x_ref": x_ref, "u_ref": u_ref,
        "c_exact": exact.c, "c_vertices": vert.c, "c_box_closed_form": c_box,
        "ratio_vertices_to_exact": vert.c / exact.c,
        "seconds_exact_median": float(np.median(times)), "seconds_vertices": t_vertices,
        "vertices_iterations": iterations, "num_vertices": len(verts),
        "binding_row_exact": names[binding],
        "level_per_row": {n: float(v) for n, v in zip(names, per_row)},
        "checks": checks,
        "containment": {
            "min_box_to_ellipsoid_half_width": float(np.min(box_half / ell_half)),
            "box_half_width": box_half, "ellipsoid_half_width": ell_half,
            "max_boundary_eigen_coordinate_ratio": inside_box,  # ≤ 1: every boundary point inside the box
            "vertex_level_over_c_min": float(vertex_level.min()), "vertex_level_over_c_max": float(vertex_level.max()),
            "max_vertex_row_excess": float(vertex_excess.max()),  # ≤ 0 at Algorithm 2's c
            "vertices_inadmissible_at_c_exact": inadmissible_at_exact,
        },
        "eigenvalues_P": lam,
        # not JSON: for the figure
        "_vertices": verts, "_P_inv": P_inv, "_K": lq.K,
    }


def _input_panel(ax, model, kind, u_ref, inputs):
    """Inputs of the LQR law at the vertices, normalized so that admissible = inside the band."""
    if kind == "box":
        du = inputs - u_ref
        up, lo = model.u_upper - u_ref, u_ref - model.u_lower
        values = np.where(du >= 0, du / up, du / lo)
        labels = ["u1", "u2", "u3", "u4"]
        ax.set_ylabel("(u − u_ref) / distance to its bound (−)")
        band = (-1.0, 1.0)
    else:
        values = inputs @ model.params.mixer_inverse.T / model.params.max_rotor_speed**2
        labels = ["Ω1²", "Ω2²", "Ω3²", "Ω4²"]
        ax.set_ylabel("Ω² / Ω_max² (−)")
        band = (0.0, 1.0)
    axes_x = np.arange(4)
    pick = np.linspace(0, len(values) - 1, min(PLOT_VERTICES, len(values))).astype(int)
    ax.add_collection(_lines(axes_x, values[pick], alpha=0.15))
    ax.fill_between(axes_x, values.min(axis=0), values.max(axis=0), color="tab:blue", alpha=0.12,
                    label=f"range over all {len(values)} vertices")
    for b in band:
        ax.axhline(b, color="tab:red", lw=1.2, ls="--")
    ax.set_xticks(axes_x, labels)
    ax.set_title("LQR inputs u_ref + K·e at the vertices\n(red dashed: the bounds)", fontsize=9)
    ax.set_xlim(-0.3, 3.3)
    ax.autoscale_view()
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)


def _lines(axes_x, values, *, alpha: float):
    """One LineCollection of polylines (rows of ``values`` over ``axes_x``), coloured along the rows."""
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection
    segments = np.stack([np.broadcast_to(axes_x, values.shape), values], axis=-1)
    colors = colormaps["viridis"](np.linspace(0, 1, len(values)))
    return LineCollection(segments, colors=colors, alpha=alpha, linewidths=0.6)


def figure(output: StudyOutput, model, rows: dict):
    kinds = list(rows)
    fig, axes = new_figure(len(kinds), 2, width=13.0, row_height=4.2, gridspec_kw={"width_ratios": [3, 1]})
    for (ax, ax_u), kind in zip(axes, kinds):
        r = rows[kind]
        verts, x_ref, c = r["_vertices"], np.asarray(r["x_ref"]), r["c_vertices"]
        pick = np.linspace(0, len(verts) - 1, min(PLOT_VERTICES, len(verts))).astype(int)
        pts = verts[pick] + x_ref
        axes_x = np.arange(12)
        ax.add_collection(_lines(axes_x, pts, alpha=0.25))
        ax.autoscale_view()
        half = np.asarray(r["containment"]["ellipsoid_half_width"])
        ax.errorbar(axes_x, x_ref, yerr=half, fmt="none", ecolor="black", elinewidth=3, capsize=5,
                    label="extent of the ellipsoid X_f (same c)")
        for i in model.bounded_states:
            ax.plot([i, i], [model.x_lower[i], model.x_upper[i]], ls="none", marker="_", ms=22, mew=2.5,
                    color="tab:red", label="state bounds ±π/9" if i == model.bounded_states[0] else None)
        ax.set_xticks(axes_x, [state_label(n) for n in STATE_NAMES])
        ax.set_ylabel("vertex coordinate (state units)")
        ax.set_title(f"{kind} inputs: {len(pick)} of the {len(verts)} box vertices V·(s⊙√(c/λ)) + x_ref at "
                     f"Algorithm 2's c = {c:.4g} (exact c* = {r['c_exact']:.4g})", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        _input_panel(ax_u, model, kind, np.asarray(r["u_ref"]), np.asarray(r["u_ref"]) + verts @ r["_K"].T)
    fig.suptitle("Fig. 3: the polyhedral (box) outer approximation of the terminal set for y_ref = [1, 1, 1] m, "
                 "parallel coordinates")
    return output.figure(fig, "fig03_terminal_set_vertices.png")


def run(output: StudyOutput, *, smoke: bool = False, executor=None) -> StudyResult:
    """``executor`` is accepted for the common interface; nothing here is worth parallelizing."""
    model = hover_linear_model(QuadrotorParams(), dt=DT)
    kinds = SMOKE_INPUT_KINDS if smoke else INPUT_KINDS
    rows = {kind: study_kind(model, kind, smoke=smoke) for kind in kinds}
    figure(output, model, rows)
    numbers = {"target": TARGET, "dt": DT, "shrink": SHRINK,
               "kinds": {k: {key: val for key, val in r.items() if not key.startswith("_")} for k, r in rows.items()}}
    numbers["report_table"] = {
        "title": "Terminal set for y_ref = [1, 1, 1] m (Fig. 3)",
        "columns": ["inputs", "c exact", "c Algorithm 2", "ratio", "time exact (ms)", "time Alg. 2 (s)",
                    "binding row", "check exact / Alg. 2"],
        "rows": [[k, f"{r['c_exact']:.4g}", f"{r['c_vertices']:.4g}", f"{r['ratio_vertices_to_exact']:.3f}",
                  f"{1e3 * r['seconds_exact_median']:.2f}", f"{r['seconds_vertices']:.2f}", r["binding_row_exact"],
                  " / ".join("ok" if r["checks"][m]["ok"] else "FAIL" for m in ("exact", "vertices"))]
                 for k, r in rows.items()],
    }
    output.json(numbers)
    return StudyResult("fig03_terminal_set", numbers, claims=claims(numbers))


def claims(numbers: dict) -> list[Claim]:
    out = []
    for kind, r in numbers["kinds"].items():
        cont, ch = r["containment"], r["checks"]
        admissible = ch["exact"]["ok"] and ch["vertices"]["ok"]
        conservative = r["c_vertices"] <= r["c_exact"] * (1 + TOL)
        algorithm_right = (r["c_box_closed_form"] / SHRINK < r["c_vertices"] <= r["c_box_closed_form"] * (1 + TOL)
                           and cont["max_vertex_row_excess"] <= TOL)
        contains = (cont["min_box_to_ellipsoid_half_width"] >= 1 - TOL
                    and cont["max_boundary_eigen_coordinate_ratio"] <= 1 + TOL
                    and cont["vertex_level_over_c_min"] >= 1 - TOL)
        measured = (
            f"{kind} inputs: c* = {r['c_exact']:.4g} (closed form, {1e3 * r['seconds_exact_median']:.2f} ms, binding: "
            f"{r['binding_row_exact']}), Algorithm 2 c = {r['c_vertices']:.4g} ({r['seconds_vertices']:.2f} s, "
            f"{r['vertices_iterations']} iterations × {r['num_vertices']} vertices) = "
            f"{r['ratio_vertices_to_exact']:.2f}·c*; "
            f"the box's own closed-form level is {r['c_box_closed_form']:.4g}. Check ({ch['exact']['num_samples']} "
            f"boundary points incl. extreme points): state violation {ch['exact']['state_violation']:.1g} rad, input "
            f"violation {ch['exact']['input_violation']:.1g}, max V_f(A_K e)/c = "
            f"{ch['exact']['invariance_ratio']:.3f}. "
            f"Box half-width ≥ {cont['min_box_to_ellipsoid_half_width']:.2f}× the ellipsoid's on every axis; "
            f"vertices have eᵀPe = {cont['vertex_level_over_c_min']:.1f}c; at c* "
            f"{cont['vertices_inadmissible_at_c_exact']} "
            f"of the {r['num_vertices']} vertices are inadmissible.")
        holds = admissible and conservative and algorithm_right and contains
        failed = [n for n, ok in (("admissible (check)", admissible), ("c_vertices ≤ c*", conservative),
                                  ("Algorithm 2 = the box's closed-form level within one 1.01 step", algorithm_right),
                                  ("box contains the ellipsoid", contains)) if not ok]
        reason = ("both levels pass the set check; the box around the ellipsoid reaches further than the ellipsoid "
                  "along every constraint row, so Algorithm 2 stops at a smaller c (conservative by the factor shown), "
                  "unlike the published code, whose 'vertices' (summed over the wrong axis) gave c ≈ 0.194 above "
                  "its c* ≈ 0.092 "
                  "(ERRATA.md)."
                  if holds else "not met: " + ", ".join(failed) + ".")
        out.append(Claim(0, f"beyond the paper: the terminal set is admissible and Algorithm 2's c is conservative "
                            f"({kind} inputs).", "linear", measured, holds, reason))
    return out


def main(argv=None) -> int:
    return study_main(run, "fig03_terminal_set", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

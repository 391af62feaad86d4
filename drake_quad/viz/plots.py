"""Standard plots of a flight: matplotlib figures from a SimulationResult.

Every function returns a ``matplotlib.figure.Figure`` built without pyplot
(:func:`drake_quad.viz.figures.new_figure`); in a notebook, display it as is.
``save_standard_plots`` writes them all as PNG files, each whole or not at all.

Units are SI and on every axis: m, N, N·m, rad, ms.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MaxNLocator

from drake_quad.io.result_files import FlightLog, writable_folder
from drake_quad.model.linear_model import LinearModel
from drake_quad.model.state import PITCH, ROLL
from drake_quad.viz.figures import new_figure, save_figure

__all__ = [
    "AXIS_NAMES",
    "BOUND_GID",
    "BOUND_STYLE",
    "INPUT_TITLES",
    "INPUT_UNITS",
    "REFERENCE_STYLE",
    "STANDARD_PLOTS",
    "disturbance_unit",
    "plot_attitude",
    "plot_disturbance",
    "plot_inputs",
    "plot_path_3d",
    "plot_position",
    "plot_solve_time",
    "save_standard_plots",
]

AXIS_NAMES = ("x", "y", "z")
INPUT_UNITS = ("N", "N", "N", "N·m")
INPUT_TITLES = ("u1: total thrust", "u2: roll thrust difference",
                "u3: pitch thrust difference", "u4: yaw torque")
BOUND_STYLE = dict(color="tab:red", linestyle="--", linewidth=1.0)
BOUND_GID = "bound"  # gid of every bound line, so that tests (and users) can find them
REFERENCE_STYLE = dict(color="black", linestyle="--", linewidth=1.2)

# Disturbance models whose d̂ is a force (N) rather than an output offset (m).
_FORCE_MODELS = ("input", "force", "wind")


def _stacked_figure(nrows: int, *, row_height: float = 2.0):
    """A figure of ``nrows`` axes over one time axis."""
    fig, axes = new_figure(nrows, 1, width=8.0, row_height=row_height, extra_height=0.8, sharex=True)
    return fig, axes[:, 0]


def _check(result: FlightLog) -> None:
    if result.num_ticks == 0:
        raise ValueError("result.t: the result has no ticks to plot")


def _bound_lines(ax, lower: float, upper: float, *, label: str = "bound") -> None:
    """Dashed horizontal lines at the finite bounds (gid ``"bound"``)."""
    first = True
    for value in (lower, upper):
        if np.isfinite(value):
            ax.axhline(value, gid=BOUND_GID, label=label if first else None, **BOUND_STYLE)
            first = False


def plot_position(result: FlightLog) -> Figure:
    """x, y, z against time: reference y_ref (dashed), measured y (thin, with the
    disturbance and noise) and the true position, m."""
    _check(result)
    fig, axes = _stacked_figure(3)
    for i, ax in enumerate(axes):
        ax.plot(result.t, result.y_ref[:, i], label="reference $y_{ref}$", **REFERENCE_STYLE)
        ax.plot(result.t, result.y[:, i], color="tab:gray", linewidth=0.8, alpha=0.8, label="measured $y$")
        ax.plot(result.t, result.state[:, i], color="tab:blue", linewidth=1.5, label="true position")
        ax.set_ylabel(f"{AXIS_NAMES[i]} (m)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title("Position")
    axes[-1].set_xlabel("time (s)")
    return fig


def plot_inputs(result: FlightLog, model: LinearModel) -> Figure:
    """The four absolute inputs (steps, held over each tick) with the bounds
    ``model.u_lower``, ``model.u_upper`` dashed, and u_ref dotted."""
    _check(result)
    fig, axes = _stacked_figure(4)
    lower, upper = np.asarray(model.u_lower), np.asarray(model.u_upper)
    for i, ax in enumerate(axes):
        ax.step(result.t, result.u[:, i], where="post", color="tab:blue", linewidth=1.3, label="u")
        ax.step(result.t, result.u_ref[:, i], where="post", color="tab:green", linestyle=":",
                linewidth=1.0, label="$u_{ref}$")
        _bound_lines(ax, lower[i], upper[i])
        ax.set_ylabel(f"$u_{i + 1}$ ({INPUT_UNITS[i]})")
        ax.set_title(INPUT_TITLES[i], fontsize="small", loc="left")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    return fig


def plot_attitude(result: FlightLog, model: LinearModel) -> Figure:
    """Roll φ and pitch θ (rad) with their bounds from ``model.x_lower/x_upper``
    (±π/9 by default), dashed."""
    _check(result)
    fig, axes = _stacked_figure(2)
    for ax, index, name in ((axes[0], ROLL, "roll φ"), (axes[1], PITCH, "pitch θ")):
        ax.plot(result.t, result.state[:, index], color="tab:blue", linewidth=1.3, label=name)
        lo, hi = float(model.x_lower[index]), float(model.x_upper[index])
        label = f"bound ±{np.degrees(max(abs(lo), abs(hi))):.0f}°" if np.isfinite(hi) else "bound"
        _bound_lines(ax, lo, hi, label=label)
        ax.set_ylabel(f"{name} (rad)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[0].set_title("Attitude")
    axes[-1].set_xlabel("time (s)")
    return fig


def disturbance_unit(result: FlightLog) -> str:
    """Unit of ``result.d_hat``: "N" when the scenario's disturbance model is a
    force ("input", "force", "wind"), else "m" (the output model)."""
    scenario = result.scenario_dict or {}
    disturbance = scenario.get("disturbance") if isinstance(scenario.get("disturbance"), dict) else {}
    return "N" if str(disturbance.get("model", "output")).lower() in _FORCE_MODELS else "m"


def plot_disturbance(result: FlightLog, *, d_hat_unit: str | None = None,
                     d_hat_label: str = r"estimate $\hat d$") -> Figure:
    """The disturbance and the observer's estimate d̂, per axis, each in its own unit.

    Output model (d̂ in m): the true output offset d (m, dashed) and d̂ (m).
    Force model (d̂ in N): the true wind force (N, dashed; ``result.wind``, not drawn
    when unknown) and d̂ (N), on the same axis: the estimate is the whole unmodelled
    force, so with a mass error it settles away from the wind (by (1 − s)·m·g in z).
    A measurement offset in a force-model flight (which that model does not see) is
    drawn on a second axis in m.

    Args:
        d_hat_unit: unit of d̂, "m" or "N"; None: from the scenario (``disturbance_unit``).
        d_hat_label: legend label of d̂.
    """
    _check(result)
    unit = disturbance_unit(result) if d_hat_unit is None else d_hat_unit
    fig, axes = _stacked_figure(3)
    wind = np.asarray(getattr(result, "wind", None) if getattr(result, "wind", None) is not None
                      else np.full((result.num_ticks, 3), np.nan), float)
    offset = np.asarray(result.d, float)
    for i, ax in enumerate(axes):
        name = AXIS_NAMES[i]
        if unit == "m":
            ax.plot(result.t, offset[:, i], **REFERENCE_STYLE, label="true offset $d$ (m)")
            ax.plot(result.t, result.d_hat[:, i], color="tab:orange", linewidth=1.3, label=f"{d_hat_label} (m)")
            ax.set_ylabel(f"$d_{name}$ (m)")
        else:
            if np.all(np.isfinite(wind[:, i])):
                ax.plot(result.t, wind[:, i], **REFERENCE_STYLE, label=f"true wind force ({unit})")
            ax.plot(result.t, result.d_hat[:, i], color="tab:orange", linewidth=1.3, label=f"{d_hat_label} ({unit})")
            ax.set_ylabel(f"force ${name}$ ({unit})")
        ax.grid(True, alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if unit != "m" and np.any(offset != 0.0):
            twin = ax.twinx()
            twin.plot(result.t, offset[:, i], color="tab:gray", linestyle=":", linewidth=1.0,
                      label="measurement offset $d$ (m, not estimated)")
            twin.set_ylabel(f"$d_{name}$ (m)", color="tab:gray")
            h2, l2 = twin.get_legend_handles_labels()
            handles, labels = handles + h2, labels + l2
        if i == 0:
            ax.legend(handles, labels, loc="best", fontsize="small")
    axes[0].set_title("Disturbance and its estimate" if unit == "m" else "External force and its estimate")
    axes[-1].set_xlabel("time (s)")
    return fig


def plot_solve_time(result: FlightLog) -> Figure:
    """Wall time of the controller per step, ms, log scale; ticks whose solve was
    not optimal (status ≠ 0) or that used a fallback are marked."""
    _check(result)
    fig, axes = _stacked_figure(1, row_height=3.0)
    ax = axes[0]
    ms = np.asarray(result.solve_time, float) * 1e3
    positive = np.isfinite(ms) & (ms > 0)
    ax.plot(result.t[positive], ms[positive], ".", markersize=3, color="tab:blue", label="solve time")
    bad = positive & (np.asarray(result.status) != 0)
    if np.any(bad):
        ax.plot(result.t[bad], ms[bad], "x", color="tab:red", label="status ≠ optimal")
    fell_back = positive & (np.asarray(result.fallback) != 0)
    if np.any(fell_back):
        ax.plot(result.t[fell_back], ms[fell_back], "o", mfc="none", color="tab:purple", label="fallback used")
    if np.any(positive):
        ax.set_yscale("log")
        # Plain numbers (0.5, 1, 10) rather than 5×10⁻¹; on a range of about one
        # decade or less, label the minor ticks 2, 3 and 5 too.
        decades = np.log10(ms[positive].max() / ms[positive].min())
        ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(
            lambda value, _: f"{value:g}" if decades < 1.5 and f"{value:.0e}"[0] in "235" else ""))
        median = float(np.median(ms[positive]))
        ax.axhline(median, color="tab:gray", linestyle=":", label=f"median {median:.3g} ms")
    ax.set_ylabel("solve time (ms)")
    ax.set_xlabel("time (s)")
    ax.set_title("Controller step time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_path_3d(result: FlightLog, *, reference_path=None) -> Figure:
    """The flown path (true position) against the reference path in 3-D, m.

    Args:
        reference_path: M×3 points, m; default ``result.y_ref``.
    """
    _check(result)
    ref = result.y_ref if reference_path is None else np.asarray(reference_path, float)
    fig, axes = new_figure(1, 1, width=7.0, row_height=6.0, subplot_kw={"projection": "3d"})
    ax = axes[0, 0]
    p = result.state[:, :3]
    finite_ref = ref[np.all(np.isfinite(ref), axis=1)]
    if len(finite_ref) and np.ptp(finite_ref, axis=0).max() == 0.0:
        # A fixed target: a line through one point draws nothing, so mark the point.
        ax.scatter(*finite_ref[0], marker="x", color="black", s=60, label="target")
    else:
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], label="reference", **REFERENCE_STYLE)
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:blue", linewidth=1.5, label="flown")
    ax.scatter(*p[0], color="tab:green", s=30, label="start")
    ax.scatter(*p[-1], color="tab:red", s=30, label="end")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    # Equal scale on the three axes, so that the path's shape is not distorted.
    pts = np.vstack([p, ref])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts):
        box = np.maximum(np.ptp(pts, axis=0), 1e-3 + 0.05 * np.ptp(pts, axis=0).max())
        ax.set_box_aspect(box)
        # As many ticks as fit: an axis drawn 3× shorter than the longest gets a third of
        # its ticks, so that the labels of a tall helix's x and y axes do not overlap.
        for axis, length in zip((ax.xaxis, ax.yaxis, ax.zaxis), box / box.max()):
            axis.set_major_locator(MaxNLocator(nbins=max(2, int(round(6 * length))), steps=[1, 2, 2.5, 5, 10]))
    ax.legend(loc="upper left", fontsize="small")
    ax.set_title("Path")
    return fig


STANDARD_PLOTS = ("position", "inputs", "attitude", "disturbance", "solve_time", "path_3d")


def save_standard_plots(
    result: FlightLog,
    model: LinearModel,
    out_dir: str | os.PathLike,
    *,
    reference_path=None,
    d_hat_unit: str | None = None,
    dpi: int = 120,
) -> list[Path]:
    """Write the standard plots of a flight as PNGs into ``out_dir``.

    Files, in order: position.png, inputs.png, attitude.png, disturbance.png,
    solve_time.png, path_3d.png (see the ``plot_*`` functions). ``out_dir`` is
    created if missing. Each file is written to a temporary name and renamed.

    Raises:
        OSError: naming the folder, before anything is drawn, if it cannot be
            created or written.
    """
    _check(result)
    out = writable_folder(out_dir, what="plot", create=True)
    makers = {
        "position": lambda: plot_position(result),
        "inputs": lambda: plot_inputs(result, model),
        "attitude": lambda: plot_attitude(result, model),
        "disturbance": lambda: plot_disturbance(result, d_hat_unit=d_hat_unit),
        "solve_time": lambda: plot_solve_time(result),
        "path_3d": lambda: plot_path_3d(result, reference_path=reference_path),
    }
    written = []
    for name in STANDARD_PLOTS:
        written.append(save_figure(makers[name](), out / f"{name}.png", dpi=dpi))
    return written

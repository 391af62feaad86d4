"""Block diagrams of the standard loops, drawn from the code itself.

``write_diagrams(folder)`` builds each loop with ``build_closed_loop`` and writes
Drake's ``GetGraphvizString`` as ``<name>.dot``, and ``<name>.svg`` when Graphviz's
``dot`` program is on the PATH (Debian: ``apt-get install graphviz``). When the SVGs are
skipped (no ``dot``, or ``dot`` failed) it says so, once, with the reason: to ``on_skip``
if given (the CLI prints it), else as a warning.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import warnings
from pathlib import Path

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.result_files import atomic_write_bytes
from drake_quad.simulation.closed_loop import build_closed_loop
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, Scenario

__all__ = [
    "STANDARD_LOOPS",
    "graphviz_string",
    "write_diagrams",
]

STANDARD_LOOPS = {
    # The paper's offset-free loop: output disturbance, noise, observer, OTS, MPC, nonlinear plant.
    "offset_free_mpc": Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set")),
                                disturbance=DisturbanceSpec(output_offset=(0.0, 0.5, 0.0)), noise_std=0.01),
    # Beyond the paper: the force (input-disturbance) model feeds the MPC's prediction too.
    "force_model_mpc": Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost")),
                                disturbance=DisturbanceSpec(wind_force=(0.5, 0.0, 0.0), model="input")),
    # The unconstrained LQR baseline in the same loop.
    "lqr_baseline": Scenario(controller=ControllerSpec(kind="lqr"), disturbance=DisturbanceSpec(model="none")),
    # Path following with a reference preview (one target per stage).
    "path_preview_mpc": Scenario(path=PathSpec(shape="helix"), controller=ControllerSpec(
        tracking="preview", mpc=MpcConfig(horizon=5, terminal="cost")), disturbance=DisturbanceSpec(model="none")),
    # Trajectory tracking: the flat full-state reference per stage (TrackingReference), force model.
    "tracking_feedforward_mpc": Scenario(
        path=PathSpec(shape="figure_eight", profile="min_snap", v_max=1.0, a_max=1.0), discretization="zoh",
        controller=ControllerSpec(tracking="feedforward", mpc=MpcConfig(horizon=10, terminal="cost")),
        disturbance=DisturbanceSpec(model="input")),
    # The published code's loop: the linear model as the plant.
    "linear_plant_mpc": Scenario(plant="linear", controller=ControllerSpec(mpc=MpcConfig(horizon=5,
                                                                                         terminal="cost+set"))),
}


_SYSTEM_ID = re.compile(r"(?<=\b_)(\d+)|(?<=\bcluster)(\d+)|(?<=\bs)(\d+)\b")


def _stable_ids(source: str) -> str:
    """Drake names graph nodes by system id, which depends on what the process built
    before, and lists edges in hash order; renumber the ids in order of appearance and
    sort the edges so that the files are reproducible."""
    ids: dict[str, str] = {}

    def renumber(match):
        old = match.group(0)
        return ids.setdefault(old, str(len(ids)))
    lines = _SYSTEM_ID.sub(renumber, source).split("\n")
    # Drake lists the edges in hash order; sort each run of edge lines.
    out, run = [], []
    for line in lines + [""]:
        if " -> " in line:
            run.append(line)
            continue
        out += sorted(run) + [line]
        run = []
    return "\n".join(out[:-1])


def graphviz_string(scenario: Scenario, *, max_depth: int = 1) -> str:
    """The Graphviz source of the scenario's loop (loggers left out), with stable node ids."""
    loop = build_closed_loop(scenario, loggers=False)
    return _stable_ids(loop.diagram.GetGraphvizString(max_depth=max_depth))


SVG_SKIPPED = ("SVGs skipped: {why}; only the .dot files were written (install Graphviz, e.g. apt-get install "
               "graphviz, to draw them)")


def _svg(dot: str, source: str) -> tuple[bytes | None, str]:
    """(the SVG, "") or (None, why it could not be drawn)."""
    try:
        done = subprocess.run([dot, "-Tsvg"], input=source.encode(), capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        return None, f"Graphviz's dot ({dot}) could not run ({e})"
    if done.returncode != 0:
        first = (done.stderr.decode(errors="replace").strip().splitlines() or [f"exit code {done.returncode}"])[0]
        return None, f"Graphviz's dot ({dot}) failed: {first[:200]}"
    return done.stdout, ""


def write_diagrams(folder: str | os.PathLike, *, max_depth: int = 1, on_skip=None) -> list[Path]:
    """Write every standard loop as .dot (and .svg with Graphviz); returns the paths written.
    ``on_skip(message)`` is told, once, why the SVGs were not drawn (default: a warning)."""
    folder = Path(folder)
    dot = shutil.which("dot")
    why = "" if dot else "Graphviz's 'dot' program is not on the PATH"
    written = []
    for name, scenario in STANDARD_LOOPS.items():
        source = graphviz_string(scenario, max_depth=max_depth)
        written.append(atomic_write_bytes(folder / f"{name}.dot", source.encode()))
        if not why:
            svg, why = _svg(dot, source)
            if svg is not None:
                written.append(atomic_write_bytes(folder / f"{name}.svg", svg))
    if why:
        (on_skip or (lambda message: warnings.warn(message, stacklevel=2)))(SVG_SKIPPED.format(why=why))
    return written

"""The figure factory: matplotlib Figures made without pyplot, and written as PNG files.

No global figure state is touched, no window opens, and it works headless (Agg).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from drake_quad.io.result_files import atomic_write_bytes

__all__ = ["new_figure", "save_figure"]


def new_figure(nrows: int = 1, ncols: int = 1, *, width: float = 7.0, row_height: float = 3.2,
               extra_height: float = 0.0, column_projections=None, **subplots) -> tuple[Figure, np.ndarray]:
    """A Figure (constrained layout, Agg canvas) with its axes as an nrows × ncols array.

    Args:
        nrows, ncols: the grid of axes.
        width: inches. row_height: inches per row of axes. extra_height: inches added to
            the figure's height (nrows · row_height), e.g. for titles.
        column_projections: one projection per column (e.g. ``("3d", None)``: 3-D axes on
            the left, plain ones on the right); None: plain axes everywhere, or
            ``subplot_kw={"projection": ...}`` for one projection in every cell.
        subplots: passed to ``Figure.subplots`` (sharex, sharey, gridspec_kw, subplot_kw);
            not with ``column_projections``.
    """
    fig = Figure(figsize=(width, extra_height + row_height * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    if column_projections is None:
        return fig, fig.subplots(nrows, ncols, squeeze=False, **subplots)
    if len(column_projections) != ncols or subplots:
        raise ValueError(f"column_projections: one per column ({ncols}), without other subplot options")
    axes = np.empty((nrows, ncols), dtype=object)
    for i in range(nrows):
        for j, projection in enumerate(column_projections):
            axes[i, j] = fig.add_subplot(nrows, ncols, i * ncols + j + 1, projection=projection)
    return fig, axes


def save_figure(fig: Figure, path: str | os.PathLike, *, dpi: int = 120) -> Path:
    """Render ``fig`` as a PNG to ``path``, whole or not at all (temporary name + rename)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return atomic_write_bytes(path, buffer.getvalue())

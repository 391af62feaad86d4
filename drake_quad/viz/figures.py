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
               extra_height: float = 0.0, **subplots) -> tuple[Figure, np.ndarray]:
    """A Figure (constrained layout, Agg canvas) with its axes as an nrows × ncols array.

    Args:
        nrows, ncols: the grid of axes.
        width: inches. row_height: inches per row of axes. extra_height: inches added to
            the figure's height (nrows · row_height), e.g. for titles.
        subplots: passed to ``Figure.subplots`` (sharex, sharey, gridspec_kw, subplot_kw).
    """
    fig = Figure(figsize=(width, extra_height + row_height * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False, **subplots)


def save_figure(fig: Figure, path: str | os.PathLike, *, dpi: int = 120) -> Path:
    """Render ``fig`` as a PNG to ``path``, whole or not at all (temporary name + rename)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return atomic_write_bytes(path, buffer.getvalue())

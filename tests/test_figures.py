"""The figure factory (drake_quad/viz/figures.py): Figures without pyplot, written whole."""

import subprocess
import sys

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from drake_quad.viz.figures import new_figure, save_figure


def test_a_grid_of_axes_of_the_asked_size_on_an_agg_canvas():
    fig, axes = new_figure(3, 2, width=10.0, row_height=2.5, extra_height=0.5, sharex=True)
    assert axes.shape == (3, 2) and isinstance(fig.canvas, FigureCanvasAgg)
    assert tuple(fig.get_size_inches()) == pytest.approx((10.0, 8.0))
    assert axes[0, 0].get_shared_x_axes().joined(axes[0, 0], axes[2, 0])


def test_one_projection_per_column():
    fig, axes = new_figure(2, 3, column_projections=("3d", None, None))
    assert axes.shape == (2, 3)
    assert [a.name for a in axes[1]] == ["3d", "rectilinear", "rectilinear"]
    with pytest.raises(ValueError, match="^column_projections"):
        new_figure(1, 2, column_projections=("3d",))


def test_saved_as_a_png_without_pyplot(tmp_path):
    code = ("import sys; from drake_quad.viz.figures import new_figure, save_figure; "
            "fig, axes = new_figure(); axes[0, 0].plot([0, 1]); save_figure(fig, sys.argv[1]); "
            "print('matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "a.png")], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_failed_write_leaves_no_file(tmp_path):
    fig, _ = new_figure()
    with pytest.raises(OSError):
        save_figure(fig, tmp_path / "missing" / "a.png")
    assert not (tmp_path / "missing").exists() and not list(tmp_path.iterdir())

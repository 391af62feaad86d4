"""Standard plots: files written, bounds drawn, units on the axes."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from synthetic_flight import synthetic_result

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.state import PITCH, ROLL
from drake_quad.simulation.flight_setup import build_trajectory
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, Scenario
from drake_quad.viz import plots
from drake_quad.viz.plots import plot_disturbance, plot_path_3d


@pytest.fixture(scope="module")
def model():
    return hover_linear_model(dt=0.1)


@pytest.fixture(scope="module")
def result():
    return synthetic_result(duration=4.0, horizon=5)


def bound_values(ax) -> list[float]:
    """y values of the dashed horizontal bound lines of an axis."""
    values = []
    for line in ax.get_lines():
        if line.get_gid() == plots.BOUND_GID:
            assert line.get_linestyle() == "--"
            y = np.asarray(line.get_ydata(), float)
            assert np.ptp(y) == 0, "a bound line must be horizontal"
            values.append(float(y[0]))
    return sorted(values)


def test_plots_do_not_import_pyplot():
    """Figures are built directly, so no GUI backend is ever chosen and no global
    figure list grows (the module never calls plt.show)."""
    code = "import sys, drake_quad.viz.plots; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_save_standard_plots_writes_every_png(result, model, tmp_path):
    out = tmp_path / "plots" / "nested"  # created on demand
    paths = plots.save_standard_plots(result, model, out)
    assert [p.name for p in paths] == [f"{name}.png" for name in plots.STANDARD_PLOTS]
    for p in paths:
        assert p.parent == out and p.stat().st_size > 5000, p
        image = imread(p)
        assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 300
        # Not a blank canvas.
        assert np.std(image[..., :3]) > 0.05, p
    # Nothing but the PNGs (no temporary or probe files left behind).
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in paths)


def test_input_plot_has_the_model_bounds(result, model):
    fig = plots.plot_inputs(result, model)
    axes = fig.axes
    assert len(axes) == 4
    for i, ax in enumerate(axes):
        np.testing.assert_allclose(bound_values(ax), sorted([model.u_lower[i], model.u_upper[i]]))
        assert re.search(r"\((N|N·m)\)", ax.get_ylabel()), ax.get_ylabel()
    assert axes[3].get_ylabel().endswith("(N·m)")
    assert axes[-1].get_xlabel() == "time (s)"


def test_attitude_plot_has_the_angle_bounds(result, model):
    fig = plots.plot_attitude(result, model)
    roll_ax, pitch_ax = fig.axes
    np.testing.assert_allclose(bound_values(roll_ax), [-np.pi / 9, np.pi / 9])
    np.testing.assert_allclose(bound_values(pitch_ax), [model.x_lower[PITCH], model.x_upper[PITCH]])
    assert model.x_upper[ROLL] == pytest.approx(np.pi / 9)
    assert "(rad)" in roll_ax.get_ylabel() and "(rad)" in pitch_ax.get_ylabel()


def test_position_plot_shows_reference_and_measurement(result):
    fig = plots.plot_position(result)
    assert len(fig.axes) == 3
    for i, ax in enumerate(fig.axes):
        assert ax.get_ylabel() == f"{'xyz'[i]} (m)"
        lines = ax.get_lines()
        assert len(lines) == 3
        np.testing.assert_allclose(lines[0].get_ydata(), result.y_ref[:, i])
        np.testing.assert_allclose(lines[1].get_ydata(), result.y[:, i])


def test_disturbance_in_metres_shares_the_axis_and_in_newtons_gets_its_own(result):
    fig = plots.plot_disturbance(result)  # scenario says "output": metres
    assert len(fig.axes) == 3
    assert all("(m)" in ax.get_ylabel() for ax in fig.axes)
    force = synthetic_result(duration=2.0, disturbance_model="input")
    assert plots.disturbance_unit(force) == "N"
    fig = plots.plot_disturbance(force)
    assert len(fig.axes) == 6  # a twin axis per row for d̂ in N
    assert sum("(N)" in ax.get_ylabel() for ax in fig.axes) == 3
    fig = plots.plot_disturbance(result, d_hat_unit="N", d_hat_label="force estimate")
    assert "force estimate (N)" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_solve_time_is_in_ms_on_a_log_scale_and_marks_bad_solves(result):
    fig = plots.plot_solve_time(result)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log" and ax.get_ylabel() == "solve time (ms)"
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), result.solve_time * 1e3)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "status ≠ optimal" in labels


def test_path_3d_has_flown_and_reference(result):
    fig = plots.plot_path_3d(result)
    (ax,) = fig.axes
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("x (m)", "y (m)", "z (m)")
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:2] == ["reference", "flown"]


def test_unwritable_plot_folder_raises_oserror_naming_it(result, model, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(OSError, match=re.escape(str(blocker))):
        plots.save_standard_plots(result, model, blocker / "plots")
    if os.geteuid() == 0:
        folder = Path("/proc")  # refuses new files even for root
    else:
        folder = tmp_path / "read_only"
        folder.mkdir()
        folder.chmod(0o555)
    with pytest.raises(OSError, match=re.escape(str(folder))):
        plots.save_standard_plots(result, model, folder)


def test_failed_png_write_keeps_the_previous_file(result, model, tmp_path, monkeypatch):
    previous = tmp_path / "position.png"
    previous.write_bytes(b"previous")

    def failing_replace(src, dst):
        raise OSError(28, "No space left on device (simulated)")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="simulated"):
        plots.save_standard_plots(result, model, tmp_path)
    monkeypatch.undo()
    assert previous.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["position.png"]


def test_an_empty_result_is_an_error(model):
    empty = synthetic_result(duration=1.0)
    empty = type(empty)(**{name: getattr(empty, name)[:0] for name in (
        "t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref",
        "status", "fallback", "solve_time", "cost", "plan")})
    with pytest.raises(ValueError, match="no ticks"):
        plots.plot_position(empty)


# --- Plots that do not mislead: the true force beside its estimate, the legend, tick labels --------------


@pytest.fixture(scope="module")
def windy():
    return dq.simulate(Scenario(duration=6.0,
                                controller=ControllerSpec(mpc=MpcConfig(horizon=10, terminal="cost", beta=4.0)),
                                disturbance=DisturbanceSpec(wind_force=(0.5, -0.3, 0.0), wind_step_time=2.0,
                                                            model="input")))


def _lines(ax):
    return {line.get_label(): line for line in ax.get_lines()}


def test_the_force_model_plots_the_true_force_beside_the_estimate_in_newtons(windy):
    fig = plot_disturbance(windy)
    for i, ax in enumerate(fig.axes[:3]):
        lines = _lines(ax)
        assert set(lines) == {"true wind force (N)", r"estimate $\hat d$ (N)"}, lines.keys()
        np.testing.assert_array_equal(lines["true wind force (N)"].get_ydata(), windy.wind[:, i])
        np.testing.assert_array_equal(lines[r"estimate $\hat d$ (N)"].get_ydata(), windy.d_hat[:, i])
        assert "(N)" in ax.get_ylabel()
    assert len(fig.axes) == 3  # no second axis in m for a d that is zero
    # The estimate converges to the wind it is plotted against.
    np.testing.assert_allclose(windy.d_hat[-1], [0.5, -0.3, 0.0], atol=0.05)


def test_the_output_model_plot_is_in_metres():
    r = dq.simulate(Scenario(duration=3.0, disturbance=DisturbanceSpec(output_offset=(0.0, 0.5, 0.0), model="output"),
                             controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))
    ax = plot_disturbance(r).axes[1]
    assert set(_lines(ax)) == {"true offset $d$ (m)", r"estimate $\hat d$ (m)"}
    np.testing.assert_array_equal(_lines(ax)["true offset $d$ (m)"].get_ydata(), r.d[:, 1])


def test_the_3d_plot_draws_what_its_legend_lists(windy):
    ax = plot_path_3d(windy).axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "reference" not in labels and "target" in labels  # a fixed target is a marker, not a line
    scenario = Scenario(path=PathSpec(shape="zigzag"), duration=3.0,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=5)))
    r = dq.simulate(scenario)
    ax = plot_path_3d(r, reference_path=build_trajectory(scenario).waypoints).axes[0]
    ref = [line for line in ax.get_lines() if line.get_label() == "reference"]
    assert len(ref) == 1 and len(ref[0].get_data_3d()[0]) == 60


def _shown_ticks(ax, axis, limits) -> int:
    lo, hi = limits
    return sum(lo - 1e-9 <= v <= hi + 1e-9 for v in axis.get_majorticklocs())


def test_the_helix_tick_labels_do_not_overlap():
    """The helix is drawn 3× taller than wide: its x and y axes get a third of the ticks of
    z (6 on the longest axis), so that their labels fit (matplotlib's 3-D axes give no
    reliable label extents to test the overlap itself; it was checked on the PNG)."""
    scenario = Scenario(path=PathSpec(shape="helix"), duration=5.0, controller=ControllerSpec(mpc=MpcConfig(horizon=5)))
    r = dq.simulate(scenario)
    fig = plot_path_3d(r, reference_path=build_trajectory(scenario).waypoints)
    ax = fig.axes[0]
    fig.canvas.draw()
    shown = [_shown_ticks(ax, ax.xaxis, ax.get_xlim()), _shown_ticks(ax, ax.yaxis, ax.get_ylim()),
             _shown_ticks(ax, ax.zaxis, ax.get_zlim())]
    assert shown[0] <= 3 and shown[1] <= 3 and shown[2] >= 5, shown

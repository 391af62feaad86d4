"""Plots and docs that do not mislead (issue 14, item 6): the force model's true force
beside its estimate in N, the 3-D plot draws what its legend lists, axis tick labels do
not overlap, and the cost's documentation matches what the ports carry."""

import numpy as np
import pytest

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.simulation.flight_setup import build_trajectory
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, Scenario
from drake_quad.viz.plots import plot_disturbance, plot_path_3d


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
    r = dq.simulate(Scenario(preset="paper", duration=3.0, disturbance=DisturbanceSpec(output_offset=(0.0, 0.5, 0.0)),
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


def test_cost_is_documented_as_it_is():
    lqr = dq.simulate(Scenario(duration=2.0, controller=ControllerSpec(kind="lqr")))
    assert np.all(np.isfinite(lqr.cost))  # the LQR's cost-to-go, not NaN
    assert "NaN for the LQR" not in SimulationResult.__doc__
    mpc = dq.simulate(Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set"))))
    fell_back = mpc.fallback != 0
    assert fell_back.sum() == 8  # the terminal set out of reach (ZOH, force model; 10 under preset paper)
    assert np.all(np.isnan(mpc.cost[fell_back])) and np.all(np.isfinite(mpc.cost[~fell_back]))
    assert np.all(np.isfinite(mpc.u))  # a fallback never puts NaN on u

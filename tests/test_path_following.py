"""Path following on the nonlinear plant (issue 5's "Show"; claim 6, Figs. 14–17).

Nothing is shortened: the paper's three paths with the project's default thinning
(every 4th sample of the Lissajous curve and of the helix, all 60 zigzag
waypoints), the paper's bang-bang profile at v_max = a_max = 1, N = 5, flown for
the path's duration + 5 s. Each flight takes 2–4 s here (about 1.7 ms per
0.1 s tick), the module about 15 s.

Shown and asserted:
* with the β-scaled terminal cost (terminal "cost", β = 4) each path reaches its
  end soon after the reference does, violates no constraint, needs no fallback,
  and its time-aligned RMSE and contour error stay within bounds a broken
  tracker would exceed (measured: contour RMSE 0.09 / 0.044 / 0.047 m, tracking
  RMSE 0.37 / 0.21 / 0.63 m for Lissajous / helix / zigzag; the tracking error is
  mostly a ~1.2 s lag behind the moving reference);
* without terminal cost the zigzag is followed clearly worse (measured: contour
  RMSE 9×, tracking RMSE 3×, and the end is never reached);
* with a preview (one target per stage) the zigzag's RMSE falls (measured 0.63 →
  0.40 m) with the same contour error.
The numbers are attached to the test report (``record_property``).
"""

import math

import numpy as np
import pytest

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation.path_metrics import path_metrics
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.flight_setup import build_trajectory
from drake_quad.simulation.scenario import ControllerSpec, PathSpec, Scenario

N = 5
BETA = 4.0
VIOLATION_TOL = 1e-6
# Bounds with margin over the measured values (see the module docstring).
CONTOUR_RMSE_MAX = 0.12  # m
CONTOUR_MAX_MAX = 0.25  # m
TRACKING_RMSE_MAX = {"lissajous": 0.5, "helix": 0.3, "zigzag": 0.8}  # m
LATE_MAX = 3.0  # s after the reference's end
WORSE_CONTOUR = 4.0  # the no-terminal-cost zigzag's contour RMSE is at least 4× ...
WORSE_TRACKING = 2.0  # ... and its tracking RMSE at least 2× the terminal-cost run's
PREVIEW_GAIN = 0.8  # preview RMSE ≤ 80 % of the RMSE without


def _scenario(shape, *, terminal="cost", preview=False):
    return Scenario(path=PathSpec(shape=shape, profile="bang_bang", v_max=1.0, a_max=1.0),
                    controller=ControllerSpec(tracking="preview" if preview else "target",
                                              mpc=MpcConfig(horizon=N, terminal=terminal, beta=BETA)))


def _fly(scenario):
    result = simulate(scenario, log_plan=False)
    trajectory = build_trajectory(scenario)
    m = path_metrics(result.t, result.position, result.y_ref, trajectory.waypoints)
    return result, trajectory, m


@pytest.fixture(scope="module")
def terminal_cost_flights():
    return {shape: _fly(_scenario(shape)) for shape in ("lissajous", "helix", "zigzag")}


@pytest.fixture(scope="module")
def zigzag_no_terminal():
    return _fly(_scenario("zigzag", terminal="none"))


@pytest.mark.parametrize("shape", ["lissajous", "helix", "zigzag"])
def test_terminal_cost_follows_each_path(terminal_cost_flights, shape, record_property):
    result, trajectory, m = terminal_cost_flights[shape]
    for key, value in m.items():
        record_property(f"{shape}_{key}", value)
    # the flight starts at the first waypoint and covers the path + 5 s
    np.testing.assert_allclose(result.position[0], trajectory.waypoints[0], atol=1e-12)
    assert result.t[-1] == pytest.approx(trajectory.end_time + 5.0, abs=0.11)
    # reaches the end, and soon after the reference does
    assert math.isfinite(m["time_to_reach_end"])
    assert trajectory.end_time < m["time_to_reach_end"] <= trajectory.end_time + LATE_MAX
    assert m["final_error"] < 0.01
    # no constraint violated, no failure, no fallback
    assert result.metrics["max_angle_violation"] <= VIOLATION_TOL
    assert result.metrics["max_input_violation"] <= VIOLATION_TOL
    assert result.metrics["solver_failures"] == 0 and result.metrics["fallback_count"] == 0
    # close to the path, and not far behind the reference
    assert m["contour_rmse"] <= CONTOUR_RMSE_MAX
    assert m["contour_max_error"] <= CONTOUR_MAX_MAX
    assert m["tracking_rmse"] <= TRACKING_RMSE_MAX[shape]
    # the reference runs along the polyline, so the contour error is the smaller one
    assert m["contour_rmse"] <= m["tracking_rmse"] and m["contour_max_error"] <= m["tracking_max_error"]


def test_without_terminal_cost_the_zigzag_is_followed_clearly_worse(terminal_cost_flights, zigzag_no_terminal,
                                                                     record_property):
    _, trajectory, with_cost = terminal_cost_flights["zigzag"]
    result, _, without = zigzag_no_terminal
    contour_ratio = without["contour_rmse"] / with_cost["contour_rmse"]
    tracking_ratio = without["tracking_rmse"] / with_cost["tracking_rmse"]
    record_property("zigzag_no_terminal_contour_rmse", without["contour_rmse"])
    record_property("zigzag_contour_ratio", contour_ratio)
    record_property("zigzag_tracking_ratio", tracking_ratio)
    assert contour_ratio >= WORSE_CONTOUR
    assert tracking_ratio >= WORSE_TRACKING
    assert without["contour_max_error"] > 0.5  # strays more than half a row (rows are 1 m apart)
    assert math.isinf(without["time_to_reach_end"])  # still far from the end 5 s after the reference
    assert without["final_error"] > 0.5
    # poor, but not unsafe: the constraints still hold
    assert result.metrics["max_angle_violation"] <= VIOLATION_TOL
    assert result.metrics["max_input_violation"] <= VIOLATION_TOL


def test_preview_lowers_the_rmse(terminal_cost_flights, record_property):
    _, _, plain = terminal_cost_flights["zigzag"]
    result, trajectory, m = _fly(_scenario("zigzag", preview=True))
    record_property("zigzag_preview_tracking_rmse", m["tracking_rmse"])
    record_property("zigzag_plain_tracking_rmse", plain["tracking_rmse"])
    assert m["tracking_rmse"] <= PREVIEW_GAIN * plain["tracking_rmse"]
    assert m["tracking_max_error"] < plain["tracking_max_error"]
    assert m["contour_rmse"] <= 1.1 * plain["contour_rmse"]  # the shape is not traded for the timing
    assert math.isfinite(m["time_to_reach_end"]) and m["time_to_reach_end"] <= plain["time_to_reach_end"]
    assert result.metrics["max_angle_violation"] <= VIOLATION_TOL
    assert result.metrics["max_input_violation"] <= VIOLATION_TOL
    assert result.metrics["fallback_count"] == 0

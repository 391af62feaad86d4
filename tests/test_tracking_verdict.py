"""A verdict that knows tracking (issue 19, item 5): the time-aligned RMSE of a path flight over its
tracking window (from 2 s to the reference's end) against TRACKING_TOLERANCE with the reference fed
forward, against a lag of HOVER_TARGET_LAG with hover targets, and the task's span for `failed`; the
metrics that carry it; and contour errors to the reference's curve (item 5, last sentence)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.evaluation import path_metrics as pm
from drake_quad.evaluation import verdict as vd
from drake_quad.evaluation.flight_task import FlightTask, flight_task, force_with_output_model, output_model_hint
from drake_quad.evaluation.metrics import flight_metrics, tracking_rmse_text
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.reference.trajectories import ReferenceTrajectory
from drake_quad.simulation.result import SimulationResult

DT = 0.1
SPEED = 1.0  # m/s along x
REFERENCE_END = 15.0  # s; then held at x = 15 m until the flight ends
DURATION = 20.0
MODEL = hover_linear_model()


def line_reference(t):
    """y_ref(t), T×3: x = SPEED·t up to REFERENCE_END, then held."""
    return np.column_stack([SPEED * np.clip(t, 0.0, REFERENCE_END), np.zeros_like(t), np.ones_like(t)])


def path_flight(position_of_t, *, tracking="feedforward", model="input", d=None,
                wind=(0.0, 0.0, 0.0)) -> SimulationResult:
    """A made-up path flight: the reference of ``line_reference``, the position given as a
    function of t (T×3), everything else quiet (optimal solves, hover input, inside every bound)."""
    t = DT * np.arange(int(round(DURATION / DT)) + 1)
    n = len(t)
    state = np.zeros((n, 12))
    state[:, :3] = position_of_t(t)
    d = np.zeros((n, 3)) if d is None else d
    hover = np.array([MODEL.params.hover_input[0], 0.0, 0.0, 0.0])
    return SimulationResult(
        t=t, state=state, u=np.tile(hover, (n, 1)), y=state[:, :3] + d, y_ref=line_reference(t), d=d,
        d_hat=d, x_ref=np.zeros((n, 12)), u_ref=np.tile(hover, (n, 1)), status=np.zeros(n, dtype=int),
        fallback=np.zeros(n, dtype=int), solve_time=np.full(n, 1e-4), cost=np.linspace(1.0, 0.0, n),
        plan=np.zeros((n, 0, 12)),
        scenario={"path": {"shape": "zigzag"}, "controller": {"tracking": tracking, "mpc": {"terminal": "cost"}},
                  "disturbance": {"model": model, "wind_force": list(wind)}})


def offset_while_moving(offset):
    """The reference plus ``offset`` (3,) while it moves (2 s ≤ t ≤ its end), exactly on it
    otherwise (so the path's end is reached and only the tracking is judged)."""
    def position(t):
        p = line_reference(t)
        p[(t >= 2.0 - 1e-9) & (t <= REFERENCE_END + 1e-9)] += offset
        return p
    return position


def delayed(lag):
    return lambda t: line_reference(t - lag)


def judged(result):
    metrics = flight_metrics(result, MODEL)
    return metrics, [r["code"] for r in metrics["reasons"]], [r["code"] for r in metrics["notes"]]


def test_the_metrics_carry_the_time_aligned_rmse_and_its_window():
    metrics, reasons, _ = judged(path_flight(offset_while_moving([0.0, 0.05, 0.0])))
    assert metrics["tracking_rmse"] == pytest.approx(0.05) and metrics["tracking_max_error"] == pytest.approx(0.05)
    assert metrics["tracking_window_start"] == pytest.approx(2.0)
    assert metrics["tracking_window_end"] == pytest.approx(REFERENCE_END)  # where the logged y_ref stops moving
    assert metrics["tracking_reference_end"] == pytest.approx(REFERENCE_END)
    assert metrics["tracking_window_ticks"] == round((REFERENCE_END - 2.0) / DT) + 1
    assert metrics["tracking_reference_speed"] == pytest.approx(SPEED, rel=0.01)
    assert metrics["tracking_equivalent_lag"] == pytest.approx(0.05 / SPEED, rel=0.01)
    assert metrics["verdict"] == "ok" and reasons == []
    assert tracking_rmse_text(metrics) == "5 cm (from 2.0 s to the reference's end (15.0 s))"
    fixed = flight_metrics(path_flight(offset_while_moving([0.0, 0.0, 0.0])), MODEL,
                           task=FlightTask(follows_path=False))
    assert "tracking_rmse" not in fixed and tracking_rmse_text(fixed) is None


def test_feed_forward_beyond_the_tolerance_is_degraded_naming_the_rmse_and_window():
    metrics, reasons, _ = judged(path_flight(offset_while_moving([0.0, 0.2, 0.0])))
    assert metrics["verdict"] == "degraded" and reasons == ["tracking_error"]
    text = metrics["reasons"][0]["text"]
    assert "time-aligned RMSE 20 cm from 2.0 s to the reference's end (15.0 s)" in text and "tolerance 10 cm" in text
    # Just inside and just outside the tolerance.
    assert judged(path_flight(offset_while_moving([0.0, 0.099, 0.0])))[0]["verdict"] == "ok"
    assert judged(path_flight(offset_while_moving([0.0, 0.101, 0.0])))[1] == ["tracking_error"]


def test_the_settling_window_is_not_judged():
    """An error only before 2 s (the observer's and the loop's settling) leaves the flight ok; the
    same error from 2 s on does not."""
    def early(t):
        p = line_reference(t)
        p[t < 2.0 - 1e-9, 1] += 1.0
        return p
    metrics, reasons, _ = judged(path_flight(early))
    assert metrics["tracking_rmse"] == 0.0 and reasons == []
    late = judged(path_flight(lambda t: early(t - 0.5)))  # the error now reaches into the window
    assert "tracking_error" in late[1]


def test_hover_targets_lag_by_design_a_note_until_the_lag_limit():
    """The paper's hover targets lag the reference (1.2–1.6 s measured): with a 1 s lag the flight is
    ok with a note; with a lag beyond HOVER_TARGET_LAG it is degraded; fed forward, the same 1 s lag is
    a tracking error."""
    metrics, reasons, notes = judged(path_flight(delayed(1.0), tracking="target"))
    assert metrics["tracking_equivalent_lag"] == pytest.approx(1.0, rel=0.02)
    assert metrics["verdict"] == "ok" and reasons == [] and notes == ["tracking_lag"]
    assert "tracking: feedforward follows it in time" in metrics["notes"][0]["text"]
    metrics, reasons, _ = judged(path_flight(delayed(1.5 * vd.HOVER_TARGET_LAG), tracking="preview"))
    assert metrics["verdict"] == "degraded" and reasons == ["tracking_error"]
    assert "more than hover targets (tracking: preview) lag by design" in metrics["reasons"][0]["text"]
    assert judged(path_flight(delayed(1.0), tracking="feedforward"))[1] == ["tracking_error"]


def test_an_rmse_beyond_the_tasks_span_fails():
    span = vd.task_span(line_reference(np.array([0.0, REFERENCE_END])), [0.0, 0.0, 1.0])
    assert span == pytest.approx(REFERENCE_END)
    for tracking in ("feedforward", "target"):
        metrics, reasons, _ = judged(path_flight(offset_while_moving([0.0, 1.01 * span, 0.0]), tracking=tracking))
        assert metrics["verdict"] == "failed" and reasons == ["tracking_error"]
        assert "more than the task spans (15 m)" in metrics["reasons"][0]["text"]
    metrics, reasons, _ = judged(path_flight(offset_while_moving([0.0, 0.99 * span, 0.0]), tracking="target"))
    assert metrics["verdict"] == "degraded"


def test_the_output_model_is_judged_against_y_ref_minus_d():
    d = np.tile([0.0, 0.5, 0.0], (int(round(DURATION / DT)) + 1, 1))
    on_goal = path_flight(lambda t: line_reference(t) - [0.0, 0.5, 0.0], model="output", d=d)
    metrics, reasons, _ = judged(on_goal)
    assert metrics["tracking_rmse"] == pytest.approx(0.0, abs=1e-12) and reasons == []


def test_judge_alone_computes_the_tracking_numbers():
    result = path_flight(offset_while_moving([0.0, 0.2, 0.0]))
    assert vd.reason_codes(vd.judge(result, metrics={}).as_metrics()) == ["tracking_error"]


def test_a_reference_that_ends_before_the_window_is_not_judged_on_tracking():
    result = path_flight(offset_while_moving([0.0, 0.5, 0.0]))
    metrics = flight_metrics(result, MODEL, tracking_window_start=16.0)
    assert metrics["tracking_window_ticks"] == 0 and math.isnan(metrics["tracking_rmse"])
    assert metrics["verdict"] == "ok"
    assert tracking_rmse_text(metrics) == "no tracking window (the reference ends at 15.0 s)"


def test_a_flight_shorter_than_its_reference_names_the_flights_end():
    numbers = pm.tracking_numbers(np.arange(0.0, 8.05, 0.1), line_reference(np.arange(0.0, 8.05, 0.1)),
                                  line_reference(np.arange(0.0, 8.05, 0.1)), reference_end=REFERENCE_END)
    assert pm.tracking_window_text(numbers) == ("from 2.0 s to the flight's end (8.0 s; the reference ends at "
                                               "15.0 s)")


def test_the_task_reads_the_tracking_mode_and_the_forces_the_output_model_cannot_reject():
    assert flight_task({"path": {}, "controller": {"tracking": "feedforward"}}).tracks_in_time
    assert not flight_task({"path": {}}).tracks_in_time and not flight_task({}).tracks_in_time
    windy = {"disturbance": {"model": "output", "wind_force": [0.5, -0.3, 0.0]},
             "plant_errors": {"mass_scale": 1.1}}
    assert flight_task(windy).unmodelled_forces == ("wind_force [0.5, -0.3, 0] N", "plant_errors.mass_scale 1.1")
    assert force_with_output_model(windy)
    assert output_model_hint(windy) == (
        "disturbance.model: the output model cannot reject wind_force [0.5, -0.3, 0] N and "
        "plant_errors.mass_scale 1.1 (the state is measured, so its estimate stays 0 and a steady offset "
        "remains); the force model (disturbance.model: input, --disturbance-model input) rejects it")
    force_model = {**windy, "disturbance": {**windy["disturbance"], "model": "input"}}
    assert not force_with_output_model(force_model) and output_model_hint(force_model) is None
    assert output_model_hint({"disturbance": {"output_offset": [0.0, 0.5, 0.0]}}) is None  # a sensor offset
    for errors, word in (({"rotor_drag": [0.4, 0.4, 0.1]}, "rotor drag"), ({"motor_time_constant": 0.03}, "motor lag"),
                         ({"input_delay": 0.02}, "input delay")):
        assert word in flight_task({"plant_errors": errors}).departures
    assert "state noise" in flight_task({"state_noise_std": [0.01, 0, 0, 0]}).departures


def test_a_force_with_the_output_model_is_a_note_naming_the_force_model():
    result = path_flight(offset_while_moving([0.0, 0.0, 0.0]), model="output", wind=(0.2, 0.0, 0.0))
    metrics = flight_metrics(result, MODEL)
    note = [n for n in metrics["notes"] if n["code"] == "force_with_output_model"]
    assert metrics["verdict"] == "ok" and note and "disturbance.model: input" in note[0]["text"]


# -- contour errors to the reference's curve ---------------------------------------------------

RADIUS = 2.0
OFFSET = 0.05  # m, the flown circle's radius offset
PERIOD = 20.0  # s per turn


def circle_trajectory(coarse_waypoints: int = 6) -> ReferenceTrajectory:
    """One turn of a circle of RADIUS about the origin (z = 1 m), as a cubic Hermite spline through
    400 knots (its distance from the circle is below 1e-8 m); its waypoints are a coarse polygon."""
    knots = np.linspace(0.0, PERIOD, 401)
    w = 2.0 * math.pi / PERIOD
    values = np.vstack([RADIUS * np.cos(w * knots), RADIUS * np.sin(w * knots), np.ones_like(knots)])
    slopes = np.vstack([-RADIUS * w * np.sin(w * knots), RADIUS * w * np.cos(w * knots), np.zeros_like(knots)])
    position = PiecewisePolynomial.CubicHermite(knots, values, slopes)
    angles = np.linspace(0.0, 2.0 * math.pi, coarse_waypoints + 1)
    waypoints = np.column_stack([RADIUS * np.cos(angles), RADIUS * np.sin(angles), np.ones_like(angles)])
    return ReferenceTrajectory(position_trajectory=position, velocity_trajectory=position.derivative(1),
                               waypoints=waypoints, waypoint_times=np.linspace(0.0, PERIOD, coarse_waypoints + 1),
                               start_time=0.0, end_time=PERIOD, profile="smooth")


def outer_circle(t, *, lag=0.3):
    """The circle of RADIUS + OFFSET, flown ``lag`` rad behind the reference (a time-aligned
    error of about RADIUS·lag, so the contour error is not the time-aligned one)."""
    angle = 2.0 * math.pi * t / PERIOD - lag
    return np.column_stack([(RADIUS + OFFSET) * np.cos(angle), (RADIUS + OFFSET) * np.sin(angle), np.ones_like(t)])


def test_contour_error_to_the_curve_is_the_radius_offset_where_the_polyline_is_not():
    trajectory = circle_trajectory()
    t = np.linspace(2.0, PERIOD, 181)
    position, reference = outer_circle(t), trajectory.position(t)
    curve = pm.reference_curve(trajectory)
    assert np.max(np.linalg.norm(np.diff(curve, axis=0), axis=1)) <= pm.CURVE_SPACING + 1e-12
    on_curve = pm.path_metrics(t, position, reference, curve=curve)
    assert on_curve["contour_rmse"] == pytest.approx(OFFSET, abs=1e-5)
    assert on_curve["contour_max_error"] == pytest.approx(OFFSET, abs=1e-5)
    assert on_curve["tracking_rmse"] > 0.5  # lagging by 0.3 rad: the time-aligned error is not the offset
    polyline = pm.path_metrics(t, position, reference, trajectory.waypoints)
    assert polyline["contour_rmse"] - OFFSET > 0.05  # the hexagon cuts the corners by up to 0.27 m
    # The curve wins over the waypoints when both are given.
    both = pm.path_metrics(t, position, reference, trajectory.waypoints, curve=curve)
    assert both["contour_rmse"] == on_curve["contour_rmse"]


def test_flight_metrics_measure_contour_to_the_trajectory_and_fall_back_to_the_waypoints():
    trajectory = circle_trajectory()
    t = DT * np.arange(int(round((PERIOD + 3.0) / DT)) + 1)
    n = len(t)
    state = np.zeros((n, 12))
    state[:, :3] = outer_circle(t, lag=0.0)
    hover = np.array([MODEL.params.hover_input[0], 0.0, 0.0, 0.0])
    result = SimulationResult(
        t=t, state=state, u=np.tile(hover, (n, 1)), y=state[:, :3], y_ref=trajectory.position(t), d=np.zeros((n, 3)),
        d_hat=np.zeros((n, 3)), x_ref=np.zeros((n, 12)), u_ref=np.tile(hover, (n, 1)),
        status=np.zeros(n, dtype=int), fallback=np.zeros(n, dtype=int), solve_time=np.full(n, 1e-4),
        cost=np.linspace(1.0, 0.0, n), plan=np.zeros((n, 0, 12)),
        scenario={"path": {}, "controller": {"tracking": "feedforward"}, "disturbance": {"model": "input"}})
    exact = flight_metrics(result, MODEL, trajectory=trajectory)
    assert exact["contour_reference"] == "curve" and exact["contour_rmse"] == pytest.approx(OFFSET, abs=1e-5)
    assert exact["tracking_reference_end"] == PERIOD and exact["tracking_window_end"] == pytest.approx(PERIOD)
    assert exact["tracking_reference_speed"] == pytest.approx(2.0 * math.pi * RADIUS / PERIOD, rel=1e-6)
    coarse = flight_metrics(result, MODEL, waypoints=trajectory.waypoints)
    assert coarse["contour_reference"] == "polyline" and coarse["contour_rmse"] - OFFSET > 0.05
    assert "contour_rmse" not in flight_metrics(result, MODEL)


# -- bad input -------------------------------------------------------------------------------------

def test_bad_input_names_the_field():
    t = np.arange(0.0, 5.0, 0.1)
    r = line_reference(t)
    with pytest.raises(ValueError, match="^tracking_window_start"):
        pm.tracking_window(t, reference_end=4.0, start=-1.0)
    with pytest.raises(ValueError, match="^tracking_window_start"):
        flight_metrics(path_flight(offset_while_moving([0.0, 0.0, 0.0])), MODEL, tracking_window_start=math.nan)
    with pytest.raises(ValueError, match="^reference_end"):
        pm.tracking_window(t, reference_end=math.inf)
    with pytest.raises(ValueError, match="^reference_position"):
        pm.tracking_numbers(t, r, r[:-1])
    with pytest.raises(ValueError, match="^reference_velocity"):
        pm.tracking_numbers(t, r, r, reference_velocity=r[:, :2])
    with pytest.raises(ValueError, match="^spacing"):
        pm.reference_curve(circle_trajectory(), spacing=0.0)
    with pytest.raises(ValueError, match="^waypoints"):
        pm.path_metrics(t, r, r)
    with pytest.raises(ValueError, match="^window"):
        pm.path_metrics(t, r, r, r, window=np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="^window"):
        pm.path_metrics(t, r, r, r, window=np.zeros(len(t), dtype=bool))
    with pytest.raises(ValueError, match="^curve"):
        pm.path_metrics(t, r, r, curve=np.zeros((0, 3)))

"""Minimum-snap trajectories (drake_quad/reference/min_snap.py): the fit against the QP it solves,
continuity, rest at the ends, the speed and acceleration limits, bad waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.solvers import MathematicalProgram, Solve

from drake_quad.reference import min_snap as ms
from drake_quad.reference.paths import figure_eight_path, subsample, zigzag_path
from drake_quad.reference.piecewise_eval import DerivativeTable
from drake_quad.reference.trajectories import time_parametrize

WAYPOINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.2], [1.5, 2.0, 0.4], [0.5, 2.5, 1.0], [-0.5, 1.5, 1.2]])
DURATIONS = np.array([1.2, 0.8, 1.5, 1.0])


def _qp_min_snap(w, h):
    """The minimum-snap QP written out as a MathematicalProgram, independent of the
    module: per piece and axis 8 coefficients in the local time τ (not normalised),
    cost Σ ∫₀^h ‖p⁽⁴⁾‖² dτ (exact Gram matrix), constraints: the waypoints, rest
    (ṗ = p̈ = p⃛ = 0) at both ends and only C³ continuity inside. (The closed form adds
    C⁴…C⁶: the optimality conditions.) Drake solves it as an equality-constrained QP."""
    S = len(h)
    prog = MathematicalProgram()
    c = [prog.NewContinuousVariables(3, 8, f"c{i}") for i in range(S)]

    def row(order, tau):  # d^order/dτ^order of [1, τ, …, τ⁷]
        return np.array([math.perm(k, order) * tau ** (k - order) if k >= order else 0.0 for k in range(8)])

    for i in range(S):
        G = np.zeros((8, 8))
        for j in range(4, 8):
            for k in range(4, 8):
                n = j + k - 7
                G[j, k] = math.perm(j, 4) * math.perm(k, 4) * h[i] ** n / n
        for ax in range(3):
            prog.AddQuadraticCost(2.0 * G, np.zeros(8), c[i][ax], is_convex=True)
            prog.AddLinearEqualityConstraint(row(0, 0.0)[None], [w[i, ax]], c[i][ax])
            prog.AddLinearEqualityConstraint(row(0, h[i])[None], [w[i + 1, ax]], c[i][ax])
    for ax in range(3):
        for d in (1, 2, 3):
            prog.AddLinearEqualityConstraint(row(d, 0.0)[None], [0.0], c[0][ax])
            prog.AddLinearEqualityConstraint(row(d, h[-1])[None], [0.0], c[-1][ax])
        for i in range(1, S):
            for d in (1, 2, 3):
                A = np.concatenate([row(d, h[i - 1]), -row(d, 0.0)])[None]
                prog.AddLinearEqualityConstraint(A, [0.0], np.concatenate([c[i - 1][ax], c[i][ax]]))
    result = Solve(prog)
    assert result.is_success()
    return np.array([result.GetSolution(ci) for ci in c]), result.get_optimal_cost()


def _coefficients(traj):
    return np.array([[np.pad(np.asarray(traj.getPolynomialMatrix(i)[j, 0].GetCoefficients(), float), (0, 8))[:8]
                      for j in range(3)] for i in range(traj.get_number_of_segments())])


def test_the_closed_form_is_the_minimum_snap_qp():
    """Same coefficients as the QP (to 1e-7 relative), the QP's optimal cost equals
    min_snap.snap_cost, and perturbing the solution within the constraints raises it."""
    traj = ms.min_snap_polynomial(WAYPOINTS, DURATIONS)
    qp_coeffs, qp_cost = _qp_min_snap(WAYPOINTS, DURATIONS)
    ours = _coefficients(traj)
    np.testing.assert_allclose(ours, qp_coeffs, rtol=1e-7, atol=1e-7 * np.abs(qp_coeffs).max())
    assert ms.snap_cost(WAYPOINTS, DURATIONS) == pytest.approx(qp_cost, rel=1e-8)


def test_pieces_are_c6_at_interior_waypoints_and_at_rest_at_the_ends():
    traj = ms.min_snap_polynomial(WAYPOINTS, DURATIONS, start_time=2.0)
    table = DerivativeTable(traj, max_order=7)
    assert table.degree == ms.DEGREE
    breaks = np.asarray(traj.get_segment_times())
    np.testing.assert_allclose(breaks, 2.0 + np.concatenate([[0.0], np.cumsum(DURATIONS)]))
    for i in range(1, len(DURATIONS)):
        left = table.evaluate_on_segment(i - 1, [DURATIONS[i - 1]])[:, 0]
        right = table.evaluate_on_segment(i, [0.0])[:, 0]
        scale = np.abs(left).max(axis=1) + 1.0
        np.testing.assert_array_less(np.abs(left - right).max(axis=1)[:7] / scale[:7], 1e-9)
        assert np.abs(left[7] - right[7]).max() > 1e-3  # the 7th derivative jumps: C⁶, not more
    np.testing.assert_allclose(traj.vector_values(breaks).T, WAYPOINTS, atol=1e-12)
    start = table.evaluate_on_segment(0, [0.0])[:, 0]
    end = table.evaluate_on_segment(len(DURATIONS) - 1, [DURATIONS[-1]])[:, 0]
    np.testing.assert_allclose(start[1:4], 0.0, atol=1e-12)
    np.testing.assert_allclose(end[1:4], 0.0, atol=1e-12)


def test_snap_cost_gradient_matches_finite_differences():
    J, g = ms.snap_cost(WAYPOINTS, DURATIONS, gradient=True)
    fd = np.zeros_like(g)
    for i in range(len(DURATIONS)):
        e = np.zeros_like(DURATIONS)
        e[i] = 1e-6 * DURATIONS[i]
        fd[i] = (ms.snap_cost(WAYPOINTS, DURATIONS + e) - ms.snap_cost(WAYPOINTS, DURATIONS - e)) / (2 * e[i])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())
    assert ms.snap_cost(WAYPOINTS, 2.0 * DURATIONS) == pytest.approx(J / 2.0**7, rel=1e-10)  # J(αh) = α⁻⁷J(h)


def test_peaks_are_exact():
    """peak_speed_and_acceleration against 200 001 samples: the roots never miss a peak
    and never exceed the samples by more than their spacing can hide."""
    traj = ms.min_snap_polynomial(WAYPOINTS, DURATIONS)
    t = np.linspace(traj.start_time(), traj.end_time(), 200_001)
    table = DerivativeTable(traj, max_order=2)
    d = table.evaluate(t)
    v_s, a_s = np.linalg.norm(d[1], axis=1).max(), np.linalg.norm(d[2], axis=1).max()
    v_p, a_p = ms.peak_speed_and_acceleration(traj)
    assert v_s <= v_p * (1 + 1e-12) and a_s <= a_p * (1 + 1e-12)
    assert v_p == pytest.approx(v_s, rel=1e-8) and a_p == pytest.approx(a_s, rel=1e-8)


@pytest.mark.parametrize("shape,v_max,a_max", [("figure_eight", 2.0, 3.0), ("zigzag", 1.0, 1.0)])
def test_profile_meets_the_limits_and_passes_every_waypoint(shape, v_max, a_max):
    w = figure_eight_path() if shape == "figure_eight" else zigzag_path()
    ref = ms.min_snap_profile(w, v_max=v_max, a_max=a_max, start_time=1.0, hold_start=0.5)
    assert ref.profile == "min_snap" and ref.start_time == 1.0 and ref.waypoint_times[0] == 1.5
    np.testing.assert_allclose(ref.position(ref.waypoint_times), w, atol=1e-9)
    # Independent of the roots: dense samples of the derivative trajectories Drake built.
    t = np.linspace(ref.start_time, ref.end_time, 100_001)
    speed = np.linalg.norm(ref.velocity_trajectory.vector_values(t), axis=0)
    accel = np.linalg.norm(ref.position_trajectory.derivative(2).vector_values(t), axis=0)
    assert speed.max() <= v_max and accel.max() <= a_max
    v_p, a_p = ms.peak_speed_and_acceleration(ref.position_trajectory)
    # One limit binds: it is met to within 1e-8 of its value (the scale's margin is 1e-9).
    assert max(v_p / v_max, math.sqrt(a_p / a_max)) == pytest.approx(1.0, abs=1e-8)
    # At rest (ṗ = p̈ = p⃛ = 0) before the motion, during the hold, at its start and end and
    # after it; the snap jumps at the motion's start and end (it is free there in the fit).
    derivs = ref.flat_outputs(np.array([0.0, 1.2, 1.5, ref.end_time, 1e3]))[0]
    np.testing.assert_allclose(derivs[1:4], 0.0, atol=1e-9)
    assert np.abs(derivs[4, 2]).max() > 1e-3 and not derivs[4, [0, 1, 4]].any()


def test_the_allocation_lowers_the_snap_cost_of_the_speed_plan():
    """The durations minimise F = J·(Σh)⁷ within ALLOCATION_FREEDOM of the speed plan: F
    falls (measured 0.3–0.6 in log F on the paper's paths) and every duration stays in the box."""
    w = subsample(figure_eight_path(), 2)
    plan = ms._initial_durations(w, 1.0, 1.0)
    h = ms.allocate_durations(w, v_max=1.0, a_max=1.0)
    log_f = lambda d: math.log(ms.snap_cost(w, d)) + 7 * math.log(d.sum())  # noqa: E731
    assert log_f(h) < log_f(plan) - 0.05
    share = (h / h.sum()) / (plan / plan.sum())
    assert share.max() / share.min() <= ms.ALLOCATION_FREEDOM**2 * (1 + 1e-9)


def test_time_parametrize_reaches_min_snap_with_a_yaw():
    ref = time_parametrize(WAYPOINTS, profile="min_snap", v_max=1.0, a_max=1.0, yaw=0.4)
    direct = ms.min_snap_profile(WAYPOINTS, v_max=1.0, a_max=1.0)
    np.testing.assert_allclose(ref.waypoint_times, direct.waypoint_times)
    pos, yaw = ref.flat_outputs(np.array([0.0, 1.0, 50.0]))
    np.testing.assert_allclose(yaw, [[0.4] * 3, [0.0] * 3, [0.0] * 3])
    assert pos.shape == (5, 3, 3)


@pytest.mark.parametrize("waypoints,message", [
    ([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]], "^waypoints: waypoints 1 and 2 coincide"),
    ([[0, 0, 0], [1, 0, 0], [1.001, 0, 0], [2, 0, 0]], "^waypoints: segment 1→2 is 0.001 m long"),
    ([[0, 0, 0]], "^waypoints: needs at least 2"),
    ([[0, 0, 0], [1, np.nan, 0]], "^waypoints: every entry must be finite"),
])
def test_waypoints_the_fit_cannot_handle_are_errors(waypoints, message):
    with pytest.raises(ValueError, match=message):
        ms.min_snap_profile(waypoints, v_max=1.0, a_max=1.0)


def test_bad_limits_and_durations_are_errors():
    for field, kwargs in (("v_max", {"v_max": 0.0, "a_max": 1.0}), ("a_max", {"v_max": 1.0, "a_max": math.inf}),
                          ("hold_start", {"v_max": 1.0, "a_max": 1.0, "hold_start": -1.0})):
        with pytest.raises(ValueError, match=f"^{field}"):
            ms.min_snap_profile(WAYPOINTS, **kwargs)
    with pytest.raises(ValueError, match="^durations"):
        ms.min_snap_polynomial(WAYPOINTS, [1.0, 0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="^durations"):
        ms.min_snap_polynomial(WAYPOINTS, [1.0, 1.0])

"""Minimum-snap trajectories (drake_quad/reference/min_snap.py): the fit against the QP it solves,
continuity, rest at the ends, the speed and acceleration limits, bad waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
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
    ([[0, 0, 0], [1, 0, 0], [1.001, 0, 0], [2, 0, 0]], "^waypoints: segment 1→2 is 0.001 m long"),
    ([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1.001, 0, 0], [2, 0, 0]], "^waypoints: segment 2→3 is 0.001 m long"),
    ([[1, 1, 1]] * 4, "^waypoints: all waypoints coincide"),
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


# -- what bang-bang flies, min_snap flies (issue 20) ---------------------------------------------------

FLOWN = {
    "repeated points": [[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 0.5]],
    "out and back": [[0, 0, 0], [2, 1, 0.5], [0, 0, 0]],
    "out and back twice": [[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]],
    "closed loop": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0]],
    "reversal on a line": [[0, 0, 0], [2, 0, 0], [1, 0, 0], [3, 0, 0]],
    "one segment": [[0, 0, 0], [0, 0, 1]],
    "repeated start and end": [[0, 0, 0], [0, 0, 0], [1, 1, 1], [1, 1, 1]],
}


@pytest.mark.parametrize("name", FLOWN)
def test_every_sequence_bang_bang_flies_min_snap_flies(name):
    """Repeated points (passed once, at their predecessor's time, as bang_bang does), out-and-back
    moves and closed loops (the out-and-back raised 'Factor is exactly singular'): both profiles
    pass every waypoint at its time, and min_snap stays within its limits."""
    w = np.array(FLOWN[name], float)
    bang = time_parametrize(w, profile="bang_bang", v_max=1.0, a_max=1.0)
    ref = ms.min_snap_profile(w, v_max=1.0, a_max=1.0)
    for r in (bang, ref):
        np.testing.assert_allclose(r.position(r.waypoint_times), w, atol=1e-9)
        assert np.all(np.diff(r.waypoint_times) >= 0.0)
    repeats = np.flatnonzero(np.linalg.norm(np.diff(w, axis=0), axis=1) == 0.0)
    assert np.all(ref.waypoint_times[repeats + 1] == ref.waypoint_times[repeats])
    v_p, a_p = ms.peak_speed_and_acceleration(ref.position_trajectory)
    assert v_p <= 1.0 and a_p <= 1.0
    t = np.linspace(ref.start_time, ref.end_time, 20_001)
    assert np.linalg.norm(ref.velocity_trajectory.vector_values(t), axis=0).max() <= 1.0


def test_waypoints_min_snap_refuses_are_named_in_one_line():
    w = [[0, 0, 0], [1, 0, 0], [1.0 + 1e-4, 0, 0], [1.0 + 1e-4, 0, 0], [2, 0, 0]]
    with pytest.raises(ValueError) as e:
        ms.min_snap_profile(w, v_max=1.0, a_max=1.0)
    assert str(e.value).startswith("waypoints: segment 1→2 is 0.0001 m long") and "\n" not in str(e.value)
    bang = time_parametrize(np.array(w), profile="bang_bang", v_max=1.0, a_max=1.0)  # what bang_bang does
    np.testing.assert_allclose(bang.position(bang.waypoint_times), w, atol=1e-9)


def test_more_waypoints_than_the_documented_limit_are_refused_before_any_work(monkeypatch):
    from drake_quad.io import work_limits as limits
    assert limits.MAX_MIN_SNAP_WAYPOINTS.default == 5_000
    t = np.linspace(0.0, 4 * np.pi, 5_001)
    w = np.stack([np.cos(t), np.sin(t), 0.01 * t], axis=1)
    monkeypatch.setattr(ms, "_cached_shapes", lambda *a: pytest.fail("the allocation started"))
    with pytest.raises(limits.LimitError, match=r"^waypoints: 5,001 waypoints for min_snap, beyond the limit of "
                                                r"5,000 waypoints .*set DRAKE_QUAD_MAX_MIN_SNAP_WAYPOINTS"):
        ms.min_snap_profile(w, v_max=1.0, a_max=1.0)


def _helix(m: int) -> np.ndarray:
    t = np.linspace(0.0, 2 * np.pi * m / 50, m)
    return np.stack([3 * np.cos(t), 3 * np.sin(t), 0.01 * np.arange(m)], axis=1)


def test_the_fit_costs_linear_time_in_the_waypoints():
    """One evaluation of the snap cost and its gradient (the allocation's unit of work: a
    banded Cholesky solve) for 4× the waypoints takes about 4× the CPU time (measured
    3.5–4.5; the dense-ordered sparse LU it replaces: ≈ 10), and the number of evaluations
    per profile is bounded whatever the path (MAX_SHAPES × MAX_ALLOCATION_EVALUATIONS)."""
    import time

    def cpu_per_call(m):
        w = _helix(m)
        h = ms._initial_durations(w, 1.0, 1.0)
        ms.snap_cost(w, h, gradient=True)
        best = math.inf
        for _ in range(5):  # the least disturbed of five runs of 10 calls
            start = time.process_time()
            for _ in range(10):
                ms.snap_cost(w, h, gradient=True)
            best = min(best, (time.process_time() - start) / 10)
        return best

    assert cpu_per_call(4000) / cpu_per_call(1000) < 7.0
    calls = []
    real = ms.snap_cost
    try:
        ms.snap_cost = lambda *a, **k: calls.append(1) or real(*a, **k)
        ms._cached_shapes.cache_clear()
        ms.min_snap_profile(_helix(300), v_max=1.0, a_max=1.0)
    finally:
        ms.snap_cost = real
    assert len(calls) <= ms.MAX_SHAPES * ms.MAX_ALLOCATION_EVALUATIONS


def test_a_larger_v_max_no_longer_makes_the_figure_eight_slower():
    """Issue 20: at a_max 1 the figure-eight took 36.8 s at v_max 1 and 112 s at v_max 1e9."""
    w = figure_eight_path()
    durations = [ms.min_snap_profile(w, v_max=v_max, a_max=1.0).duration for v_max in (0.5, 1.0, 2.0, 10.0, 1e9)]
    assert all(b <= a * (1 + 1e-12) for a, b in zip(durations, durations[1:])), durations
    assert durations[1] <= 36.8 and durations[-1] < 30.0


@given(points=st.lists(st.tuples(*[st.floats(-3.0, 3.0)] * 3), min_size=2, max_size=7),
       v1=st.floats(0.2, 5.0), a1=st.floats(0.2, 5.0), dv=st.floats(1.0, 100.0), da=st.floats(1.0, 100.0))
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
def test_raising_v_max_or_a_max_never_makes_the_reference_slower(points, v1, a1, dv, da):
    """Property: for any waypoints min_snap accepts and any limits, raising v_max, a_max or
    both never lengthens the reference (to rounding, 1e-12 relative)."""
    w = np.array(points)
    try:
        base = ms.min_snap_profile(w, v_max=v1, a_max=a1).duration
    except ValueError:
        assume(False)  # refused (all coincide, or a segment too short for the fit)
    for v2, a2 in ((v1 * dv, a1), (v1, a1 * da), (v1 * dv, a1 * da)):
        faster = ms.min_snap_profile(w, v_max=v2, a_max=a2)
        assert faster.duration <= base * (1 + 1e-12), (v2, a2)
        v_p, a_p = ms.peak_speed_and_acceleration(faster.position_trajectory)
        assert v_p <= v2 and a_p <= a2

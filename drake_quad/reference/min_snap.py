"""Minimum-snap trajectories through waypoints, time-allocated within speed and acceleration limits.

The fit (``min_snap_polynomial``), for given segment durations h_i: the position p(t)
through every waypoint w_i at its time t_i that minimises ∫‖p⁽⁴⁾(t)‖² dt, starting and
ending at rest (ṗ = p̈ = p⃛ = 0 at both ends). Its minimiser is known in closed form:
a piecewise polynomial of degree 7 (odd degree 2·4 − 1) whose derivatives up to the 6th
are continuous at the interior waypoints (the Euler–Lagrange condition of the
variational problem, e.g. de Boor, "A Practical Guide to Splines"). So the QP of
minimum snap (Mellinger & Kumar 2011) is solved exactly by one square, sparse linear
system per call: 8 coefficients per segment, from 2 interpolation conditions per
segment, 3 + 3 rest conditions at the ends and 6 continuity conditions per interior
waypoint (tests/test_min_snap.py checks it against the QP written as a
``MathematicalProgram``). Coefficients are solved in the normalised time s = τ/h_i ∈ [0, 1]
of each piece, with the continuity rows scaled by the shorter neighbour's duration,
so that the system stays well conditioned for any overall time scale.

The time allocation (``min_snap_profile``):
  1. initial durations from a speed plan at the waypoints (``trajectories._knot_speeds``:
     at rest at both ends, ≤ v_max, ≤ sqrt(a/κ) at a bend of curvature κ);
  2. fit, then for each segment its peak ratio r_i = max(v_peak/v_max, sqrt(a_peak/a_max))
     (dense samples); scaling every duration by α = max_i r_i makes the whole trajectory
     meet both limits exactly (a uniform time scale leaves the normalised coefficients
     unchanged and divides speeds by α and accelerations by α²);
  3. to shorten the flight, segments well below the limit are shortened,
     h_i ← h_i·(r_i/α)^½, and the fit repeated (up to ``MAX_ALLOCATION_ITERATIONS``
     times) while the scaled total time α·Σh_i falls; the shortest one is kept;
  4. the final α comes from the *exact* extrema of every piece (roots of v·a and of
     a·j, ``peak_speed_and_acceleration``), times (1 + 1e-9), so both limits hold on the
     returned trajectory, with the binding one met to within 1e-9 of its value.

Waypoints closer than the fit can handle are an error (``ValueError`` naming
``waypoints``): coincident consecutive waypoints (the fit passes through every one at a
distinct time), and a segment shorter than ``MIN_SEGMENT_RATIO`` of a neighbouring one
(its duration would be so much shorter than its neighbour's that the continuity
conditions of six derivatives lose all precision).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.io import validation as v
from drake_quad.reference.trajectories import ReferenceTrajectory, _knot_speeds, _snap_to_breaks

__all__ = [
    "DEGREE",
    "ALLOCATION_FREEDOM",
    "MAX_ALLOCATION_ITERATIONS",
    "MIN_SEGMENT_RATIO",
    "min_snap_polynomial",
    "min_snap_profile",
    "peak_speed_and_acceleration",
]

DEGREE = 7  # polynomial degree of each piece
_NC = DEGREE + 1  # coefficients per piece and axis
MIN_SEGMENT_RATIO = 1e-2  # shortest segment length / its longer neighbour's
MAX_ALLOCATION_ITERATIONS = 50
ALLOCATION_FREEDOM = 1.5  # each duration stays within this factor of the speed plan's (relative to the others)
_LIMIT_MARGIN = 1e-9  # the final time scale is the exact one times (1 + this)
_COINCIDENT = 1e-9  # m: consecutive waypoints closer than this coincide
_SAMPLES_PER_PIECE = 24  # samples of each piece in the allocation loop (the final check is exact)
_FIT_TOLERANCE = 1e-7  # relative residual of the linear system above which the fit is refused


def _check_waypoints(waypoints) -> np.ndarray:
    w = v.points("waypoints", waypoints, min_rows=2)
    lengths = np.linalg.norm(np.diff(w, axis=0), axis=1)
    for i, length in enumerate(lengths):
        if length <= _COINCIDENT:
            raise ValueError(
                f"waypoints: waypoints {i} and {i + 1} coincide ({length:.3g} m apart); min_snap passes through "
                "every waypoint at its own time, so remove the repeat (bang_bang and smooth skip repeats)")
    for i, length in enumerate(lengths):
        neighbour = max(lengths[i - 1] if i > 0 else 0.0, lengths[i + 1] if i + 1 < len(lengths) else 0.0)
        if length < MIN_SEGMENT_RATIO * neighbour:
            raise ValueError(
                f"waypoints: segment {i}→{i + 1} is {length:.3g} m long, less than {MIN_SEGMENT_RATIO:g} of its "
                f"neighbour ({neighbour:.3g} m); the min_snap fit would be ill-conditioned there: drop or merge "
                f"waypoint {i + 1 if i + 1 < len(lengths) else i}, or resample the path more evenly")
    return w


_PERM = np.array([[math.perm(k, d) for k in range(_NC)] for d in range(_NC)], dtype=float)  # d/ds^d of s^k at 1
_FACT = np.array([math.factorial(d) for d in range(_NC)], dtype=float)
_ORDERS = np.arange(1, DEGREE)  # continuity orders 1…6 at interior waypoints


def _continuity_layout(S: int):
    """Row indices (S−1, 6) of the continuity conditions, after 2S interpolation and 6 rest rows."""
    return 2 * S + 6 + np.arange((S - 1) * (DEGREE - 1)).reshape(S - 1, DEGREE - 1)


def _system(h: np.ndarray) -> sp.csc_matrix:
    """The square system of the fit for durations h (S,), unknowns a[i, k] at 8i + k
    (normalised coefficients: p_i(s) = Σ_k a_ik s^k, s = τ/h_i).

    Rows: p_i(0) = w_i and p_i(1) = w_{i+1} (2 per piece); ṗ, p̈, p⃛ zero at s = 0 of the
    first and s = 1 of the last piece (6); at each interior waypoint i, for d = 1…6,
    c·[h_{i−1}^−d Σ_k k!/(k−d)!/d! a_{i−1,k} − h_i^−d a_{i,d}] = 0 with c = min(h_{i−1}, h_i)^d
    (the d-th time derivatives of both pieces agree; the scale c keeps the row O(1)).
    """
    S = len(h)
    rows, cols, vals = [], [], []
    seg = np.arange(S)
    rows += [2 * seg, np.repeat(2 * seg + 1, _NC)]
    cols += [_NC * seg, (_NC * seg[:, None] + np.arange(_NC)).ravel()]
    vals += [np.ones(S), np.ones(S * _NC)]
    for n, d in enumerate((1, 2, 3)):
        r0 = 2 * S + 2 * n
        rows += [np.array([r0]), np.full(_NC - d, r0 + 1)]
        cols += [np.array([d]), _NC * (S - 1) + np.arange(d, _NC)]
        vals += [np.ones(1), _PERM[d, d:] / _FACT[d]]
    if S > 1:
        r = _continuity_layout(S)  # (S−1, 6)
        h_left, h_right = h[:-1, None], h[1:, None]
        c = np.minimum(h_left, h_right) ** _ORDERS
        left = (c / h_left**_ORDERS)[:, :, None] * (_PERM[_ORDERS] / _FACT[_ORDERS, None])[None]  # (S−1, 6, 8)
        rows += [np.repeat(r.ravel(), _NC), r.ravel()]
        cols += [(_NC * seg[:-1, None, None] + np.arange(_NC)[None, None, :] + 0 * _ORDERS[None, :, None]).ravel(),
                 (_NC * seg[1:, None] + _ORDERS[None, :]).ravel()]
        vals += [left.ravel(), (-c / h_right**_ORDERS).ravel()]
    n = _NC * S
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def _rhs(w: np.ndarray) -> np.ndarray:
    S = len(w) - 1
    b = np.zeros((_NC * S, 3))
    b[0 : 2 * S : 2] = w[:-1]
    b[1 : 2 * S : 2] = w[1:]
    return b


def _snap_gram() -> np.ndarray:
    """G with ∫₀¹ (d⁴/ds⁴ Σ_k a_k s^k)² ds = aᵀ G a."""
    G = np.zeros((_NC, _NC))
    for j in range(4, _NC):
        for k in range(4, _NC):
            G[j, k] = math.perm(j, 4) * math.perm(k, 4) / (j + k - 7)
    return G


_GRAM = _snap_gram()


def _solve(w: np.ndarray, h: np.ndarray):
    """(coefficients (8S, 3), the factorised system) of the fit for durations h."""
    A = _system(h)
    b = _rhs(w)
    lu = spla.splu(A)
    x = lu.solve(b)
    residual = np.abs(A @ x - b).max()
    if not np.all(np.isfinite(x)) or residual > _FIT_TOLERANCE * max(1.0, np.abs(b).max()):
        raise ValueError(
            f"waypoints: the min_snap fit is numerically singular for these segment durations (residual "
            f"{residual:.3g}); resample the path more evenly")
    return x, lu


def _fit(w: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Normalised coefficients (S, 3, 8) of the minimum-snap fit for durations h."""
    x, _ = _solve(w, h)
    return x.reshape(len(h), _NC, 3).transpose(0, 2, 1)


def snap_cost(w: np.ndarray, h: np.ndarray, *, gradient: bool = False):
    """J(h) = ∫‖p⁽⁴⁾‖² dt of the fit through w (M×3, m) for durations h (S,), m²/s⁷, and
    optionally dJ/dh (S,) by the adjoint of the fit's linear system (one extra solve).

    Per piece, in the normalised time, J_i = h_i⁻⁷ Σ_axes a_iᵀ G a_i. With A(h)·x = b the
    fit, dJ/dh = ∂J/∂h − λᵀ (∂A/∂h) x with Aᵀλ = ∂J/∂x; only the continuity rows depend
    on h (their scale c does not matter: those rows vanish at the solution).
    """
    x, lu = _solve(w, h)
    S = len(h)
    a = x.reshape(S, _NC, 3)  # [segment, k, axis]
    Ga = np.einsum("jk,skx->sjx", _GRAM, a)
    quad = np.einsum("sjx,sjx->s", a, Ga)
    J = float(np.sum(quad / h**7))
    if not gradient:
        return J
    dJ_dx = (2.0 * Ga / h[:, None, None] ** 7).reshape(_NC * S, 3)
    lam = lu.solve(dJ_dx, trans="T")
    grad = -7.0 * quad / h**8
    if S > 1:
        r = _continuity_layout(S)
        d = _ORDERS[None, :]
        h_left, h_right = h[:-1, None], h[1:, None]
        c = np.minimum(h_left, h_right) ** d
        left_sum = np.einsum("dk,skx->sdx", _PERM[_ORDERS] / _FACT[_ORDERS, None], a[:-1])  # (S−1, 6, 3)
        right_val = a[1:, _ORDERS, :]  # (S−1, 6, 3)
        lam_r = lam[r]  # (S−1, 6, 3)
        grad[:-1] -= np.sum(np.sum(lam_r * left_sum, axis=2) * (-d * c / h_left ** (d + 1)), axis=1)
        grad[1:] -= np.sum(np.sum(lam_r * right_val, axis=2) * (d * c / h_right ** (d + 1)), axis=1)
    return J, grad


def _to_polynomial(a: np.ndarray, h: np.ndarray, start_time: float) -> PiecewisePolynomial:
    """A PiecewisePolynomial in Drake's local time τ = t − t_i: c_k = a_k / h_i^k."""
    breaks = start_time + np.concatenate([[0.0], np.cumsum(h)])
    scale = h[:, None, None] ** -np.arange(_NC)[None, None, :]
    c = a * scale
    polys = [np.array([[Polynomial(c[i, j])] for j in range(3)]) for i in range(len(h))]
    return PiecewisePolynomial(polys, breaks.tolist())


def min_snap_polynomial(waypoints, durations, *, start_time: float = 0.0) -> PiecewisePolynomial:
    """The minimum-snap trajectory (3×1, m) through ``waypoints`` (M×3, m) with the given
    segment ``durations`` (M−1,) s (each > 0), at rest at both ends; pieces of degree 7,
    C⁶ at interior waypoints, starting at ``start_time`` (s)."""
    w = _check_waypoints(waypoints)
    h = np.array(v.finite_vector("durations", durations, len(w) - 1))
    if np.any(h <= 0.0):
        raise ValueError("durations: every segment duration must be > 0 s")
    return _to_polynomial(_fit(w, h), h, v.real_scalar("start_time", start_time))


def _sampled_peaks(a: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-piece peak speed and acceleration norm from dense samples, (S,) each."""
    s = np.linspace(0.0, 1.0, _SAMPLES_PER_PIECE)
    k = np.arange(_NC)
    d1 = np.where(k >= 1, k * s[:, None] ** np.maximum(k - 1, 0), 0.0)  # (n, 8)
    d2 = np.where(k >= 2, k * (k - 1) * s[:, None] ** np.maximum(k - 2, 0), 0.0)
    vel = np.einsum("ijk,nk->inj", a, d1) / h[:, None, None]
    acc = np.einsum("ijk,nk->inj", a, d2) / h[:, None, None] ** 2
    return np.linalg.norm(vel, axis=2).max(axis=1), np.linalg.norm(acc, axis=2).max(axis=1)


def _poly_derivative(c: np.ndarray) -> np.ndarray:
    """Coefficients (ascending, last axis) of the derivative."""
    k = np.arange(1, c.shape[-1])
    return c[..., 1:] * k


def _inner_product_poly(f: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Σ_axes f_j(τ)·g_j(τ) as ascending coefficients, for f, g (3, n) and (3, m)."""
    return sum(np.convolve(f[j], g[j]) for j in range(f.shape[0]))


def _piece_maximum(c: np.ndarray, h: float) -> float:
    """max over τ ∈ [0, h] of ‖c(τ)‖ for a polynomial vector c (3, n): at an end or at a
    real root of d/dτ ‖c‖²/2 = c·c'."""
    crit = _inner_product_poly(c, _poly_derivative(c)) if c.shape[-1] > 1 else np.zeros(1)
    taus = [0.0, h]
    trimmed = np.trim_zeros(crit[::-1], "f")  # descending, leading zeros dropped
    if trimmed.size > 1:
        roots = np.roots(trimmed)
        taus += [r.real for r in roots if abs(r.imag) <= 1e-7 * max(1.0, h) and 0.0 < r.real < h]
    taus = np.array(taus)
    values = np.stack([np.polynomial.polynomial.polyval(taus, c[j]) for j in range(c.shape[0])])
    return float(np.linalg.norm(values, axis=0).max())


def peak_speed_and_acceleration(trajectory: PiecewisePolynomial, *, segments=None) -> tuple[float, float]:
    """The exact maximum speed (m/s) and acceleration norm (m/s²) of a 3×1 piecewise
    polynomial: per piece, the largest of its values at the ends and at the real roots
    of v·a (speed) and of a·j (acceleration) inside the piece. ``segments`` restricts
    it to some pieces (indices)."""
    v_best = a_best = 0.0
    indices = range(trajectory.get_number_of_segments()) if segments is None else segments
    for i in indices:
        mat = trajectory.getPolynomialMatrix(i)
        coeffs = [np.asarray(mat[j, 0].GetCoefficients(), dtype=float) for j in range(3)]
        n = max(len(c) for c in coeffs)
        c = np.zeros((3, max(n, 2)))
        for j, cj in enumerate(coeffs):
            c[j, : len(cj)] = cj
        vel = _poly_derivative(c)
        acc = _poly_derivative(vel) if vel.shape[-1] > 1 else np.zeros((3, 1))
        h = trajectory.duration(i)
        v_best = max(v_best, _piece_maximum(vel, h))
        a_best = max(a_best, _piece_maximum(acc, h))
    return v_best, a_best


def _ramp_speed(distance: np.ndarray, v_cruise: float, a_peak: float) -> np.ndarray:
    """Speed (m/s) at a distance (m) from rest along a ramp whose speed is the quintic
    smoothstep of time, v = v_cruise·(10x³ − 15x⁴ + 6x⁵), x = t/T (zero acceleration and
    jerk at rest, as min_snap's ends need), with peak acceleration a_peak: T = 15·v_cruise/(8·a_peak),
    distance s(x) = v_cruise·T·(2.5x⁴ − 3x⁵ + x⁶); v_cruise beyond the ramp."""
    T = 15.0 * v_cruise / (8.0 * a_peak)
    x = np.linspace(0.0, 1.0, 2001)
    s = v_cruise * T * (2.5 * x**4 - 3.0 * x**5 + x**6)
    speed = v_cruise * (10.0 * x**3 - 15.0 * x**4 + 6.0 * x**5)
    return np.interp(distance, s, speed, right=v_cruise)


def _initial_durations(w: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """The speed plan's durations (S,) s: a speed at each waypoint, the smallest of
    ``trajectories._knot_speeds`` (≤ v_max, ≤ sqrt(a/κ) at a bend of curvature κ, reachable
    with a constant acceleration) and of a smooth ramp from rest at each end
    (``_ramp_speed``; tangential and centripetal parts get a_max/√2 each); each chord
    takes 2Δs/(v_i + v_{i+1}), the two end chords 4Δs/v (the ramp starts as v ∝ s^¾)."""
    ds = np.linalg.norm(np.diff(w, axis=0), axis=1)
    a_part = a_max / math.sqrt(2.0)
    arc = np.concatenate([[0.0], np.cumsum(ds)])
    speed = np.minimum.reduce([
        _knot_speeds(w, v_max=v_max, a_tangential=a_part, a_normal=a_part),
        _ramp_speed(arc, v_max, a_part),
        _ramp_speed(arc[-1] - arc, v_max, a_part),
    ])
    with np.errstate(divide="ignore"):
        h = 2.0 * ds / (speed[:-1] + speed[1:])
    if len(ds) == 1:
        return np.array([2.0 * 15.0 / 8.0 * math.sqrt(ds[0] / (2.0 * a_part))])  # one rest-to-rest piece
    h[0], h[-1] = 4.0 * ds[0] / speed[1], 4.0 * ds[-1] / speed[-2]
    return h


def _ratios(a, h, v_max, a_max) -> np.ndarray:
    vp, ap = _sampled_peaks(a, h)
    return np.maximum(vp / v_max, np.sqrt(ap / a_max))


def _projected_descent(objective, y0, lower, upper, *, max_iterations: int = MAX_ALLOCATION_ITERATIONS):
    """Minimise objective(y) → (f, ∇f) over the box [lower, upper]: projected gradient
    steps of Barzilai–Borwein length with an Armijo backtracking safeguard. (Elementwise
    numpy only: scipy's L-BFGS-B calls BLAS, whose threads slow it 50× on a busy 2-core
    machine.) Stops when a step lowers f by less than 1e-9 or after max_iterations."""
    y = np.clip(y0, lower, upper)
    f, g = objective(y)
    step = 0.1 / max(float(np.abs(g).max()), 1e-12)
    for _ in range(max_iterations):
        for _ in range(30):  # backtracking
            y_new = np.clip(y - step * g, lower, upper)
            f_new, g_new = objective(y_new)
            if f_new <= f - 1e-4 * float(g @ (y - y_new)):
                break
            step *= 0.5
        else:
            break
        s, dg = y_new - y, g_new - g
        decrease = f - f_new
        y, f, g = y_new, f_new, g_new
        if decrease < 1e-9:
            break
        curvature = float(s @ dg)
        step = float(s @ s) / curvature if curvature > 0.0 else 2.0 * step
        step = min(max(step, 1e-8), 1e3)
    return y


def allocate_durations(w: np.ndarray, *, v_max: float, a_max: float) -> np.ndarray:
    """Segment durations (S,) s of the minimum-snap allocation (steps 1–3 of the module
    docstring), before the final exact scaling to the limits.

    The relative durations minimise the scale-free snap cost F(h) = J(h)·(Σh)⁷ (J of
    ``snap_cost``; J(αh) = α⁻⁷J(h), so F depends only on how the time is shared out):
    projected gradient descent on log h with the exact gradient of ``snap_cost``, from the
    speed plan's durations and within a factor ``ALLOCATION_FREEDOM`` of them (unbounded,
    the smoothing would trade the plan's time efficiency away: it slows the zigzag path
    from 103 s to 220 s, all of it spent in its corners). Then one uniform scale puts the
    sampled peaks at the limits.
    """
    h0 = _initial_durations(w, v_max, a_max)
    y0 = np.log(h0 / h0.mean())  # F is scale-free: work near unit durations

    def objective(y):
        h = np.exp(y)
        try:
            J, g = snap_cost(w, h, gradient=True)
        except ValueError:  # a trial step so wild that the fit became singular
            return math.inf, np.zeros_like(y)
        T = math.fsum(h)
        # log F = log J + 7 log T, and its gradient with respect to y = log h.
        return math.log(J) + 7.0 * math.log(T), h * (g / J + 7.0 / T)

    y = _projected_descent(objective, y0, y0 - math.log(ALLOCATION_FREEDOM), y0 + math.log(ALLOCATION_FREEDOM))
    h = np.exp(y)
    r = _ratios(_fit(w, h), h, v_max, a_max)
    return h * float(r.max())


def min_snap_profile(
    waypoints,
    *,
    v_max: float,
    a_max: float,
    start_time: float = 0.0,
    hold_start: float = 0.0,
) -> ReferenceTrajectory:
    """The minimum-snap reference through every waypoint within v_max and a_max.

    Args:
        waypoints: M×3 (m), M ≥ 2, finite, consecutive ones distinct (see the module
            docstring for "closer than the fit can handle").
        v_max: speed limit, m/s (> 0); a_max: acceleration-norm limit, m/s² (> 0).
        start_time: s, when the reference begins (at waypoint 0, at rest).
        hold_start: s (≥ 0) at rest at waypoint 0 before moving.

    Returns:
        ReferenceTrajectory (profile "min_snap"): pieces of degree 7, C⁶ at the
        waypoints, at rest (zero velocity, acceleration and jerk) at both ends, passing
        waypoint i at ``waypoint_times[i]``; its exact peak speed and acceleration are
        at most v_max and a_max (``peak_speed_and_acceleration``).

    Raises ``ValueError`` naming the field for bad arguments and for waypoints the fit
    cannot handle.
    """
    w = _check_waypoints(waypoints)
    v_max = v.positive_finite("v_max", v_max)
    a_max = v.positive_finite("a_max", a_max)
    start_time = v.real_scalar("start_time", start_time)
    hold_start = v.nonnegative_finite("hold_start", hold_start)

    h = allocate_durations(w, v_max=v_max, a_max=a_max)
    a = _fit(w, h)
    traj = _to_polynomial(a, h, 0.0)
    vp, ap = peak_speed_and_acceleration(traj)
    alpha = max(vp / v_max, math.sqrt(ap / a_max)) * (1.0 + _LIMIT_MARGIN)
    h = h * alpha
    motion = _to_polynomial(a, h, start_time + hold_start)
    if hold_start > 0.0:
        position = PiecewisePolynomial.FirstOrderHold(
            [start_time, start_time + hold_start], np.column_stack([w[0], w[0]]))
        position.ConcatenateInTime(motion)
    else:
        position = motion
    waypoint_times = start_time + hold_start + np.concatenate([[0.0], np.cumsum(h)])
    waypoint_times = _snap_to_breaks(waypoint_times, np.asarray(position.get_segment_times()))
    return ReferenceTrajectory(
        position_trajectory=position,
        velocity_trajectory=position.derivative(1),
        waypoints=w,
        waypoint_times=waypoint_times,
        start_time=position.start_time(),
        end_time=position.end_time(),
        profile="min_snap",
    )

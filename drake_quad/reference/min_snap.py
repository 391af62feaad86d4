"""Minimum-snap trajectories through waypoints, time-allocated within speed and acceleration limits.

The fit (``min_snap_polynomial``), for given segment durations h_i: the position p(t)
through every waypoint w_i at its time t_i that minimises ∫‖p⁽⁴⁾(t)‖² dt, starting and
ending at rest (ṗ = p̈ = p⃛ = 0 at both ends). Its minimiser is known in closed form:
a piecewise polynomial of degree 7 (odd degree 2·4 − 1) whose derivatives up to the 6th
are continuous at the interior waypoints (the Euler–Lagrange condition of the
variational problem, e.g. de Boor, "A Practical Guide to Splines"). So the QP of
minimum snap (Mellinger & Kumar 2011) is solved exactly by one square linear system:
8 coefficients per segment, from 2 interpolation conditions per segment, 3 + 3 rest
conditions at the ends and 6 continuity conditions per interior waypoint
(tests/test_min_snap.py checks it against the QP written as a ``MathematicalProgram``).
The unknowns are ordered by segment and the equations interleaved with them, so the
system is banded (10 sub-, 4 super-diagonals) and solved by LAPACK's banded LU
(``gbtrf``/``gbtrs``): time and memory grow linearly with the number of waypoints.
Coefficients are solved in the normalised time s = τ/h_i ∈ [0, 1] of each piece, with
the continuity rows scaled by the shorter neighbour's duration, so that the system
stays well conditioned for any overall time scale.

The time allocation (``min_snap_profile``):
  1. *Shapes*: for each L on a ladder of powers of √2 spanning the path's length scales
     (``shape_ladder``), the relative segment durations allocated for v_max = 1 m/s,
     a_max = 1/L m/s² (``allocate_durations``: a speed plan at the waypoints, then the
     minimum of the scale-free snap cost within ``ALLOCATION_FREEDOM`` of it). By time
     scaling, a plan depends on (v_max, a_max) only through L = v_max²/a_max.
  2. A shape of unit total time with exact peak speed V and acceleration A flies at
     (v_max, a_max) in max(V/v_max, sqrt(A/a_max)) s: the fastest shape is taken and
     scaled by that factor times (1 + 1e-9), from the *exact* extrema of every piece
     (roots of v·a and of a·j), so both limits hold on the returned trajectory, the
     binding one to within 1e-9 of its value.
  The shapes depend on the waypoints alone and each one's time falls as either limit
  grows: raising v_max or a_max never makes the reference slower.

Waypoints: repeated consecutive ones (closer than 1e-9 m) are passed once, at the time of
the first (as ``bang_bang_profile`` does); out-and-back moves and closed loops are flown
like any other. A segment shorter than ``MIN_SEGMENT_RATIO`` of a neighbouring one is an
error naming its waypoints (its duration would be so much shorter than its neighbour's
that the continuity conditions of six derivatives lose all precision), and so are more
than ``MAX_MIN_SNAP_WAYPOINTS`` waypoints (limit documented in drake_quad.io.work_limits).
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial
from scipy.linalg import lapack

from drake_quad.io import validation as v
from drake_quad.io import work_limits as limits
from drake_quad.reference.polynomial_peaks import exact_peaks, peak_speed_and_acceleration
from drake_quad.reference.reference_trajectory import ReferenceTrajectory, profile_args, snap_to_breaks
from drake_quad.reference.speed_plan import knot_speeds

__all__ = [
    "ALLOCATION_FREEDOM",
    "DEGREE",
    "MAX_ALLOCATION_EVALUATIONS",
    "MAX_ALLOCATION_ITERATIONS",
    "MAX_SHAPES",
    "MAX_SHAPE_WORK",
    "MIN_SEGMENT_RATIO",
    "allocate_durations",
    "min_snap_polynomial",
    "min_snap_profile",
    "peak_speed_and_acceleration",
    "shape_ladder",
    "snap_cost",
]

DEGREE = 7  # polynomial degree of each piece
_NC = DEGREE + 1  # coefficients per piece and axis
MIN_SEGMENT_RATIO = 1e-2  # shortest segment length / its longer neighbour's
MAX_ALLOCATION_ITERATIONS = 50
MAX_ALLOCATION_EVALUATIONS = 200  # of the snap cost per allocation (backtracking included): bounds the work
ALLOCATION_FREEDOM = 1.5  # each duration stays within this factor of the speed plan's (relative to the others)
MAX_SHAPES = 32  # allocations on the ladder of L = v_max²/a_max
MAX_SHAPE_WORK = 30_000  # waypoints × shapes: a long path gets fewer shapes
_LIMIT_MARGIN = 1e-9  # the final time scale is the exact one times (1 + this)
_COINCIDENT = 1e-9  # m: consecutive waypoints closer than this coincide
_SAMPLES_PER_PIECE = 24  # samples of each piece in the allocation loop (the final scale is exact)
_FIT_TOLERANCE = 1e-7  # relative residual of the linear system above which the fit is refused


# -- waypoints --------------------------------------------------------------------------------------

def _segment_lengths(w: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(w, axis=0), axis=1)


def _check_spacing(w: np.ndarray, index: np.ndarray) -> None:
    """Refuse a segment much shorter than a neighbour (``index``: each row's first original
    waypoint; a segment starts at the last repeat of its first row)."""
    lengths = _segment_lengths(w)
    neighbour = np.maximum(np.concatenate([[0.0], lengths[:-1]]), np.concatenate([lengths[1:], [0.0]]))
    short = np.flatnonzero(lengths < MIN_SEGMENT_RATIO * neighbour)
    if short.size:
        i = int(short[0])
        a, b = int(index[i + 1]) - 1, int(index[i + 1])
        raise ValueError(
            f"waypoints: segment {a}→{b} is {lengths[i]:.3g} m long, less than {MIN_SEGMENT_RATIO:g} of its "
            f"neighbour ({neighbour[i]:.3g} m); the min_snap fit would be ill-conditioned there: drop or merge "
            f"waypoint {b if i + 1 < len(lengths) else a}, or resample the path more evenly")


def _distinct_waypoints(waypoints) -> tuple[np.ndarray, np.ndarray]:
    """The waypoints without consecutive repeats, and the row of each original waypoint in them."""
    w = v.points("waypoints", waypoints, min_rows=2)
    limits.check(limits.MAX_MIN_SNAP_WAYPOINTS, len(w), "waypoints", what=f"{len(w):,} waypoints for min_snap",
                 hint="subsample the path (path.subsample), or use the bang_bang or smooth profile")
    keep = np.concatenate([[True], _segment_lengths(w) > _COINCIDENT])
    if keep.sum() < 2:
        raise ValueError("waypoints: all waypoints coincide; use constant_reference for a fixed target")
    _check_spacing(w[keep], np.flatnonzero(keep))
    return w[keep], np.cumsum(keep) - 1


def _check_fit_waypoints(waypoints) -> np.ndarray:
    """Waypoints for a fit with given durations: one duration per segment, so no repeats."""
    w = v.points("waypoints", waypoints, min_rows=2)
    lengths = _segment_lengths(w)
    same = np.flatnonzero(lengths <= _COINCIDENT)
    if same.size:
        i = int(same[0])
        raise ValueError(
            f"waypoints: waypoints {i} and {i + 1} coincide ({lengths[i]:.3g} m apart); min_snap_polynomial "
            "passes through every waypoint at its own time, so remove the repeat (min_snap_profile skips repeats)")
    _check_spacing(w, np.arange(len(w)))
    return w


# -- the fit: one banded linear system -------------------------------------------------------------

_PERM = np.array([[math.perm(k, d) for k in range(_NC)] for d in range(_NC)], dtype=float)  # d/ds^d of s^k at 1


def _hermite_basis() -> tuple[np.ndarray, np.ndarray]:
    """(H, M) (8×8 each) with a = H·q and q = M·a: the normalised coefficients a of the
    degree-7 piece whose s-derivatives 0…3 at s = 0 and at s = 1 are q (q_d = h^d × the d-th
    time derivative)."""
    M = [[Fraction(0)] * _NC for _ in range(_NC)]
    for d in range(4):
        M[d][d] = Fraction(math.factorial(d))
        M[4 + d] = [Fraction(math.perm(k, d)) for k in range(_NC)]
    M_exact = [row[:] for row in M]
    inverse = [[Fraction(int(i == j)) for j in range(_NC)] for i in range(_NC)]
    for col in range(_NC):  # Gauss–Jordan in exact arithmetic: H's entries are small rationals
        pivot = next(r for r in range(col, _NC) if M[r][col] != 0)
        M[col], M[pivot], inverse[col], inverse[pivot] = M[pivot], M[col], inverse[pivot], inverse[col]
        scale = M[col][col]
        M[col] = [x / scale for x in M[col]]
        inverse[col] = [x / scale for x in inverse[col]]
        for r in range(_NC):
            if r != col and M[r][col] != 0:
                f = M[r][col]
                M[r] = [x - f * y for x, y in zip(M[r], M[col])]
                inverse[r] = [x - f * y for x, y in zip(inverse[r], inverse[col])]
    return np.array(inverse, dtype=float), np.array(M_exact, dtype=float)


def _snap_gram() -> np.ndarray:
    """G with ∫₀¹ (d⁴/ds⁴ Σ_k a_k s^k)² ds = aᵀ G a."""
    G = np.zeros((_NC, _NC))
    for j in range(4, _NC):
        for k in range(4, _NC):
            G[j, k] = math.perm(j, 4) * math.perm(k, 4) / (j + k - 7)
    return G


_HERMITE, _ENDS = _hermite_basis()
_GRAM = _snap_gram()
_KERNEL = _HERMITE.T @ _GRAM @ _HERMITE  # snap of one piece: h⁻⁷ qᵀ K q
_POWERS = np.array([0, 1, 2, 3, 0, 1, 2, 3])  # q = h^_POWERS ∘ u, u = [p, v, a, j] at both ends
_FREE_START, _FREE_END, _POSITIONS = slice(1, 4), slice(5, 8), [0, 4]
_KD = 5  # super-diagonals of the block-tridiagonal (3×3 blocks) system


def _piece_weights(h: np.ndarray) -> np.ndarray:
    """Q (S, 8, 8) with the snap of piece i = u_iᵀ Q_i u_i per axis, u_i its end data in time units."""
    scale = _scales(h) * h[:, None] ** -3.5  # h⁻⁷ split between the two sides
    return scale[:, :, None] * scale[:, None, :] * _KERNEL[None]


def _scales(h: np.ndarray) -> np.ndarray:
    """h^_POWERS (S, 8): 1, h, h², h³ twice."""
    powers = np.stack([np.ones_like(h), h, h * h, h * h * h], axis=1)
    return np.concatenate([powers, powers], axis=1)


def _free_derivatives(w: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Velocity, acceleration and jerk (S+1, 3 derivatives, 3 axes) at every waypoint that
    minimise the total snap: zero at both ends (rest), and at the interior waypoints the
    solution of the block-tridiagonal SPD system ∂J/∂x = 0, by LAPACK's banded Cholesky
    (dpbtrf/dpbtrs) after a Jacobi scaling. A ValueError if it is numerically singular."""
    S = len(Q)
    out = np.zeros((S + 1, 3, 3))
    if S == 1:
        return out
    ends = Q[:-1, _FREE_END, _FREE_END]      # (S−1, 3, 3): waypoint k as the end of piece k−1
    starts = Q[1:, _FREE_START, _FREE_START]  # ... and as the start of piece k
    diagonal = ends + starts
    coupling = Q[1:-1, _FREE_START, _FREE_END]  # (S−2, 3, 3): waypoints k and k + 1 (piece k)
    p = w[:, None, :]  # (S+1, 1, 3)
    rhs = -(Q[:-1, _FREE_END][:, :, _POSITIONS] @ np.concatenate([p[:-2], p[1:-1]], 1)
            + Q[1:, _FREE_START][:, :, _POSITIONS] @ np.concatenate([p[1:-1], p[2:]], 1))
    n = 3 * (S - 1)
    jacobi = 1.0 / np.sqrt(np.einsum("kaa->ka", diagonal).ravel())
    band = np.zeros((_KD + 1, n))  # upper storage: A[i, j] at band[kd + i − j, j]; unknown 3k + a
    blocks = band.reshape(_KD + 1, S - 1, 3)
    for a in range(3):
        for b in range(3):
            if a <= b:
                blocks[_KD + a - b, :, b] = diagonal[:, a, b]
            blocks[_KD + a - b - 3, 1:, b] = coupling[:, a, b]
    band *= jacobi[None, :]
    for offset in range(min(_KD + 1, n)):  # row scaling of each diagonal: A[i, j]·s_i·s_j
        band[_KD - offset, offset:] *= jacobi[: n - offset]
    b = rhs.reshape(n, 3) * jacobi[:, None]
    factor, info = lapack.dpbtrf(band)
    if info != 0:
        raise ValueError("waypoints: the min_snap fit is numerically singular for these segment durations; "
                         "resample the path more evenly")
    y, _ = lapack.dpbtrs(factor, b)
    residual = _band_residual(band, y, b)
    if not residual <= _FIT_TOLERANCE * max(1.0, np.abs(b).max()):
        raise ValueError(f"waypoints: the min_snap fit is numerically singular for these segment durations "
                         f"(residual {residual:.3g}); resample the path more evenly")
    out[1:-1] = (y * jacobi[:, None]).reshape(S - 1, 3, 3)
    return out


def _band_residual(band: np.ndarray, x: np.ndarray, b: np.ndarray) -> float:
    """max |A·x − b| for a symmetric A in upper band storage."""
    ax = band[_KD][:, None] * x
    for offset in range(1, min(_KD + 1, len(x))):
        upper = band[_KD - offset, offset:][:, None]  # A[j − offset, j]
        ax[:-offset] += upper * x[offset:]
        ax[offset:] += upper * x[:-offset]
    return float(np.abs(ax - b).max())


def _end_data(w: np.ndarray, derivatives: np.ndarray) -> np.ndarray:
    """u (S, 8, 3): [p, v, a, j] at the start and at the end of every piece, per axis."""
    at = np.concatenate([w[:, None, :], derivatives], axis=1)  # (S+1, 4, 3)
    return np.concatenate([at[:-1], at[1:]], axis=1)


def _solve(w: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u (S, 8, 3) the end data of every piece, Q (S, 8, 8) the pieces' snap weights)."""
    Q = _piece_weights(h)
    return _end_data(w, _free_derivatives(w, Q)), Q


def _fit(w: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Normalised coefficients (S, 3, 8) of the minimum-snap fit for durations h."""
    u, _ = _solve(w, h)
    q = u * _scales(h)[:, :, None]
    a = _HERMITE @ q
    a += _HERMITE @ (q - _ENDS @ a)  # one refinement step:
    return a.transpose(0, 2, 1)  # the end conditions (rest at both ends) then hold to rounding


def snap_cost(w: np.ndarray, h: np.ndarray, *, gradient: bool = False):
    """J(h) = ∫‖p⁽⁴⁾‖² dt of the fit through w (M×3, m) for durations h (S,), m²/s⁷, and
    optionally dJ/dh (S,).

    Per piece, J_i = h_i⁻⁷ qᵀ K q with q its end data scaled by h_i^d. J(h) is the minimum
    over the free derivatives at the interior waypoints, so (envelope theorem) dJ/dh_i is
    the partial derivative of piece i's snap at the optimal end data: −7J_i/h_i +
    2h_i⁻⁷ q'ᵀ K q, q' = ∂q/∂h_i.
    """
    u, Q = _solve(w, h)
    per_piece = np.sum(u * (Q @ u), axis=(1, 2))
    J = float(per_piece.sum())
    if not gradient:
        return J
    scale = _scales(h)
    d_scale = np.zeros_like(scale)  # d/dh of 1, h, h², h³
    d_scale[:, [1, 5]] = 1.0
    d_scale[:, [2, 6]] = 2.0 * h[:, None]
    d_scale[:, [3, 7]] = 3.0 * h[:, None] ** 2
    q, dq = u * scale[:, :, None], u * d_scale[:, :, None]
    grad = -7.0 * per_piece / h + 2.0 * h**-7.0 * np.sum(dq * (_KERNEL @ q), axis=(1, 2))
    return J, grad


def _to_polynomial(a: np.ndarray, h: np.ndarray, start_time: float) -> PiecewisePolynomial:
    """A PiecewisePolynomial in Drake's local time τ = t − t_i: c_k = a_k / h_i^k."""
    breaks = start_time + np.concatenate([[0.0], np.cumsum(h)])
    c = a * h[:, None, None] ** -np.arange(_NC)[None, None, :]
    polys = [np.array([[Polynomial(c[i, j])] for j in range(3)]) for i in range(len(h))]
    return PiecewisePolynomial(polys, breaks.tolist())


def min_snap_polynomial(waypoints, durations, *, start_time: float = 0.0) -> PiecewisePolynomial:
    """The minimum-snap trajectory (3×1, m) through ``waypoints`` (M×3, m, consecutive ones
    distinct) with the given segment ``durations`` (M−1,) s (each > 0), at rest at both
    ends; pieces of degree 7, C⁶ at interior waypoints, starting at ``start_time`` (s)."""
    w = _check_fit_waypoints(waypoints)
    h = np.array(v.finite_vector("durations", durations, len(w) - 1))
    if np.any(h <= 0.0):
        raise ValueError("durations: every segment duration must be > 0 s")
    return _to_polynomial(_fit(w, h), h, v.real_scalar("start_time", start_time))


# -- the time allocation ---------------------------------------------------------------------------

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
    ``speed_plan.knot_speeds`` (≤ v_max, ≤ sqrt(a/κ) at a bend of curvature κ, zero where
    the path turns back, reachable with a constant acceleration) and of a smooth ramp from
    rest at each end (``_ramp_speed``; tangential and centripetal parts get a_max/√2 each);
    each chord takes 2Δs/(v_i + v_{i+1}), the two end chords 4Δs/v (the ramp starts as
    v ∝ s^¾), and never longer than a smooth rest-to-rest move (which also times a chord
    between two stops)."""
    ds = _segment_lengths(w)
    a_part = a_max / math.sqrt(2.0)
    arc = np.concatenate([[0.0], np.cumsum(ds)])
    speed = np.minimum.reduce([
        knot_speeds(w, v_max=v_max, a_tangential=a_part, a_normal=a_part),
        _ramp_speed(arc, v_max, a_part),
        _ramp_speed(arc[-1] - arc, v_max, a_part),
    ])
    rest_to_rest = 2.0 * 15.0 / 8.0 * np.sqrt(ds / (2.0 * a_part))
    with np.errstate(divide="ignore", invalid="ignore"):
        h = 2.0 * ds / (speed[:-1] + speed[1:])
        if len(ds) > 1:
            h[0], h[-1] = 4.0 * ds[0] / speed[1], 4.0 * ds[-1] / speed[-2]
    return np.where(np.isfinite(h), np.minimum(h, rest_to_rest), rest_to_rest)


def _sampled_ratios(a: np.ndarray, h: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """Per piece max(v_peak/v_max, sqrt(a_peak/a_max)) from dense samples, (S,)."""
    s = np.linspace(0.0, 1.0, _SAMPLES_PER_PIECE)
    k = np.arange(_NC)
    d1 = np.where(k >= 1, k * s[:, None] ** np.maximum(k - 1, 0), 0.0)  # (n, 8)
    d2 = np.where(k >= 2, k * (k - 1) * s[:, None] ** np.maximum(k - 2, 0), 0.0)
    vel = np.linalg.norm(np.einsum("ijk,nk->inj", a, d1), axis=2).max(axis=1) / h
    acc = np.linalg.norm(np.einsum("ijk,nk->inj", a, d2), axis=2).max(axis=1) / h**2
    return np.maximum(vel / v_max, np.sqrt(acc / a_max))


def _projected_descent(objective, y0, lower, upper, *, max_iterations: int = MAX_ALLOCATION_ITERATIONS):
    """Minimise objective(y) → (f, ∇f) over the box [lower, upper]: projected gradient
    steps of Barzilai–Borwein length with an Armijo backtracking safeguard. (Elementwise
    numpy only: scipy's L-BFGS-B calls BLAS, whose threads slow it 50× on a busy 2-core
    machine.) Stops when a step lowers f by less than 1e-9, after max_iterations, or once
    MAX_ALLOCATION_EVALUATIONS evaluations of the objective are spent."""
    budget = [MAX_ALLOCATION_EVALUATIONS]

    def evaluate(y):
        budget[0] -= 1
        return objective(y)

    y = np.clip(y0, lower, upper)
    f, g = evaluate(y)
    step = 0.1 / max(float(np.abs(g).max()), 1e-12)
    for _ in range(max_iterations):
        for _ in range(30):  # backtracking
            if budget[0] <= 0:
                return y
            y_new = np.clip(y - step * g, lower, upper)
            f_new, g_new = evaluate(y_new)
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
    """Segment durations (S,) s of the minimum-snap allocation for one (v_max, a_max), scaled
    so that their sampled peaks meet the limits (``min_snap_profile`` then scales exactly).

    The relative durations minimise the scale-free snap cost F(h) = J(h)·(Σh)⁷ (J of
    ``snap_cost``; J(αh) = α⁻⁷J(h), so F depends only on how the time is shared out):
    projected gradient descent on log h with the exact gradient of ``snap_cost``, from the
    speed plan's durations (``_initial_durations``) and within a factor
    ``ALLOCATION_FREEDOM`` of them (docs/choices.md says why the box is there).
    """
    w = np.asarray(w, dtype=float)
    h = np.exp(_allocated_log_durations(w, _initial_durations(w, v_max, a_max)))
    return h * float(_sampled_ratios(_fit(w, h), h, v_max, a_max).max())


def _allocated_log_durations(w: np.ndarray, plan: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """log h of the allocation within the box around the speed ``plan`` (see
    allocate_durations), descending from ``start`` (log durations of a neighbouring
    allocation, for fewer iterations) or from the plan."""
    y0 = np.log(plan / plan.mean())  # F is scale-free: work near unit durations
    if len(plan) == 1:
        return y0
    if start is not None:
        start = start - start.mean() + y0.mean()

    def objective(y):
        h = np.exp(y)
        try:
            J, g = snap_cost(w, h, gradient=True)
        except ValueError:  # a trial step so wild that the fit became singular
            return math.inf, np.zeros_like(y)
        T = math.fsum(h)
        # log F = log J + 7 log T, and its gradient with respect to y = log h.
        return math.log(J) + 7.0 * math.log(T), h * (g / J + 7.0 / T)

    width = math.log(ALLOCATION_FREEDOM)
    return _projected_descent(objective, y0 if start is None else start, y0 - width, y0 + width)


def shape_ladder(w: np.ndarray) -> np.ndarray:
    """The values of L = v_max²/a_max (m) at which ``min_snap_profile`` allocates a shape:
    powers of √2 from a quarter of the path's shortest feature (segment, or radius of a
    bend; turning back is not a bend) to twice its length, beyond which the speed plan no
    longer changes its shape; at most ``MAX_SHAPES``, and at most ``MAX_SHAPE_WORK`` /
    waypoints (but 4) for a long path (then every k-th power, 1 m kept)."""
    ds = _segment_lengths(w)
    features = [ds.min()]
    if len(w) > 2:
        a, b = np.diff(w, axis=0)[:-1], np.diff(w, axis=0)[1:]
        chord = np.linalg.norm(w[2:] - w[:-2], axis=1)
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            radius = ds[:-1] * ds[1:] * chord / (2.0 * cross)
        radius = radius[np.isfinite(radius) & (radius > 0.0)]
        if radius.size:
            features.append(radius.min())
    lo, hi = math.floor(2.0 * math.log2(0.25 * min(features))), math.ceil(2.0 * math.log2(2.0 * ds.sum()))
    most = max(4, min(MAX_SHAPES, MAX_SHAPE_WORK // len(w)))
    step = max(1, math.ceil((hi - lo + 1) / most))
    exponents = [j for j in range(lo, hi + 1) if j % step == 0] or [lo]
    return 2.0 ** (np.array(exponents, dtype=float) / 2.0)


@functools.lru_cache(maxsize=16)
def _cached_shapes(data: bytes, rows: int) -> tuple[tuple[np.ndarray, float, float], ...]:
    w = np.frombuffer(data, dtype=float).reshape(rows, 3)
    shapes, last_plan = [], None
    for L in shape_ladder(w):
        plan = _initial_durations(w, 1.0, 1.0 / L)
        plan = plan / plan.sum()
        if last_plan is not None and np.allclose(plan, last_plan, rtol=1e-12, atol=0.0):
            continue  # the same plan allocates the same shape
        last_plan = plan
        y = _allocated_log_durations(w, plan)
        h = np.exp(y - y.max())
        h = h / math.fsum(h)
        shapes.append((h, *exact_peaks(_fit(w, h), h)))
    return tuple(shapes)


def _shapes(w: np.ndarray) -> tuple[tuple[np.ndarray, float, float], ...]:
    """The allocated shapes of ``w``: (durations of unit total time, exact peak speed, exact
    peak acceleration) per distinct plan on the ladder; cached per waypoint array."""
    w = np.ascontiguousarray(w, dtype=float)
    return _cached_shapes(w.tobytes(), len(w))


def min_snap_profile(waypoints, *, v_max: float, a_max: float, start_time: float = 0.0,
                     hold_start: float = 0.0) -> ReferenceTrajectory:
    """The minimum-snap reference through every waypoint within v_max and a_max.

    Args:
        waypoints: M×3 (m), M ≥ 2, finite; see the module docstring for repeats and
            for what the fit refuses.
        v_max: speed limit, m/s (> 0); a_max: acceleration-norm limit, m/s² (> 0).
        start_time: s, when the reference begins (at waypoint 0, at rest).
        hold_start: s (≥ 0) at rest at waypoint 0 before moving.

    Returns:
        ReferenceTrajectory (profile "min_snap"): pieces of degree 7, C⁶ at the
        waypoints, at rest (zero velocity, acceleration and jerk) at both ends, passing
        waypoint i at ``waypoint_times[i]`` (a repeat at its predecessor's time); its
        exact peak speed and acceleration are at most v_max and a_max
        (``peak_speed_and_acceleration``).

    Raises ``ValueError`` naming the field for bad arguments, and naming the waypoints
    the fit cannot handle.
    """
    w, row_of = _distinct_waypoints(waypoints)
    v_max, a_max, start_time, hold_start = profile_args(v_max, a_max, start_time, hold_start)

    times = [max(speed / v_max, math.sqrt(accel / a_max)) for _, speed, accel in _shapes(w)]
    best = int(np.argmin(times))
    shape = _shapes(w)[best][0]
    h = shape * (times[best] * (1.0 + _LIMIT_MARGIN))
    motion = _to_polynomial(_fit(w, shape), h, start_time + hold_start)
    if hold_start > 0.0:
        position = PiecewisePolynomial.FirstOrderHold(
            [start_time, start_time + hold_start], np.column_stack([w[0], w[0]]))
        position.ConcatenateInTime(motion)
    else:
        position = motion
    waypoint_times = start_time + hold_start + np.concatenate([[0.0], np.cumsum(h)])
    waypoint_times = snap_to_breaks(waypoint_times[row_of], np.asarray(position.get_segment_times()))
    return ReferenceTrajectory(
        position_trajectory=position,
        velocity_trajectory=position.derivative(1),
        waypoints=v.points("waypoints", waypoints, min_rows=2),
        waypoint_times=waypoint_times,
        start_time=position.start_time(),
        end_time=position.end_time(),
        profile="min_snap",
    )

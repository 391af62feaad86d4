"""Benchmark of one MPC step: drake_quad against bare solver floors, cvxpy and Drake's OSQP.

Scenario: the linear model (``model.step(x, u)``) is the plant; the quadrotor starts
in hover at the origin and flies to x_ref = [1, 1, 1, 0, …], u_ref = u_op.
Q = 0.1·I, R = 0.01·I, DARE terminal cost (β = 1), the input box, |φ|, |θ| ≤ π/9.

For every horizon N and two variants

* ``qp``:  terminal="cost" — a QP; drake_quad solves it with its default back end
  (``solver: auto``, DAQP on the condensed QP);
* ``set``: terminal="cost+set" — the Lorentz-cone terminal set, Clarabel through Drake,

drake_quad's closed loop is run once to record the measured states x_0 … x_{T−1};
that sequence is replayed to every contender, so that all of them solve identical
problems. Contenders (all set up before the clock starts):

* ``drake_quad``: ``MpcController.solve``, the whole step as the diagram calls it
  (validation, the solve, the cost, the projection onto 𝕌; the predicted state plan is
  computed when read, which this contender does not do);
* ``drake_quad_plan`` (``qp``): the same, reading ``MpcSolution.plan`` too (what a step costs
  when its plan is logged or drawn);
* ``drake_quad_osqp`` (``qp``): the same with ``solver: osqp`` (the persistent OSQP
  workspace compiled from the program);
* ``osqp_floor`` (``qp``): a bare ``osqp`` workspace on ``MpcProblem.qp_data().sparse``,
  set up once, warm-started, tolerances 1e-5 (the floor of the issue's table); only
  ``update`` + ``solve`` and the bound vector are timed;
* ``daqp_floor`` (``qp``): a bare ``daqp.Model`` on the same condensed QP as drake_quad
  (``MpcProblem.condensed_qp()``), hot-started; timed: the gradient and the bounds for the
  fixed target (two matrix-vector products), ``update`` and ``solve``;
* ``clarabel_floor`` (``set``): a bare Clarabel solver set up once on the sparse QP plus
  the cone; per step only b changes (Clarabel does not warm-start);
* ``drake_osqp`` (``qp``): ``solver: drake_osqp``, Drake's OsqpSolver on the program
  (it re-runs OSQP's setup on every Solve);
* ``cvxpy`` / ``cvxpy_rebuild``: the problem as the paper's published code writes it
  (andrejcarlo/mpc_drone, ``src/mpc.py``), built once (or rebuilt every step, as that
  code does whenever ``c_level``/``beta`` is reassigned), solved by Clarabel.

Timing: every repetition gives each contender a fresh workspace (off the clock) and
replays the states; contenders are interleaved step by step (in an order rotated with
t) inside groups run one after the other: the fast ones [drake_quad, floors,
drake_quad_osqp], then [drake_osqp], then [cvxpy, cvxpy_rebuild] (mixing heavy
contenders into the fast group evicts the caches the microsecond steps rely on;
``--mix-groups`` shows it). Repetitions are pooled; medians and p95 over all steps.

Accuracy: every contender's first input u_0 is compared with a reference (cvxpy +
Clarabel at tolerances 1e-10) on the same problem, per component relative to
u_upper − u_lower; "accurate" means ≤ 1e-4 (the reported number is the largest seen).
Steps where the problem is infeasible (the terminal set out of reach at small N) are
compared by status only.

Clock: the CPU time of the thread by default (``--clock cpu``: what other work on a loaded
machine takes away does not count; each reading costs ~1 µs here, the same for every contender),
or ``--clock wall``. Also reported: each step's fastest repetition, its median and p95 over the
steps (``robust_*``), which filter out the machine's other work further.

Also measured: the per-tick cost of a stage-model change (``prediction_model:
along_reference``: DAQP re-condenses, OSQP updates its matrix values and refactorizes), with
DAQP the library's re-condensing against ``numpy_condense`` (the same condensing written plainly
in numpy, on one BLAS thread) on the same models, interleaved; and
``terminal_level_set`` (exact closed form and the paper's Algorithm 2).

Targets: the step ≤ 0.25× the bare OSQP floor at every N (stretch 0.15×), its p95 ≤ 2× its
median, its overhead over the bare DAQP call ≤ 5 µs (issue 21), and the re-condensing no
slower than ``numpy_condense``.

Run:  python experiments/bench_mpc.py [--steps 400] [--horizons 5 10 20 40] [--repeats 3]
                                        [--variants qp set] [--no-cvxpy] [--clock cpu|wall]
                                        [--cvxpy-repeats 1] [--mix-groups] [--smoke] [--out FILE]
"""

from __future__ import annotations

import gc
import os
import sys
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from drake_quad.evaluation.machine import machine_info
from drake_quad.evaluation.timing import timing_stats

DEFAULT_HORIZONS = (5, 10, 20, 40)
DEFAULT_STEPS = 400
DEFAULT_REPEATS = 3
DEFAULT_OUT = os.path.join("bench_results", "bench_mpc.json")
ACCURACY_TOL = 1e-4  # max |Δu_0| per component, relative to u_upper − u_lower
FLOOR_OSQP_EPS = 1e-5  # the bare OSQP floor's tolerances (the table)
REFERENCE_CLARABEL = dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, tol_ktratio=1e-8, max_iter=400)
VARIANTS = ("qp", "set")
TARGET_RATIO, STRETCH_RATIO = 0.25, 0.15  # step median / bare OSQP floor median
TARGET_P95_OVER_MEDIAN = 2.0
TARGET_OVERHEAD_US = 5.0  # step median − bare DAQP median (issue 21)
STAGE_MODEL_PERTURBATION = 0.02  # relative size of the per-tick change of A_k, B_k in the time-varying case


CLOCKS = {"cpu": time.thread_time, "wall": time.perf_counter}
CLOCK = time.thread_time  # every timing reads this (set_clock); CPU time of this thread by default


def set_clock(name: str) -> None:
    """Time with "cpu" (this thread's CPU time: what a loaded machine takes away does not count)
    or "wall" (perf_counter)."""
    global CLOCK
    if name not in CLOCKS:
        raise ValueError(f"clock: must be one of {tuple(CLOCKS)}; got {name!r}")
    CLOCK = CLOCKS[name]


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------
# Scenario and recorded closed loop
# ----------------------------------------------------------------------------


@dataclass
class Scenario:
    model: object
    x0: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray

    @property
    def u_range(self) -> np.ndarray:
        return np.asarray(self.model.u_upper) - np.asarray(self.model.u_lower)


def make_scenario() -> Scenario:
    from drake_quad.model.linear_model import hover_linear_model

    model = hover_linear_model()
    x_ref = np.array(model.x_op, float)
    x_ref[:3] += 1.0
    return Scenario(model=model, x0=np.array(model.x_op, float), x_ref=x_ref, u_ref=np.array(model.u_op, float))


def mpc_config(variant: str, N: int, solver: str = "auto"):
    from drake_quad.control.mpc import MpcConfig

    if variant == "qp":
        return MpcConfig(horizon=N, terminal="cost", beta=1.0, solver=solver)
    return MpcConfig(horizon=N, terminal="cost+set", beta=1.0, solver="clarabel")


def record_closed_loop(sc: Scenario, config, steps: int) -> dict:
    """drake_quad's closed loop on the linear plant: the states it measured, its inputs."""
    from drake_quad.control.mpc import MpcController

    ctrl = MpcController(sc.model, config)
    x, prev = sc.x0.copy(), None
    states, fallbacks = [], []
    for _ in range(steps):
        states.append(x.copy())
        sol = ctrl.solve(x, sc.x_ref, sc.u_ref, previous=prev)
        fallbacks.append(int(sol.fallback))
        prev = sol
        x = sc.model.step(x, sol.u)
    return {
        "states": np.array(states),
        "fallbacks": np.array(fallbacks),
        "final_position_error_m": float(np.linalg.norm(x[:3] - sc.x_ref[:3])),
        "level": float(ctrl.problem.terminal_level(sc.x_ref, sc.u_ref)) if config.has_terminal_set else None,
    }


def _problem_at_target(sc: Scenario, config):
    """An MpcProblem that has solved one step for the scenario's target (its data is in the program)."""
    from drake_quad.control.mpc import MpcController

    ctrl = MpcController(sc.model, config)
    ctrl.solve(sc.x0, sc.x_ref, sc.u_ref)
    return ctrl.problem


# ----------------------------------------------------------------------------
# The published code's formulation in cvxpy
# ----------------------------------------------------------------------------


class CvxpyMpc:
    """eq. (6) written as andrejcarlo/mpc_drone's ``src/mpc.py`` writes it
    (``_buildMPCProblem``/``computeControl``), in deviations from hover, on this
    project's model and conventions (state bounds on x_1 … x_N, the box 𝕌 on u_k)."""

    def __init__(self, sc: Scenario, N: int, P: np.ndarray, beta: float, c_level, solver_opts: dict):
        import cvxpy as cp

        from drake_quad.control.weights import default_weights

        self.cp, self.sc, self.N = cp, sc, N
        self.A, self.B = np.asarray(sc.model.A), np.asarray(sc.model.B)
        (self.Q, self.R), self.P, self.beta, self.c_level = default_weights(), P, beta, c_level
        m = sc.model
        self.xmin, self.xmax = np.asarray(m.x_lower - m.x_op), np.asarray(m.x_upper - m.x_op)
        self.umin, self.umax = np.asarray(m.du_lower), np.asarray(m.du_upper)
        self.solver_opts = solver_opts
        self.build()

    def build(self):
        cp, N = self.cp, self.N
        cost = 0.0
        constraints = []
        x_ref = cp.Parameter(12, name="x_ref")
        u_ref = cp.Parameter(4, name="u_ref")
        x_init = cp.Parameter(12, name="x_init")
        x = cp.Variable((12, N + 1), name="x")
        u = cp.Variable((4, N), name="u")
        for k in range(N):
            x_e = x[:, k] - x_ref
            cost += cp.quad_form(x_e, self.Q)
            cost += cp.quad_form(u[:, k] - u_ref, self.R)
            constraints += [x[:, k + 1] == self.A @ x[:, k] + self.B @ u[:, k]]
            constraints += [self.xmin <= x[:, k + 1], x[:, k + 1] <= self.xmax]
            constraints += [self.umin <= u[:, k], u[:, k] <= self.umax]
        Vf = cp.quad_form(x[:, N] - x_ref, self.P)
        cost += self.beta * Vf
        if self.c_level:
            constraints += [Vf <= self.c_level]
        constraints += [x[:, 0] == x_init]
        self.problem = cp.Problem(cp.Minimize(cost), constraints)

    def compute_control(self, x_abs):
        """Set the Parameters, solve; u_0 absolute (None if not solved) and the status."""
        p = self.problem.param_dict
        p["x_init"].value = np.asarray(x_abs) - self.sc.model.x_op
        p["x_ref"].value = self.sc.x_ref - self.sc.model.x_op
        p["u_ref"].value = self.sc.u_ref - self.sc.model.u_op
        try:
            self.problem.solve(solver=self.cp.CLARABEL, verbose=False, **self.solver_opts)
        except self.cp.error.SolverError:
            return None, "solver_error"
        status = self.problem.status
        if status not in ("optimal", "optimal_inaccurate"):
            return None, status
        return self.problem.var_dict["u"][:, 0].value + self.sc.model.u_op, status



# ----------------------------------------------------------------------------
# Contenders: reset() untimed; step(x) -> (u0 or None, status, seconds)
# ----------------------------------------------------------------------------


class DrakeQuad:
    """``MpcController.solve``: the whole step (and, with ``read_plan``, its state plan)."""

    def __init__(self, name, sc, config, read_plan=False):
        self.name, self.sc, self.config, self.read_plan = name, sc, config, read_plan

    def reset(self):
        from drake_quad.control.mpc import MpcController

        self.ctrl, self.prev = MpcController(self.sc.model, self.config), None

    def step(self, x):
        sc = self.sc
        t0 = CLOCK()
        sol = self.ctrl.solve(x, sc.x_ref, sc.u_ref, previous=self.prev)
        if self.read_plan:
            sol.plan  # noqa: B018 (read: computed now)
        dt = CLOCK() - t0
        self.prev = sol
        ok = int(sol.fallback) == 0
        return (sol.u if ok else None), sol.status.name.lower(), dt


class OsqpFloor:
    """A bare OSQP workspace on ``qp_data().sparse`` (the program compiled to one sparse QP),
    set up once, warm-started; per step only the bounds of the initial-state rows change."""

    name = "osqp_floor"

    def __init__(self, sc, config):
        self.sc, self.config = sc, config
        problem = _problem_at_target(sc, config)
        self.qp = problem.qp_data().sparse
        self.x0_rows = self.qp.rows["bounding_box"][0]
        self.u0_index = (config.horizon + 1) * sc.model.num_states

    def reset(self):
        import osqp

        qp, c = self.qp, self.config
        self.solver = osqp.OSQP()
        self.solver.setup(sp.triu(qp.P, format="csc"), qp.q, qp.A, qp.lower, qp.upper,
                          eps_abs=FLOOR_OSQP_EPS, eps_rel=FLOOR_OSQP_EPS, max_iter=c.max_iterations,
                          polishing=False, warm_starting=True, verbose=False)
        self.l, self.u = qp.lower.copy(), qp.upper.copy()
        self.solved = osqp.SolverStatus.OSQP_SOLVED

    def step(self, x):
        t0 = CLOCK()
        self.l[self.x0_rows] = x
        self.u[self.x0_rows] = x
        self.solver.update(l=self.l, u=self.u)
        res = self.solver.solve(raise_error=False)
        dt = CLOCK() - t0
        ok = res.info.status_val == self.solved
        return (res.x[self.u0_index:self.u0_index + 4].copy() if ok else None), res.info.status, dt


class DaqpFloor:
    """A bare ``daqp.Model`` on drake_quad's condensed QP for the fixed target, hot-started.
    Per step: f = F·x + f0 and the state rows' bounds (two matrix-vector products), update, solve."""

    name = "daqp_floor"

    def __init__(self, sc, config):
        self.sc, self.config = sc, config
        problem = _problem_at_target(sc, config)
        c = problem.condensed_qp()
        N = config.horizon
        Xs, Us = np.tile(sc.x_ref, N), np.tile(sc.u_ref, N)
        Gamma_T = np.ascontiguousarray(c.Gamma.T)
        self.F = Gamma_T @ c.P_XX @ c.Phi
        self.f0 = Gamma_T @ (c.P_XX @ (c.s_offset - Xs)) - c.P_UU @ Us
        self.rows_x, self.rows_0 = c.Phi[c.state_index], c.s_offset[c.state_index]
        self.state_lower, self.state_upper = c.state_lower, c.state_upper
        step = problem.qp_data().condensed
        self.H, self.A, self.lower0, self.upper0 = step.H, step.A, step.lower, step.upper
        self.rows = slice(step.num_simple_bounds, step.num_simple_bounds + len(c.state_index))

    def reset(self):
        import daqp

        self.model = daqp.Model()
        self.model.setup(self.H, self.f0, self.A, self.upper0, self.lower0)
        self.lower, self.upper = self.lower0.copy(), self.upper0.copy()

    def step(self, x):
        t0 = CLOCK()
        f = self.F @ x + self.f0
        shift = self.rows_x @ x + self.rows_0
        self.lower[self.rows] = self.state_lower - shift
        self.upper[self.rows] = self.state_upper - shift
        self.model.update(f=f, bupper=self.upper, blower=self.lower)
        U, _, flag, _ = self.model.solve()
        dt = CLOCK() - t0
        return (U[:4].copy() if flag == 1 else None), f"daqp_{flag}", dt


class ClarabelFloor:
    """The terminal-set problem in a bare Clarabel solver set up once on ``qp_data().sparse``
    plus its Lorentz cone; per step only b changes (Clarabel does not warm-start)."""

    name = "clarabel_floor"

    def __init__(self, sc, config):
        self.sc, self.config = sc, config
        problem = _problem_at_target(sc, config)
        qp = problem.qp_data().sparse
        eq = np.flatnonzero(qp.lower == qp.upper)
        up = np.flatnonzero((qp.lower != qp.upper) & np.isfinite(qp.upper))
        lo = np.flatnonzero((qp.lower != qp.upper) & np.isfinite(qp.lower))
        (A_c, b_c, idx), = qp.cones  # v = A_c z[idx] + b_c ∈ SOC  ⇔  −A_c z + s = b_c, s ∈ SOC
        cone = sp.csr_matrix((-A_c[np.nonzero(A_c)], (np.nonzero(A_c)[0], idx[np.nonzero(A_c)[1]])),
                             shape=(A_c.shape[0], qp.num_vars))
        A = qp.A.tocsr()
        self.A_all = sp.vstack([A[eq], A[up], -A[lo], cone]).tocsc()
        self.b0 = np.concatenate([qp.lower[eq], qp.upper[up], -qp.lower[lo], b_c])
        self.cone_sizes = (len(eq), len(up) + len(lo), A_c.shape[0])
        x0_rows = np.arange(qp.rows["bounding_box"][0].start, qp.rows["bounding_box"][0].stop)
        self.x0_b = np.searchsorted(eq, x0_rows)  # the x_0 rows are equalities (lower = upper = x)
        self.P, self.q = qp.P, qp.q
        self.u0_index = (config.horizon + 1) * sc.model.num_states

    def reset(self):
        import clarabel

        settings = clarabel.DefaultSettings()
        settings.verbose = False
        n_eq, n_ineq, n_cone = self.cone_sizes
        cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(n_ineq), clarabel.SecondOrderConeT(n_cone)]
        self.solver = clarabel.DefaultSolver(sp.triu(self.P, format="csc"), self.q, self.A_all, self.b0,
                                             cones, settings)
        if not self.solver.is_data_update_allowed():
            raise RuntimeError("ClarabelFloor: Clarabel does not allow data updates for this problem")
        self.b = self.b0.copy()

    def step(self, x):
        t0 = CLOCK()
        self.b[self.x0_b] = x
        self.solver.update(b=self.b)
        sol = self.solver.solve()
        dt = CLOCK() - t0
        status = str(sol.status)
        ok = status.endswith("Solved") and not status.endswith("AlmostSolved")
        return (np.asarray(sol.x[self.u0_index:self.u0_index + 4]) if ok else None), status, dt


class CvxpyPublished:
    """Built once (untimed, like the published Controller.__init__); each step sets
    the Parameters and solves (the first step includes cvxpy's compilation)."""

    name = "cvxpy"

    def __init__(self, sc, N, P, beta, c_level):
        self.args = (sc, N, P, beta, c_level, {})

    def reset(self):
        self.mpc = CvxpyMpc(*self.args)

    def step(self, x):
        t0 = CLOCK()
        u0, status = self.mpc.compute_control(x)
        return u0, status, CLOCK() - t0


class CvxpyRebuild(CvxpyPublished):
    """``_buildMPCProblem()`` + ``computeControl()`` every step, both timed."""

    name = "cvxpy_rebuild"

    def step(self, x):
        t0 = CLOCK()
        self.mpc.build()
        u0, status = self.mpc.compute_control(x)
        return u0, status, CLOCK() - t0



@dataclass
class Record:
    times: list = field(default_factory=list)  # s, pooled over repetitions
    rep_medians: list = field(default_factory=list)  # s, one per repetition
    u0: list = field(default_factory=list)  # first repetition's u_0 (None: not solved)
    statuses: dict = field(default_factory=dict)
    by_repetition: list = field(default_factory=list)  # s, one list of steps per repetition


def _accuracy(u0s, ref_u0s, u_range) -> dict:
    """Max |Δu_0| relative to the input range over the steps both solved, and how
    many steps disagree on solvability."""
    rel, absd, mismatch, compared = 0.0, np.zeros(4), 0, 0
    for u, r in zip(u0s, ref_u0s):
        if (u is None) != (r is None):
            mismatch += 1
            continue
        if u is None:
            continue
        d = np.abs(np.asarray(u) - r)
        absd = np.maximum(absd, d)
        rel = max(rel, float(np.max(d / u_range)))
        compared += 1
    return {
        "max_rel_du": rel,
        "max_abs_du": absd.tolist(),
        "steps_compared": compared,
        "solvability_mismatches": mismatch,
        "accurate": bool(rel <= ACCURACY_TOL and mismatch == 0),
    }


def reference_inputs(sc, states, N, P, beta, c_level) -> tuple[list, dict]:
    """u_0 of a tight-tolerance cvxpy + Clarabel solve for every recorded state.

    Tolerances 1e-10 first; where Clarabel stops short of them ("optimal_inaccurate":
    a few steps where the terminal set has just come within reach, so the problem is
    barely feasible), 1e-9, then Clarabel's defaults (1e-8). Returns the inputs
    (None where infeasible) and how many steps each tolerance served."""
    ladder = [REFERENCE_CLARABEL] + [dict(REFERENCE_CLARABEL, tol_gap_abs=t, tol_gap_rel=t, tol_feas=t)
                                     for t in (1e-9, 1e-8)]
    refs = [CvxpyMpc(sc, N, P, beta, c_level, opts) for opts in ladder]
    out, used = [], {}
    for x in states:
        for ref, opts in zip(refs, ladder):  # noqa: B007  (opts of the tolerance that served is read below)
            u0, status = ref.compute_control(x)
            if status in ("optimal", "infeasible"):
                break
        key = f"{opts['tol_gap_abs']:.0e}:{status}"
        used[key] = used.get(key, 0) + 1
        out.append(u0 if status == "optimal" else (None if status == "infeasible" else u0))
    return out, used



# ----------------------------------------------------------------------------
# The benchmark
# ----------------------------------------------------------------------------

FAST = ("drake_quad", "drake_quad_plan", "osqp_floor", "daqp_floor", "clarabel_floor", "drake_quad_osqp")
GROUP_OF = {**{name: 0 for name in FAST}, "drake_osqp": 1, "cvxpy": 2, "cvxpy_rebuild": 2}


def make_contenders(sc, variant, N, P, c_level, *, with_cvxpy_rebuild=True, with_drake_osqp=True, with_cvxpy=True):
    config = mpc_config(variant, N)
    contenders = [DrakeQuad("drake_quad", sc, config)]
    if variant == "qp":
        contenders += [DrakeQuad("drake_quad_plan", sc, config, read_plan=True), OsqpFloor(sc, config),
                       DaqpFloor(sc, config),
                       DrakeQuad("drake_quad_osqp", sc, mpc_config(variant, N, "osqp"))]
        if with_drake_osqp:
            contenders.append(DrakeQuad("drake_osqp", sc, mpc_config(variant, N, "drake_osqp")))
    else:
        contenders.append(ClarabelFloor(sc, config))
    if with_cvxpy:
        contenders.append(CvxpyPublished(sc, N, P, 1.0, c_level))
    if with_cvxpy and with_cvxpy_rebuild:
        contenders.append(CvxpyRebuild(sc, N, P, 1.0, c_level))
    return contenders


def bench_case(sc: Scenario, variant: str, N: int, steps: int, repeats: int, *, with_cvxpy_rebuild: bool = True,
               with_drake_osqp: bool = True, mix_groups: bool = False, cvxpy_repeats: int | None = None,
               with_cvxpy: bool = True) -> dict:
    from drake_quad.control.terminal import lqr

    config = mpc_config(variant, N)
    _log(f"[bench_mpc] N={N} {variant}: recording the closed loop ({steps} steps)")
    loop = record_closed_loop(sc, config, steps)
    states = loop["states"]
    P = lqr(sc.model).P
    c_level = loop["level"] if variant == "set" else None
    contenders = make_contenders(sc, variant, N, P, c_level, with_cvxpy_rebuild=with_cvxpy_rebuild,
                                 with_drake_osqp=with_drake_osqp, with_cvxpy=with_cvxpy)
    records = {c.name: Record() for c in contenders}
    cvxpy_repeats = repeats if cvxpy_repeats is None else max(1, min(repeats, cvxpy_repeats))
    if mix_groups:
        groups = [contenders]
    else:
        groups = [[c for c in contenders if GROUP_OF[c.name] == g] for g in sorted(set(GROUP_OF.values()))]
        groups = [g for g in groups if g]
    for rep in range(repeats):
        _log(f"[bench_mpc] N={N} {variant}: repetition {rep + 1}/{repeats}")
        active = [c for c in contenders if not c.name.startswith("cvxpy") or rep < cvxpy_repeats]
        rep_times = {c.name: [] for c in active}
        for group in groups:
            group = [c for c in group if c in active]
            if not group:
                continue
            for c in group:
                c.reset()
            gc.collect()
            for t, x in enumerate(states):
                k = t % len(group)
                for c in group[k:] + group[:k]:
                    u0, status, dt = c.step(x)
                    rep_times[c.name].append(dt)
                    rec = records[c.name]
                    rec.statuses[status] = rec.statuses.get(status, 0) + 1
                    if rep == 0:
                        rec.u0.append(u0)
        for name, ts in rep_times.items():
            records[name].times.extend(ts)
            records[name].rep_medians.append(float(np.median(ts)))
            records[name].by_repetition.append(ts)

    _log(f"[bench_mpc] N={N} {variant}: reference solves (cvxpy + Clarabel, tolerances 1e-10)")
    ref_u0, ref_used = reference_inputs(sc, states, N, P, 1.0, c_level)
    out = {"N": N, "variant": variant, "steps": steps, "repeats": repeats, "cvxpy_repeats": cvxpy_repeats,
           "solver": config.resolved_solver,
           "closed_loop": {"final_position_error_m": loop["final_position_error_m"],
                           "fallback_steps": int(np.count_nonzero(loop["fallbacks"])),
                           "reference_infeasible_steps": int(sum(u is None for u in ref_u0)),
                           "terminal_level_c": c_level},
           "reference_solves": ref_used, "contenders": {}}
    for name, rec in records.items():
        entry = timing_stats(rec.times)
        entry["repetition_medians_ms"] = [m * 1e3 for m in rec.rep_medians]
        # Each step's fastest repetition: what the step costs without the machine's other work.
        fastest = 1e3 * np.min(rec.by_repetition, axis=0)
        entry["robust_median_ms"], entry["robust_p95_ms"] = float(np.median(fastest)), float(np.percentile(fastest, 95))
        entry["statuses"] = rec.statuses
        entry.update(_accuracy(rec.u0, ref_u0, sc.u_range))
        out["contenders"][name] = entry
    cs = out["contenders"]
    dq = cs["drake_quad"]["median_ms"]
    out["p95_over_median"] = cs["drake_quad"]["p95_ms"] / dq
    if variant == "qp":
        out["ratio_to_osqp_floor"] = dq / cs["osqp_floor"]["median_ms"]
        out["overhead_over_daqp_floor_us"] = 1e3 * (dq - cs["daqp_floor"]["median_ms"])
        out["robust_overhead_over_daqp_floor_us"] = 1e3 * (cs["drake_quad"]["robust_median_ms"]
                                                           - cs["daqp_floor"]["robust_median_ms"])
        out["ratio_to_floor"] = out["ratio_to_osqp_floor"]
    else:
        out["ratio_to_floor"] = dq / cs["clarabel_floor"]["median_ms"]
    out["speedup_vs"] = {name: cs[name]["median_ms"] / dq for name in cs if name != "drake_quad"}
    return out


def numpy_condense(A, B, c, B_force, P_blocks, R_blocks) -> dict:
    """The condensing of x_{k+1} = A_k x_k + B_k (u_k + δû) + c_k + B_force ŵ written plainly in
    numpy (the reference the library's condensing is measured against): Γ and V = [Φ, S_d, s_c]
    stage by stage, then H = ΓᵀP̄Γ + R̄, F = ΓᵀP̄V and G = VᵀP̄V with P̄Γ and P̄V taken block by block
    (P̄, R̄ block-diagonal) and the rest as dense products."""
    N, n, m = B.shape
    nd = B_force.shape[1] + m
    Gamma, V = np.zeros((N * n, N * m)), np.zeros((N * n, n + nd + 1))
    previous = np.hstack([np.eye(n), np.zeros((n, nd + 1))])
    for k in range(N):
        rows = slice(k * n, (k + 1) * n)
        V[rows] = A[k] @ previous
        V[rows, n:n + nd] += np.hstack([B_force, B[k]])
        V[rows, -1] += c[k]
        if k:
            Gamma[rows, :k * m] = A[k] @ Gamma[(k - 1) * n:k * n, :k * m]
        Gamma[rows, k * m:(k + 1) * m] = B[k]
        previous = V[rows]
    PG = (P_blocks @ Gamma.reshape(N, n, N * m)).reshape(N * n, N * m)
    PV = (P_blocks @ V.reshape(N, n, -1)).reshape(N * n, -1)
    H = Gamma.T @ PG
    for k in range(N):
        H[k * m:(k + 1) * m, k * m:(k + 1) * m] += R_blocks[k]
    return {"Gamma": Gamma, "V": V, "H": H, "F": PG.T @ V, "G": V.T @ PV}


def _perturbed_stage_models(model, N: int, rng):
    A, B = np.asarray(model.A), np.asarray(model.B)
    c = model.x_op - A @ model.x_op - B @ model.u_op
    dA = STAGE_MODEL_PERTURBATION * rng.standard_normal((N, 12, 12)) * np.abs(A - np.eye(12)).max()
    dB = STAGE_MODEL_PERTURBATION * rng.standard_normal((N, 12, 4)) * np.abs(B).max()
    return A + dA * (A != 0), B + dB * (B != 0), np.tile(c, (N, 1))


def bench_time_varying(sc: Scenario, N: int, steps: int, solver: str) -> dict:
    """Per-tick cost when every stage's model changes every tick (prediction_model: along_reference):
    the hover model perturbed by a seeded relative STAGE_MODEL_PERTURBATION, a new draw each tick.

    With DAQP, each tick also times the library's re-condensing of that tick's models
    (``update_models``, again) and ``numpy_condense`` on them, interleaved (order alternating),
    on one BLAS thread for the reference's dense products."""
    from threadpoolctl import threadpool_limits

    from drake_quad.control.mpc import MpcConfig, MpcController
    from drake_quad.model.stage_models import pack_stage_models

    model = sc.model
    ctrl = MpcController(model, MpcConfig(horizon=N, terminal="cost", solver=solver, preview=True,
                                          prediction_model="along_reference"))
    rng = np.random.default_rng(11)
    xs, us = np.tile(sc.x_ref, (N + 1, 1)), np.tile(sc.u_ref, (N + 1, 1))
    x, prev = sc.x0.copy(), None
    times = {"step": [], "model_update": [], "library_condense": [], "numpy_condense": []}
    condensed = getattr(ctrl.problem.backend, "condensed", None)
    if condensed is not None:
        m = model.num_inputs
        R_blocks = np.array([condensed.P_UU[k * m:(k + 1) * m, k * m:(k + 1) * m] for k in range(N)])
    for t in range(steps):
        A, B, c = _perturbed_stage_models(model, N, rng)
        t0 = CLOCK()
        sol = ctrl.solve(x, xs, us, stage_model=pack_stage_models(A, B, c), previous=prev)
        times["step"].append(CLOCK() - t0)
        times["model_update"].append(ctrl.problem.backend.last_update_time)
        if condensed is not None:
            with threadpool_limits(limits=1, user_api="blas"):
                for name in (("library_condense", "numpy_condense") if t % 2 else ("numpy_condense",
                                                                                  "library_condense")):
                    t0 = CLOCK()
                    if name == "numpy_condense":
                        numpy_condense(A, B, c, np.asarray(model.B_force), condensed.P_blocks, R_blocks)
                    else:
                        ctrl.problem.backend.update_models()
                    times[name].append(CLOCK() - t0)
        prev, x = sol, model.step(x, sol.u)
    out = {"N": N, "solver": solver, "steps": steps,
           "final_position_error_m": float(np.linalg.norm(x[:3] - sc.x_ref[:3]))}
    out.update({name: timing_stats(ts) for name, ts in times.items() if ts})
    if condensed is not None:
        out["condense_over_numpy"] = out["library_condense"]["median_ms"] / out["numpy_condense"]["median_ms"]
    return out


def bench_terminal_level(sc: Scenario, exact_calls: int, vertices_calls: int) -> dict:
    from drake_quad.control.terminal import lqr, terminal_level_set

    lq = lqr(sc.model)
    out = {}
    for method, calls in (("exact", exact_calls), ("vertices", vertices_calls)):
        _log(f"[bench_mpc] terminal_level_set method={method}: {calls} calls")
        c = terminal_level_set(sc.model, sc.x_ref, sc.u_ref, method=method, lqr_design=lq)  # warm-up
        times = []
        for _ in range(calls):
            t0 = CLOCK()
            terminal_level_set(sc.model, sc.x_ref, sc.u_ref, method=method, lqr_design=lq)
            times.append(CLOCK() - t0)
        out[method] = {"c": float(c), **timing_stats(times)}
    return out


def cvxpy_dpp(sc: Scenario) -> dict:
    """Whether cvxpy treats the published formulation as DPP (if not, every ``solve``
    re-canonicalizes the whole problem, as if it had been rebuilt)."""
    from drake_quad.control.terminal import lqr

    prob = CvxpyMpc(sc, 3, lqr(sc.model).P, 1.0, None, {}).problem
    out = {"dcp_rules": bool(prob.is_dpp("dcp"))}
    try:  # cvxpy >= 1.8: the rules it applies for solvers with a quadratic objective (Clarabel, OSQP, Gurobi)
        out["qp_solver_rules"] = bool(prob.is_dpp("dcp", quad_form_dpp="qp"))
    except TypeError:
        out["qp_solver_rules"] = None
    return out


def _targets(results: list, levels: dict, time_varying: list) -> dict:
    out = {}
    for r in time_varying:
        if "condense_over_numpy" in r:
            ratio = r["condense_over_numpy"]
            out[f"along_N{r['N']}_condense_over_numpy"] = {"value": ratio, "target": "<= 1", "met": ratio <= 1.0}
    for r in results:
        N = r["N"]
        if r["variant"] == "qp":
            ratio = r["ratio_to_osqp_floor"]
            out[f"qp_N{N}_step_over_osqp_floor"] = {"value": ratio, "target": f"<= {TARGET_RATIO}",
                                                    "met": ratio <= TARGET_RATIO,
                                                    "stretch_met": ratio <= STRETCH_RATIO}
            over = r["overhead_over_daqp_floor_us"]
            out[f"qp_N{N}_overhead_over_daqp_floor_us"] = {"value": over, "target": f"<= {TARGET_OVERHEAD_US}",
                                                           "met": over <= TARGET_OVERHEAD_US}
            p = r["p95_over_median"]
            out[f"qp_N{N}_p95_over_median"] = {"value": p, "target": f"<= {TARGET_P95_OVER_MEDIAN}",
                                               "met": p <= TARGET_P95_OVER_MEDIAN}
            if N == 20 and "cvxpy" in r["speedup_vs"]:
                s = r["speedup_vs"]["cvxpy"]
                out["qp_N20_speedup_vs_cvxpy"] = {"value": s, "target": ">= 100", "met": s >= 100}
        elif N == 5:
            med = r["contenders"]["drake_quad"]["median_ms"]
            out["set_N5_median_ms"] = {"value": med, "target": "< 1", "met": med < 1.0}
    if "exact" in levels:
        med = levels["exact"]["median_ms"]
        out["exact_level_median_ms"] = {"value": med, "target": "< 1", "met": med < 1.0}
    return out


def run_benchmark(horizons=DEFAULT_HORIZONS, steps: int = DEFAULT_STEPS, repeats: int = DEFAULT_REPEATS,
                  variants=VARIANTS, level_calls: int = 1000, vertices_calls: int = 10,
                  with_cvxpy_rebuild: bool = True, with_drake_osqp: bool = True, mix_groups: bool = False,
                  cvxpy_repeats: int | None = 1, time_varying_steps: int | None = None, with_cvxpy: bool = True,
                  clock: str = "cpu") -> dict:
    """Run the whole benchmark; returns the JSON-able result (see the module docstring)."""
    for v_ in variants:
        if v_ not in VARIANTS:
            raise ValueError(f"variants: must be among {VARIANTS}; got {v_!r}")
    if steps < 1 or repeats < 1:
        raise ValueError("steps and repeats: must be >= 1")
    set_clock(clock)
    sc = make_scenario()
    started = time.time()
    results = []
    with warnings.catch_warnings():
        # cvxpy warns on every compile that the published formulation is not DPP
        # (see cvxpy_dpp below) and on "optimal_inaccurate" reference solves.
        warnings.simplefilter("ignore", UserWarning)
        for N in horizons:
            for variant in variants:
                results.append(bench_case(sc, variant, int(N), steps, repeats, with_cvxpy_rebuild=with_cvxpy_rebuild,
                                          with_drake_osqp=with_drake_osqp, mix_groups=mix_groups,
                                          cvxpy_repeats=cvxpy_repeats, with_cvxpy=with_cvxpy))
        dpp = cvxpy_dpp(sc)
    tv_steps = time_varying_steps or steps
    time_varying = []
    for N in horizons:
        for solver in ("daqp", "osqp"):
            _log(f"[bench_mpc] N={N} time-varying stage models, {solver}: {tv_steps} steps")
            time_varying.append(bench_time_varying(sc, int(N), tv_steps, solver))
    levels = bench_terminal_level(sc, level_calls, vertices_calls)
    return {
        "benchmark": "bench_mpc",
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
        "wall_time_s": time.time() - started,
        "machine": machine_info(),
        "settings": {
            "horizons": [int(N) for N in horizons], "variants": list(variants), "steps": steps, "repeats": repeats,
            "clock": {"cpu": "CPU time of the thread (time.thread_time)", "wall": "time.perf_counter"}[clock],
            "with_cvxpy": with_cvxpy,
            "cvxpy_repeats": repeats if cvxpy_repeats is None else max(1, min(repeats, cvxpy_repeats)),
            "osqp_floor": {"eps_abs": FLOOR_OSQP_EPS, "eps_rel": FLOOR_OSQP_EPS, "polishing": False,
                           "warm_starting": True},
            "cvxpy_solver": "CLARABEL (default tolerances; the published code used GUROBI, absent here)",
            "cvxpy_dpp": dpp,
            "groups": "all contenders interleaved" if mix_groups else
                      "interleaved in groups run one after the other in each repetition: [drake_quad, the floors, "
                      "drake_quad_osqp], [drake_osqp], [cvxpy, cvxpy_rebuild]",
            "reference": {"solver": "cvxpy + CLARABEL", **REFERENCE_CLARABEL},
            "accuracy_tol_rel_input_range": ACCURACY_TOL,
            "stage_model_perturbation": STAGE_MODEL_PERTURBATION,
            "scenario": {"plant": "linear model.step", "x0": sc.x0.tolist(), "x_ref": sc.x_ref.tolist(),
                         "u_ref": sc.u_ref.tolist(), "u_range": sc.u_range.tolist()},
        },
        "results": results,
        "time_varying": time_varying,
        "terminal_level": levels,
        "targets": _targets(results, levels, time_varying),
    }


# ----------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------


def format_table(report: dict) -> str:
    us = lambda e: f"{1e3 * e['median_ms']:7.1f} {1e3 * e['p95_ms']:7.1f}"  # noqa: E731
    head = (f"{'N':>3} {'var':<3} | {'drake_quad µs':>15} | {'daqp_floor':>15} | {'osqp_floor':>15} | "
            f"{'step/osqp':>9} {'over µs':>8} {'p95/med':>7} | {'dq_osqp µs':>10} {'drake_osqp':>10} "
            f"{'cvxpy':>9} | max|Δu|/range")
    clock = report["settings"].get("clock", "")
    lines = [f"median and p95 per step (µs; {clock})", head, "-" * len(head)]
    for r in report["results"]:
        c = r["contenders"]
        med = lambda n, c=c: f"{1e3 * c[n]['median_ms']:10.0f}" if n in c else f"{'-':>10}"  # noqa: E731
        acc = " ".join(f"{n}={c[n]['max_rel_du']:.0e}" + ("" if c[n]["accurate"] else "!") for n in c)
        if r["variant"] == "qp":
            lines.append(f"{r['N']:>3} {'qp':<3} | {us(c['drake_quad'])} | {us(c['daqp_floor'])} | "
                         f"{us(c['osqp_floor'])} | {r['ratio_to_osqp_floor']:9.3f} "
                         f"{r['overhead_over_daqp_floor_us']:8.1f} {r['p95_over_median']:7.2f} | "
                         f"{med('drake_quad_osqp')} {med('drake_osqp')} {med('cvxpy'):>9} | {acc}")
        else:
            lines.append(f"{r['N']:>3} {'set':<3} | {us(c['drake_quad'])} | {'clarabel_floor':>15} "
                         f"{us(c['clarabel_floor'])} | ratio {r['ratio_to_floor']:5.2f} "
                         f"{'':>8} {r['p95_over_median']:7.2f} | {'':>10} {'':>10} {med('cvxpy'):>9} | {acc}")
    lines.append("")
    lines.append("qp: terminal=cost (DAQP on the condensed QP); set: terminal=cost+set (Clarabel through Drake).")
    lines.append("step/osqp = drake_quad median / bare OSQP median; over = drake_quad median − bare DAQP median; "
                 "'!' = misses the 1e-4 accuracy or disagrees on feasibility.")
    for r in report["results"]:
        if r["variant"] == "qp":
            c = r["contenders"]
            dq, plan = c["drake_quad"], c["drake_quad_plan"]
            lines.append(f"N={r['N']} qp: with the plan read {1e3 * plan['median_ms']:.1f} µs (p95 "
                         f"{1e3 * plan['p95_ms']:.1f}); each step's fastest repetition: drake_quad "
                         f"{1e3 * dq['robust_median_ms']:.1f} (p95 {1e3 * dq['robust_p95_ms']:.1f}), "
                         f"daqp_floor {1e3 * c['daqp_floor']['robust_median_ms']:.1f} µs: over "
                         f"{r['robust_overhead_over_daqp_floor_us']:.1f} µs")
    for r in report["results"]:
        cl = r["closed_loop"]
        if cl["fallback_steps"] or cl["reference_infeasible_steps"]:
            lines.append(f"N={r['N']} {r['variant']}: {cl['fallback_steps']} drake_quad steps infeasible "
                         f"(fallback); reference infeasible on {cl['reference_infeasible_steps']}.")
    if report.get("time_varying"):
        lines += ["", "stage models changing every tick (along_reference): median per tick, µs",
                  f"{'N':>3} {'solver':<6} | {'whole step':>10} {'model update':>12} | {'re-condense':>11} "
                  f"{'numpy':>8} {'ratio':>6}"]
        for r in report["time_varying"]:
            line = (f"{r['N']:>3} {r['solver']:<6} | {1e3 * r['step']['median_ms']:10.0f} "
                    f"{1e3 * r['model_update']['median_ms']:12.0f} |")
            if "condense_over_numpy" in r:
                line += (f" {1e3 * r['library_condense']['median_ms']:11.0f} "
                         f"{1e3 * r['numpy_condense']['median_ms']:8.0f} {r['condense_over_numpy']:6.2f}")
            lines.append(line)
        lines.append("re-condense: the library's update_models; numpy: numpy_condense on the same models "
                     "(model update: wall time)")
    lines.append("")
    for method, e in report["terminal_level"].items():
        lines.append(f"terminal_level_set {method:<8}: c = {e['c']:.6g}, median {e['median_ms']:.4f} ms, "
                     f"p95 {e['p95_ms']:.4f} ms ({e['samples']} calls)")
    lines.append("")
    for key, t in report["targets"].items():
        stretch = "" if "stretch_met" not in t else f", stretch {'met' if t['stretch_met'] else 'not met'}"
        lines.append(f"target {key}: {t['value']:.3g} (want {t['target']}) -> "
                     f"{'met' if t['met'] else 'NOT met'}{stretch}")
    m = report["machine"]
    lines.append("")
    lines.append(f"machine: {m['cpu']} x{m['cores']}, {m['platform']}, python {m['python']}, "
                 f"drake {m['drake']}, daqp {m['daqp']}, osqp {m['osqp']}, clarabel {m['clarabel']}, "
                 f"cvxpy {m['cvxpy']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    from drake_quad_experiments.common import benchmark_parser, run_benchmark_into
    ap = benchmark_parser(__doc__, default_out=DEFAULT_OUT, smoke="tiny run: N=5, 20 steps, 1 repetition")
    ap.add_argument("--steps", type=int, default=None, help=f"closed-loop steps per case (default {DEFAULT_STEPS})")
    ap.add_argument("--horizons", type=int, nargs="+", default=None, help="horizons N (default 5 10 20 40)")
    ap.add_argument("--repeats", type=int, default=None, help=f"repetitions, pooled (default {DEFAULT_REPEATS})")
    ap.add_argument("--cvxpy-repeats", type=int, default=1,
                    help="repetitions in which the (slow) cvxpy contenders take part (default 1)")
    ap.add_argument("--mix-groups", action="store_true",
                    help="interleave the cvxpy contenders with the fast ones (shows their cache pollution)")
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=None, help="qp and/or set (default both)")
    ap.add_argument("--no-cvxpy", action="store_true", help="leave out the cvxpy contenders (the reference stays)")
    ap.add_argument("--clock", choices=tuple(CLOCKS), default="cpu", help="cpu (default) or wall")
    args = ap.parse_args(argv)
    if args.smoke:
        kw = dict(horizons=args.horizons or (5,), steps=args.steps or 20, repeats=args.repeats or 1,
                  level_calls=20, vertices_calls=1)
    else:
        kw = dict(horizons=args.horizons or DEFAULT_HORIZONS, steps=args.steps or DEFAULT_STEPS,
                  repeats=args.repeats or DEFAULT_REPEATS)

    def run() -> dict:
        report = run_benchmark(mix_groups=args.mix_groups, cvxpy_repeats=args.cvxpy_repeats,
                               variants=tuple(args.variants or VARIANTS), with_cvxpy=not args.no_cvxpy,
                               clock=args.clock, **kw)
        report["settings"]["smoke"] = bool(args.smoke)
        return report
    return run_benchmark_into(args.out, "bench_mpc", run, format_table)


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of one MPC step (issue 3): drake_quad against the floor, cvxpy and Drake's OSQP.

Scenario: the linear model (``model.step(x, u)``) is the plant; the quadrotor starts
in hover at the origin and flies to x_ref = [1, 1, 1, 0, …], u_ref = u_op.

For every horizon N and two variants

* ``qp``:  terminal="cost", β = 1, solver="osqp" (drake_quad's persistent OSQP workspace);
* ``set``: terminal="cost+set", solver="clarabel" (Lorentz-cone terminal set through Drake),

drake_quad's closed loop is run once to record the sequence of measured states
x_0 … x_{T−1}; that sequence is then replayed to every contender so that all of them
solve identical problems. Contenders (all set up before the clock starts):

* ``drake_quad``: ``MpcController.solve`` — the whole step, as the diagram calls it;
* ``floor``: the same QP in a bare ``osqp`` workspace set up once from
  ``MpcProblem``'s matrices (``_P2``, ``_A_eq``, the bounds) with the same settings,
  warm-started; only ``update`` + ``solve`` are timed (for ``set``: a bare Clarabel
  solver set up once, with the same cones, timing ``update`` + ``solve``);
* ``cvxpy``: the problem written as the paper's published code writes it
  (andrejcarlo/mpc_drone, ``src/mpc.py``: Variables x (12×(N+1)) and u (4×N),
  a loop over k of ``quad_form`` costs and dynamics/bound constraints, Parameters
  x_init, x_ref, u_ref, ``Vf <= c`` for the set), built once, and each step sets
  the Parameters and calls ``problem.solve`` (build excluded, as in that code);
* ``cvxpy_rebuild``: the same, but ``_buildMPCProblem`` is run inside every step
  (what that code does whenever ``c_level``/``beta`` is reassigned, e.g. every step
  of its disturbance run with a terminal set): build + solve timed;
* ``drake_osqp`` (``qp`` only): ``MpcConfig(solver="drake_osqp")``, Drake's
  OsqpSolver through MathematicalProgram (re-runs OSQP's setup on every Solve).

Gurobi (the published code's solver) is absent; cvxpy uses Clarabel (free,
interior point) with its default tolerances.

Timing: in each repetition every contender gets a fresh workspace (set up off the
clock) and replays the recorded states. Contenders are interleaved step by step
(step t of each, in an order rotated with t) within groups run one after the other:
[drake_quad, floor], [drake_osqp], [cvxpy, cvxpy_rebuild]. Mixing the heavy
contenders into the first group evicts the caches the sub-millisecond steps rely on
and inflates drake_quad's (Python-heavy) step more than the floor's; ``--mix-groups``
shows it. Repetitions are pooled; median, p95 and max are over all pooled steps.
The cvxpy contenders, 100× slower, take part in the first ``--cvxpy-repeats``
repetitions only (default 1, i.e. ``--steps`` samples each).

Accuracy: every contender's first input u_0 is compared with an independent
high-accuracy reference (cvxpy + Clarabel with tolerances 1e-10) solving the
same problem; the deviation is per component, relative to the input range
u_upper − u_lower; it must stay below 1e-4. Steps where the problem is infeasible
(the terminal set out of reach at small N) are compared by status only.

Also timed: ``terminal_level_set`` (exact closed form, with a precomputed LQR via
``lqr_design=``) and the paper's Algorithm 2 (``method="vertices"``), per call.

Run:  python experiments/bench_mpc.py [--steps 200] [--horizons 5 10 20 40] [--repeats 3]
                                        [--cvxpy-repeats 1] [--osqp-eps 1e-6] [--mix-groups]
                                        [--smoke] [--out FILE]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

DEFAULT_HORIZONS = (5, 10, 20, 40)
DEFAULT_STEPS = 200
DEFAULT_REPEATS = 3
DEFAULT_OUT = os.path.join("bench_results", "bench_mpc.json")
ACCURACY_TOL = 1e-4  # max |Δu_0| per component, relative to u_upper − u_lower
# OSQP tolerances for drake_quad's workspace and for the floor (the same for both).
# MpcConfig's defaults (1e-6) meet ACCURACY_TOL on this scenario (see the JSON's
# accuracy numbers); the flag --osqp-eps changes both at once.
DEFAULT_OSQP_EPS = 1e-6
REFERENCE_CLARABEL = dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, tol_ktratio=1e-8, max_iter=400)
VARIANTS = ("qp", "set")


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
    from drake_quad.linear_model import hover_linear_model  # noqa: PLC0415

    model = hover_linear_model()
    x_ref = np.array(model.x_op, float)
    x_ref[:3] += 1.0
    return Scenario(model=model, x0=np.array(model.x_op, float), x_ref=x_ref, u_ref=np.array(model.u_op, float))


def mpc_config(variant: str, N: int, osqp_eps: float):
    from drake_quad.mpc import MpcConfig  # noqa: PLC0415

    if variant == "qp":
        return MpcConfig(horizon=N, terminal="cost", beta=1.0, solver="osqp", eps_abs=osqp_eps, eps_rel=osqp_eps)
    return MpcConfig(horizon=N, terminal="cost+set", beta=1.0, solver="clarabel")


def record_closed_loop(sc: Scenario, config, steps: int) -> dict:
    """drake_quad's closed loop on the linear plant: the states it measured, its inputs."""
    from drake_quad.mpc import MpcController  # noqa: PLC0415

    ctrl = MpcController(sc.model, config)
    x, prev = sc.x0.copy(), None
    states, inputs, fallbacks = [], [], []
    for _ in range(steps):
        states.append(x.copy())
        sol = ctrl.solve(x, sc.x_ref, sc.u_ref, previous=prev)
        inputs.append(sol.u)
        fallbacks.append(int(sol.fallback))
        prev = sol
        x = sc.model.step(x, sol.u)
    return {
        "states": np.array(states),
        "inputs": np.array(inputs),
        "fallbacks": np.array(fallbacks),
        "final_position_error_m": float(np.linalg.norm(x[:3] - sc.x_ref[:3])),
        "level": float(ctrl.problem.terminal_level(sc.x_ref, sc.u_ref)) if config.has_terminal_set else None,
    }


# ----------------------------------------------------------------------------
# The published code's formulation in cvxpy
# ----------------------------------------------------------------------------


class CvxpyMpc:
    """eq. (6) written as andrejcarlo/mpc_drone's ``src/mpc.py`` writes it
    (``_buildMPCProblem``/``computeControl``), in deviations from hover, on this
    project's model and conventions (state bounds on x_1 … x_N, the box 𝕌 on u_k)."""

    def __init__(self, sc: Scenario, N: int, P: np.ndarray, beta: float, c_level, solver_opts: dict):
        import cvxpy as cp  # noqa: PLC0415

        self.cp, self.sc, self.N = cp, sc, N
        self.A, self.B = np.asarray(sc.model.A), np.asarray(sc.model.B)
        self.Q, self.R, self.P, self.beta, self.c_level = 0.1 * np.eye(12), 0.01 * np.eye(4), P, beta, c_level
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
    def __init__(self, name, sc, config):
        self.name, self.sc, self.config = name, sc, config

    def reset(self):
        from drake_quad.mpc import MpcController  # noqa: PLC0415

        self.ctrl, self.prev = MpcController(self.sc.model, self.config), None

    def step(self, x):
        sc = self.sc
        t0 = time.perf_counter()
        sol = self.ctrl.solve(x, sc.x_ref, sc.u_ref, previous=self.prev)
        dt = time.perf_counter() - t0
        self.prev = sol
        ok = int(sol.fallback) == 0
        return (sol.u if ok else None), sol.status.name.lower(), dt



def _variable_bounds(model, N: int):
    """Bounds of z = [δu_0 … δu_{N−1}, δx_1 … δx_N] (±inf where unbounded), as MpcProblem sets them."""
    nz = (model.num_states + model.num_inputs) * N
    lb, ub = np.full(nz, -np.inf), np.full(nz, np.inf)
    nu = model.num_inputs * N
    lb[:nu], ub[:nu] = np.tile(model.du_lower, N), np.tile(model.du_upper, N)
    lb[nu:], ub[nu:] = np.tile(model.x_lower - model.x_op, N), np.tile(model.x_upper - model.x_op, N)
    return lb, ub

class OsqpFloor:
    """A bare OSQP workspace on MpcProblem's own matrices, set up once, warm-started."""

    name = "floor"

    def __init__(self, sc, config):
        from drake_quad.mpc import MpcProblem  # noqa: PLC0415

        self.sc, self.config = sc, config
        pb = MpcProblem(sc.model, config)
        m, N, n, nu = sc.model, config.horizon, 12, 4
        nz = (n + nu) * N
        lb, ub = _variable_bounds(sc.model, N)
        finite = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        self.P2 = pb._P2
        self.A_all = sp.vstack([pb._A_eq, sp.eye(nz, format="csr")[finite]]).tocsc()
        self.l0 = np.concatenate([np.zeros(n * N), lb[finite]])
        self.u0 = np.concatenate([np.zeros(n * N), ub[finite]])
        # q for the constant target: the cost is (z − z_ref)ᵀH(z − z_ref) + const.
        z_ref = np.concatenate([np.tile(sc.u_ref - m.u_op, N), np.tile(sc.x_ref - m.x_op, N)])
        self.q = -(self.P2 @ z_ref)
        self.A = np.asarray(m.A)
        self.n = n

    def reset(self):
        import osqp  # noqa: PLC0415

        c = self.config
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.triu(self.P2, format="csc"), self.q, self.A_all, self.l0, self.u0,
            eps_abs=c.eps_abs, eps_rel=c.eps_rel, max_iter=c.max_iterations,
            polishing=False, warm_starting=True, verbose=False,
        )
        self.l, self.u = self.l0.copy(), self.u0.copy()
        self.solved = osqp.SolverStatus.OSQP_SOLVED

    def step(self, x):
        b = self.A @ (np.asarray(x) - self.sc.model.x_op)
        self.l[: self.n] = b
        self.u[: self.n] = b
        t0 = time.perf_counter()
        self.solver.update(l=self.l, u=self.u)
        res = self.solver.solve(raise_error=False)
        dt = time.perf_counter() - t0
        ok = res.info.status_val == self.solved
        return (res.x[:4] + self.sc.model.u_op if ok else None), res.info.status, dt


class ClarabelFloor:
    """The terminal-set problem in a bare Clarabel solver set up once (same cones as
    drake_quad's program: equalities, the box rows, the Lorentz cone); per step only
    b changes (Clarabel, an interior-point method, does not warm-start)."""

    name = "floor"

    def __init__(self, sc, config, level: float):
        from drake_quad.mpc import MpcProblem  # noqa: PLC0415

        self.sc, self.config = sc, config
        pb = MpcProblem(sc.model, config)
        m, N, n, nu = sc.model, config.horizon, 12, 4
        nz = (n + nu) * N
        lb, ub = _variable_bounds(sc.model, N)
        fu, fl = np.flatnonzero(np.isfinite(ub)), np.flatnonzero(np.isfinite(lb))
        eye = sp.eye(nz, format="csr")
        LT = pb.lqr.P_cholesky.T  # ‖Lᵀ(x_N − x_ref)‖ ≤ √c
        cone_A = sp.hstack([sp.csr_matrix((n + 1, nz - n)), sp.vstack([sp.csr_matrix((1, n)), -sp.csr_matrix(LT)])])
        dx_ref = sc.x_ref - m.x_op
        self.A_all = sp.vstack([pb._A_eq, eye[fu], -eye[fl], cone_A]).tocsc()
        self.b0 = np.concatenate([np.zeros(n * N), ub[fu], -lb[fl], [np.sqrt(level)], -LT @ dx_ref])
        self.n_eq, self.n_ineq, self.n_cone = n * N, len(fu) + len(fl), n + 1
        z_ref = np.concatenate([np.tile(sc.u_ref - m.u_op, N), np.tile(dx_ref, N)])
        self.P2 = pb._P2
        self.q = -(self.P2 @ z_ref)
        self.A = np.asarray(m.A)
        self.n = n

    def reset(self):
        import clarabel  # noqa: PLC0415

        self.clarabel = clarabel
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        cones = [clarabel.ZeroConeT(self.n_eq), clarabel.NonnegativeConeT(self.n_ineq),
                 clarabel.SecondOrderConeT(self.n_cone)]
        self.solver = clarabel.DefaultSolver(sp.triu(self.P2, format="csc"), self.q, self.A_all, self.b0,
                                             cones, settings)
        if not self.solver.is_data_update_allowed():
            raise RuntimeError("ClarabelFloor: Clarabel does not allow data updates for this problem")
        self.b = self.b0.copy()

    def step(self, x):
        self.b[: self.n] = self.A @ (np.asarray(x) - self.sc.model.x_op)
        t0 = time.perf_counter()
        self.solver.update(b=self.b)
        sol = self.solver.solve()
        dt = time.perf_counter() - t0
        status = str(sol.status)
        ok = status.endswith("Solved") and not status.endswith("AlmostSolved")
        return (np.asarray(sol.x[:4]) + self.sc.model.u_op if ok else None), status, dt


class CvxpyPublished:
    """Built once (untimed, like the published Controller.__init__); each step sets
    the Parameters and solves (the first step includes cvxpy's compilation)."""

    name = "cvxpy"

    def __init__(self, sc, N, P, beta, c_level):
        self.args = (sc, N, P, beta, c_level, {})

    def reset(self):
        self.mpc = CvxpyMpc(*self.args)

    def step(self, x):
        t0 = time.perf_counter()
        u0, status = self.mpc.compute_control(x)
        return u0, status, time.perf_counter() - t0


class CvxpyRebuild(CvxpyPublished):
    """``_buildMPCProblem()`` + ``computeControl()`` every step, both timed."""

    name = "cvxpy_rebuild"

    def step(self, x):
        t0 = time.perf_counter()
        self.mpc.build()
        u0, status = self.mpc.compute_control(x)
        return u0, status, time.perf_counter() - t0


# ----------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------


@dataclass
class Record:
    times: list = field(default_factory=list)  # s, pooled over repetitions
    rep_medians: list = field(default_factory=list)  # s, one per repetition
    u0: list = field(default_factory=list)  # first repetition's u_0 (None: not solved)
    statuses: dict = field(default_factory=dict)


def _stats_ms(times) -> dict:
    t = np.asarray(times) * 1e3
    return {
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "max_ms": float(np.max(t)),
        "mean_ms": float(np.mean(t)),
        "min_ms": float(np.min(t)),
        "samples": int(t.size),
    }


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


def bench_case(sc: Scenario, variant: str, N: int, steps: int, repeats: int, osqp_eps: float,
               with_cvxpy_rebuild: bool = True, with_drake_osqp: bool = True, mix_groups: bool = False,
               cvxpy_repeats: int | None = None) -> dict:
    from drake_quad.mpc import MpcConfig  # noqa: PLC0415

    config = mpc_config(variant, N, osqp_eps)
    _log(f"[bench_mpc] N={N} {variant}: recording the closed loop ({steps} steps)")
    loop = record_closed_loop(sc, config, steps)
    states = loop["states"]
    from drake_quad.terminal import lqr  # noqa: PLC0415

    P = lqr(sc.model).P
    c_level = loop["level"] if variant == "set" else None

    contenders = [DrakeQuad("drake_quad", sc, config)]
    if variant == "qp":
        contenders.append(OsqpFloor(sc, config))
    else:
        contenders.append(ClarabelFloor(sc, config, c_level))
    contenders.append(CvxpyPublished(sc, N, P, 1.0, c_level))
    if with_cvxpy_rebuild:
        contenders.append(CvxpyRebuild(sc, N, P, 1.0, c_level))
    if variant == "qp" and with_drake_osqp:
        dcfg = MpcConfig(horizon=N, terminal="cost", beta=1.0, solver="drake_osqp", eps_abs=osqp_eps, eps_rel=osqp_eps)
        contenders.append(DrakeQuad("drake_osqp", sc, dcfg))
    records = {c.name: Record() for c in contenders}
    cvxpy_repeats = repeats if cvxpy_repeats is None else max(1, min(repeats, cvxpy_repeats))

    # Interleaved groups, one after the other in each repetition, same process, same
    # states: drake_quad with its floor (the ratio that matters), then Drake's OSQP,
    # then the cvxpy ones. Mixing them in one group lets the heavy contenders (object
    # churn, large code paths) evict the caches that the sub-millisecond steps of the
    # others rely on; --mix-groups measures that effect.
    group_of = {"drake_quad": 0, "floor": 0, "drake_osqp": 1, "cvxpy": 2, "cvxpy_rebuild": 2}
    if mix_groups:
        groups = [contenders]
    else:
        groups = [[c for c in contenders if group_of[c.name] == g] for g in sorted(set(group_of.values()))]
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

    _log(f"[bench_mpc] N={N} {variant}: reference solves (cvxpy + Clarabel, tolerances 1e-10)")
    ref_u0, ref_used = reference_inputs(sc, states, N, P, 1.0, c_level)

    out = {"N": N, "variant": variant, "steps": steps, "repeats": repeats, "cvxpy_repeats": cvxpy_repeats,
           "closed_loop": {"final_position_error_m": loop["final_position_error_m"],
                           "fallback_steps": int(np.count_nonzero(loop["fallbacks"])),
                           "reference_infeasible_steps": int(sum(u is None for u in ref_u0)),
                           "terminal_level_c": c_level},
           "reference_solves": ref_used,
           "contenders": {}}
    for name, rec in records.items():
        entry = _stats_ms(rec.times)
        entry["repetition_medians_ms"] = [m * 1e3 for m in rec.rep_medians]
        entry["statuses"] = rec.statuses
        entry.update(_accuracy(rec.u0, ref_u0, sc.u_range))
        out["contenders"][name] = entry
    cs = out["contenders"]
    dq, fl = cs["drake_quad"]["median_ms"], cs["floor"]["median_ms"]
    out["ratio_to_floor"] = dq / fl
    out["speedup_vs"] = {name: cs[name]["median_ms"] / dq for name in cs if name not in ("drake_quad", "floor")}
    return out


def bench_terminal_level(sc: Scenario, exact_calls: int, vertices_calls: int) -> dict:
    from drake_quad.terminal import lqr, terminal_level_set  # noqa: PLC0415

    lq = lqr(sc.model)
    out = {}
    for method, calls in (("exact", exact_calls), ("vertices", vertices_calls)):
        _log(f"[bench_mpc] terminal_level_set method={method}: {calls} calls")
        c = terminal_level_set(sc.model, sc.x_ref, sc.u_ref, method=method, lqr_design=lq)  # warm-up
        times = []
        for _ in range(calls):
            t0 = time.perf_counter()
            terminal_level_set(sc.model, sc.x_ref, sc.u_ref, method=method, lqr_design=lq)
            times.append(time.perf_counter() - t0)
        out[method] = {"c": float(c), **_stats_ms(times)}
    return out


def cvxpy_dpp(sc: Scenario) -> dict:
    """Whether cvxpy treats the published formulation as DPP (if not, every ``solve``
    re-canonicalizes the whole problem, as if it had been rebuilt)."""
    from drake_quad.terminal import lqr  # noqa: PLC0415

    prob = CvxpyMpc(sc, 3, lqr(sc.model).P, 1.0, None, {}).problem
    out = {"dcp_rules": bool(prob.is_dpp("dcp"))}
    try:  # cvxpy >= 1.8: the rules it applies for solvers with a quadratic objective (Clarabel, OSQP, Gurobi)
        out["qp_solver_rules"] = bool(prob.is_dpp("dcp", quad_form_dpp="qp"))
    except TypeError:
        out["qp_solver_rules"] = None
    return out


def machine_info() -> dict:
    import importlib.metadata as md  # noqa: PLC0415

    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass

    def version(dist):
        try:
            return md.version(dist)
        except md.PackageNotFoundError:
            return None

    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_model": cpu,
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "drake": version("drake"),
        "osqp": version("osqp"),
        "clarabel": version("clarabel"),
        "cvxpy": version("cvxpy"),
        "numpy": version("numpy"),
        "scipy": version("scipy"),
    }


def _targets(results: list, levels: dict) -> dict:
    def find(variant, N):
        return next((r for r in results if r["variant"] == variant and r["N"] == N), None)

    out = {}
    r = find("qp", 20)
    if r:
        ratio = r["ratio_to_floor"]
        out["qp_N20_median_over_floor"] = {"value": ratio, "target": "<= 1.5", "met": ratio <= 1.5}
        sp_ = r["speedup_vs"].get("cvxpy")
        out["qp_N20_speedup_vs_cvxpy"] = {"value": sp_, "target": ">= 100", "met": sp_ >= 100}
        if "cvxpy_rebuild" in r["speedup_vs"]:
            sr = r["speedup_vs"]["cvxpy_rebuild"]
            out["qp_N20_speedup_vs_cvxpy_rebuild"] = {"value": sr, "target": ">= 100", "met": sr >= 100}
    r = find("set", 5)
    if r:
        med = r["contenders"]["drake_quad"]["median_ms"]
        out["set_N5_median_ms"] = {"value": med, "target": "< 1", "met": med < 1.0}
    if "exact" in levels:
        med = levels["exact"]["median_ms"]
        out["exact_level_median_ms"] = {"value": med, "target": "< 1", "met": med < 1.0}
    return out


def run_benchmark(horizons=DEFAULT_HORIZONS, steps: int = DEFAULT_STEPS, repeats: int = DEFAULT_REPEATS,
                  variants=VARIANTS, osqp_eps: float = DEFAULT_OSQP_EPS, level_calls: int = 1000,
                  vertices_calls: int = 10, with_cvxpy_rebuild: bool = True, with_drake_osqp: bool = True,
                  mix_groups: bool = False, cvxpy_repeats: int | None = 1) -> dict:
    """Run the whole benchmark; returns the JSON-able result (see the module docstring)."""
    for v_ in variants:
        if v_ not in VARIANTS:
            raise ValueError(f"variants: must be among {VARIANTS}; got {v_!r}")
    if steps < 1 or repeats < 1:
        raise ValueError("steps and repeats: must be >= 1")
    sc = make_scenario()
    started = time.time()
    results = []
    with warnings.catch_warnings():
        # cvxpy warns on every compile that the published formulation is not DPP
        # (see cvxpy_dpp below) and on "optimal_inaccurate" reference solves.
        warnings.simplefilter("ignore", UserWarning)
        for N in horizons:
            for variant in variants:
                results.append(bench_case(sc, variant, int(N), steps, repeats, osqp_eps,
                                          with_cvxpy_rebuild=with_cvxpy_rebuild, with_drake_osqp=with_drake_osqp,
                                          mix_groups=mix_groups, cvxpy_repeats=cvxpy_repeats))
        dpp = cvxpy_dpp(sc)
    levels = bench_terminal_level(sc, level_calls, vertices_calls)
    return {
        "benchmark": "bench_mpc",
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
        "wall_time_s": time.time() - started,
        "machine": machine_info(),
        "settings": {
            "horizons": [int(N) for N in horizons],
            "variants": list(variants),
            "steps": steps,
            "repeats": repeats,
            "cvxpy_repeats": repeats if cvxpy_repeats is None else max(1, min(repeats, cvxpy_repeats)),
            "osqp": {"eps_abs": osqp_eps, "eps_rel": osqp_eps, "polishing": False, "warm_starting": True},
            "cvxpy_solver": "CLARABEL (default tolerances; the published code used GUROBI, absent here)",
            "cvxpy_dpp": dpp,
            "groups": "all contenders interleaved" if mix_groups else
                      "interleaved in groups run one after the other in each repetition: [drake_quad, floor], "
                      "[drake_osqp], [cvxpy, cvxpy_rebuild]",
            "reference": {"solver": "cvxpy + CLARABEL", **REFERENCE_CLARABEL},
            "accuracy_tol_rel_input_range": ACCURACY_TOL,
            "scenario": {"plant": "linear model.step", "x0": sc.x0.tolist(), "x_ref": sc.x_ref.tolist(),
                         "u_ref": sc.u_ref.tolist(), "u_range": sc.u_range.tolist()},
        },
        "results": results,
        "terminal_level": levels,
        "targets": _targets(results, levels),
    }


# ----------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------


def format_table(report: dict) -> str:
    names = ["drake_quad", "floor", "cvxpy", "cvxpy_rebuild", "drake_osqp"]
    head = (f"{'N':>3} {'variant':<4} | {'drake_quad med/p95/max ms':>25} | {'floor med/p95/max ms':>22} | "
            f"{'ratio':>5} | {'cvxpy med ms':>12} {'x':>6} | {'rebuild ms':>10} {'x':>6} | "
            f"{'drake_osqp ms':>13} {'x':>5} | max|Δu|/range dq floor cvxpy rebuild d_osqp")
    lines = [head, "-" * len(head)]
    for r in report["results"]:
        c = r["contenders"]

        def trio(name, c=c):
            e = c[name]
            return f"{e['median_ms']:.3f}/{e['p95_ms']:.3f}/{e['max_ms']:.2f}"

        def med(name, width, c=c):
            return f"{c[name]['median_ms']:>{width}.2f}" if name in c else f"{'-':>{width}}"

        def spd(name, width, r=r):
            return f"{r['speedup_vs'][name]:>{width}.0f}" if name in r["speedup_vs"] else f"{'-':>{width}}"

        acc = " ".join(f"{c[n]['max_rel_du']:.1e}" + ("" if c[n]["accurate"] else "!") if n in c else "-"
                       for n in names)
        lines.append(
            f"{r['N']:>3} {r['variant']:<4} | {trio('drake_quad'):>25} | {trio('floor'):>22} | "
            f"{r['ratio_to_floor']:>5.2f} | {med('cvxpy', 12)} {spd('cvxpy', 6)} | {med('cvxpy_rebuild', 10)} "
            f"{spd('cvxpy_rebuild', 6)} | {med('drake_osqp', 13)} {spd('drake_osqp', 5)} | {acc}"
        )
    lines.append("")
    lines.append("qp: terminal=cost, beta=1, drake_quad's OSQP workspace; floor = bare osqp workspace (update+solve)."
                 " set: terminal=cost+set, Clarabel via Drake; floor = bare Clarabel (update+solve).")
    lines.append("x = contender median / drake_quad median. '!' = misses the 1e-4 accuracy (or disagrees on"
                 " feasibility).")
    for r in report["results"]:
        cl = r["closed_loop"]
        if cl["fallback_steps"] or cl["reference_infeasible_steps"]:
            lines.append(f"N={r['N']} {r['variant']}: {cl['fallback_steps']} drake_quad steps infeasible "
                         f"(fallback); reference infeasible on {cl['reference_infeasible_steps']}.")
    lv = report["terminal_level"]
    lines.append("")
    for method, e in lv.items():
        lines.append(f"terminal_level_set {method:<8}: c = {e['c']:.6g}, median {e['median_ms']:.4f} ms, "
                     f"p95 {e['p95_ms']:.4f} ms, max {e['max_ms']:.4f} ms ({e['samples']} calls)")
    lines.append("")
    for key, t in report["targets"].items():
        val = t["value"]
        lines.append(f"target {key}: {val:.3g} (want {t['target']}) -> {'met' if t['met'] else 'NOT met'}")
    m = report["machine"]
    lines.append("")
    lines.append(f"machine: {m['cpu_model']} x{m['cpu_count']}, {m['platform']}, python {m['python']}, "
                 f"drake {m['drake']}, osqp {m['osqp']}, clarabel {m['clarabel']}, cvxpy {m['cvxpy']}")
    return "\n".join(lines)


def write_json(report: dict, path) -> None:
    """Write the report into ``path`` (a temporary file of :func:`drake_quad.output_folder.output_file`)."""
    with open(path, "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=None, help=f"closed-loop steps per case (default {DEFAULT_STEPS})")
    ap.add_argument("--horizons", type=int, nargs="+", default=None, help="horizons N (default 5 10 20 40)")
    ap.add_argument("--repeats", type=int, default=None, help=f"repetitions, pooled (default {DEFAULT_REPEATS})")
    ap.add_argument("--cvxpy-repeats", type=int, default=1,
                    help="repetitions in which the (slow) cvxpy contenders take part (default 1)")
    ap.add_argument("--osqp-eps", type=float, default=DEFAULT_OSQP_EPS,
                    help="eps_abs = eps_rel of drake_quad's OSQP and of the floor (default 1e-6)")
    ap.add_argument("--smoke", action="store_true", help="tiny run: N=5, 20 steps, 1 repetition")
    ap.add_argument("--mix-groups", action="store_true",
                    help="interleave the cvxpy contenders with the fast ones (shows their cache pollution)")
    ap.add_argument("--out", default=DEFAULT_OUT, help=f"JSON output (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    if args.smoke:
        kw = dict(horizons=args.horizons or (5,), steps=args.steps or 20, repeats=args.repeats or 1,
                  level_calls=20, vertices_calls=1)
    else:
        kw = dict(horizons=args.horizons or DEFAULT_HORIZONS, steps=args.steps or DEFAULT_STEPS,
                  repeats=args.repeats or DEFAULT_REPEATS)
    from drake_quad.output_folder import OutputFolderError, output_file
    try:
        # The JSON is written whole or not at all, one benchmark at a time: its lock is taken before the
        # benchmark runs (a second one writing the same file is refused at once), the file is written to a
        # temporary name and renamed at the end; temporaries of killed runs are removed.
        with output_file(args.out, what="benchmark", flag="--out") as tmp:
            report = run_benchmark(osqp_eps=args.osqp_eps, mix_groups=args.mix_groups,
                                   cvxpy_repeats=args.cvxpy_repeats, **kw)
            report["settings"]["smoke"] = bool(args.smoke)
            print(format_table(report))
            write_json(report, tmp)
    except OutputFolderError as e:
        print(f"bench_mpc: error: {e}", file=sys.stderr)
        return 2
    _log(f"[bench_mpc] wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

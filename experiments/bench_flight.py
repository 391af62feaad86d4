"""Benchmark of whole flights: drake_quad's Drake diagram against a bare-numpy loop of the same flight.

Flights (issue 21):

* ``fixed_target``: hover at the origin to the fixed target [1, 1, 1]; N = 10, terminal cost,
  β = 4, measurement noise σ = 0.01 m (seed 0), the output observer; 10 s (100 ticks);
* ``lissajous``: the paper's Lissajous path, bang-bang profile (v_max = a_max = 1), N = 5,
  terminal cost, β = 4, the path's duration + 5 s (122 s, 1225 ticks);
* ``min_snap_along``: the figure-eight as a minimum-snap trajectory at 1 m/s, flat
  feed-forward per stage, predicted with the plant linearized along the reference
  (``along_reference``, ZOH, re-condensed every tick), N = 10, terminal cost; nominal (no
  observer), the reference's duration + 2 s.

The bare loop is this file's own: the same 12-state dynamics in plain floats
(``dynamics.quadrotor_rhs`` with ``FLOAT_OPS``: no Drake), RK4 with 4 substeps per tick, the
sensor (the same counter-based noise samples), the output observer, the target of eq. (8)
(least-norm steady state, bounds checked), and the condensed QP hot-started in bare DAQP,
condensed here from the controller's linear model (or, along the reference, from the same
linearization table, re-condensed stage by stage every tick). Its matrices are made before
the clock starts. It must fly the same flight: the largest position difference to
drake_quad's flight is reported (drake_quad integrates with its own error-controlled
integrator, so they differ by its error).

Timing: CPU time (``time.process_time``) of drake_quad's ``run`` (the built loop flown, logs
without the plan, which the bare loop does not keep; the build is reported apart) and of the
bare loop's flight, interleaved (the order alternates), ``repeats`` times after one untimed
warm-up flight of each; medians. BLAS runs on one thread in both (``single_blas_thread``).

Breakdown (one more, instrumented drake_quad flight): every Python callback of the diagram's
systems (output calcs, discrete updates, the plant's derivatives) and the watchdog timed
exclusively (a callback's time without the callbacks it triggers), per system; the integrator's
steps and derivative evaluations; what remains is Drake's C++ (integrator, events, caches, logs).

BLAS (``--blas``): the along-reference flight's build and run with BLAS pinned to one thread and
with BLAS left at its default, interleaved; ``--load K`` runs K busy processes meanwhile.

Run:  python -m drake_quad_experiments.bench_flight [--repeats 5] [--flights ...] [--blas] [--load 2]
                                          [--smoke] [--out bench_results/bench_flight.json]
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

FLIGHTS = ("fixed_target", "lissajous", "min_snap_along")
DEFAULT_REPEATS = 5
DEFAULT_OUT = os.path.join("bench_results", "bench_flight.json")
SUBSTEPS = 4  # RK4 steps per control tick in the bare loop
TARGET_RATIO, STRETCH_RATIO = 3.0, 2.0  # drake_quad flight CPU / bare loop CPU (issue 21)
SMOKE_DURATION = {"fixed_target": 1.0, "lissajous": 3.0, "min_snap_along": 2.0}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------
# The flights
# ----------------------------------------------------------------------------------------


def scenario(name: str, *, smoke: bool = False):
    """The Scenario of one benchmark flight."""
    from drake_quad.control.mpc_config import MpcConfig
    from drake_quad.simulation.flight_setup import build_trajectory
    from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, Scenario

    duration = SMOKE_DURATION[name] if smoke else None
    # The flights of issue 21 are the paper's loop (preset paper: Euler model, output observer,
    # hover targets), which the bare loop implements.
    if name == "fixed_target":
        return Scenario(preset="paper", duration=duration or 10.0, noise_std=0.01, seed=0,
                        controller=ControllerSpec(mpc=MpcConfig(horizon=10, terminal="cost", beta=4.0)))
    if name == "lissajous":
        return Scenario(preset="paper", duration=duration, path=PathSpec(shape="lissajous", profile="bang_bang"),
                        controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost", beta=4.0)))
    if name == "min_snap_along":
        path = PathSpec(shape="figure_eight", profile="min_snap", v_max=1.0, a_max=1.0)
        if duration is None:
            duration = build_trajectory(Scenario(path=path)).end_time + 2.0
        return Scenario(duration=duration, discretization="zoh", path=path,
                        controller=ControllerSpec(tracking="feedforward", model="along_reference",
                                                  mpc=MpcConfig(horizon=10, terminal="cost")),
                        disturbance=DisturbanceSpec(model="none"))
    raise ValueError(f"flights: unknown flight {name!r} (choose from {', '.join(FLIGHTS)})")


# ----------------------------------------------------------------------------------------
# The bare loop
# ----------------------------------------------------------------------------------------


def _condense(A_st, B_st, c_st):
    """Stage-wise condensing of x_{k+1} = A_k x_k + B_k u_k + c_k, k = 0…N−1:
    X = [x_1 … x_N] = Γ U + Φ x_0 + s. Returns Φ (N×n×n), Γ (N×n×N·m), s (N×n)."""
    N, n, m = B_st.shape
    Phi, Gamma, s = np.empty((N, n, n)), np.zeros((N, n, N * m)), np.empty((N, n))
    prev = np.eye(n)
    for k in range(N):
        Phi[k] = prev = A_st[k] @ prev
        if k:
            np.matmul(A_st[k], Gamma[k - 1, :, :k * m], out=Gamma[k, :, :k * m])
            s[k] = A_st[k] @ s[k - 1] + c_st[k]
        else:
            s[k] = c_st[k]
        Gamma[k, :, k * m:(k + 1) * m] = B_st[k]
    return Phi, Gamma, s


@dataclass(eq=False)
class BareLoop:
    """The bare loop of one flight (see the module docstring); ``fly()`` flies it once."""

    scenario: object
    loop: object  # drake_quad's ClosedLoop of the same scenario (its model, reference tables)
    states: np.ndarray = field(init=False)
    inputs: np.ndarray = field(init=False)

    def __post_init__(self):
        from scipy.linalg import solve_discrete_are

        from drake_quad.estimation.noise import CounterGaussian
        from drake_quad.model.dynamics import plant_constants

        loop = self.loop
        sc = loop.scenario  # resolved: every field the flight used
        model, spec, mpc = loop.model, sc.controller, sc.controller.mpc
        if sc.disturbance.model == "input" or spec.tracking == "preview" or spec.kind != "mpc" \
                or mpc.terminal not in ("cost", "none"):
            raise ValueError("bare loop: only the MPC with terminal cost or none, target or feed-forward tracking, "
                             "and the output model or none")
        self.dt, self.K = sc.dt, loop.num_ticks
        self.N, n, m = mpc.horizon, 12, 4
        self.k_plant = plant_constants(sc.plant_errors.apply(model.params))
        self.saturate = sc.saturate_rotors
        self.wind = list(map(float, sc.disturbance.wind_force)) if any(sc.disturbance.wind_force) else None
        self.offset = np.array(sc.disturbance.output_offset, float)
        self.offset_time = sc.disturbance.output_step_time
        self.sigma = np.full(3, sc.noise_std)
        self.noise = CounterGaussian(3) if sc.noise_std > 0 else None
        self.seed = sc.seed
        self.observer = sc.disturbance.model == "output"
        self.L = sc.observer_gain * np.eye(3) if self.observer else None
        self.C = np.asarray(model.C, float)
        self.x0 = np.asarray(loop.initial_state, float)
        A, B = np.asarray(model.A, float), np.asarray(model.B, float)
        x_op, u_op = np.asarray(model.x_op, float), np.asarray(model.u_op, float)
        self.x_op, self.u_op = x_op, u_op
        self.u_lower, self.u_upper = np.asarray(model.u_lower, float), np.asarray(model.u_upper, float)
        # Costs: Σ (x_k − r_k)ᵀQ(x_k − r_k) + (u_k − v_k)ᵀR(u_k − v_k) + βP at stage N; Hessian blocks 2Q, 2R.
        Q, R = np.asarray(mpc.Q, float), np.asarray(mpc.R, float)
        P = solve_discrete_are(A, B, Q, R)
        terminal = mpc.beta * 0.5 * (P + P.T) if mpc.terminal == "cost" else np.zeros((n, n))
        self.P_st = 2.0 * np.array([Q] * (self.N - 1) + [terminal])
        self.P_UU = 2.0 * np.kron(np.eye(self.N), R)
        self.bounded = np.asarray(model.bounded_states)
        self.x_lo, self.x_hi = np.asarray(model.x_lower, float)[self.bounded], np.asarray(model.x_upper)[self.bounded]
        self.along = spec.model == "along_reference"
        if self.along:
            lin = loop.diagram.GetSubsystemByName("reference_linearization")
            if lin.t0 != 0.0 or loop.reference.grid_times[0] != 0.0:
                raise ValueError("bare loop: the reference's table must start at t = 0")
            self.A_tab, self.B_tab, self.c_tab = lin.A, lin.B, lin.c
            self.x_tab, self.u_tab = loop.reference.grid_states, loop.reference.grid_inputs
            _, Gamma, _ = _condense(self.A_tab[:self.N], self.B_tab[:self.N], self.c_tab[:self.N])
        else:
            c = x_op - A @ x_op - B @ u_op
            Phi, Gamma, s = _condense(*(np.repeat(a[None], self.N, axis=0) for a in (A, B, c)))
            self._hover_qp(Phi, Gamma, s)
            self._target_map(model, A, B)
            traj = loop.trajectory
            times = self.dt * np.arange(self.K)
            self.y_refs = (np.tile(np.asarray(sc.fixed_target, float), (self.K, 1)) if traj is None
                           else np.array([traj.position(t) for t in times]))
        # The bounded states' rows of X (stage-major), without the rows no input reaches (φ_1, θ_1
        # under Euler: their bounds are the state's, checked by nobody here).
        rows = (np.arange(self.N)[:, None] * n + self.bounded[None, :]).ravel()
        reached = np.any(Gamma.reshape(self.N * n, -1)[rows] != 0.0, axis=1)
        self.rows = rows[reached]
        self.row_lo = np.tile(self.x_lo, self.N)[reached]
        self.row_hi = np.tile(self.x_hi, self.N)[reached]
        self.nU = self.N * m
        self.lower = np.concatenate([np.tile(self.u_lower, self.N), self.row_lo])
        self.upper = np.concatenate([np.tile(self.u_upper, self.N), self.row_hi])

    def _hover_qp(self, Phi, Gamma, s):
        N, n = self.N, 12
        G = Gamma.reshape(N * n, -1)
        PG = np.matmul(self.P_st, Gamma)  # N×n×nU
        H = np.einsum("kia,kib->ab", Gamma, PG) + self.P_UU
        self.H = 0.5 * (H + H.T)
        GtP = PG.transpose(0, 2, 1)  # N×nU×n: Γ_kᵀ P_k
        # f = Γᵀ P̄ (Φ x_0 + s − X_ref) − P_UU U_ref, with X_ref = [x_ref]*N and U_ref = [u_ref]*N:
        self.F = np.ascontiguousarray(np.hstack([
            np.einsum("kua,kab->ub", GtP, Phi), -GtP.sum(axis=0), -self.P_UU @ np.tile(np.eye(4), (N, 1))]))
        self.f0 = np.einsum("kua,ka->u", GtP, s)
        self.Phi_rows, self.s_rows = Phi.reshape(N * n, n), s.ravel()
        self.G_full = G

    def _target_map(self, model, A, B):
        n, m = 12, 4
        M = np.block([[np.eye(n) - A, -B], [self.C, np.zeros((3, m))]])
        self.target_gain = np.linalg.pinv(M)[:, n:]  # z = M⁺ [0; y_ref − C x_op − d̂]
        self.y_op = self.C @ self.x_op
        self.z_op = np.concatenate([self.x_op, self.u_op])
        # The admissible box of the target: |φ|, |θ| bounds and the input box, on z + z_op.
        self.z_lo = np.concatenate([np.full(n, -np.inf), self.u_lower])
        self.z_hi = np.concatenate([np.full(n, np.inf), self.u_upper])
        self.z_lo[self.bounded], self.z_hi[self.bounded] = self.x_lo, self.x_hi

    def reset(self):
        import daqp

        self.qp = daqp.Model()
        if self.along:
            H, f, A_rows, lower, upper = self._along_qp(0, self.x0)
        else:
            H, A_rows = self.H, self.G_full[self.rows]
            f, lower, upper = self.f0.copy(), self.lower.copy(), self.upper.copy()
        flag, _ = self.qp.setup(H, f, A_rows, upper, lower)
        if flag < 0:
            raise RuntimeError(f"bare loop: DAQP setup failed ({flag})")
        self.buf_lower, self.buf_upper = self.lower.copy(), self.upper.copy()

    def _along_qp(self, j, x):
        N, n = self.N, 12
        J = len(self.x_tab)
        stage = np.minimum(j + np.arange(N), J - 1)
        ref = np.minimum(j + np.arange(N + 1), J - 1)
        Phi, Gamma, s = _condense(self.A_tab[stage], self.B_tab[stage], self.c_tab[stage])
        PG = np.matmul(self.P_st, Gamma)
        H = np.einsum("kia,kib->ab", Gamma, PG) + self.P_UU
        s_total = np.matmul(Phi, x) + s  # N×n: the states for U = 0
        err = s_total - self.x_tab[ref[1:]]
        f = np.einsum("kia,ki->a", PG, err) - self.P_UU @ self.u_tab[ref[:N]].ravel()
        shift = s_total.ravel()[self.rows]
        lower, upper = self.lower.copy(), self.upper.copy()
        lower[self.nU:] -= shift
        upper[self.nU:] -= shift
        return 0.5 * (H + H.T), f, Gamma.reshape(N * n, -1)[self.rows], lower, upper

    def _mpc(self, k, x, x_ref, u_ref):
        if self.along:
            H, f, A_rows, lower, upper = self._along_qp(k, x)
            self.qp.update(H=H, f=f, A=A_rows, bupper=upper, blower=lower)
        else:
            f = self.F @ np.concatenate([x, x_ref, u_ref])
            f += self.f0
            shift = self.Phi_rows[self.rows] @ x + self.s_rows[self.rows]
            lower, upper = self.buf_lower, self.buf_upper
            np.subtract(self.row_lo, shift, out=lower[self.nU:])
            np.subtract(self.row_hi, shift, out=upper[self.nU:])
            self.qp.update(f=f, bupper=upper, blower=lower)
        U, _, flag, _ = self.qp.solve()
        if flag not in (1, 2):
            raise RuntimeError(f"bare loop: DAQP exit flag {flag} at tick {k}")
        return np.clip(U[:4], self.u_lower, self.u_upper)

    def fly(self):
        """One flight; fills ``states`` (K×12) and ``inputs`` (K×4)."""
        from drake_quad.model.dynamics import quadrotor_rhs
        from drake_quad.model.scalar_ops import FLOAT_OPS

        self.reset()
        rhs, k_plant, sat, wind = quadrotor_rhs, self.k_plant, self.saturate, self.wind
        h = self.dt / SUBSTEPS
        h2, h6 = 0.5 * h, h / 6.0
        x = self.x0.tolist()
        d_hat = np.zeros(3)
        states, inputs = np.empty((self.K, 12)), np.empty((self.K, 4))
        zero3 = np.zeros(3)
        for k in range(self.K):
            xa = np.array(x)
            states[k] = xa
            t = k * self.dt
            if self.observer:
                y = self.C @ xa + (self.offset if t >= self.offset_time else zero3)
                if self.noise is not None:
                    y += self.sigma * self.noise.row(self.seed, k)
            if self.observer:
                d_hat = d_hat + self.L @ (y - self.C @ xa - d_hat)
            if self.along:
                u = self._mpc(k, xa, None, None)
            else:
                z = self.target_gain @ (self.y_refs[k] - self.y_op - d_hat)
                z += self.z_op
                if np.any(z < self.z_lo - 1e-12) or np.any(z > self.z_hi + 1e-12):
                    raise RuntimeError(f"bare loop: the target of tick {k} is not admissible")
                u = self._mpc(k, xa, z[:12], z[12:])
            inputs[k] = u
            u = u.tolist()
            for _ in range(SUBSTEPS):  # RK4
                k1 = rhs(FLOAT_OPS, x, u, wind, k_plant, sat)
                k2 = rhs(FLOAT_OPS, [a + h2 * b for a, b in zip(x, k1)], u, wind, k_plant, sat)
                k3 = rhs(FLOAT_OPS, [a + h2 * b for a, b in zip(x, k2)], u, wind, k_plant, sat)
                k4 = rhs(FLOAT_OPS, [a + h * b for a, b in zip(x, k3)], u, wind, k_plant, sat)
                x = [a + h6 * (b + 2.0 * c + 2.0 * e + g) for a, b, c, e, g in zip(x, k1, k2, k3, k4)]
        self.states, self.inputs = states, inputs
        return states, inputs


# ----------------------------------------------------------------------------------------
# Timing drake_quad's flight, and its breakdown
# ----------------------------------------------------------------------------------------


def _build(sc):
    from drake_quad.simulation.closed_loop import build_closed_loop

    return build_closed_loop(sc, log_plan=False)


def _cpu(fn):
    gc.collect()
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


class _Profiler:
    """Exclusive CPU time per system of every Python callback declared while patched."""

    def __init__(self):
        self.total, self.calls = defaultdict(float), defaultdict(int)
        self._stack = []

    def wrap(self, name, fn):
        # CPU time of this thread: a preempted callback (the machine is shared) is not charged.
        stack, total, calls, clock = self._stack, self.total, self.calls, time.thread_time

        def timed(*args):
            stack.append(0.0)
            t0 = clock()
            try:
                return fn(*args)
            finally:
                elapsed = clock() - t0
                inner = stack.pop()
                total[name] += elapsed - inner
                calls[name] += 1
                if stack:
                    stack[-1] += elapsed

        return timed

    def patch(self):
        """Wrap the callbacks of systems declared from now on; returns an undo function."""
        from pydrake.systems.framework import LeafSystem

        from drake_quad.model.plant import QuadrotorPlant_
        from drake_quad.simulation import closed_loop

        undo = []
        profiler = self

        def declaring(method_name):
            original = getattr(LeafSystem, method_name)

            def declare(system, *args, **kwargs):
                name = type(system).__name__.lstrip("_")
                args = [profiler.wrap(name, a) if callable(a) and not isinstance(a, type) else a for a in args]
                kwargs = {k: profiler.wrap(name, a) if callable(a) and not isinstance(a, type) else a
                          for k, a in kwargs.items()}
                return original(system, *args, **kwargs)

            setattr(LeafSystem, method_name, declare)
            undo.append(lambda: setattr(LeafSystem, method_name, original))

        for method_name in ("DeclareVectorOutputPort", "DeclareAbstractOutputPort",
                            "DeclarePeriodicDiscreteUpdateEvent", "DeclarePeriodicUnrestrictedUpdateEvent",
                            "DeclarePeriodicPublishEvent", "DeclareForcedPublishEvent", "DeclarePerStepPublishEvent"):
            if hasattr(LeafSystem, method_name):
                declaring(method_name)
        plant_cls = QuadrotorPlant_[float]
        plant_fn = plant_cls.DoCalcTimeDerivatives
        plant_cls.DoCalcTimeDerivatives = self.wrap("plant derivatives", plant_fn)
        undo.append(lambda: setattr(plant_cls, "DoCalcTimeDerivatives", plant_fn))
        dog = getattr(closed_loop, "Watchdog", None)
        if dog is not None and "__call__" in vars(dog):
            dog_fn = dog.__call__
            dog.__call__ = self.wrap("watchdog", dog_fn)
            undo.append(lambda: setattr(dog, "__call__", dog_fn))
        simulators = []
        make = getattr(closed_loop, "make_simulator", None)
        if make is not None:
            def capture(*args, **kwargs):
                simulators.append(make(*args, **kwargs))
                return simulators[-1]
            closed_loop.make_simulator = capture
            undo.append(lambda: setattr(closed_loop, "make_simulator", make))
        self.simulators = simulators

        def restore():
            for u in reversed(undo):
                u()
        return restore


def breakdown(sc) -> dict:
    """One instrumented flight: exclusive Python time per system, integrator counts, the rest."""
    from drake_quad.simulation.closed_loop import simulate_loop as run

    profiler = _Profiler()
    restore = profiler.patch()
    try:
        loop = _build(sc)
        profiler.total.clear(), profiler.calls.clear()
        gc.collect()
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        run(loop)
        wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
    finally:
        restore()
    stats = {}
    if profiler.simulators:
        integrator = profiler.simulators[-1].get_integrator()
        stats = {"integrator_steps": int(integrator.get_num_steps_taken()),
                 "derivative_evaluations": int(integrator.get_num_derivative_evaluations())}
    parts = {name: {"s": profiler.total[name], "calls": profiler.calls[name],
                    "us_per_call": 1e6 * profiler.total[name] / max(1, profiler.calls[name])}
             for name in sorted(profiler.total, key=profiler.total.get, reverse=True)}
    python = sum(profiler.total.values())
    parts["Drake C++ (integrator, events, caches, logs)"] = {"s": max(0.0, cpu - python), "calls": None,
                                                            "us_per_call": None}
    for p in parts.values():
        p["fraction"] = p["s"] / cpu
    return {"wall_s": wall, "cpu_s": cpu, "ticks": loop.num_ticks, **stats, "parts": parts,
            "per_tick_us": {k: 1e6 * p["s"] / loop.num_ticks for k, p in parts.items()}}


def bench_flight(name: str, *, repeats: int, smoke: bool) -> dict:
    from drake_quad.io.blas_threads import single_blas_thread
    from drake_quad.simulation.closed_loop import simulate_loop as run

    sc = scenario(name, smoke=smoke)
    bare = BareLoop(sc, _build(sc))
    _log(f"[bench_flight] {name}: {bare.loop.duration:g} s")
    dq_times, bare_times, build_times, result = [], [], [], None
    run(_build(sc))  # warm-up flights, untimed: first calls (imports, caches, allocators) stay out
    with single_blas_thread():
        bare.fly()
    for r in range(repeats):
        build_cpu, loop = _cpu(lambda: _build(sc))
        build_times.append(build_cpu)

        def drake_quad_flight(loop=loop):
            return run(loop)

        def bare_flight():
            with single_blas_thread():
                return bare.fly()

        order = [("dq", drake_quad_flight), ("bare", bare_flight)]
        for who, fn in (order if r % 2 == 0 else order[::-1]):
            if who == "bare":
                bare.reset()  # a fresh DAQP workspace, off the clock
            cpu, out = _cpu(fn)
            (dq_times if who == "dq" else bare_times).append(cpu)
            if who == "dq":
                result = out
    K = min(len(result.state), len(bare.states))
    dp = np.abs(result.state[:K, :3] - bare.states[:K, :3]).max()
    du = np.abs(result.u[:K] - bare.inputs[:K]).max()
    dq, bl = float(np.median(dq_times)), float(np.median(bare_times))
    row = {
        "flight": name, "duration_s": bare.loop.duration, "ticks": int(K), "repeats": repeats,
        "drake_quad_cpu_s": dq, "bare_cpu_s": bl, "ratio": dq / bl,
        "drake_quad_cpu_s_all": dq_times, "bare_cpu_s_all": bare_times,
        "build_cpu_s": float(np.median(build_times)),
        "drake_quad_per_tick_us": 1e6 * dq / K, "bare_per_tick_us": 1e6 * bl / K,
        "max_position_difference_m": float(dp), "max_input_difference": float(du),
        "verdict": result.metrics.get("verdict"),
        "breakdown": breakdown(sc),
    }
    _log(f"[bench_flight] {name}: drake_quad {dq:.3f} s, bare {bl:.3f} s, ratio {dq / bl:.2f}, "
         f"max |Δp| {dp:.2e} m")
    return row


# ----------------------------------------------------------------------------------------
# BLAS threads
# ----------------------------------------------------------------------------------------


def _busy(stop_at: float) -> None:  # pragma: no cover - runs in a child process
    x = 0
    while time.time() < stop_at:
        x += 1


def bench_blas(*, repeats: int, smoke: bool, load: int) -> dict:
    """The along-reference flight (build: the ZOH linearization; run: re-condensing every tick)
    with BLAS on one thread and at its default, interleaved, wall and CPU time."""
    from drake_quad.io.blas_threads import ENV
    from drake_quad.simulation.closed_loop import simulate_loop as run

    sc = scenario("min_snap_along", smoke=smoke)
    saved = os.environ.get(ENV)
    rows = {"one_thread": defaultdict(list), "default": defaultdict(list)}
    procs = []
    try:
        if load:
            stop_at = time.time() + 3600
            ctx = multiprocessing.get_context("spawn")
            procs = [ctx.Process(target=_busy, args=(stop_at,), daemon=True) for _ in range(load)]
            for p in procs:
                p.start()
        for r in range(repeats):
            for setting in (("one_thread", "default") if r % 2 == 0 else ("default", "one_thread")):
                os.environ[ENV] = "1" if setting == "one_thread" else "default"
                w0, c0 = time.perf_counter(), time.process_time()
                loop = _build(sc)
                w1, c1 = time.perf_counter(), time.process_time()
                run(loop)
                w2, c2 = time.perf_counter(), time.process_time()
                for key, value in (("build_wall_s", w1 - w0), ("build_cpu_s", c1 - c0),
                                   ("run_wall_s", w2 - w1), ("run_cpu_s", c2 - c1)):
                    rows[setting][key].append(value)
    finally:
        for p in procs:
            p.terminate()
            p.join()
        if saved is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = saved
    out = {"flight": "min_snap_along", "load_processes": load, "repeats": repeats,
           "loadavg": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}
    for setting, values in rows.items():
        out[setting] = {k: float(np.median(v)) for k, v in values.items()}
        out[setting]["all"] = {k: list(v) for k, v in values.items()}
    one, default = out["one_thread"], out["default"]
    out["slowdown_default_over_one_thread"] = {k: default[k] / one[k] for k in ("build_wall_s", "run_wall_s")}
    return out


# ----------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------


def run_benchmark(flights=FLIGHTS, *, repeats: int = DEFAULT_REPEATS, smoke: bool = False, blas: bool = False,
                  load: int = 0) -> dict:
    from drake_quad.evaluation.machine import machine_info

    rows = [bench_flight(name, repeats=repeats, smoke=smoke) for name in flights]
    targets = {}
    for r in rows:
        targets[f"{r['flight']}_ratio"] = {"value": r["ratio"], "target": TARGET_RATIO, "stretch": STRETCH_RATIO,
                                           "met": r["ratio"] <= TARGET_RATIO}
    report = {
        "benchmark": "bench_flight", "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": machine_info(),
        "settings": {"flights": list(flights), "repeats": repeats, "smoke": smoke, "substeps": SUBSTEPS,
                     "clock": "process_time (CPU)", "blas": "one thread (single_blas_thread)"},
        "results": rows, "targets": targets,
    }
    if blas:
        report["blas"] = bench_blas(repeats=repeats, smoke=smoke, load=load)
    return report


def format_table(report: dict) -> str:
    lines = ["flight            ticks  drake_quad s  bare s   ratio  per tick µs (dq / bare)  build s  max|Δp| m",
             "-" * 101]
    for r in report["results"]:
        lines.append(f"{r['flight']:16s} {r['ticks']:6d} {r['drake_quad_cpu_s']:12.3f} {r['bare_cpu_s']:7.3f} "
                     f"{r['ratio']:7.2f}  {r['drake_quad_per_tick_us']:9.0f} / {r['bare_per_tick_us']:5.0f}"
                     f"       {r['build_cpu_s']:7.3f}  {r['max_position_difference_m']:.2e}")
    for r in report["results"]:
        b = r["breakdown"]
        counts = ""
        if "integrator_steps" in b:
            counts = (f"; {b['integrator_steps']} integrator steps, {b['derivative_evaluations']} derivative "
                      f"evaluations ({b['derivative_evaluations'] / r['ticks']:.1f} per tick)")
        lines += ["", f"{r['flight']}: where drake_quad's time goes (instrumented flight, {b['cpu_s']:.3f} s CPU"
                      f"{counts})",
                  "  part                                          share   per tick µs   calls   µs/call"]
        for name, p in b["parts"].items():
            calls = "" if p["calls"] is None else f"{p['calls']:7d}"
            per_call = "" if p["us_per_call"] is None else f"{p['us_per_call']:9.1f}"
            lines.append(f"  {name:45s} {100 * p['fraction']:5.1f} %  {b['per_tick_us'][name]:10.0f}   {calls:>7s} "
                         f"{per_call:>9s}")
    if "blas" in report:
        bl = report["blas"]
        lines += ["", f"BLAS threads, {bl['flight']} (load: {bl['load_processes']} busy processes, "
                      f"load average {bl['loadavg']:.1f}): median wall s"]
        for setting in ("one_thread", "default"):
            s = bl[setting]
            lines.append(f"  {setting:10s}  build {s['build_wall_s']:7.3f}  run {s['run_wall_s']:7.3f}  "
                         f"(CPU {s['build_cpu_s']:.3f} / {s['run_cpu_s']:.3f})")
    return "\n".join(lines)


def main(argv=None) -> int:
    from drake_quad_experiments.common import benchmark_parser, run_benchmark_into
    ap = benchmark_parser(__doc__, default_out=DEFAULT_OUT, smoke="short flights (1–3 s), one repetition")
    ap.add_argument("--repeats", type=int, default=None, help=f"interleaved repetitions (default {DEFAULT_REPEATS})")
    ap.add_argument("--flights", nargs="+", choices=FLIGHTS, default=list(FLIGHTS))
    ap.add_argument("--blas", action="store_true", help="also time the along-reference flight with BLAS at its "
                    "default thread count")
    ap.add_argument("--load", type=int, default=0, help="busy processes to run during --blas (default 0)")
    args = ap.parse_args(argv)
    repeats = args.repeats or (1 if args.smoke else DEFAULT_REPEATS)
    if repeats < 1 or args.load < 0:
        ap.error("--repeats must be ≥ 1 and --load ≥ 0")
    return run_benchmark_into(args.out, "bench_flight", lambda: run_benchmark(
        args.flights, repeats=repeats, smoke=args.smoke, blas=args.blas, load=args.load), format_table)


if __name__ == "__main__":
    sys.exit(main())

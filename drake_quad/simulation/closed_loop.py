"""The closed loop of Algorithm 1 as a Drake diagram, and ``simulate``.

    reference ──y_ref──► OptimalTargetSelection ──x_ref,u_ref──► controller ──u──► plant ──state──┐
                               ▲ d_hat                              ▲ state                      │
                        observer ◄── y ── OutputSensor ◄────────────┴────────────────────────────┘

How the reference reaches the controller (``controller.tracking``):
  target       y_ref(t) → OptimalTargetSelection → one hover target (the paper's);
  preview      y_ref(t + k·dt), k = 0…N (ReferencePreview) → OptimalTargetSelection per
               stage → N + 1 hover targets;
  feedforward  TrackingReference → the flat state and input of every stage, corrected
               by d̂ (no target selection). Its reference is checked against the tilt,
               input and rotor limits before the flight (``feasibility.check_reference``).

Order of events in one tick t_k = k·dt (Drake evaluates every discrete update of a
tick from the values before the tick):
  1. the sensor's y_k = C·x_k + d + v (v: the noise sample held since the last tick);
  2. the observer's d̂_k = d̂_{k−1} + L(y_k − C·x_k − d̂_{k−1}) (direct feedthrough);
  3. the target (x_ref, u_ref) from (y_ref(t_k), d̂_k) (direct feedthrough);
  4. the controller solves from x_k and holds u_k over [t_k, t_{k+1});
  5. the plant flows (nonlinear) or steps at mid-period (linear) to x_{k+1}.
So one tick is one pass of Algorithm 1, with one documented difference: Algorithm 1
starts with d̂ = 0 and ignores y_0, the diagram uses y_0 at once.

A logger reads at t_k the values before the tick's updates: the state, y, d̂ and the
target of tick k, but the controller's held outputs of tick k−1. ``simulate``
therefore takes the held outputs of row k from the sample at t_{k+1}.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.control.lqr import LqrController
from drake_quad.control.mpc import MpcController, MpcInfeasibleError
from drake_quad.control.target_selection import OptimalTargetSelection, TargetUnreachableError
from drake_quad.estimation.observer import DisturbanceObserver, InputDisturbanceObserver
from drake_quad.estimation.sensor import OutputSensor
from drake_quad.evaluation.metrics import summarize
from drake_quad.evaluation.verdict import TUMBLE_ANGLE
from drake_quad.io import validation as v
from drake_quad.io import work_limits as limits
from drake_quad.model.dynamics import BODY_RATES, PITCH, POSITION, ROLL, YAW
from drake_quad.model.linear_model import LinearModel, hover_linear_model
from drake_quad.model.linear_plant import LinearQuadrotorPlant
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.reference.feasibility import check_reference
from drake_quad.reference.linearization import ReferenceLinearization
from drake_quad.reference.paths import path_from_spec
from drake_quad.reference.sources import ReferencePreview, ReferenceSource
from drake_quad.reference.tracking_reference import TrackingReference
from drake_quad.reference.trajectories import ReferenceTrajectory, constant_reference, time_parametrize
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import PathSpec, Scenario

__all__ = [
    "ClosedLoop",
    "PATH_SETTLE_TIME",
    "TARGET_DURATION",
    "Watchdog",
    "build_closed_loop",
    "build_trajectory",
    "check_scenario",
    "check_tracking_reference",
    "controller_model",
    "initial_state",
    "make_simulator",
    "run",
    "simulate",
    "tracking_trajectory",
]

PATH_SETTLE_TIME = 5.0  # s flown after a path's end when the scenario gives no duration
TARGET_DURATION = 10.0  # s, the paper's point-to-point runs (100 steps)


@dataclass(eq=False)
class ClosedLoop:
    """A built closed loop: the diagram, its named parts, and what ``simulate`` needs.

    Attributes:
        scenario: the Scenario it was built from.
        diagram: the Drake Diagram.
        model: the controller's linear model (nominal parameters).
        plant, controller, sensor: the systems; observer may be None ("none").
        ots: the OptimalTargetSelection (None with ``tracking: feedforward``).
        reference: the y_ref source (ConstantVectorSource, ReferenceSource, or the
            TrackingReference with ``tracking: feedforward``).
        trajectory: the ReferenceTrajectory for a path, else None.
        duration: simulated time, s; initial_state: x_0 (12,).
        loggers: VectorLogSink per logged signal name.
    """

    scenario: Scenario
    diagram: object
    model: LinearModel
    plant: object
    controller: object
    ots: object
    sensor: object
    observer: object
    reference: object
    trajectory: ReferenceTrajectory | None
    duration: float
    initial_state: np.ndarray
    loggers: dict = field(default_factory=dict)

    @property
    def num_ticks(self) -> int:
        """Rows of the result: t_k = k·dt, k = 0 … round(duration/dt)."""
        return int(round(self.duration / self.model.dt)) + 1


def build_trajectory(scenario: Scenario) -> ReferenceTrajectory | None:
    """The path's time-parametrised reference, or None for a fixed target.

    Errors of the time-parametrisation (e.g. waypoints too close for min_snap) are
    prefixed "path:". The last few trajectories are cached by their PathSpec (and the
    waypoint file's size and modification time), since a min_snap allocation takes a
    fraction of a second and ``check_scenario`` builds the same one the flight uses.
    """
    if scenario.path is None:
        return None
    spec = scenario.path
    stamp = None
    if spec.shape == "file":
        try:
            st = os.stat(spec.file)
            stamp = (st.st_size, st.st_mtime_ns)
        except OSError:
            stamp = None  # load_path reports the problem
    return _cached_trajectory(spec, stamp, scenario.dt)


@functools.lru_cache(maxsize=8)
def _cached_trajectory(spec: PathSpec, _file_stamp, dt: float) -> ReferenceTrajectory:
    waypoints = path_from_spec(spec.shape, file=spec.file or None, every=spec.every)
    # Both profiles fly the waypoint polyline at most at v_max: its length/v_max bounds
    # the reference's duration from below. Refuse one too long to fly before building it
    # (a reference of 1e20 s is also beyond what PiecewisePolynomial's breaks resolve).
    length = float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1)))
    shortest = length / spec.v_max + spec.hold_start
    limits.check(limits.MAX_TICKS, shortest / dt, "path.v_max",
                 what=f"a path of {length:.4g} m at v_max = {spec.v_max:g} m/s takes at least {shortest:.3g} s, "
                      f"{shortest / dt:.3g} control ticks at dt = {dt:g} s",
                 hint="a larger v_max or a shorter path")
    try:
        return time_parametrize(waypoints, profile=spec.profile, v_max=spec.v_max, a_max=spec.a_max,
                                hold_start=spec.hold_start, yaw=spec.yaw)
    except ValueError as e:
        raise ValueError(f"path: {e}") from None


def _flight_duration(scenario: Scenario, trajectory: ReferenceTrajectory | None) -> float:
    if scenario.duration is not None:
        return scenario.duration
    if trajectory is not None:
        return trajectory.end_time + PATH_SETTLE_TIME
    return TARGET_DURATION


def _check_work(scenario: Scenario, trajectory: ReferenceTrajectory | None, duration: float, *,
                log_plan: bool) -> None:
    """The limits on ticks and memory (``limits.check_flight``), before anything is built."""
    spec = scenario.controller
    solver = spec.mpc_config().resolved_solver if spec.kind == "mpc" else None
    stages = spec.horizon + 1 if spec.kind == "mpc" and spec.per_stage else 1
    limits.check_flight(duration=duration, dt=scenario.dt, horizon=spec.horizon, solver=solver,
                        log_plan=log_plan and spec.kind == "mpc", stages=stages,
                        duration_field="duration" if scenario.duration is not None
                        else "duration (the path's, + 5 s)" if trajectory is not None else "duration (default)")


def controller_model(scenario: Scenario, params: QuadrotorParams) -> LinearModel:
    """The controller's hover model: the scenario's dt and discretization, |φ|, |θ| ≤
    controller.max_tilt, linearized at the reference's yaw."""
    return hover_linear_model(params, dt=scenario.dt, discretization=scenario.discretization,
                              angle_limit=scenario.controller.max_tilt, yaw=scenario.reference_yaw)


def check_scenario(scenario: Scenario, *, params: QuadrotorParams | None = None) -> None:
    """Everything about the scenario that can be checked before building the loop:
    the path's time-parametrisation, the work limits (``limits.check_flight``) and, with
    ``tracking: feedforward``, the flat reference's tilt, inputs and rotor speeds.
    Raises ValueError ("path: ..." or "target: ...", or a ``limits.LimitError``) naming
    what is wrong; otherwise returns None."""
    nominal = QuadrotorParams() if params is None else params
    trajectory = build_trajectory(scenario)
    _check_work(scenario, trajectory, _flight_duration(scenario, trajectory), log_plan=True)
    if scenario.controller.tracking == "feedforward":
        flat = tracking_trajectory(scenario, trajectory, _flight_duration(scenario, trajectory))
        check_tracking_reference(scenario, flat, controller_model(scenario, nominal), nominal)


def tracking_trajectory(scenario: Scenario, trajectory: ReferenceTrajectory | None,
                        duration: float) -> ReferenceTrajectory:
    """The trajectory a TrackingReference flies: the path's, or a hover at the fixed target
    (with target_yaw) over the flight."""
    if trajectory is not None:
        return trajectory
    return constant_reference(scenario.fixed_target, duration, yaw=scenario.reference_yaw)


def check_tracking_reference(scenario: Scenario, trajectory: ReferenceTrajectory, model: LinearModel,
                             params: QuadrotorParams):
    """Raise ValueError (prefixed "path:" or "target:") if the flat reference breaks the
    tilt limit, the input box or the rotor limits; see ``feasibility.check_reference``."""
    try:
        return check_reference(trajectory, params, max_tilt=scenario.controller.max_tilt,
                               u_lower=model.u_lower, u_upper=model.u_upper)
    except ValueError as e:
        raise ValueError(f"{'path' if scenario.path is not None else 'target'}: {e}") from None


def initial_state(scenario: Scenario, trajectory: ReferenceTrajectory | None) -> np.ndarray:
    """x_0: the scenario's initial_state, else hover at initial_position (default: the
    origin, or the path's first point)."""
    if scenario.initial_state is not None:
        return np.array(scenario.initial_state)
    x0 = np.zeros(12)
    if scenario.initial_position is not None:
        x0[:3] = scenario.initial_position
    elif trajectory is not None:
        x0[:3] = trajectory.position(trajectory.start_time)
    if scenario.path is not None:
        x0[YAW] = scenario.path.yaw  # the path's reference starts at its yaw; a target is turned to
    return x0


def _force_source(scenario: Scenario, builder):
    force = np.array(scenario.disturbance.wind_force)
    t0 = scenario.disturbance.wind_step_time
    if t0 <= 0.0 or not np.any(force):
        return builder.AddNamedSystem("wind", ConstantVectorSource(force))
    # Breaks t0 − s, t0, t0 + s with s = max(1, t0) are far enough apart for
    # PiecewisePolynomial for any t0 > 0 (1e-300 s and 1e20 s alike); before t0 − s ≤ 0
    # the value is clamped to the first piece's, zero.
    s = max(1.0, t0)
    step = PiecewisePolynomial.ZeroOrderHold([t0 - s, t0, t0 + s], np.column_stack([np.zeros(3), force, force]))
    return builder.AddNamedSystem("wind", TrajectorySource(step))


def build_closed_loop(scenario: Scenario, *, params: QuadrotorParams | None = None,
                      log_plan: bool = True, loggers: bool = True, meshcat=None) -> ClosedLoop:
    """Wire the scenario's loop with DiagramBuilder (see the module docstring).

    Args:
        scenario: the flight.
        params: the nominal quadrotor (the controller's); the plant gets
            ``scenario.plant_errors`` applied on top. Default: the paper's.
        log_plan: also log the controller's predicted plan every tick.
        loggers: add the loggers that ``run`` reads (off for drawing the diagram).
        meshcat: draw the flight live in this Meshcat (a ``QuadrotorVisualizer`` on
            the plant's state and, for the MPC, its plan, at 30 Hz); None: no drawing.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: must be a Scenario, got {type(scenario).__name__}")
    nominal = QuadrotorParams() if params is None else params
    true_params = scenario.plant_errors.apply(nominal)
    spec = scenario.controller
    model = controller_model(scenario, nominal)
    trajectory = build_trajectory(scenario)
    duration = _flight_duration(scenario, trajectory)
    x0 = initial_state(scenario, trajectory)
    _check_work(scenario, trajectory, duration, log_plan=log_plan and loggers)
    feedforward = spec.tracking == "feedforward"
    flat_trajectory = None
    if feedforward:  # before anything is built: an infeasible reference is an error now
        flat_trajectory = tracking_trajectory(scenario, trajectory, duration)
        check_tracking_reference(scenario, flat_trajectory, model, nominal)

    builder = DiagramBuilder()
    if scenario.plant == "nonlinear":
        plant = builder.AddNamedSystem("plant", QuadrotorPlant(true_params, saturate_rotors=scenario.saturate_rotors))
    else:
        true_model = hover_linear_model(true_params, dt=scenario.dt, discretization=scenario.discretization,
                                        angle_limit=spec.max_tilt, yaw=scenario.reference_yaw)
        plant = builder.AddNamedSystem("plant", LinearQuadrotorPlant(true_model))
    wind = _force_source(scenario, builder)
    builder.Connect(wind.get_output_port(), plant.GetInputPort("external_force"))

    if spec.kind == "mpc":
        config = spec.mpc_config()
        controller = builder.AddNamedSystem("controller", MpcController(model, config))
    else:
        controller = builder.AddNamedSystem("controller", LqrController(
            model, Q=spec.Q, R=spec.R, horizon=spec.horizon))
    preview = spec.per_stage
    stages = spec.horizon + 1 if preview else 1

    dist = scenario.disturbance
    sensor = builder.AddNamedSystem("sensor", OutputSensor(
        model, offset=dist.output_offset, step_time=dist.output_step_time, noise_std=scenario.noise_std,
        seed=scenario.seed))

    ots = None
    if feedforward:
        along = spec.model == "along_reference"
        reference = builder.AddNamedSystem("tracking_reference", TrackingReference(
            flat_trajectory, model, horizon=stages - 1, disturbance_model=dist.model,
            force_law="flat" if along else "model"))
        if along:  # the table is built once, on the reference's own grid, before the flight
            linearization = builder.AddNamedSystem("reference_linearization", ReferenceLinearization(
                reference.grid_times, reference.grid_states, reference.grid_inputs, dt=scenario.dt,
                horizon=spec.horizon, params=nominal, discretization=scenario.discretization))
            builder.Connect(linearization.get_output_port_stage_model(), controller.get_input_port_stage_model())
        y_ref_port = reference.get_output_port_y_ref()
        x_ref_port, u_ref_port = reference.get_output_port_x_ref(), reference.get_output_port_u_ref()
        d_hat_port = reference.get_input_port_d_hat()
    else:
        ots = builder.AddNamedSystem("target_selection", OptimalTargetSelection(
            model, disturbance_model=dist.model, input_constraints=spec.input_constraints, stages=stages))
        if trajectory is None:
            target = np.array(scenario.fixed_target)
            reference = builder.AddNamedSystem("reference", ConstantVectorSource(target))
            y_ref_port = reference.get_output_port()
            preview_port = (builder.AddNamedSystem("reference_preview", ConstantVectorSource(
                np.tile(target, stages))).get_output_port() if preview else None)
        else:
            reference = builder.AddNamedSystem("reference", ReferenceSource(trajectory))
            y_ref_port = reference.GetOutputPort("y_ref")
            preview_port = (builder.AddNamedSystem("reference_preview", ReferencePreview(
                trajectory, dt=scenario.dt, horizon=spec.horizon)).get_output_port() if preview else None)
        builder.Connect(preview_port if preview else y_ref_port, ots.GetInputPort("y_ref"))
        x_ref_port, u_ref_port = ots.GetOutputPort("x_ref"), ots.GetOutputPort("u_ref")
        d_hat_port = ots.GetInputPort("d_hat")

    state = plant.GetOutputPort("state")
    builder.Connect(state, sensor.GetInputPort("state"))
    builder.Connect(state, controller.GetInputPort("state"))
    builder.Connect(x_ref_port, controller.GetInputPort("x_ref"))
    builder.Connect(u_ref_port, controller.GetInputPort("u_ref"))
    builder.Connect(controller.GetOutputPort("u"), plant.GetInputPort("u"))

    observer = None
    if dist.model == "output":
        observer = builder.AddNamedSystem("observer", DisturbanceObserver(model, scenario.observer_gain))
        builder.Connect(sensor.GetOutputPort("y"), observer.GetInputPort("y"))
        builder.Connect(state, observer.GetInputPort("state"))
    elif dist.model == "input":
        along = spec.model == "along_reference"
        observer = builder.AddNamedSystem("observer", InputDisturbanceObserver(
            model, scenario.observer_gain, along_reference=along, thrust_offset=dist.thrust_offset))
        if along:  # the estimate and the prediction use one model
            builder.Connect(builder.GetSubsystemByName("reference_linearization").get_output_port_first_stage_model(),
                            observer.get_input_port_stage_model())
        if dist.thrust_offset:  # the prediction and the feed-forward both compensate δT̂
            builder.Connect(observer.get_output_port_input_disturbance(), controller.get_input_port_input_disturbance())
            builder.Connect(observer.get_output_port_input_disturbance(), reference.get_input_port_input_disturbance())
        builder.Connect(state, observer.GetInputPort("state"))
        builder.Connect(controller.GetOutputPort("u"), observer.GetInputPort("u"))
        builder.Connect(observer.GetOutputPort("d_hat"), controller.GetInputPort("disturbance_force"))
    if observer is not None:
        builder.Connect(observer.GetOutputPort("d_hat"), d_hat_port)

    dt = scenario.dt
    ports = {
        "state": state, "y": sensor.GetOutputPort("y"), "d": sensor.GetOutputPort("d"), "y_ref": y_ref_port,
        "x_ref": x_ref_port, "u_ref": u_ref_port,
        "u": controller.GetOutputPort("u"), "status": controller.GetOutputPort("status"),
        "fallback": controller.GetOutputPort("fallback"), "solve_time": controller.GetOutputPort("solve_time"),
        "cost": controller.GetOutputPort("cost"), "wind": wind.get_output_port(),
    }
    if observer is not None:
        ports["d_hat"] = observer.GetOutputPort("d_hat")
    if log_plan and spec.kind == "mpc":
        ports["plan"] = controller.GetOutputPort("plan")
    sinks = {}
    for name, port in (ports.items() if loggers else ()):
        sinks[name] = LogVectorOutput(port, builder, dt)
        sinks[name].set_name(f"log_{name}")
    if meshcat is not None:
        from drake_quad.viz.visualization import QuadrotorVisualizer
        N = controller.horizon if spec.kind == "mpc" else None
        reference_points = trajectory.waypoints if trajectory is not None else None
        viz = builder.AddNamedSystem("visualizer", QuadrotorVisualizer(
            meshcat, params=true_params, horizon=N, reference_path=reference_points,
            target=scenario.fixed_target))
        builder.Connect(state, viz.get_input_port_state())
        if N is not None:
            builder.Connect(controller.GetOutputPort("plan"), viz.get_input_port_plan())
    diagram = builder.Build()
    diagram.set_name("drake_quad_closed_loop")
    return ClosedLoop(scenario=scenario, diagram=diagram, model=model, plant=plant, controller=controller, ots=ots,
                      sensor=sensor, observer=observer, reference=reference, trajectory=trajectory,
                      duration=duration, initial_state=x0, loggers=sinks)


def _set_initial_state(loop: ClosedLoop, context) -> None:
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    if isinstance(loop.plant, LinearQuadrotorPlant):
        loop.plant.set_state(plant_context, loop.initial_state)
    else:
        plant_context.SetContinuousState(loop.initial_state)


def make_simulator(loop: ClosedLoop) -> Simulator:
    """A Simulator for the loop: x_0 set, noise seeded from the scenario, integrator
    configured (error-controlled, the scenario's scheme and accuracy, steps ≤ dt)."""
    simulator = Simulator(loop.diagram)
    sc = loop.scenario
    ApplySimulatorConfig(SimulatorConfig(integration_scheme=sc.integrator, accuracy=sc.integrator_accuracy,
                                         max_step_size=sc.dt, use_error_control=True), simulator)
    context = simulator.get_mutable_context()
    loop.sensor.set_seed(context, sc.seed)
    _set_initial_state(loop, context)
    return simulator


class Watchdog:
    """Stops a flight whose simulation has gone wrong, as a Simulator monitor.

    Called after every integrator step (``Simulator.set_monitor``), it ends the
    simulation (``EventStatus.ReachedTermination``) when, per ``limits``:

    * integrator_stalled: more than MAX_STEPS_PER_TICK integrator steps within one
      control tick (an ordinary tick takes 1-20; the step is capped at dt);
    * non_finite_state: a state entry is NaN or infinite;
    * tumbled: |φ| or |θ| reaches ``verdict.TUMBLE_ANGLE`` (90°);
    * body_rate_runaway: |p|, |q| or |r| beyond MAX_BODY_RATE;
    * position_runaway: farther from the start than RUNAWAY_FACTOR × the task's scale
      (the largest distance from the start to a reference point), and at least
      RUNAWAY_MIN_DISTANCE.

    ``stop`` is then {"code", "text", "time"}; None while all is well.
    """

    def __init__(self, loop: ClosedLoop, integrator):
        self.loop, self.integrator = loop, integrator
        self.dt = loop.model.dt
        self.start = np.asarray(loop.initial_state[POSITION], float)
        if loop.trajectory is not None:
            points = np.asarray(loop.trajectory.waypoints, float)
        else:
            points = np.asarray(loop.scenario.fixed_target, float)[None, :]
        scale = float(np.max(np.linalg.norm(points - self.start, axis=1)))
        self.runaway = max(limits.RUNAWAY_FACTOR.value() * scale, limits.RUNAWAY_MIN_DISTANCE.value())
        self.max_steps = limits.MAX_STEPS_PER_TICK.value()
        self.max_rate = limits.MAX_BODY_RATE.value()
        self.stop: dict | None = None
        self._tick, self._steps_at_tick = -1, 0
        self._port = loop.plant.GetOutputPort("state")

    def _trip(self, code: str, text: str, t: float):
        self.stop = {"code": code, "text": f"{text} at t = {t:.3f} s; the simulation was stopped", "time": t}
        return EventStatus.ReachedTermination(self.loop.diagram, self.stop["text"])

    def __call__(self, root_context):
        t = root_context.get_time()
        x = self._port.Eval(self.loop.plant.GetMyContextFromRoot(root_context))
        if not np.all(np.isfinite(x)):
            return self._trip("non_finite_state", "the state is not finite", t)
        tilt = max(abs(x[ROLL]), abs(x[PITCH]))
        if tilt >= TUMBLE_ANGLE:
            return self._trip("tumbled", f"roll or pitch reached {np.degrees(tilt):.0f}° (control lost)", t)
        rate = float(np.max(np.abs(x[BODY_RATES])))
        if rate > self.max_rate:
            return self._trip("body_rate_runaway", f"a body rate reached {rate:.3g} rad/s (limit {self.max_rate:g}; "
                              f"{limits.MAX_BODY_RATE.env} raises it)", t)
        distance = float(np.linalg.norm(x[POSITION] - self.start))
        if distance > self.runaway:
            return self._trip("position_runaway", f"the vehicle is {distance:.3g} m from its start (limit "
                              f"{self.runaway:.3g} m)", t)
        steps = self.integrator.get_num_steps_taken()
        tick = int(np.floor(t / self.dt + 1e-9))
        if tick != self._tick:
            self._tick, self._steps_at_tick = tick, steps
        elif steps - self._steps_at_tick > self.max_steps:
            return self._trip("integrator_stalled", f"{steps - self._steps_at_tick} integrator steps within one "
                              f"control tick (limit {self.max_steps}; {limits.MAX_STEPS_PER_TICK.env} raises it)", t)
        return EventStatus.Succeeded()


def _advance(simulator, loop: ClosedLoop, watchdog: Watchdog | None, progress) -> dict | None:
    """Advance to one sample beyond the last row (the held outputs of row k are read at
    t_{k+1}); returns the stop record if the flight was stopped early."""
    K, dt = loop.num_ticks, loop.model.dt
    t_end = K * dt + 0.25 * dt
    step = max(dt, round(1.0 / dt) * dt)
    t = 0.0
    while t < t_end:
        t = min(t + step, t_end)
        try:
            simulator.AdvanceTo(t)
        except (MpcInfeasibleError, TargetUnreachableError):
            raise  # the user asked for strict mode
        except (RuntimeError, ValueError) as e:  # a Drake-internal failure, a diverged state
            now = simulator.get_context().get_time()
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            return {"code": "simulation_error", "text": f"{first[:300]} at t = {now:.3f} s", "time": now}
        if watchdog is not None and watchdog.stop is not None:
            return watchdog.stop
        if progress is not None:
            progress(min(1.0, t / t_end))
    return None


def run(loop: ClosedLoop, *, progress=None, watchdog: bool = True,
        realtime_rate: float | None = None) -> SimulationResult:
    """Simulate a built loop and collect its logs into a SimulationResult.

    Args:
        progress: optional callable(fraction_done) called about every simulated second.
        realtime_rate: fly no faster than this many simulated seconds per wall second
            (e.g. 1.0 for a live view); None: as fast as possible.
        watchdog: stop the flight early when its simulation goes wrong (see
            ``Watchdog``); the result then holds the ticks up to the stop, and its
            metrics the record ("watchdog") and the verdict "failed".
    """
    if not loop.loggers:
        raise ValueError("loop: built with loggers=False; build_closed_loop(scenario) to simulate it")
    simulator = make_simulator(loop)
    if realtime_rate is not None:
        simulator.set_target_realtime_rate(v.positive_finite("realtime_rate", realtime_rate))
    dog = Watchdog(loop, simulator.get_integrator()) if watchdog else None
    if dog is not None:
        simulator.set_monitor(dog)
    try:
        simulator.Initialize()
        stop = _advance(simulator, loop, dog, progress)
    finally:
        if dog is not None:
            # The monitor (held in C++) refers to the loop and the integrator, which keep the
            # simulator alive: a cycle the garbage collector cannot see. Break it.
            simulator.clear_monitor()
            dog.integrator = None
    context = simulator.get_context()
    data = {name: log.FindLog(context).data().T for name, log in loop.loggers.items()}
    times = loop.loggers["state"].FindLog(context).sample_times()
    K = loop.num_ticks
    if stop is None and len(times) < K + 1:
        raise RuntimeError(f"simulate: expected {K + 1} log samples, got {len(times)}")
    if stop is not None:
        # Stopped between two samples: the held outputs of the last logged row are the
        # ones on the ports now (the controller has not updated since).
        K = min(len(times), K)
        for name, log in loop.loggers.items():
            if len(data[name]) < K + 1:
                now = log.get_input_port().Eval(log.GetMyContextFromRoot(context))
                data[name] = np.vstack([data[name], np.asarray(now, float)[None, :]])
    now, held = slice(0, K), slice(1, K + 1)
    N = loop.controller.horizon
    plan = data["plan"][held].reshape(K, N + 1, 12) if "plan" in data else np.zeros((K, 0, 12))
    result = SimulationResult(
        t=times[now], state=data["state"][now], u=data["u"][held], y=data["y"][now],
        y_ref=data["y_ref"][now], d=data["d"][now],
        d_hat=data["d_hat"][now] if "d_hat" in data else np.zeros((K, 3)),
        x_ref=data["x_ref"][now][:, :12], u_ref=data["u_ref"][now][:, :4],
        status=data["status"][held][:, 0], fallback=data["fallback"][held][:, 0],
        solve_time=data["solve_time"][held][:, 0], cost=data["cost"][held][:, 0], plan=plan,
        scenario=loop.scenario, wind=data["wind"][now],
    )
    spec = loop.scenario.controller
    result.metrics = summarize(result, loop.model, Q=spec.Q, R=spec.R,
                               input_constraints=spec.input_constraints,
                               disturbance_model=loop.scenario.disturbance.model, stop=stop)
    result.metrics["duration"] = loop.duration
    return result


def simulate(scenario: Scenario, *, progress=None, log_plan: bool = True,
             params: QuadrotorParams | None = None) -> SimulationResult:
    """Build the scenario's loop and fly it; one row per control tick (see SimulationResult)."""
    return run(build_closed_loop(scenario, params=params, log_plan=log_plan), progress=progress)


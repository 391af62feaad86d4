"""The closed loop of Algorithm 1 as a Drake diagram, ``simulate_loop`` and ``simulate``.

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
target of tick k, but the controller's held outputs of tick k−1. ``simulate_loop``
therefore takes the held outputs of row k from the sample at t_{k+1}.

``build_closed_loop`` adds one subsystem at a time (``_add_plant``, ``_add_controller``,
``_add_sensor``, ``_add_reference_chain``, ``_add_observer``, ``_add_loggers``,
``_add_visualizer``), each wired through the systems' named port accessors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.control.mpc import MpcInfeasibleError
from drake_quad.control.target_selection import OptimalTargetSelection, TargetUnreachableError
from drake_quad.estimation.drag_estimator import RotorDragEstimator
from drake_quad.estimation.observer import DisturbanceObserver, InputDisturbanceObserver
from drake_quad.estimation.observer_design import EstimatorSpec, design_observer_gain
from drake_quad.estimation.sensor import OutputSensor
from drake_quad.estimation.state_sensor import StateSensor
from drake_quad.evaluation.metrics import flight_metrics
from drake_quad.io import validation as v
from drake_quad.io.blas_threads import single_blas_thread
from drake_quad.model.input_delay import InputDelay
from drake_quad.model.linear_model import LinearModel, hover_linear_model
from drake_quad.model.linear_plant import LinearQuadrotorPlant
from drake_quad.model.motor_lag import MotorLag
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.model.rotor_drag import add_rotor_drag
from drake_quad.reference.linearization import ReferenceLinearization
from drake_quad.reference.sources import ReferencePreview, ReferenceSource
from drake_quad.reference.tracking_reference import TrackingReference
from drake_quad.reference.trajectories import ReferenceTrajectory
from drake_quad.simulation.flight_setup import (
    build_trajectory,
    check_tracking_reference,
    check_work,
    controller_model,
    flight_duration,
    initial_state,
    make_controller,
    reference_peaks,
    tracking_trajectory,
)
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import Scenario
from drake_quad.simulation.watchdog import Watchdog

__all__ = [
    "ClosedLoop",
    "build_closed_loop",
    "make_simulator",
    "simulate",
    "simulate_loop",
]


@dataclass(eq=False)
class ClosedLoop:
    """A built closed loop: the diagram, its named parts, and what ``simulate_loop`` needs.

    Attributes:
        scenario: the resolved Scenario it was built from (``Scenario.resolved()``).
        diagram: the Drake Diagram.
        model: the controller's linear model (nominal parameters).
        plant, controller, sensor: the systems; observer may be None ("none").
        ots: the OptimalTargetSelection (None with ``tracking: feedforward``).
        reference: the y_ref source (ConstantVectorSource, ReferenceSource, or the
            TrackingReference with ``tracking: feedforward``).
        trajectory: the ReferenceTrajectory for a path, else None.
        duration: simulated time, s; initial_state: x_0 (12,).
        loggers: VectorLogSink per logged signal name.
        vehicle: the systems of the realistic vehicle in the loop, by name ("rotor_drag",
            "input_delay", "motor_lag", "state_sensor"; only those the scenario has).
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
    vehicle: dict = field(default_factory=dict)

    @property
    def num_ticks(self) -> int:
        """Rows of the result: t_k = k·dt, k = 0 … round(duration/dt)."""
        return int(round(self.duration / self.model.dt)) + 1


@dataclass
class _ReferenceChain:
    """What the reference chain gives the rest of the loop: its systems and its ports."""

    reference: object  # the y_ref source, or the TrackingReference
    ots: object  # OptimalTargetSelection, or None (feedforward)
    linearization: object  # ReferenceLinearization, or None
    y_ref: object  # output ports ...
    x_ref: object
    u_ref: object
    d_hat: object  # ... and the input port the observer's d̂ feeds


# -- one helper per subsystem -----------------------------------------------------------------

def _add_plant(builder, scenario: Scenario, true_params: QuadrotorParams):
    """The true plant (with plant_errors applied), and the wind (with the rotor drag, if
    any) on its external_force port."""
    if scenario.plant == "nonlinear":
        plant = builder.AddNamedSystem("plant", QuadrotorPlant(true_params, saturate_rotors=scenario.saturate_rotors))
    else:
        true_model = hover_linear_model(true_params, dt=scenario.dt, discretization=scenario.discretization,
                                        angle_limit=scenario.controller.max_tilt, yaw=scenario.reference_yaw)
        plant = builder.AddNamedSystem("plant", LinearQuadrotorPlant(true_model))
    wind = _add_wind(builder, scenario)
    drag = _add_rotor_drag(builder, scenario, plant, wind, true_params)
    return plant, wind, drag


def _add_rotor_drag(builder, scenario: Scenario, plant, wind, true_params: QuadrotorParams):
    """With plant_errors.rotor_drag: RotorDrag on the plant's state (the true mass scales
    it), summed with the wind into external_force; else the wind alone."""
    return add_rotor_drag(builder, plant, wind.get_output_port(), scenario.plant_errors.rotor_drag,
                          params=true_params)


def _add_actuators(builder, scenario: Scenario, controller, nominal: QuadrotorParams,
                   true_params: QuadrotorParams) -> dict:
    """The controller's u to the plant's u, through the input delay and the motor lag when
    plant_errors has them (u → InputDelay → MotorLag → plant). Both start at the nominal
    hover input, what the controller commanded before t = 0. Returns ({name: system}, the
    port that drives the plant's u); the observers keep reading the commanded u."""
    errors, systems = scenario.plant_errors, {}
    u = controller.get_output_port_u()
    if errors.input_delay > 0.0:
        systems["input_delay"] = builder.AddNamedSystem("input_delay", InputDelay(
            errors.input_delay, period=scenario.dt, params=nominal, require_multiple=scenario.plant == "linear"))
        builder.Connect(u, systems["input_delay"].get_input_port_u())
        u = systems["input_delay"].get_output_port_u_delayed()
    if errors.motor_time_constant > 0.0:
        systems["motor_lag"] = builder.AddNamedSystem("motor_lag", MotorLag(
            errors.motor_time_constant, params=true_params, initial_input=nominal.hover_input))
        builder.Connect(u, systems["motor_lag"].get_input_port_u())
        u = systems["motor_lag"].get_output_port_u_applied()
    return systems, u


def _add_state_sensor(builder, scenario: Scenario, plant):
    """(the StateSensor or None, the state port the controller and the observers read):
    with state_noise_std the sensor's seeded measured_state, else the plant's state."""
    if not any(scenario.state_noise_std):
        return None, plant.get_output_port_state()
    sensor = builder.AddNamedSystem("state_sensor", StateSensor(scenario.state_noise_std, period=scenario.dt,
                                                                seed=scenario.seed))
    builder.Connect(plant.get_output_port_state(), sensor.get_input_port_state())
    return sensor, sensor.get_output_port_measured_state()


def _add_wind(builder, scenario: Scenario):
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


def _add_controller(builder, scenario: Scenario, model: LinearModel):
    return builder.AddNamedSystem("controller", make_controller(scenario, model))


def _add_sensor(builder, scenario: Scenario, model: LinearModel):
    dist = scenario.disturbance
    return builder.AddNamedSystem("sensor", OutputSensor(
        model, offset=dist.output_offset, step_time=dist.output_step_time, noise_std=scenario.noise_std,
        seed=scenario.seed))


def _add_tracking_reference(builder, scenario: Scenario, model: LinearModel, nominal: QuadrotorParams,
                            flat_trajectory: ReferenceTrajectory, controller) -> _ReferenceChain:
    """feedforward: the flat state and input per stage (and, along the reference, the
    stage models), no target selection."""
    spec = scenario.controller
    along = spec.model == "along_reference"
    stages = spec.mpc.horizon + 1 if spec.per_stage else 1
    reference = builder.AddNamedSystem("tracking_reference", TrackingReference(
        flat_trajectory, model, horizon=stages - 1, disturbance_model=scenario.disturbance.model,
        force_law="flat" if along else "model"))
    linearization = None
    if along:  # the table is built once, on the reference's own grid, before the flight
        linearization = builder.AddNamedSystem("reference_linearization", ReferenceLinearization(
            reference.grid_times, reference.grid_states, reference.grid_inputs, dt=scenario.dt,
            horizon=spec.mpc.horizon, params=nominal, discretization=scenario.discretization))
        builder.Connect(linearization.get_output_port_stage_model(), controller.get_input_port_stage_model())
    return _ReferenceChain(reference=reference, ots=None, linearization=linearization,
                           y_ref=reference.get_output_port_y_ref(), x_ref=reference.get_output_port_x_ref(),
                           u_ref=reference.get_output_port_u_ref(), d_hat=reference.get_input_port_d_hat())


def _add_target_selection(builder, scenario: Scenario, model: LinearModel,
                          trajectory: ReferenceTrajectory | None) -> _ReferenceChain:
    """target / preview: y_ref (one, or one per stage) → OptimalTargetSelection."""
    spec = scenario.controller
    preview = spec.per_stage
    stages = spec.mpc.horizon + 1 if preview else 1
    ots = builder.AddNamedSystem("target_selection", OptimalTargetSelection(
        model, disturbance_model=scenario.disturbance.model, input_constraints=spec.mpc.input_constraints,
        stages=stages))
    if trajectory is None:
        target = np.array(scenario.fixed_target)
        reference = builder.AddNamedSystem("reference", ConstantVectorSource(target))
        y_ref = reference.get_output_port()
        ots_input = y_ref if not preview else builder.AddNamedSystem(
            "reference_preview", ConstantVectorSource(np.tile(target, stages))).get_output_port()
    else:
        reference = builder.AddNamedSystem("reference", ReferenceSource(trajectory))
        y_ref = reference.get_output_port_y_ref()
        ots_input = y_ref if not preview else builder.AddNamedSystem("reference_preview", ReferencePreview(
            trajectory, dt=scenario.dt, horizon=spec.mpc.horizon)).get_output_port_y_ref_preview()
    builder.Connect(ots_input, ots.get_input_port_y_ref())
    return _ReferenceChain(reference=reference, ots=ots, linearization=None, y_ref=y_ref,
                           x_ref=ots.get_output_port_x_ref(), u_ref=ots.get_output_port_u_ref(),
                           d_hat=ots.get_input_port_d_hat())


def _add_reference_chain(builder, scenario: Scenario, model: LinearModel, nominal: QuadrotorParams,
                         trajectory: ReferenceTrajectory | None, flat_trajectory: ReferenceTrajectory | None,
                         controller) -> _ReferenceChain:
    """The reference chain of ``controller.tracking``, connected to the controller's x_ref, u_ref."""
    if scenario.controller.tracking == "feedforward":
        chain = _add_tracking_reference(builder, scenario, model, nominal, flat_trajectory, controller)
    else:
        chain = _add_target_selection(builder, scenario, model, trajectory)
    builder.Connect(chain.x_ref, controller.get_input_port_x_ref())
    builder.Connect(chain.u_ref, controller.get_input_port_u_ref())
    return chain


def observer_gain(scenario: Scenario, model: LinearModel):
    """The observer's L: ``observer_gain``·I when given, else the force observer's
    steady-state Kalman gain designed from ``estimator`` (``design_observer_gain``; its
    measurement_std defaults to the scenario's state_noise_std). ``scenario`` resolved."""
    if scenario.observer_gain is not None:
        return scenario.observer_gain
    spec = scenario.estimator.with_measurement_std(scenario.state_noise_std)
    return design_observer_gain(model, spec, thrust_offset=scenario.disturbance.thrust_offset)


def _add_observer(builder, scenario: Scenario, model: LinearModel, state, sensor, controller,
                  chain: _ReferenceChain):
    """The observer of ``disturbance.model`` (None for "none") on the measured ``state``
    port and the commanded u, feeding d̂ to the chain."""
    dist = scenario.disturbance
    if dist.model == "none":
        return None
    if dist.model == "output":
        observer = builder.AddNamedSystem("observer", DisturbanceObserver(model, observer_gain(scenario, model)))
        builder.Connect(sensor.get_output_port_y(), observer.get_input_port_y())
    else:
        along = chain.linearization is not None
        observer = builder.AddNamedSystem("observer", InputDisturbanceObserver(
            model, observer_gain(scenario, model), along_reference=along, thrust_offset=dist.thrust_offset))
        if along:  # the estimate and the prediction use one model
            builder.Connect(chain.linearization.get_output_port_first_stage_model(),
                            observer.get_input_port_stage_model())
        if dist.thrust_offset:  # the prediction and the feed-forward both compensate δT̂
            builder.Connect(observer.get_output_port_input_disturbance(), controller.get_input_port_input_disturbance())
            builder.Connect(observer.get_output_port_input_disturbance(),
                            chain.reference.get_input_port_input_disturbance())
        builder.Connect(controller.get_output_port_u(), observer.get_input_port_u())
        builder.Connect(observer.get_output_port_d_hat(), controller.get_input_port_disturbance_force())
    builder.Connect(state, observer.get_input_port_state())
    builder.Connect(observer.get_output_port_d_hat(), chain.d_hat)
    return observer


def _add_drag_estimator(builder, scenario: Scenario, model: LinearModel, state, observer,
                        chain: _ReferenceChain):
    """A RotorDragEstimator on the force estimate, feeding the linearization along the reference
    (``disturbance.rotor_drag``; its memory and prior from ``estimator``, or that group's
    defaults under a hand-set ``observer_gain``); None otherwise."""
    if not scenario.disturbance.rotor_drag or observer is None or chain.linearization is None:
        return None
    spec = scenario.estimator or EstimatorSpec()
    estimator = builder.AddNamedSystem("drag_estimator", RotorDragEstimator(
        dt=scenario.dt, params=model.params, memory=spec.rotor_drag_memory, prior_std=spec.rotor_drag_prior_std,
        horizontal_only=bool(scenario.disturbance.thrust_offset)))
    builder.Connect(state, estimator.get_input_port_state())
    builder.Connect(observer.get_output_port_d_hat(), estimator.get_input_port_d_hat())
    builder.Connect(estimator.get_output_port_drag_coefficient(), chain.linearization.get_input_port_drag_coefficient())
    return estimator


def _add_loggers(builder, scenario: Scenario, *, plant, wind, sensor, state_sensor, controller, observer,
                 chain: _ReferenceChain, log_plan: bool) -> dict:
    """One VectorLogSink per signal ``simulate_loop`` reads, sampled every dt (the true
    state, and with a StateSensor the measured one too)."""
    ports = {
        "state": plant.get_output_port_state(), "y": sensor.get_output_port_y(), "d": sensor.get_output_port_d(),
        "y_ref": chain.y_ref, "x_ref": chain.x_ref, "u_ref": chain.u_ref,
        "u": controller.get_output_port_u(), "status": controller.get_output_port_status(),
        "fallback": controller.get_output_port_fallback(), "solve_time": controller.get_output_port_solve_time(),
        "cost": controller.get_output_port_cost(), "wind": wind.get_output_port(),
    }
    if observer is not None:
        ports["d_hat"] = observer.get_output_port_d_hat()
    if state_sensor is not None:
        ports["measured_state"] = state_sensor.get_output_port_measured_state()
    if log_plan and scenario.controller.kind == "mpc":
        ports["plan"] = controller.get_output_port_plan()
    sinks = {}
    for name, port in ports.items():
        sinks[name] = LogVectorOutput(port, builder, scenario.dt)
        sinks[name].set_name(f"log_{name}")
    return sinks


def _add_visualizer(builder, meshcat, scenario: Scenario, *, plant, controller, true_params,
                    trajectory: ReferenceTrajectory | None) -> None:
    """A QuadrotorVisualizer on the plant's state and, for the MPC, its plan (30 Hz)."""
    from drake_quad.viz.meshcat_visualizer import QuadrotorVisualizer
    N = controller.horizon if scenario.controller.kind == "mpc" else None
    viz = builder.AddNamedSystem("visualizer", QuadrotorVisualizer(
        meshcat, params=true_params, horizon=N, reference_path=trajectory.waypoints if trajectory is not None else None,
        target=scenario.fixed_target))
    builder.Connect(plant.get_output_port_state(), viz.get_input_port_state())
    if N is not None:
        builder.Connect(controller.get_output_port_plan(), viz.get_input_port_plan())


@single_blas_thread()  # small matrices: one BLAS thread (io/blas_threads.py; DRAKE_QUAD_BLAS_THREADS)
def build_closed_loop(scenario: Scenario, *, params: QuadrotorParams | None = None,
                      log_plan: bool = True, loggers: bool = True, meshcat=None) -> ClosedLoop:
    """Wire the scenario's loop with DiagramBuilder (see the module docstring).

    Args:
        scenario: the flight (resolved first: ``Scenario.resolved()``).
        params: the nominal quadrotor (the controller's); the plant gets
            ``scenario.plant_errors`` applied on top. Default: the paper's.
        log_plan: also log the controller's predicted plan every tick.
        loggers: add the loggers that ``simulate_loop`` reads (off for drawing the diagram).
        meshcat: draw the flight live in this Meshcat (a ``QuadrotorVisualizer`` on
            the plant's state and, for the MPC, its plan, at 30 Hz); None: no drawing.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: must be a Scenario, got {type(scenario).__name__}")
    scenario = scenario.resolved()
    nominal = QuadrotorParams() if params is None else params
    true_params = scenario.plant_errors.apply(nominal)
    model = controller_model(scenario, nominal)
    trajectory = build_trajectory(scenario)
    duration = flight_duration(scenario, trajectory)
    x0 = initial_state(scenario, trajectory)
    check_work(scenario, trajectory, duration, log_plan=log_plan and loggers)
    flat_trajectory = None
    if scenario.controller.tracking == "feedforward":  # before anything is built: refuse an infeasible reference
        flat_trajectory = tracking_trajectory(scenario, trajectory, duration)
        check_tracking_reference(scenario, flat_trajectory, model, nominal)

    builder = DiagramBuilder()
    plant, wind, drag = _add_plant(builder, scenario, true_params)
    state_sensor, measured = _add_state_sensor(builder, scenario, plant)
    controller = _add_controller(builder, scenario, model)
    builder.Connect(measured, controller.get_input_port_state())
    vehicle, applied = _add_actuators(builder, scenario, controller, nominal, true_params)
    builder.Connect(applied, plant.get_input_port_u())
    sensor = _add_sensor(builder, scenario, model)
    builder.Connect(plant.get_output_port_state(), sensor.get_input_port_state())
    chain = _add_reference_chain(builder, scenario, model, nominal, trajectory, flat_trajectory, controller)
    observer = _add_observer(builder, scenario, model, measured, sensor, controller, chain)
    _add_drag_estimator(builder, scenario, model, measured, observer, chain)
    sinks = _add_loggers(builder, scenario, plant=plant, wind=wind, sensor=sensor, state_sensor=state_sensor,
                         controller=controller, observer=observer, chain=chain, log_plan=log_plan) if loggers else {}
    vehicle.update({name: system for name, system in (("rotor_drag", drag), ("state_sensor", state_sensor))
                    if system is not None})
    if meshcat is not None:
        _add_visualizer(builder, meshcat, scenario, plant=plant, controller=controller, true_params=true_params,
                        trajectory=trajectory)
    diagram = builder.Build()
    diagram.set_name("drake_quad_closed_loop")
    return ClosedLoop(scenario=scenario, diagram=diagram, model=model, plant=plant, controller=controller,
                      ots=chain.ots, sensor=sensor, observer=observer, reference=chain.reference,
                      trajectory=trajectory, duration=duration, initial_state=x0, loggers=sinks, vehicle=vehicle)


# -- flying it ----------------------------------------------------------------------------------

def _set_initial_state(loop: ClosedLoop, context) -> None:
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    if isinstance(loop.plant, LinearQuadrotorPlant):
        loop.plant.set_state(plant_context, loop.initial_state)
    else:
        plant_context.SetContinuousState(loop.initial_state)


def make_simulator(loop: ClosedLoop) -> Simulator:
    """A Simulator for the loop: x_0 set, noise seeded from the scenario, the integrator
    configured by ``scenario.simulator_config`` (``ApplySimulatorConfig``)."""
    simulator = Simulator(loop.diagram)
    ApplySimulatorConfig(loop.scenario.simulator_config, simulator)
    context = simulator.get_mutable_context()
    loop.sensor.set_seed(context, loop.scenario.seed)
    if "state_sensor" in loop.vehicle:
        state_sensor = loop.vehicle["state_sensor"]
        state_sensor.set_seed(state_sensor.GetMyMutableContextFromRoot(context), loop.scenario.seed)
    _set_initial_state(loop, context)
    return simulator


def _watchdog(loop: ClosedLoop, simulator) -> Watchdog:
    if loop.trajectory is not None:
        points = loop.trajectory.waypoints
    else:
        points = np.asarray(loop.scenario.fixed_target, float)[None, :]
    return Watchdog(plant=loop.plant, diagram=loop.diagram, integrator=simulator.get_integrator(),
                    dt=loop.model.dt, start=loop.initial_state[:3], task_points=points)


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


def _collect(loop: ClosedLoop, context, stop: dict | None) -> SimulationResult:
    """The logs as a SimulationResult, one row per tick (up to the stop, if any)."""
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
    return SimulationResult(
        t=times[now], state=data["state"][now], u=data["u"][held], y=data["y"][now],
        y_ref=data["y_ref"][now], d=data["d"][now],
        d_hat=data["d_hat"][now] if "d_hat" in data else np.zeros((K, 3)),
        x_ref=data["x_ref"][now][:, :12], u_ref=data["u_ref"][now][:, :4],
        status=data["status"][held][:, 0], fallback=data["fallback"][held][:, 0],
        solve_time=data["solve_time"][held][:, 0], cost=data["cost"][held][:, 0], plan=plan,
        scenario=loop.scenario, wind=data["wind"][now],
        measured_state=data["measured_state"][now] if "measured_state" in data else None,
    )


@single_blas_thread()
def simulate_loop(loop: ClosedLoop, *, progress=None, watchdog: bool = True,
                  realtime_rate: float | None = None, simulator: Simulator | None = None) -> SimulationResult:
    """Simulate a built loop and collect its logs into a SimulationResult.

    Args:
        simulator: a fresh ``make_simulator(loop)`` to fly with (e.g. to read its
            integrator's statistics afterwards); default: a new one.
        progress: optional callable(fraction_done) called about every simulated second.
        realtime_rate: fly no faster than this many simulated seconds per wall second
            (e.g. 1.0 for a live view); None: the scenario's simulator_config says
            (``target_realtime_rate``, 0 = as fast as possible).
        watchdog: stop the flight early when its simulation goes wrong (see
            ``Watchdog``); the result then holds the ticks up to the stop, and its
            metrics the record ("watchdog") and the verdict "failed".
    """
    if not loop.loggers:
        raise ValueError("loop: built with loggers=False; build_closed_loop(scenario) to simulate it")
    simulator = make_simulator(loop) if simulator is None else simulator
    if realtime_rate is not None:
        simulator.set_target_realtime_rate(v.positive_finite("realtime_rate", realtime_rate))
    dog = _watchdog(loop, simulator) if watchdog else None
    if dog is not None:
        simulator.set_monitor(dog)
    try:
        simulator.Initialize()
        stop = _advance(simulator, loop, dog, progress)
    finally:
        if dog is not None:  # the monitor, held in C++, keeps the simulator alive: break the cycle
            simulator.clear_monitor()
            dog.release()
    result = _collect(loop, simulator.get_context(), stop)
    spec = loop.scenario.controller
    result.metrics = flight_metrics(result, loop.model, Q=spec.mpc.Q, R=spec.mpc.R,
                                    input_constraints=spec.mpc.input_constraints,
                                    disturbance_model=loop.scenario.disturbance.model, stop=stop,
                                    trajectory=loop.trajectory)
    result.metrics["duration"] = loop.duration
    if loop.trajectory is not None:
        speed, acceleration = reference_peaks(loop.trajectory)
        result.metrics.update(reference_peak_speed=speed, reference_peak_acceleration=acceleration)
    return result


def simulate(scenario: Scenario, *, progress=None, log_plan: bool = True,
             params: QuadrotorParams | None = None) -> SimulationResult:
    """Build the scenario's loop and fly it; one row per control tick (see SimulationResult)."""
    return simulate_loop(build_closed_loop(scenario, params=params, log_plan=log_plan), progress=progress)

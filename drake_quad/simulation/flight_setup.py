"""What a flight needs before its diagram is built, and the checks that come first.

``build_trajectory`` (the path's time-parametrised reference), ``flight_duration``,
``initial_state``, ``controller_model`` (the controller's hover model) and
``check_scenario`` (everything about a scenario that can be refused before any work:
the path, the work limits, the flat reference's feasibility). ``build_closed_loop``
uses each of them; a caller can run ``check_scenario`` alone, e.g. before making an
output folder.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from drake_quad.io import work_limits as limits
from drake_quad.model.linear_model import LinearModel, hover_linear_model
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import YAW
from drake_quad.reference.feasibility import check_reference
from drake_quad.reference.paths import path_from_spec
from drake_quad.reference.trajectories import ReferenceTrajectory, constant_reference, time_parametrize
from drake_quad.simulation.scenario import PathSpec, Scenario

__all__ = [
    "PATH_SETTLE_TIME",
    "TARGET_DURATION",
    "build_trajectory",
    "check_scenario",
    "check_tracking_reference",
    "check_work",
    "controller_model",
    "make_controller",
    "flight_duration",
    "initial_state",
    "tracking_trajectory",
]

PATH_SETTLE_TIME = 5.0  # s flown after a path's end when the scenario gives no duration
TARGET_DURATION = 10.0  # s, the paper's point-to-point runs (100 steps)


def build_trajectory(scenario: Scenario) -> ReferenceTrajectory | None:
    """The path's time-parametrised reference, or None for a fixed target.

    Errors of the time-parametrisation (e.g. waypoints too close for min_snap) are
    prefixed "path:". The last few trajectories are cached by their PathSpec (and the
    waypoint file's size and modification time), since a min_snap allocation takes a
    fraction of a second and ``check_scenario`` builds the same one the flight uses.
    """
    if scenario.path is None:
        return None
    spec = scenario.resolved().path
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


def flight_duration(scenario: Scenario, trajectory: ReferenceTrajectory | None) -> float:
    """The simulated time, s: ``duration``, else the path's end + PATH_SETTLE_TIME, else
    TARGET_DURATION."""
    if scenario.duration is not None:
        return scenario.duration
    if trajectory is not None:
        return trajectory.end_time + PATH_SETTLE_TIME
    return TARGET_DURATION


def check_work(scenario: Scenario, trajectory: ReferenceTrajectory | None, duration: float, *,
               log_plan: bool) -> None:
    """The limits on ticks and memory (``limits.check_flight``) of a resolved scenario,
    before anything is built."""
    spec = scenario.controller
    solver = spec.mpc_config().resolved_solver if spec.kind == "mpc" else None
    stages = spec.mpc.horizon + 1 if spec.per_stage else 1
    limits.check_flight(duration=duration, dt=scenario.dt, horizon=spec.mpc.horizon, solver=solver,
                        log_plan=log_plan and spec.kind == "mpc", stages=stages,
                        duration_field="duration" if scenario.duration is not None
                        else "duration (the path's, + 5 s)" if trajectory is not None else "duration (default)")


def controller_model(scenario: Scenario, params: QuadrotorParams) -> LinearModel:
    """The controller's hover model: the scenario's dt and discretization, |φ|, |θ| ≤
    controller.max_tilt, linearized at the reference's yaw."""
    return hover_linear_model(params, dt=scenario.dt, discretization=scenario.resolved().discretization,
                              angle_limit=scenario.controller.max_tilt, yaw=scenario.reference_yaw)


def make_controller(scenario: Scenario, model: LinearModel):
    """The controller system of a resolved scenario (MpcController or LqrController) on ``model``."""
    from drake_quad.control.lqr import LqrController
    from drake_quad.control.mpc import MpcController

    spec = scenario.controller
    if spec.kind == "mpc":
        return MpcController(model, spec.mpc_config())
    return LqrController(model, Q=spec.mpc.Q, R=spec.mpc.R, horizon=spec.mpc.horizon)


def check_scenario(scenario: Scenario, *, params: QuadrotorParams | None = None) -> None:
    """Everything about the scenario that can be checked before building the loop:
    the path's time-parametrisation, the work limits (``limits.check_flight``) and, with
    ``tracking: feedforward``, the flat reference's tilt, inputs and rotor speeds.
    Raises ValueError ("path: ..." or "target: ...", or a ``limits.LimitError``) naming
    what is wrong; otherwise returns None."""
    scenario = scenario.resolved()
    nominal = QuadrotorParams() if params is None else params
    trajectory = build_trajectory(scenario)
    duration = flight_duration(scenario, trajectory)
    check_work(scenario, trajectory, duration, log_plan=True)
    if scenario.controller.tracking == "feedforward":
        flat = tracking_trajectory(scenario, trajectory, duration)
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

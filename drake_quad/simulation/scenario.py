"""Scenario: one closed-loop flight, as a frozen dataclass or a YAML file.

Example (every key optional; unknown keys are errors naming the key and file)::

    plant: nonlinear              # or: linear (the published code's loop)
    dt: 0.1                       # s, control period
    duration: 30.0                # s
    initial_position: [0.0, 0.0, 0.0]
    target: [1.0, 1.0, 1.0]       # a fixed y_ref ... or a path:
    # target_yaw: 0.0            # rad, the fixed target's yaw (default: 0)
    # path: {shape: lissajous, profile: bang_bang, v_max: 1.0, a_max: 1.0, subsample: 4, yaw: 0.0}
    controller:
      kind: mpc                   # or: lqr
      tracking: target            # or: preview, feedforward
      max_tilt: 0.349
      mpc: {horizon: 5, terminal: cost+set, beta: 1.0, Q: 0.1, R: 0.01}   # MpcConfig, as it is
    disturbance: {output_offset: [0.0, 0.5, 0.0], output_step_time: 0.0, wind_force: [0, 0, 0], model: output}
    noise_std: 0.01               # m, measurement noise per axis
    observer_gain: 0.1            # L = 0.1·I
    seed: 0
    simulator_config: {integration_scheme: runge_kutta5, accuracy: 1.0e-8}  # Drake's SimulatorConfig

Fields typed ``Optional[...] = None`` that ``presets.RESOLVED_FIELDS`` lists are "not
given" when None; ``Scenario.resolved()`` fills them (``presets.resolve``), and the
resolved scenario is what flies.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Optional, Union

import numpy as np
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from drake_quad.control.mpc_config import PREDICTION_MODELS, MpcConfig
from drake_quad.estimation.observer_design import EstimatorSpec
from drake_quad.estimation.state_sensor import check_state_noise_std
from drake_quad.io import validation as v
from drake_quad.io import work_limits as limits
from drake_quad.io.typed_yaml import config_from_dict, config_key, dump_dict, load_config
from drake_quad.model.disturbance_models import DISTURBANCE_MODELS
from drake_quad.model.input_delay import input_delay_steps
from drake_quad.model.linear_model import DISCRETIZATIONS
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.rotor_drag import check_rotor_drag
from drake_quad.model.state import PITCH, ROLL
from drake_quad.reference.paths import PATH_SHAPES, path_from_spec
from drake_quad.reference.trajectories import PROFILES
from drake_quad.reference.yaw import check_yaw_count, check_yaw_value, is_constant_yaw, yaw_setting
from drake_quad.simulation.presets import PRESETS, mpc_defaults, resolve, unset_fields

__all__ = [
    "CONTROLLER_KINDS",
    "DEFAULT_MAX_TILT",
    "DEFAULT_SIMULATOR_CONFIG",
    "ControllerSpec",
    "DisturbanceSpec",
    "INTEGRATION_SCHEMES",
    "PLANTS",
    "PathSpec",
    "PlantErrors",
    "Scenario",
    "TRACKING_MODES",
    "default_simulator_config",
]

PLANTS = ("nonlinear", "linear")
CONTROLLER_KINDS = ("mpc", "lqr")
# Drake's schemes that run this loop ("cenic" needs a MultibodyPlant).
INTEGRATION_SCHEMES = tuple(s for s in GetIntegrationSchemes() if s != "cenic")
# The integrator of the nonlinear plant when the scenario gives none (docs/performance.md
# says how it was chosen); the keys a scenario's simulator_config leaves out keep these.
DEFAULT_SIMULATOR_CONFIG = {"integration_scheme": "runge_kutta5", "accuracy": 1e-8, "max_step_size": 0.1,
                            "use_error_control": True}
# target: the paper's hover target from y_ref(t) (eq. (8)); preview: one hover target per stage
# from y_ref(t + k·dt); feedforward: the flat full-state reference per stage (TrackingReference).
TRACKING_MODES = ("target", "preview", "feedforward")
DEFAULT_MAX_TILT = math.pi / 9  # rad: the paper's |φ|, |θ| ≤ 20°


@dataclass(frozen=True)
class PathSpec:
    """A path to follow.

    shape: "lissajous", "helix", "zigzag" (the paper's), "figure_eight" (12 m × 4 m,
        one loop at z = 0, ``paths.figure_eight_path``), "circle" (radius 3 m, two
        turns at z = 0, ``paths.circle_path``) or "file".
    file: a .npy or .csv waypoint file (M×3 or 3×M, m), for shape "file"; relative
        paths are relative to the scenario file's folder.
    profile: "bang_bang" (rest at every waypoint, the paper's; the default), "smooth" (a C²
        cubic spline) or "min_snap" (minimum snap, C⁶: the profile for ``tracking: feedforward``).
    v_max: m/s (> 0); a_max: m/s² (> 0).
    subsample: keep every k-th waypoint (k ≥ 1; the last is always kept); default 4
        for the sampled curves (lissajous, helix), 1 for zigzag and files.
    hold_start: s (≥ 0) to wait at the first waypoint before moving.
    yaw: the reference's yaw ψ(t), the fourth flat output (``reference/yaw.py``): a number
        (rad, constant; not wrapped), "tangent" (the horizontal direction of travel,
        unwrapped and smooth), or a list of one yaw per waypoint flown, i.e. after
        ``subsample`` (rad; consecutive ones joined by the shorter turn). Every yaw given
        is within ±2π rad. The flight starts at the reference's yaw at its start.
    """

    shape: str = "lissajous"
    file: str = ""
    profile: Optional[str] = None
    v_max: float = 1.0
    a_max: float = 1.0
    subsample: Optional[int] = None
    hold_start: float = 0.0
    yaw: Union[float, str, tuple[float, ...]] = 0.0

    def __post_init__(self):
        v.one_of("shape", self.shape, PATH_SHAPES)
        if not isinstance(self.file, (str, os.PathLike)):
            raise ValueError(f"file: must be a file name, got {self.file!r}")
        object.__setattr__(self, "file", os.fspath(self.file))
        if self.shape == "file" and not self.file:
            raise ValueError("file: required when shape is 'file'")
        if self.shape != "file" and self.file:
            raise ValueError(f"file: only used when shape is 'file' (shape is {self.shape!r})")
        if self.profile is not None:
            v.one_of("profile", self.profile, PROFILES)
        object.__setattr__(self, "v_max", v.positive_finite("v_max", self.v_max))
        object.__setattr__(self, "a_max", v.positive_finite("a_max", self.a_max))
        if self.subsample is not None:
            object.__setattr__(self, "subsample", v.positive_int("subsample", self.subsample))
        object.__setattr__(self, "hold_start", v.nonnegative_finite("hold_start", self.hold_start))
        object.__setattr__(self, "yaw", yaw_setting("yaw", self.yaw))
        if isinstance(self.yaw, tuple) and self.shape != "file":  # a file's waypoints are counted when read
            check_yaw_count("yaw", self.yaw, len(path_from_spec(self.shape, every=self.every)),
                            where=f"the {self.shape} path", every=self.every)

    @property
    def every(self) -> int:
        """The subsampling actually used (see ``subsample``)."""
        if self.subsample is not None:
            return self.subsample
        return 4 if self.shape in ("lissajous", "helix") else 1


@dataclass(frozen=True)
class ControllerSpec:
    """The controller: its kind, how the reference reaches it, and the MPC's own settings.

    kind: "mpc" (default) or "lqr" (u = u_ref + K(x − x_ref), unconstrained, with the
        weights ``mpc.Q``, ``mpc.R``; its predicted plan is ``mpc.horizon`` steps long).
    tracking: how the reference reaches the controller:
        "target" (default, the paper's): one hover target per tick from y_ref(t) (eq. (8));
        "preview": one hover target per stage from y_ref(t + k·dt), k = 0…N (MPC only);
        "feedforward": the flat full-state reference per stage (position, velocity,
            attitude, body rates, thrust and torques; ``TrackingReference``), corrected
            by the disturbance estimate. With kind "lqr" the LQR tracks its stage 0.
    model: the MPC's prediction model: "hover" (default, the paper's: one model linearized at
        hover) or "along_reference" (the plant linearized by Drake at the flat reference of
        every stage, precomputed along the trajectory before the flight;
        ``ReferenceLinearization``). "along_reference" needs kind "mpc", tracking
        "feedforward" and terminal "none" or "cost"; with the force model the feed-forward
        compensates d̂ exactly and the observer predicts with the same stage models.
    max_tilt: the bound on |φ| and |θ|, rad, in (0, π/2) (default π/9, the paper's); the
        MPC's state bound, and with ``tracking: feedforward`` a limit the reference is
        checked against before the flight.
    mpc: the MpcConfig (horizon, Q, R, terminal, beta, solver, fallback, ...). Its
        ``preview`` and ``prediction_model`` are set from ``tracking`` and ``model``
        (``mpc_config()``): leave them out.

    tracking and model are None when not given (``presets.resolve`` fills them).
    """

    kind: str = "mpc"
    tracking: Optional[str] = None
    model: Optional[str] = None
    max_tilt: float = DEFAULT_MAX_TILT
    mpc: Optional[MpcConfig] = None

    def __post_init__(self):
        v.one_of("kind", self.kind, CONTROLLER_KINDS)
        if self.tracking is not None:
            v.one_of("tracking", self.tracking, TRACKING_MODES)
        if self.model is not None:
            v.one_of("model", self.model, PREDICTION_MODELS)
        tilt = v.positive_finite("max_tilt", self.max_tilt)
        if tilt >= math.pi / 2:
            raise ValueError(f"max_tilt: must be in (0, π/2) rad (the Euler angles are singular at π/2), got {tilt}")
        object.__setattr__(self, "max_tilt", tilt)
        if self.mpc is not None:
            self._check_mpc()
        if self.kind == "lqr" and self.tracking == "preview":
            raise ValueError("tracking: 'preview' needs kind 'mpc' (the LQR has no horizon to preview over)")
        if self.model == "along_reference" and self.tracking is not None:  # else: checked once resolved
            if self.kind != "mpc" or self.tracking != "feedforward":
                raise ValueError("model: 'along_reference' needs kind 'mpc' and tracking 'feedforward' (the model "
                                 "is linearized at the flat reference of every stage)")
        if self.model == "along_reference" and self.mpc is not None and self.mpc.has_terminal_set:
            raise ValueError(f"model: 'along_reference' cannot use terminal {self.mpc.terminal!r}: the terminal "
                             f"set is admissible only for the hover model's LQR law (use 'cost' or 'none')")
        if self.tracking is not None and self.model is not None and self.mpc is not None:
            self.mpc_config()  # the checks of MpcConfig that depend on them (e.g. the solver's horizon)

    def _check_mpc(self) -> None:
        if not isinstance(self.mpc, MpcConfig):
            raise ValueError(f"mpc: must be an MpcConfig, got {type(self.mpc).__name__}")
        if self.mpc.preview:
            raise ValueError("mpc.preview: set by tracking ('preview' and 'feedforward' give a reference per "
                             "stage); leave it out")
        if self.mpc.prediction_model != "hover":
            raise ValueError(f"mpc.prediction_model: set by model (model: {self.mpc.prediction_model}); leave it "
                             "out")

    def __eq__(self, other):
        return type(other) is type(self) and config_key(self) == config_key(other)

    def __hash__(self):
        return hash(config_key(self))

    @property
    def per_stage(self) -> bool:
        """True when the MPC gets one reference per stage (preview or feedforward)."""
        return self.kind == "mpc" and self._given("tracking") != "target"

    def _given(self, name: str):
        value = getattr(self, name)
        if value is None:
            raise ValueError(f"{name}: not resolved; use Scenario.resolved() (presets.resolve) first")
        return value

    def mpc_config(self) -> MpcConfig:
        """The MpcConfig the controller is built with: ``mpc`` with a reference per stage
        (``preview``) for tracking "preview" and "feedforward", and the prediction model."""
        model = self._given("model")
        mpc = self._given("mpc")
        if not self.per_stage and model == "hover":
            return mpc
        return dataclasses.replace(mpc, preview=self.per_stage, prediction_model=model)


@dataclass(frozen=True)
class DisturbanceSpec:
    """What disturbs the flight and how the controller models it.

    output_offset (3,): constant offset d on the measured position, m.
    output_step_time: when d appears, s (≥ 0).
    wind_force (3,): constant external force on the body, world frame, N.
    wind_step_time: when the wind starts, s (≥ 0).
    model: the controller's disturbance model: "output" (the paper's observer of d; the
        default), "input" (a force observer, beyond the paper) or "none" (no observer).
    thrust_offset: with model "input" and tracking "feedforward", also estimate a thrust
        offset δT (N; what a mass error is on an accelerating reference, where its effect turns
        with the thrust) and compensate it in the prediction and the feed-forward (see
        observer.InputDisturbanceObserver). Default false.
    rotor_drag: with model "input" and the model along the reference, also identify rotor-drag
        coefficients from the force estimate (``RotorDragEstimator``; its memory and prior in
        ``estimator``) and predict the drag along the horizon. The default there; false under
        ``preset: paper``.

    model, thrust_offset and rotor_drag are None when not given (``presets.resolve`` fills them).
    """

    output_offset: tuple[float, ...] = (0.0, 0.0, 0.0)
    output_step_time: float = 0.0
    wind_force: tuple[float, ...] = (0.0, 0.0, 0.0)
    wind_step_time: float = 0.0
    model: Optional[str] = None
    thrust_offset: Optional[bool] = None
    rotor_drag: Optional[bool] = None

    def __post_init__(self):
        object.__setattr__(self, "output_offset", v.finite_vector("output_offset", self.output_offset, 3))
        object.__setattr__(self, "wind_force", v.finite_vector("wind_force", self.wind_force, 3))
        object.__setattr__(self, "output_step_time", v.nonnegative_finite("output_step_time", self.output_step_time))
        object.__setattr__(self, "wind_step_time", v.nonnegative_finite("wind_step_time", self.wind_step_time))
        if self.model is not None:
            v.one_of("model", self.model, DISTURBANCE_MODELS)
        if self.thrust_offset is not None and not isinstance(self.thrust_offset, bool):
            raise ValueError(f"thrust_offset: must be true or false, got {self.thrust_offset!r}")
        if self.thrust_offset and self.model not in (None, "input"):
            raise ValueError(f"thrust_offset: needs model 'input' (the force observer), got model {self.model!r}")
        if self.rotor_drag is not None and not isinstance(self.rotor_drag, bool):
            raise ValueError(f"rotor_drag: must be true or false, got {self.rotor_drag!r}")
        if self.rotor_drag and self.model not in (None, "input"):
            raise ValueError(f"rotor_drag: needs model 'input' (the force observer), got model {self.model!r}")


@dataclass(frozen=True)
class PlantErrors:
    """The true vehicle where it differs from the controller's model (the controller knows none
    of it; each is off by default).

    mass_scale: true mass / nominal (> 0); inertia_scale: true inertia / nominal (> 0).
    rotor_drag (3,): linear rotor drag [dx, dy, dz] along the body axes, 1/s, each ≥ 0:
        a force −m·R·diag(d)·Rᵀ·v (``RotorDrag``, Faessler et al. 2018), summed with the wind.
    motor_time_constant: τ of a first-order lag of every rotor's thrust, s (≥ 0; 0: none;
        ``MotorLag``, nonlinear plant only).
    input_delay: a transport delay of the applied input, s (≥ 0; 0: none; ``InputDelay``);
        with the linear plant, which reads its input once per period, a multiple of dt.
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    rotor_drag: tuple[float, ...] = (0.0, 0.0, 0.0)
    motor_time_constant: float = 0.0
    input_delay: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "mass_scale", v.positive_finite("mass_scale", self.mass_scale))
        object.__setattr__(self, "inertia_scale", v.positive_finite("inertia_scale", self.inertia_scale))
        object.__setattr__(self, "rotor_drag", check_rotor_drag(self.rotor_drag))
        object.__setattr__(self, "motor_time_constant",
                           v.nonnegative_finite("motor_time_constant", self.motor_time_constant))
        object.__setattr__(self, "input_delay", v.nonnegative_finite("input_delay", self.input_delay))

    def apply(self, params: QuadrotorParams) -> QuadrotorParams:
        s = self.inertia_scale
        return dataclasses.replace(params, mass=params.mass * self.mass_scale,
                                   ix=params.ix * s, iy=params.iy * s, iz=params.iz * s)


def default_simulator_config() -> SimulatorConfig:
    """A new SimulatorConfig with the project's default integrator (DEFAULT_SIMULATOR_CONFIG);
    change its fields and give it to ``Scenario(simulator_config=...)``."""
    return SimulatorConfig(**DEFAULT_SIMULATOR_CONFIG)


def _checked_simulator_config(config) -> SimulatorConfig:
    """A copy of ``config`` (the scenario keeps its own), each field checked."""
    if not isinstance(config, SimulatorConfig):
        raise ValueError(f"simulator_config: must be a pydrake.systems.analysis.SimulatorConfig, got "
                         f"{type(config).__name__}")
    config = copy.copy(config)
    v.one_of("simulator_config.integration_scheme", config.integration_scheme, INTEGRATION_SCHEMES)
    v.positive_finite("simulator_config.max_step_size", config.max_step_size)
    v.positive_finite("simulator_config.accuracy", config.accuracy)
    if config.start_time != 0.0:
        raise ValueError(f"simulator_config.start_time: must be 0 (a flight's ticks start at t = 0), got "
                         f"{config.start_time:g}")
    v.nonnegative_finite("simulator_config.target_realtime_rate", config.target_realtime_rate)
    return config


@dataclass(frozen=True)
class Scenario:
    """One closed-loop flight (see the module docstring for the YAML form).

    plant: "nonlinear" (the rigid body, default) or "linear" (x⁺ = Ax + Bu, the
        published code's loop).
    dt: control period, s (> 0).
    duration: simulated time, s (≥ dt); default 10 s for a target, and the
        path's duration + 5 s for a path.
    discretization: the controller's model, "euler" (eq. (5), the paper's) or "zoh" (the
        exact zero-order hold; the default without a preset).
    preset: None (the defaults that fly best for the task) or "paper" (the paper's
        configuration for every field left out; ``presets``).
    initial_position (3,): m; the flight starts in hover there (default: the
        origin for a target, the path's first point for a path), unless
        initial_state (12,) is given (it then wins).
    target (3,): a fixed output reference y_ref, m (default [1, 1, 1] when no path).
    target_yaw: the fixed target's yaw, rad (within ±2π; default 0). The flight starts at
        yaw 0 (unless initial_state says otherwise) and turns to it; for a path the
        yaw is path.yaw and the flight starts at it.
    path: a path to follow instead (PathSpec).
    controller: ControllerSpec. disturbance: DisturbanceSpec.
    noise_std: σ of the measurement noise per axis, m (≥ 0).
    observer_gain: L = observer_gain·I (0 < L < 2; default: 0.1 for the output model, the
        force model's gain designed from ``estimator`` otherwise).
    estimator: EstimatorSpec, the noise intensities the force observer's Kalman gain is
        designed from (default ``EstimatorSpec()`` with the force model, unless observer_gain
        is given).
    state_noise_std (4,): σ of the noise on the state the controller and the observers read:
        position m, velocity m/s, attitude rad, body rate rad/s (each ≥ 0; default 0).
    seed: the noise seed (integer ≥ 0).
    plant_errors: PlantErrors (the true plant vs the controller's model).
    saturate_rotors: the plant clips rotor speeds to [0, Ω_max].
    simulator_config: Drake's SimulatorConfig for the nonlinear plant's integration
        (``ApplySimulatorConfig``); default ``default_simulator_config()``. In YAML the keys
        left out keep that default. The scenario holds its own copy: do not change it in
        place, use ``replace(simulator_config=...)``. ``start_time`` must be 0.

    discretization, observer_gain and the Optional fields of the parts listed in
    ``presets.RESOLVED_FIELDS`` are None when not given; ``resolved()`` fills them.
    Scenarios compare equal when their ``to_dict()`` is equal.
    """

    preset: Optional[str] = None
    plant: str = "nonlinear"
    dt: float = 0.1
    duration: Optional[float] = None
    discretization: Optional[str] = None
    initial_position: Optional[tuple[float, ...]] = None
    initial_state: Optional[tuple[float, ...]] = None
    target: Optional[tuple[float, ...]] = None
    target_yaw: Optional[float] = None
    path: Optional[PathSpec] = None
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    noise_std: float = 0.0
    state_noise_std: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    observer_gain: Optional[float] = None
    estimator: Optional[EstimatorSpec] = None
    seed: int = 0
    plant_errors: PlantErrors = field(default_factory=PlantErrors)
    saturate_rotors: bool = False
    simulator_config: SimulatorConfig = field(default_factory=default_simulator_config)

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        if self.preset is not None:
            if not isinstance(self.preset, str) or self.preset not in PRESETS:
                raise ValueError(f"preset: unknown preset {self.preset!r}; known: {', '.join(PRESETS)} (or leave it "
                                 "out for the defaults that fly best)")
        v.one_of("plant", self.plant, PLANTS)
        set_("dt", v.positive_finite("dt", self.dt))
        if self.duration is not None:
            set_("duration", v.positive_finite("duration", self.duration))
            if self.duration < self.dt:
                raise ValueError(f"duration: must be at least one control period dt = {self.dt}, got {self.duration}")
        if self.discretization is not None:
            v.one_of("discretization", self.discretization, DISCRETIZATIONS)
        if self.initial_position is not None:
            set_("initial_position", v.finite_vector("initial_position", self.initial_position, 3))
            limits.check_coordinates("initial_position", self.initial_position)
        if self.initial_state is not None:
            set_("initial_state", v.finite_vector("initial_state", self.initial_state, 12))
            limits.check_coordinates("initial_state", self.initial_state[:3])
            if max(abs(self.initial_state[ROLL]), abs(self.initial_state[PITCH])) >= math.pi / 2:
                raise ValueError("initial_state: roll and pitch must be inside (−π/2, π/2)")
        if self.target is not None and self.path is not None:
            raise ValueError("target: give a target or a path, not both")
        if self.target is not None:
            set_("target", v.finite_vector("target", self.target, 3))
            limits.check_coordinates("target", self.target)
        if self.target_yaw is not None:
            if self.path is not None:
                raise ValueError("target_yaw: only for a fixed target; a path carries its yaw in path.yaw")
            set_("target_yaw", check_yaw_value("target_yaw", self.target_yaw))
        if self.path is not None and not isinstance(self.path, PathSpec):
            raise ValueError(f"path: must be a PathSpec, got {type(self.path).__name__}")
        for name, cls in (("controller", ControllerSpec), ("disturbance", DisturbanceSpec),
                          ("plant_errors", PlantErrors)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}: must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        if self.estimator is not None and not isinstance(self.estimator, EstimatorSpec):
            raise ValueError(f"estimator: must be an EstimatorSpec, got {type(self.estimator).__name__}")
        set_("noise_std", v.nonnegative_finite("noise_std", self.noise_std))
        set_("state_noise_std", check_state_noise_std(self.state_noise_std))
        self._check_vehicle()
        if self.observer_gain is not None:
            gain = v.real_scalar("observer_gain", self.observer_gain)
            if not 0.0 < gain < 2.0:
                raise ValueError(f"observer_gain: must be in (0, 2) so that I − L is stable, got {gain}")
            set_("observer_gain", gain)
        set_("seed", v.positive_int("seed", self.seed, minimum=0))
        if not isinstance(self.saturate_rotors, bool):
            raise ValueError(f"saturate_rotors: must be true or false, got {self.saturate_rotors!r}")
        set_("simulator_config", _checked_simulator_config(self.simulator_config))
        if unset_fields(self):
            resolve(self)  # the combination with the defaults filled in is checked there
        else:
            self._check_combination()

    def _check_vehicle(self) -> None:
        """The vehicle's errors against the plant and the control period."""
        errors = self.plant_errors
        if errors.input_delay > 0.0:  # the message names the nearest multiples where one is needed
            input_delay_steps(errors.input_delay, self.dt, require_multiple=self.plant == "linear",
                              field="plant_errors.input_delay")
        if errors.motor_time_constant > 0.0 and self.plant == "linear":
            raise ValueError("plant_errors.motor_time_constant: needs plant 'nonlinear' (the linear plant reads its "
                             "input once per control period; the motor lag is continuous)")

    def _check_combination(self) -> None:
        """The checks across parts, on a resolved scenario."""
        if self.disturbance.thrust_offset and self.controller.tracking != "feedforward":
            raise ValueError("disturbance.thrust_offset: needs controller.tracking 'feedforward' (the flat reference "
                             "compensates the offset; a hover target has no thrust to correct)")
        if self.disturbance.rotor_drag and self.controller.model != "along_reference":
            raise ValueError("disturbance.rotor_drag: needs controller.model 'along_reference' (the drag is "
                             f"predicted in its stage models), got {self.controller.model!r}")
        if self.estimator is not None:
            if self.observer_gain is not None:
                raise ValueError("estimator: give observer_gain (a fixed L = observer_gain·I) or estimator (the "
                                 "force observer's Kalman gain designed from noise intensities), not both")
            if self.disturbance.model != "input":
                raise ValueError(f"estimator: designs the force observer's gain (disturbance.model: input); with "
                                 f"disturbance.model {self.disturbance.model!r} leave it out (the output model's "
                                 f"gain is observer_gain)")
        if self.path is not None and not is_constant_yaw(self.path.yaw):
            spec = self.controller
            if self.plant != "nonlinear" or spec.tracking != "feedforward" or spec.model != "along_reference":
                raise ValueError(
                    f"path.yaw: a yaw that turns ({'tangent' if self.path.yaw == 'tangent' else 'a list'}) needs "
                    "controller.tracking 'feedforward' with controller.model 'along_reference' on the nonlinear plant "
                    f"(got tracking {spec.tracking!r}, model {spec.model!r}, plant {self.plant!r}): the hover model is "
                    "linearized at one yaw, and once the yaw has turned its prediction pushes the wrong way")

    def __eq__(self, other):
        return type(other) is type(self) and config_key(self) == config_key(other)

    def __hash__(self):
        return hash(config_key(self))

    def __reduce__(self):  # SimulatorConfig cannot be pickled: go through the plain data
        return (_scenario_from_dict, (self.to_dict(),))

    @staticmethod
    def config_defaults(data: dict) -> dict:
        """For YAML and plain data: the keys left out of a given ``controller.mpc`` take the
        default MpcConfig's values (``presets.mpc_defaults``: terminal "cost" without a
        preset), as the keys left out of ``simulator_config`` keep the project's."""
        controller = data.get("controller")
        if not isinstance(controller, dict) or not isinstance(controller.get("mpc"), dict):
            return data
        extra = mpc_defaults(data.get("preset"))
        if not extra:
            return data
        return {**data, "controller": {**controller, "mpc": {**extra, **controller["mpc"]}}}

    def resolved(self) -> Scenario:
        """This scenario with every unset field filled (``presets.resolve``): what flies."""
        return resolve(self)

    @property
    def fixed_target(self) -> tuple[float, float, float] | None:
        """The fixed y_ref, m: ``target``, or [1, 1, 1] when neither target nor path is set."""
        if self.path is not None:
            return None
        return self.target if self.target is not None else (1.0, 1.0, 1.0)

    @property
    def reference_yaw(self) -> float:
        """The reference's constant yaw, rad: path.yaw for a path (its first entry for a list; for
        "tangent" ``flight_setup.start_yaw`` gives the yaw at the start), else target_yaw (default 0)."""
        if self.path is not None:
            yaw = self.path.yaw
            return yaw[0] if isinstance(yaw, tuple) else 0.0 if isinstance(yaw, str) else yaw
        return 0.0 if self.target_yaw is None else self.target_yaw

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The scenario as plain data (YAML/JSON); the weights mpc.Q and mpc.R in their
        shortest form (a number for s·I, the diagonal for a diagonal matrix)."""
        data = dump_dict(self)
        mpc = data["controller"]["mpc"]
        for key in ("Q", "R"):
            if mpc is not None:
                mpc[key] = _short_weight(mpc[key])
        return data

    @staticmethod
    def from_dict(data: dict) -> Scenario:
        """A Scenario from plain dicts (as ``to_dict`` or a parsed YAML give)."""
        return config_from_dict(Scenario, data, where="scenario")

    @staticmethod
    def load(filename: str | os.PathLike) -> Scenario:
        """Read a YAML scenario; relative path files are resolved against its folder."""
        scenario = load_config(Scenario, filename=filename)
        if scenario.path is not None and scenario.path.shape == "file" and not os.path.isabs(scenario.path.file):
            folder = os.path.dirname(os.path.abspath(filename))
            scenario = scenario.replace(path=dataclasses.replace(
                scenario.path, file=os.path.join(folder, scenario.path.file)))
        return scenario

    @staticmethod
    def loads(text: str) -> Scenario:
        """Read a scenario from a YAML string."""
        return load_config(Scenario, data=text)


def _short_weight(matrix):
    """A weight matrix (lists) as s for s·I, its diagonal if diagonal, else as it is."""
    W = np.asarray(matrix, dtype=float)
    if W.ndim != 2 or np.count_nonzero(W - np.diag(np.diag(W))):
        return matrix
    diagonal = np.diag(W)
    return float(diagonal[0]) if np.all(diagonal == diagonal[0]) else diagonal.tolist()


def _scenario_from_dict(data: dict) -> Scenario:
    return Scenario.from_dict(data)

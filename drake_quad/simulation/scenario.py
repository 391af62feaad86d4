"""Scenario: one closed-loop flight, as a frozen dataclass or a YAML file.

Example (every key optional; unknown keys are errors naming the key and file)::

    plant: nonlinear              # or: linear (the published code's loop)
    dt: 0.1                       # s, control period
    duration: 30.0                # s
    initial_position: [0.0, 0.0, 0.0]
    target: [1.0, 1.0, 1.0]       # a fixed y_ref ... or a path:
    # target_yaw: 0.0            # rad, the fixed target's yaw (default: 0)
    # path: {shape: lissajous, profile: bang_bang, v_max: 1.0, a_max: 1.0, subsample: 4, yaw: 0.0}
    controller: {kind: mpc, horizon: 5, terminal: cost+set, beta: 1.0, tracking: target, max_tilt: 0.349}
    disturbance: {output_offset: [0.0, 0.5, 0.0], output_step_time: 0.0, wind_force: [0, 0, 0], model: output}
    noise_std: 0.01               # m, measurement noise per axis
    observer_gain: 0.1            # L = 0.1·I
    seed: 0
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import ClassVar, Optional, Union

import numpy as np

from drake_quad.control.constraints import INPUT_CONSTRAINTS
from drake_quad.control.mpc_config import FALLBACKS, PREDICTION_MODELS, SOLVERS, TERMINAL_MODES, MpcConfig
from drake_quad.control.target_selection import DISTURBANCE_MODELS
from drake_quad.control.terminal import LEVEL_METHODS
from drake_quad.control.weights import DEFAULT_Q_WEIGHT, DEFAULT_R_WEIGHT
from drake_quad.io import validation as v
from drake_quad.io import work_limits as limits
from drake_quad.io.typed_yaml import config_from_dict, dump_dict, load_config
from drake_quad.model.linear_model import DISCRETIZATIONS
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import PITCH, ROLL
from drake_quad.reference.paths import PATH_SHAPES
from drake_quad.reference.trajectories import PROFILES

__all__ = [
    "CONTROLLER_KINDS",
    "DEFAULT_MAX_TILT",
    "ControllerSpec",
    "DisturbanceSpec",
    "INTEGRATORS",
    "PLANTS",
    "PathSpec",
    "PlantErrors",
    "Scenario",
    "TRACKING_MODES",
]

PLANTS = ("nonlinear", "linear")
CONTROLLER_KINDS = ("mpc", "lqr")
INTEGRATORS = ("runge_kutta3", "runge_kutta5", "runge_kutta2", "radau3")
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
    profile: "bang_bang" (rest at every waypoint, the paper's), "smooth" (a C² cubic
        spline) or "min_snap" (minimum snap, C⁶: the profile for ``tracking: feedforward``).
    v_max: m/s (> 0); a_max: m/s² (> 0).
    subsample: keep every k-th waypoint (k ≥ 1; the last is always kept); default 4
        for the sampled curves (lissajous, helix), 1 for zigzag and files.
    hold_start: s (≥ 0) to wait at the first waypoint before moving.
    yaw: rad (finite), the constant yaw of the reference (the fourth flat output);
        not wrapped (the flight starts at it).
    """

    shape: str = "lissajous"
    file: str = ""
    profile: str = "bang_bang"
    v_max: float = 1.0
    a_max: float = 1.0
    subsample: Optional[int] = None
    hold_start: float = 0.0
    yaw: float = 0.0

    def __post_init__(self):
        v.one_of("shape", self.shape, PATH_SHAPES)
        if not isinstance(self.file, (str, os.PathLike)):
            raise ValueError(f"file: must be a file name, got {self.file!r}")
        object.__setattr__(self, "file", os.fspath(self.file))
        if self.shape == "file" and not self.file:
            raise ValueError("file: required when shape is 'file'")
        if self.shape != "file" and self.file:
            raise ValueError(f"file: only used when shape is 'file' (shape is {self.shape!r})")
        v.one_of("profile", self.profile, PROFILES)
        object.__setattr__(self, "v_max", v.positive_finite("v_max", self.v_max))
        object.__setattr__(self, "a_max", v.positive_finite("a_max", self.a_max))
        if self.subsample is not None:
            object.__setattr__(self, "subsample", v.positive_int("subsample", self.subsample))
        object.__setattr__(self, "hold_start", v.nonnegative_finite("hold_start", self.hold_start))
        object.__setattr__(self, "yaw", _yaw("yaw", self.yaw))

    @property
    def every(self) -> int:
        """The subsampling actually used (see ``subsample``)."""
        if self.subsample is not None:
            return self.subsample
        return 4 if self.shape in ("lissajous", "helix") else 1


def _yaw(field_name: str, value) -> float:
    """A reference yaw, rad, within one turn either way: a larger one is taken for a mistake
    (degrees given as radians; 1e20 rad ended in a body-rate runaway)."""
    yaw = v.real_scalar(field_name, value)
    if abs(yaw) > 2 * math.pi:
        hint = f" ({yaw:g}° is {math.radians(yaw):.4g} rad)" if abs(yaw) <= 360 else ""
        raise ValueError(f"{field_name}: must be within ±2π rad (one turn), got {yaw:g} rad{hint}")
    return yaw


def _weight(field_name: str, value, n: int, *, positive: bool):
    """A weight given as one number or n numbers (a diagonal): a float or a tuple."""
    check = v.positive_finite if positive else v.nonnegative_finite
    if isinstance(value, (list, tuple, np.ndarray)):
        values = v.finite_vector(field_name, value)
        if len(values) == 1:
            return check(field_name, values[0])
        if len(values) != n:
            raise ValueError(f"{field_name}: must be one number or {n} numbers (the diagonal), got {len(values)}")
        for x in values:
            check(field_name, x)
        return values
    return check(field_name, value)


@dataclass(frozen=True)
class ControllerSpec:
    """The controller: kind "mpc" or "lqr", and the MPC's settings (see MpcConfig).

    tracking: how the reference reaches the controller:
        "target" (default, the paper's): one hover target per tick from y_ref(t) (eq. (8));
        "preview": one hover target per stage from y_ref(t + k·dt), k = 0…N (MPC only);
        "feedforward": the flat full-state reference per stage (position, velocity,
            attitude, body rates, thrust and torques; ``TrackingReference``), corrected
            by the disturbance estimate. With kind "lqr" the LQR tracks its stage 0
            (u = u_ref + K(x − x_ref)).
    model: the MPC's prediction model: "hover" (default, the paper's: one model linearized at
        hover) or "along_reference" (the plant linearized by Drake at the flat reference of
        every stage, A_k, B_k and the affine term with the reference's one-step defect,
        precomputed along the trajectory before the flight; ``ReferenceLinearization``).
        "along_reference" needs kind "mpc", tracking "feedforward" and terminal "none" or
        "cost"; with the force model the feed-forward compensates d̂ exactly (force_law
        "flat" of TrackingReference) and the observer predicts with the same stage models.
    max_tilt: the bound on |φ| and |θ|, rad, in (0, π/2) (default π/9, the paper's); the
        MPC's state bound, and with ``tracking: feedforward`` a limit the reference is
        checked against before the flight.
    q_weight: Q = q_weight·I, or diag(q_weight) for 12 numbers (default 0.1).
    r_weight: R = r_weight·I, or diag(r_weight) for 4 numbers (default 0.01).
    """

    kind: str = "mpc"
    horizon: int = 20
    terminal: str = "cost+set"
    beta: float = 1.0
    level_method: str = "exact"
    input_constraints: str = "box"
    solver: str = "auto"
    tracking: str = "target"
    model: str = "hover"
    max_tilt: float = DEFAULT_MAX_TILT
    q_weight: Union[float, tuple[float, ...]] = DEFAULT_Q_WEIGHT
    r_weight: Union[float, tuple[float, ...]] = DEFAULT_R_WEIGHT
    fallback: str = "shift_then_lqr"
    fault_injection_period: int = 0

    # Keys that no longer exist, with what replaces them (yaml_io names them in its error).
    renamed_keys: ClassVar[dict] = {"preview": "use 'tracking: preview' (and 'tracking: target' for preview: false)"}

    def __post_init__(self):
        v.one_of("kind", self.kind, CONTROLLER_KINDS)
        v.one_of("terminal", self.terminal, TERMINAL_MODES)
        v.one_of("level_method", self.level_method, LEVEL_METHODS)
        v.one_of("input_constraints", self.input_constraints, INPUT_CONSTRAINTS)
        v.one_of("solver", self.solver, SOLVERS)
        v.one_of("fallback", self.fallback, FALLBACKS)
        v.one_of("tracking", self.tracking, TRACKING_MODES)
        if self.kind == "lqr" and self.tracking == "preview":
            raise ValueError("tracking: 'preview' needs kind 'mpc' (the LQR has no horizon to preview over)")
        v.one_of("model", self.model, PREDICTION_MODELS)
        if self.model == "along_reference":
            if self.kind != "mpc" or self.tracking != "feedforward":
                raise ValueError("model: 'along_reference' needs kind 'mpc' and tracking 'feedforward' (the model "
                                 "is linearized at the flat reference of every stage)")
            if self.terminal in ("set", "cost+set"):
                raise ValueError(f"model: 'along_reference' cannot use terminal {self.terminal!r}: the terminal "
                                 f"set is admissible only for the hover model's LQR law (use 'cost' or 'none')")
        tilt = v.positive_finite("max_tilt", self.max_tilt)
        if tilt >= math.pi / 2:
            raise ValueError(f"max_tilt: must be in (0, π/2) rad (the Euler angles are singular at π/2), got {tilt}")
        object.__setattr__(self, "max_tilt", tilt)
        object.__setattr__(self, "q_weight", _weight("q_weight", self.q_weight, 12, positive=False))
        object.__setattr__(self, "r_weight", _weight("r_weight", self.r_weight, 4, positive=True))
        self.mpc_config()  # every remaining check (horizon, beta, solver availability, ...)

    @property
    def Q(self) -> np.ndarray:
        """The state weight, 12×12."""
        return np.diag(np.broadcast_to(np.asarray(self.q_weight, float), (12,)))

    @property
    def R(self) -> np.ndarray:
        """The input weight, 4×4."""
        return np.diag(np.broadcast_to(np.asarray(self.r_weight, float), (4,)))

    @property
    def per_stage(self) -> bool:
        """True when the MPC gets one reference per stage (preview or feedforward)."""
        return self.kind == "mpc" and self.tracking != "target"

    def mpc_config(self) -> MpcConfig:
        return MpcConfig(
            horizon=self.horizon, Q=self.Q, R=self.R, terminal=self.terminal, beta=self.beta,
            level_method=self.level_method, input_constraints=self.input_constraints, solver=self.solver,
            fallback=self.fallback, fault_injection_period=self.fault_injection_period, preview=self.per_stage,
            prediction_model=self.model,
        )


@dataclass(frozen=True)
class DisturbanceSpec:
    """What disturbs the flight and how the controller models it.

    output_offset (3,): constant offset d on the measured position, m.
    output_step_time: when d appears, s (≥ 0).
    wind_force (3,): constant external force on the body, world frame, N.
    wind_step_time: when the wind starts, s (≥ 0).
    model: the controller's disturbance model: "output" (the paper's observer of d),
        "input" (a force observer, beyond the paper) or "none" (no observer).
    thrust_offset: with model "input" and tracking "feedforward", also estimate a thrust
        offset δT (N; what a mass error is on an accelerating reference, where its effect turns
        with the thrust) and compensate it in the prediction and the feed-forward (see
        observer.InputDisturbanceObserver). Default false.
    """

    output_offset: tuple[float, ...] = (0.0, 0.0, 0.0)
    output_step_time: float = 0.0
    wind_force: tuple[float, ...] = (0.0, 0.0, 0.0)
    wind_step_time: float = 0.0
    model: str = "output"
    thrust_offset: bool = False

    def __post_init__(self):
        object.__setattr__(self, "output_offset", v.finite_vector("output_offset", self.output_offset, 3))
        object.__setattr__(self, "wind_force", v.finite_vector("wind_force", self.wind_force, 3))
        object.__setattr__(self, "output_step_time", v.nonnegative_finite("output_step_time", self.output_step_time))
        object.__setattr__(self, "wind_step_time", v.nonnegative_finite("wind_step_time", self.wind_step_time))
        v.one_of("model", self.model, DISTURBANCE_MODELS)
        if not isinstance(self.thrust_offset, bool):
            raise ValueError(f"thrust_offset: must be true or false, got {self.thrust_offset!r}")
        if self.thrust_offset and self.model != "input":
            raise ValueError(f"thrust_offset: needs model 'input' (the force observer), got model {self.model!r}")


@dataclass(frozen=True)
class PlantErrors:
    """Errors of the simulated plant that the controller does not know.

    mass_scale: true mass / nominal (> 0); inertia_scale: true inertia / nominal (> 0).
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "mass_scale", v.positive_finite("mass_scale", self.mass_scale))
        object.__setattr__(self, "inertia_scale", v.positive_finite("inertia_scale", self.inertia_scale))

    def apply(self, params: QuadrotorParams) -> QuadrotorParams:
        s = self.inertia_scale
        return dataclasses.replace(params, mass=params.mass * self.mass_scale,
                                   ix=params.ix * s, iy=params.iy * s, iz=params.iz * s)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop flight (see the module docstring for the YAML form).

    plant: "nonlinear" (the rigid body, default) or "linear" (x⁺ = Ax + Bu, the
        published code's loop).
    dt: control period, s (> 0).
    duration: simulated time, s (≥ dt); default 10 s for a target, and the
        path's duration + 5 s for a path.
    discretization: the controller's model, "euler" (eq. (5)) or "zoh".
    initial_position (3,): m; the flight starts in hover there (default: the
        origin for a target, the path's first point for a path), unless
        initial_state (12,) is given (it then wins).
    target (3,): a fixed output reference y_ref, m (default [1, 1, 1] when no path).
    target_yaw: the fixed target's yaw, rad (finite; default 0). The flight starts at
        yaw 0 (unless initial_state says otherwise) and turns to it; for a path the
        yaw is path.yaw and the flight starts at it.
    path: a path to follow instead (PathSpec).
    controller: ControllerSpec. disturbance: DisturbanceSpec.
    noise_std: σ of the measurement noise per axis, m (≥ 0).
    observer_gain: L = observer_gain·I (0 < L < 2).
    seed: the noise seed (integer ≥ 0).
    plant_errors: PlantErrors (the true plant vs the controller's model).
    saturate_rotors: the plant clips rotor speeds to [0, Ω_max].
    integrator: Drake integration scheme for the nonlinear plant.
    integrator_accuracy: its target accuracy (error-controlled).
    """

    plant: str = "nonlinear"
    dt: float = 0.1
    duration: Optional[float] = None
    discretization: str = "euler"
    initial_position: Optional[tuple[float, ...]] = None
    initial_state: Optional[tuple[float, ...]] = None
    target: Optional[tuple[float, ...]] = None
    target_yaw: Optional[float] = None
    path: Optional[PathSpec] = None
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    noise_std: float = 0.0
    observer_gain: float = 0.1
    seed: int = 0
    plant_errors: PlantErrors = field(default_factory=PlantErrors)
    saturate_rotors: bool = False
    integrator: str = "runge_kutta3"
    integrator_accuracy: float = 1e-6

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        v.one_of("plant", self.plant, PLANTS)
        set_("dt", v.positive_finite("dt", self.dt))
        if self.duration is not None:
            set_("duration", v.positive_finite("duration", self.duration))
            if self.duration < self.dt:
                raise ValueError(f"duration: must be at least one control period dt = {self.dt}, got {self.duration}")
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
            set_("target_yaw", _yaw("target_yaw", self.target_yaw))
        if self.path is not None and not isinstance(self.path, PathSpec):
            raise ValueError(f"path: must be a PathSpec, got {type(self.path).__name__}")
        for name, cls in (("controller", ControllerSpec), ("disturbance", DisturbanceSpec),
                          ("plant_errors", PlantErrors)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}: must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        if self.disturbance.thrust_offset and self.controller.tracking != "feedforward":
            raise ValueError("disturbance.thrust_offset: needs controller.tracking 'feedforward' (the flat reference "
                             "compensates the offset; a hover target has no thrust to correct)")
        set_("noise_std", v.nonnegative_finite("noise_std", self.noise_std))
        gain = v.real_scalar("observer_gain", self.observer_gain)
        if not 0.0 < gain < 2.0:
            raise ValueError(f"observer_gain: must be in (0, 2) so that I − L is stable, got {gain}")
        set_("observer_gain", gain)
        set_("seed", v.positive_int("seed", self.seed, minimum=0))
        if not isinstance(self.saturate_rotors, bool):
            raise ValueError(f"saturate_rotors: must be true or false, got {self.saturate_rotors!r}")
        v.one_of("integrator", self.integrator, INTEGRATORS)
        set_("integrator_accuracy", v.positive_finite("integrator_accuracy", self.integrator_accuracy))

    @property
    def fixed_target(self) -> tuple[float, float, float] | None:
        """The fixed y_ref, m: ``target``, or [1, 1, 1] when neither target nor path is set."""
        if self.path is not None:
            return None
        return self.target if self.target is not None else (1.0, 1.0, 1.0)

    @property
    def reference_yaw(self) -> float:
        """The reference's constant yaw, rad: path.yaw for a path, else target_yaw (default 0)."""
        if self.path is not None:
            return self.path.yaw
        return 0.0 if self.target_yaw is None else self.target_yaw

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dump_dict(self)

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

"""drake_quad: constrained, offset-free linear MPC of a quadrotor as a Drake diagram.

The public API (see README.md)::

    import drake_quad as dq
    params = dq.QuadrotorParams()
    plant = dq.QuadrotorPlant(params)
    model = dq.hover_linear_model(params, dt=0.1, discretization="euler")
    mpc = dq.MpcController(model, dq.MpcConfig(horizon=5, terminal="set"))
    sol = mpc.solve(x, x_ref, u_ref)
    c = dq.terminal_level_set(model, x_ref, u_ref)
    result = dq.simulate(dq.Scenario(...))
    flight = dq.fly(dq.Scenario(...), "out/flight")     # the flight and its files (drake-quad fly)
"""

from drake_quad.control.constraints import Polytope, input_polytope, project_input, state_polytope
from drake_quad.control.controller_base import Fallback, MpcStatus
from drake_quad.control.lqr import LqrController, LqrStep
from drake_quad.control.mpc import MpcController, MpcInfeasibleError, MpcSolution
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.mpc_problem import MpcProblem
from drake_quad.control.target_selection import (
    OptimalTargetSelection,
    OtsStatus,
    Target,
    TargetSelector,
    TargetUnreachableError,
)
from drake_quad.control.terminal import Lqr, SetCheck, TerminalSet, terminal_level_set, terminal_set
from drake_quad.control.weights import DEFAULT_Q_WEIGHT, DEFAULT_R_WEIGHT
from drake_quad.estimation.drag_estimator import RotorDragEstimator
from drake_quad.estimation.observer import DisturbanceObserver, InputDisturbanceObserver
from drake_quad.estimation.observer_design import EstimatorSpec, design_observer_gain
from drake_quad.estimation.sensor import GaussianNoise, OutputSensor
from drake_quad.estimation.state_sensor import StateSensor
from drake_quad.evaluation.metrics import flight_metrics
from drake_quad.evaluation.path_metrics import (
    contour_error,
    contour_max_error,
    contour_rmse,
    time_to_reach_end,
    tracking_max_error,
    tracking_rmse,
)
from drake_quad.io.result_files import ResultFileError
from drake_quad.io.typed_yaml import ConfigError, load_config
from drake_quad.model.dynamics import quadrotor_dynamics, rotation_matrix
from drake_quad.model.input_delay import InputDelay, InputDelay_
from drake_quad.model.linear_model import LinearModel, hover_linear_model
from drake_quad.model.linear_plant import LinearQuadrotorPlant
from drake_quad.model.motor_lag import MotorLag, MotorLag_
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.plant import QuadrotorPlant, QuadrotorPlant_, hover_state
from drake_quad.model.rotor_drag import RotorDrag, RotorDrag_
from drake_quad.model.stage_models import pack_stage_models, unpack_stage_models
from drake_quad.model.state import INPUT_NAMES, STATE_NAMES, QuadrotorInput, QuadrotorState
from drake_quad.reference.feasibility import (
    ReferenceExtremes,
    ReferenceInfeasibleError,
    check_reference,
    reference_extremes,
)
from drake_quad.reference.flatness import FlatnessError, FlatReference, flat_state_input, hover_reference
from drake_quad.reference.linearization import ReferenceLinearization, linearize_along
from drake_quad.reference.min_snap import min_snap_polynomial, min_snap_profile, peak_speed_and_acceleration
from drake_quad.reference.paths import (
    PATH_SHAPES,
    circle_path,
    figure_eight_path,
    helix_path,
    lissajous_path,
    load_path,
    path_from_spec,
    subsample,
    zigzag_path,
)
from drake_quad.reference.piecewise_eval import DerivativeTable
from drake_quad.reference.sources import ReferencePreview, ReferenceSource
from drake_quad.reference.tracking_reference import TrackingReference, trajectory_reference
from drake_quad.reference.trajectories import (
    PROFILES,
    ReferenceTrajectory,
    bang_bang_profile,
    constant_reference,
    smooth_profile,
    time_parametrize,
)
from drake_quad.simulation.closed_loop import ClosedLoop, build_closed_loop, simulate, simulate_loop
from drake_quad.simulation.flight import FlightRecord, fly
from drake_quad.simulation.flight_setup import check_scenario
from drake_quad.simulation.preflight import check_setup
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import (
    TRACKING_MODES,
    ControllerSpec,
    DisturbanceSpec,
    PathSpec,
    PlantErrors,
    Scenario,
    default_simulator_config,
)
from drake_quad.viz.meshcat_scene import QuadrotorScene, make_meshcat
from drake_quad.viz.meshcat_visualizer import QuadrotorVisualizer
from drake_quad.viz.plots import save_standard_plots
from drake_quad.viz.replay import ReplayInfo, save_replay

__all__ = [
    "bang_bang_profile",
    "build_closed_loop",
    "check_reference",
    "check_scenario",
    "check_setup",
    "circle_path",
    "ClosedLoop",
    "ConfigError",
    "constant_reference",
    "contour_error",
    "contour_max_error",
    "contour_rmse",
    "ControllerSpec",
    "DEFAULT_Q_WEIGHT",
    "DEFAULT_R_WEIGHT",
    "default_simulator_config",
    "DerivativeTable",
    "design_observer_gain",
    "DisturbanceObserver",
    "DisturbanceSpec",
    "EstimatorSpec",
    "Fallback",
    "figure_eight_path",
    "flat_state_input",
    "flight_metrics",
    "FlatnessError",
    "FlatReference",
    "FlightRecord",
    "fly",
    "GaussianNoise",
    "helix_path",
    "hover_linear_model",
    "hover_reference",
    "hover_state",
    "INPUT_NAMES",
    "input_polytope",
    "InputDelay",
    "InputDelay_",
    "InputDisturbanceObserver",
    "linearize_along",
    "LinearModel",
    "LinearQuadrotorPlant",
    "lissajous_path",
    "load_config",
    "load_path",
    "Lqr",
    "LqrController",
    "LqrStep",
    "make_meshcat",
    "min_snap_polynomial",
    "min_snap_profile",
    "MotorLag",
    "MotorLag_",
    "MpcConfig",
    "MpcController",
    "MpcInfeasibleError",
    "MpcProblem",
    "MpcSolution",
    "MpcStatus",
    "OptimalTargetSelection",
    "OtsStatus",
    "OutputSensor",
    "pack_stage_models",
    "path_from_spec",
    "PATH_SHAPES",
    "PathSpec",
    "peak_speed_and_acceleration",
    "PlantErrors",
    "Polytope",
    "PROFILES",
    "project_input",
    "quadrotor_dynamics",
    "QuadrotorInput",
    "QuadrotorParams",
    "QuadrotorPlant",
    "QuadrotorPlant_",
    "QuadrotorScene",
    "QuadrotorState",
    "QuadrotorVisualizer",
    "reference_extremes",
    "ReferenceExtremes",
    "ReferenceInfeasibleError",
    "ReferenceLinearization",
    "ReferencePreview",
    "ReferenceSource",
    "ReferenceTrajectory",
    "ReplayInfo",
    "ResultFileError",
    "rotation_matrix",
    "RotorDrag",
    "RotorDrag_",
    "RotorDragEstimator",
    "save_replay",
    "save_standard_plots",
    "Scenario",
    "SetCheck",
    "simulate",
    "simulate_loop",
    "SimulationResult",
    "smooth_profile",
    "STATE_NAMES",
    "state_polytope",
    "StateSensor",
    "subsample",
    "Target",
    "TargetSelector",
    "TargetUnreachableError",
    "terminal_level_set",
    "terminal_set",
    "TerminalSet",
    "time_parametrize",
    "time_to_reach_end",
    "tracking_max_error",
    "TRACKING_MODES",
    "tracking_rmse",
    "TrackingReference",
    "trajectory_reference",
    "unpack_stage_models",
    "zigzag_path",
]

__version__ = "0.1.0"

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
"""

from .closed_loop import ClosedLoop, build_closed_loop, run, simulate
from .constraints import Polytope, input_polytope, project_input, state_polytope
from .dynamics import INPUT_NAMES, STATE_NAMES, quadrotor_dynamics, rotation_matrix
from .linear_model import LinearModel, hover_linear_model
from .linear_plant import LinearQuadrotorPlant
from .lqr import LqrController, LqrStep
from .metrics import summarize
from .mpc import (
    Fallback,
    MpcConfig,
    MpcController,
    MpcInfeasibleError,
    MpcProblem,
    MpcSolution,
    MpcStatus,
)
from .observer import DisturbanceObserver, InputDisturbanceObserver
from .ots import OptimalTargetSelection, OtsStatus, Target, TargetSelector, TargetUnreachableError
from .params import QuadrotorParams
from .path_metrics import (
    contour_error,
    contour_max_error,
    contour_rmse,
    time_to_reach_end,
    tracking_max_error,
    tracking_rmse,
)
from .paths import PATH_SHAPES, helix_path, lissajous_path, load_path, path_from_spec, subsample, zigzag_path
from .plant import QuadrotorPlant, QuadrotorPlant_, hover_state
from .plots import save_standard_plots
from .reference import ReferencePreview, ReferenceSource
from .reference_linearization import ReferenceLinearization, linearize_along
from .results import ResultFileError, SimulationResult
from .scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario
from .sensor import GaussianNoise, OutputSensor
from .stage_models import pack_stage_models, unpack_stage_models
from .state import QuadrotorInput, QuadrotorState
from .terminal import Lqr, SetCheck, TerminalSet, terminal_level_set, terminal_set
from .trajectories import (
    PROFILES,
    ReferenceTrajectory,
    bang_bang_profile,
    constant_reference,
    smooth_profile,
    time_parametrize,
)
from .visualization import QuadrotorScene, QuadrotorVisualizer, ReplayInfo, make_meshcat, save_replay
from .weights import DEFAULT_Q_WEIGHT, DEFAULT_R_WEIGHT
from .yaml_io import ConfigError, load_config

__all__ = [
    "bang_bang_profile",
    "build_closed_loop",
    "ClosedLoop",
    "ConfigError",
    "constant_reference",
    "contour_error",
    "contour_max_error",
    "contour_rmse",
    "ControllerSpec",
    "DEFAULT_Q_WEIGHT",
    "DEFAULT_R_WEIGHT",
    "DisturbanceObserver",
    "DisturbanceSpec",
    "Fallback",
    "GaussianNoise",
    "helix_path",
    "hover_linear_model",
    "hover_state",
    "INPUT_NAMES",
    "input_polytope",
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
    "ReferenceLinearization",
    "ReferencePreview",
    "ReferenceSource",
    "ReferenceTrajectory",
    "ReplayInfo",
    "ResultFileError",
    "rotation_matrix",
    "run",
    "save_replay",
    "save_standard_plots",
    "Scenario",
    "SetCheck",
    "simulate",
    "SimulationResult",
    "smooth_profile",
    "STATE_NAMES",
    "state_polytope",
    "subsample",
    "summarize",
    "Target",
    "TargetSelector",
    "TargetUnreachableError",
    "terminal_level_set",
    "terminal_set",
    "TerminalSet",
    "time_parametrize",
    "time_to_reach_end",
    "tracking_max_error",
    "tracking_rmse",
    "unpack_stage_models",
    "zigzag_path",
]

__version__ = "0.1.0"

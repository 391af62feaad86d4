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

from .params import QuadrotorParams
from .plant import QuadrotorPlant, QuadrotorPlant_, hover_state
from .dynamics import INPUT_NAMES, STATE_NAMES, quadrotor_dynamics, rotation_matrix
from .linear_model import LinearModel, hover_linear_model
from .linear_plant import LinearQuadrotorPlant
from .constraints import Polytope, input_polytope, project_input, state_polytope
from .terminal import Lqr, SetCheck, TerminalSet, terminal_level_set, terminal_set
from .mpc import (
    Fallback, MpcConfig, MpcController, MpcInfeasibleError, MpcProblem, MpcSolution, MpcStatus,
)
from .lqr import LqrController
from .ots import OptimalTargetSelection, OtsStatus, Target, TargetSelector, TargetUnreachableError
from .observer import DisturbanceObserver, InputDisturbanceObserver
from .sensor import GaussianNoise, OutputSensor
from .paths import PATH_SHAPES, helix_path, lissajous_path, load_path, path_from_spec, subsample, zigzag_path
from .trajectories import (
    PROFILES, ReferenceTrajectory, bang_bang_profile, constant_reference, smooth_profile, time_parametrize,
)
from .reference import ReferencePreview, ReferenceSource
from .path_metrics import (
    contour_error, contour_max_error, contour_rmse, time_to_reach_end, tracking_max_error, tracking_rmse,
)
from .scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario
from .yaml_io import ConfigError, load_config
from .results import ResultFileError, SimulationResult
from .closed_loop import ClosedLoop, build_closed_loop, run, simulate
from .metrics import summarize
from .visualization import QuadrotorScene, QuadrotorVisualizer, ReplayInfo, make_meshcat, save_replay
from .plots import save_standard_plots

__version__ = "0.1.0"

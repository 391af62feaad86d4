"""The flags of ``drake-quad fly`` and how they change a Scenario (``cli.py`` runs the flight).

``add_fly_arguments(parser)`` declares the flags (units and defaults in their help);
``scenario_from_args(args)`` is the scenario of a parsed command line: the file (or the
defaults), then the flags on top; ``flag_message`` names the flag that set a value a
scenario error is about. Nothing here imports the library at module level, so that
``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import dataclasses

__all__ = [
    "CliError",
    "FLAG_OF_FIELD",
    "PATH_CHOICES",
    "PROFILE_CHOICES",
    "TRACKING_CHOICES",
    "add_fly_arguments",
    "flag_message",
    "scenario_from_args",
    "scenario_message",
]

# The choices of the fly flags, spelled out so that ``--help`` does not import the library
# (tests/test_cli.py checks them against paths.PATH_SHAPES, trajectories.PROFILES, scenario.TRACKING_MODES).
PATH_CHOICES = ("lissajous", "helix", "zigzag", "figure_eight", "circle", "file")
PROFILE_CHOICES = ("bang_bang", "smooth", "min_snap")
TRACKING_CHOICES = ("target", "preview", "feedforward")
_DEFAULTS_NOTE = ("Left out, a setting takes the default that flies best for the task (with a path: min_snap, "
                  "feedforward, the model along the reference, zoh, the force model with its thrust offset and the "
                  "designed observer gain); --preset paper gives the paper's configuration; a flag always wins.")


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


def _yaw_flag(text: str):
    """--yaw's value: a float, "tangent", or a tuple of floats (a comma list); the checks of
    range and length are the scenario's (PathSpec.yaw, target_yaw)."""
    text = text.strip()
    if text.lower() == "tangent":
        return "tangent"
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number (rad), 'tangent' or a comma list of numbers, got "
                                         f"{text[:40]!r}") from None
    return values[0] if len(values) == 1 and "," not in text else values


def add_fly_arguments(p) -> None:
    """The flags of ``fly`` on the sub-parser ``p``."""
    p.add_argument("--scenario", metavar="FILE", help="YAML scenario file (see drake_quad/simulation/scenario.py); "
                   "default: a point-to-point flight to [1, 1, 1]")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created if missing); written as a whole at the end of the run, so it "
                        "holds exactly this run's files; refused while another run writes it (exit 2)")
    p.add_argument("--preset", metavar="NAME", help="a named configuration for the settings left out: paper (the "
                   "paper's: Euler model, hover targets, output disturbance model, L = 0.1, bang_bang paths); "
                   "default: none, the settings that fly best")
    g = p.add_argument_group("reference (one of)")
    g.add_argument("--target", nargs=3, type=float, metavar=("X", "Y", "Z"), help="fixed target y_ref, m")
    g.add_argument("--path", choices=PATH_CHOICES, help="path to follow")
    g.add_argument("--path-file", metavar="FILE", help="waypoints (.npy/.csv, M×3 or 3×M, m) for --path file")
    g.add_argument("--profile", choices=PROFILE_CHOICES, help="time-parametrisation of the path (default min_snap; "
                   "bang_bang with --preset paper)")
    g.add_argument("--yaw", type=_yaw_flag, metavar="YAW",
                   help="the reference's yaw (path.yaw, or target_yaw with a fixed target; default 0): a number (rad, "
                        "within ±2π), 'tangent' (a path's horizontal direction of travel) or a comma list of one yaw "
                        "per waypoint flown (rad, after subsample; e.g. --yaw=0,1.57,3.14: write '=' when it starts "
                        "with '-'); a turning yaw needs --tracking feedforward --model along_reference")
    g.add_argument("--v-max", type=float, metavar="M_PER_S", help="the path's speed, m/s: the reference reaches it "
                   "wherever the path's curvature and --a-max allow (min_snap); bang_bang and smooth never exceed "
                   "it (default 1.0)")
    g.add_argument("--a-max", type=float, metavar="M_PER_S2", help="path acceleration limit, m/s² (default 1.0)")
    g.add_argument("--initial-position", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="where the flight starts in hover, m (default: the origin, or the path's first point)")
    c = p.add_argument_group("controller")
    c.add_argument("--controller", choices=["mpc", "lqr"], help="controller kind (default mpc)")
    c.add_argument("--horizon", type=int, metavar="N", help="MPC horizon, steps (default 20)")
    c.add_argument("--terminal", choices=["none", "cost", "set", "cost+set"],
                   help="terminal ingredients (default cost+set; cost with a path)")
    c.add_argument("--beta", type=float, help="terminal cost scale β ≥ 0 (default 1.0)")
    c.add_argument("--tracking", choices=TRACKING_CHOICES,
                   help="how the reference reaches the controller: target (one hover target, the paper's), "
                        "preview (a hover target per stage) or feedforward (the flat full-state reference per "
                        "stage) (default feedforward with a path, target for a fixed target)")
    c.add_argument("--model", choices=("hover", "along_reference"),
                   help="the MPC's prediction model: hover (the paper's) or along_reference (the plant "
                        "linearized at every stage's flat reference; needs --tracking feedforward) (default "
                        "along_reference with a path, hover otherwise)")
    c.add_argument("--max-tilt", type=float, metavar="RAD", help="bound on |roll| and |pitch|, rad, in (0, π/2) "
                   "(default π/9)")
    c.add_argument("--q-weight", type=float, nargs="+", metavar="W", help="state weight: one number (Q = w·I) "
                   "or 12 (the diagonal) (default 0.1)")
    c.add_argument("--r-weight", type=float, nargs="+", metavar="W", help="input weight: one number (R = w·I) "
                   "or 4 (the diagonal) (default 0.01)")
    c.add_argument("--solver", help="auto, osqp, clarabel, scs, ... (default auto)")
    d = p.add_argument_group("disturbance, noise and the observer")
    d.add_argument("--output-offset", nargs=3, type=float, metavar=("DX", "DY", "DZ"),
                   help="constant offset on the measured position, m (default 0 0 0)")
    d.add_argument("--wind", nargs=3, type=float, metavar=("FX", "FY", "FZ"),
                   help="constant world-frame force on the body, N (default 0 0 0)")
    d.add_argument("--disturbance-model", choices=["output", "input", "none"],
                   help="the controller's disturbance model: output (the paper's), input (a force observer) or "
                        "none (default input; output with --preset paper)")
    d.add_argument("--thrust-offset", action="store_true", default=None,
                   help="with --disturbance-model input and --tracking feedforward, also estimate and compensate a "
                        "thrust offset (a mass error on an accelerating reference) (default: on where it applies)")
    d.add_argument("--noise", type=float, metavar="STD", help="measurement noise σ of the output y per axis, m "
                   "(default 0)")
    d.add_argument("--state-noise", nargs=4, type=float, metavar=("SP", "SV", "SA", "SW"),
                   help="noise σ on the state the controller and the observers read: position m, velocity m/s, "
                        "attitude rad, body rate rad/s (default 0 0 0 0)")
    d.add_argument("--observer-gain", type=float, metavar="L", help="a fixed observer gain L·I, 0 < L < 2 (default: "
                   "the force observer's Kalman gain designed from the noise intensities; 0.1 for the output model)")
    d.add_argument("--disturbance-rate-std", type=float, metavar="N_PER_SQRT_S", help="the designed gain's σ_w: "
                   "how fast the disturbance may wander, N/√s (default 0.3)")
    d.add_argument("--model-error-std", type=float, metavar="N", help="the designed gain's σ_m: the model's "
                   "one-step misfit as a force, N (default 0.01)")
    d.add_argument("--no-drag-estimate", dest="drag_estimate", action="store_false", default=None,
                   help="do not identify rotor drag from the force estimate (default: identified, and predicted "
                   "along the horizon, with --model along_reference and the force model)")
    e = p.add_argument_group("the vehicle (unknown to the controller; default: as modelled)")
    e.add_argument("--mass-scale", type=float, metavar="S", help="true mass / nominal (default 1)")
    e.add_argument("--inertia-scale", type=float, metavar="S", help="true inertia / nominal (default 1)")
    e.add_argument("--rotor-drag", nargs=3, type=float, metavar=("DX", "DY", "DZ"),
                   help="linear rotor drag along the body axes, 1/s, each ≥ 0 (default 0 0 0: none)")
    e.add_argument("--motor-time-constant", type=float, metavar="S", help="first-order lag of each rotor's thrust, "
                   "s (default 0: none)")
    e.add_argument("--input-delay", type=float, metavar="S", help="transport delay of the applied input, s "
                   "(default 0: none; with --plant linear a multiple of --dt)")
    s = p.add_argument_group("simulation")
    s.add_argument("--plant", choices=["nonlinear", "linear"], help="plant in the loop (default nonlinear)")
    s.add_argument("--duration", type=float, metavar="S", help="simulated time, s (default 10 s, or a path's "
                   "duration + 5 s)")
    s.add_argument("--dt", type=float, metavar="S", help="control period, s (default 0.1)")
    s.add_argument("--discretization", choices=("euler", "zoh"), help="the controller's model: euler (eq. (5), "
                   "the paper's) or zoh (exact zero-order hold) (default zoh; euler with --preset paper)")
    s.add_argument("--seed", type=int, help="noise seed, integer ≥ 0 (default 0)")
    p.epilog = f"{_DEFAULTS_NOTE} {p.epilog or ''}".strip()


# The flag of each scenario field that ``fly`` sets, so that an error about a value the
# user typed names the flag (--path-file), not the YAML field (file).
FLAG_OF_FIELD = {
    "plant": "plant", "duration": "duration", "dt": "dt", "seed": "seed", "noise_std": "noise",
    "kind": "controller", "horizon": "horizon", "terminal": "terminal", "beta": "beta",
    "solver": "solver", "Q": "q_weight", "R": "r_weight", "tracking": "tracking", "max_tilt": "max_tilt",
    "controller.model": "model", "output_offset": "output_offset", "wind_force": "wind",
    "model": "disturbance_model", "disturbance.model": "disturbance_model",
    "shape": "path", "file": "path_file", "profile": "profile", "v_max": "v_max", "a_max": "a_max",
    "path.v_max": "v_max", "path.a_max": "a_max", "target": "target", "discretization": "discretization",
    "yaw": "yaw", "path.yaw": "yaw", "target_yaw": "yaw", "preset": "preset",
    "initial_position": "initial_position", "mass_scale": "mass_scale",
    "inertia_scale": "inertia_scale", "rotor_drag": "rotor_drag", "motor_time_constant": "motor_time_constant",
    "plant_errors.motor_time_constant": "motor_time_constant", "input_delay": "input_delay",
    "plant_errors.input_delay": "input_delay", "state_noise_std": "state_noise", "observer_gain": "observer_gain",
    "disturbance_rate_std": "disturbance_rate_std", "model_error_std": "model_error_std",
}


def _option(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def flag_message(message: str, args, *, command: str = "drake-quad fly") -> str:
    """``message`` ("field: ...") with the field replaced by the flag the user typed, if
    the value came from a flag; else the message as it is, after "drake-quad: error:"."""
    if message.startswith("path: ") and message[6:].split(":", 1)[0] in ("a_max", "v_max"):
        message = message[6:]  # a time-parametrisation error, prefixed by build_trajectory
    field = message.split(":", 1)[0].split(" (", 1)[0].strip()
    dest = FLAG_OF_FIELD.get(field.removeprefix("controller.").removeprefix("mpc.").removeprefix("estimator."))
    if field == "file" and "required when shape is 'file'" in message:
        return f"{command}: --path file needs --path-file FILE (the waypoints, .npy or .csv)"
    path_file = getattr(args, "path_file", None)
    if path_file is not None and message.startswith(("path file ", "path: waypoints: ")):
        if message.startswith("path file "):  # it names the file
            return f"{command}: --path-file: {message}"
        rest = message.removeprefix("path: waypoints: ").replace("use constant_reference for a fixed target",
                                                                 "fly a fixed target with --target X Y Z")
        return f"{command}: --path-file {path_file}: {rest}"
    if field == "duration" and "control period" in message and getattr(args, "dt", None) is not None:
        got = message.rsplit("got ", 1)[-1]
        return (f"{command}: --dt: a control period of {args.dt:g} s is longer than the flight ({got} s); "
                "shorten --dt or lengthen --duration")
    if dest is not None and getattr(args, dest, None) is not None:
        rest = message.split(":", 1)[1].strip() if ":" in message else message
        return f"{command}: {_option(dest)}: {rest}"
    return f"drake-quad: error: {message}"


def scenario_message(message: str, args) -> str:
    """A scenario error: the flag that set the value, else the scenario file, else the field."""
    message = flag_message(message, args)
    if args.scenario and message.startswith("drake-quad: error: "):
        message = f"drake-quad: error: {args.scenario}: {message[len('drake-quad: error: '):]}"
    return message


def scenario_from_args(args):
    """The scenario of ``fly``: the file (or defaults), then the flags on top. A bad
    flag value is a CliError naming the flag."""
    from drake_quad.simulation.scenario import Scenario
    scenario = Scenario.load(args.scenario) if args.scenario else Scenario()
    try:
        return _apply_flags(scenario, args)
    except ValueError as e:
        raise CliError(flag_message(str(e), args)) from None


def _given(args, pairs) -> dict:
    """{field: value} of the (flag, field) pairs whose flag was given (lists as tuples)."""
    out = {}
    for flag, key in pairs:
        value = getattr(args, flag)
        if value is not None:
            out[key] = tuple(value) if isinstance(value, list) else value
    return out


def _weights(args) -> dict:
    out = {}
    for flag, key, n in (("q_weight", "Q", 12), ("r_weight", "R", 4)):
        value = getattr(args, flag)
        if value is not None:
            if len(value) not in (1, n):
                raise CliError(f"drake-quad fly: --{flag.replace('_', '-')}: give one number or {n}, "
                               f"got {len(value)}")
            out[key] = value[0] if len(value) == 1 else tuple(value)
    return out


def _reference(scenario, args, top: dict) -> None:
    """The flags of the reference (a target or a path, its yaw) into ``top``."""
    if args.target is not None and args.path is not None:
        raise CliError("drake-quad fly: give --target or --path, not both")
    path_flags = ("path_file", "profile", "v_max", "a_max")
    given = [_option(f) for f in path_flags if getattr(args, f) is not None]
    if given and (args.target is not None or (args.path is None and scenario.path is None)):
        raise CliError(f"drake-quad fly: {', '.join(given)} applies to a path, and the task is a fixed target: give "
                       "--path SHAPE (or a --scenario with a path), or leave out " + ", ".join(given))
    on_path = args.target is None and (args.path is not None or any(getattr(args, f) is not None for f in path_flags)
                                       or (scenario.path is not None and args.yaw is not None))
    if on_path:
        from drake_quad.simulation.scenario import PathSpec
        base = scenario.path or PathSpec(shape=args.path if args.path and args.path != "file" else "lissajous")
        changes = {k: getattr(args, f) for f, k in (("path", "shape"), ("path_file", "file"), ("profile", "profile"),
                                                    ("v_max", "v_max"), ("a_max", "a_max"), ("yaw", "yaw"))
                   if getattr(args, f) is not None}
        path = dataclasses.replace(base, **changes)
        top["path"], top["target"], top["target_yaw"] = path, None, None
    if args.target is not None:
        top["target"], top["path"] = tuple(args.target), None
    if args.yaw is not None and not on_path:
        if not isinstance(args.yaw, float):
            raise CliError(f"drake-quad fly: --yaw: {'tangent' if args.yaw == 'tangent' else 'a list of yaws'} needs a "
                           "path (--path, or a --scenario with one); a fixed target has one yaw, a number")
        top["target_yaw"] = args.yaw


def _apply_flags(scenario, args):
    top = _given(args, (("preset", "preset"), ("plant", "plant"), ("duration", "duration"), ("dt", "dt"),
                        ("seed", "seed"), ("noise", "noise_std"), ("discretization", "discretization"),
                        ("initial_position", "initial_position"), ("state_noise", "state_noise_std"),
                        ("observer_gain", "observer_gain")))
    controller = _given(args, (("controller", "kind"), ("tracking", "tracking"), ("model", "model"),
                               ("max_tilt", "max_tilt")))
    mpc = {**_given(args, (("horizon", "horizon"), ("terminal", "terminal"), ("beta", "beta"), ("solver", "solver"))),
           **_weights(args)}
    disturbance = _given(args, (("output_offset", "output_offset"), ("wind", "wind_force"),
                                ("disturbance_model", "model"), ("thrust_offset", "thrust_offset"),
                                ("drag_estimate", "rotor_drag")))
    errors = _given(args, tuple((name, name) for name in ("mass_scale", "inertia_scale", "rotor_drag",
                                                          "motor_time_constant", "input_delay")))
    estimator = _given(args, (("disturbance_rate_std", "disturbance_rate_std"), ("model_error_std", "model_error_std")))
    _reference(scenario, args, top)
    if estimator:
        from drake_quad.estimation.observer_design import EstimatorSpec
        top["estimator"] = dataclasses.replace(scenario.estimator or EstimatorSpec(), **estimator)
    if errors:
        top["plant_errors"] = dataclasses.replace(scenario.plant_errors, **errors)
    if disturbance:
        top["disturbance"] = dataclasses.replace(scenario.disturbance, **disturbance)
    if controller:
        top["controller"] = dataclasses.replace(scenario.controller, **controller)
    if mpc:  # onto the scenario's MpcConfig, or the task's default one (as YAML's keys left out)
        from drake_quad.simulation.presets import default_mpc
        task = scenario.replace(**{k: top[k] for k in ("path", "target", "target_yaw", "preset") if k in top})
        base = scenario.controller.mpc or default_mpc(task)
        top["controller"] = dataclasses.replace(top.get("controller", scenario.controller),
                                                mpc=dataclasses.replace(base, **mpc))
    return scenario.replace(**top) if top else scenario

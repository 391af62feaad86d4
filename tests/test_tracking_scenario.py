"""Scenario, closed loop and CLI of the tracking modes (issue 12): controller.tracking,
max_tilt, vector weights, path.profile min_snap, path.yaw, target_yaw, and their errors."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from drake_quad import cli
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.model.dynamics import YAW
from drake_quad.reference.paths import PATH_SHAPES
from drake_quad.reference.trajectories import PROFILES
from drake_quad.simulation.closed_loop import build_closed_loop, simulate, simulate_loop
from drake_quad.simulation.flight_setup import check_scenario
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import TRACKING_MODES, ControllerSpec, DisturbanceSpec, PathSpec, Scenario

FIG8 = PathSpec(shape="figure_eight", profile="min_snap", v_max=1.0, a_max=1.0)
FF = ControllerSpec(tracking="feedforward", mpc=MpcConfig(horizon=10, terminal="cost"))


# -- configuration ------------------------------------------------------------------------------

def test_tracking_defaults_to_the_papers_target():
    spec = Scenario().resolved().controller
    assert ControllerSpec().tracking is None  # not given: the scenario's resolution decides
    assert spec.tracking == "target" and spec.max_tilt == pytest.approx(math.pi / 9)
    assert not spec.mpc_config().preview
    assert ControllerSpec(tracking="preview", model="hover", mpc=MpcConfig()).mpc_config().preview
    assert ControllerSpec(tracking="feedforward", model="hover", mpc=MpcConfig()).mpc_config().preview
    assert TRACKING_MODES == ("target", "preview", "feedforward") == cli.TRACKING_CHOICES
    assert cli.PATH_CHOICES == PATH_SHAPES and cli.PROFILE_CHOICES == PROFILES


def test_vector_weights_in_python_and_yaml(tmp_path):
    q = (1.0, 1.0, 2.0) + (0.1,) * 9
    spec = ControllerSpec(mpc=MpcConfig(Q=q, R=[0.01, 0.02, 0.02, 0.03]))
    np.testing.assert_array_equal(np.diag(spec.mpc.Q), q)
    np.testing.assert_array_equal(spec.mpc.R, np.diag([0.01, 0.02, 0.02, 0.03]))
    loaded = Scenario.loads(f"controller: {{mpc: {{Q: {list(q)}, R: 2}}}}\n").controller
    np.testing.assert_array_equal(loaded.mpc.Q, np.diag(q))
    np.testing.assert_array_equal(loaded.mpc.R, 2.0 * np.eye(4))
    matrix = Scenario.loads(f"controller: {{mpc: {{R: {np.diag([1.0, 2, 3, 4]).tolist()}}}}}\n").controller
    np.testing.assert_array_equal(matrix.mpc.R, np.diag([1.0, 2, 3, 4]))
    data = Scenario(controller=spec).to_dict()["controller"]["mpc"]
    assert data["Q"] == list(q) and data["R"] == [0.01, 0.02, 0.02, 0.03]  # the shortest form: the diagonal
    assert Scenario().resolved().to_dict()["controller"]["mpc"]["Q"] == 0.1  # s·I as s
    back = Scenario.from_dict(Scenario(controller=spec).to_dict()).controller
    assert back == spec and np.array_equal(back.mpc.Q, spec.mpc.Q)
    for text, needle in (("controller: {mpc: {Q: [1, 2]}}", "controller.mpc.Q: must be 12 numbers"),
                         ("controller: {mpc: {R: [0.1, 0.1, 0.1, 0]}}", "controller.mpc.R: must be positive definite"),
                         ("controller: {mpc: {Q: [1, x]}}", "controller.mpc.Q: expected a number"),
                         ("controller: {mpc: {Q: []}}", "controller.mpc.Q: expected a number, a list of numbers"),
                         ("controller: {mpc: {Q: {a: 1}}}", "controller.mpc.Q: expected a number, a list of numbers")):
        with pytest.raises(ConfigError, match=needle):
            Scenario.loads(text)


@pytest.mark.parametrize("text,needle", [
    ("controller: {preview: true}", "unknown key 'controller.preview'"),
    ("controller: {mpc: {preview: true}}", "controller.mpc.preview: set by tracking"),
    ("controller: {mpc: {prediction_model: along_reference, preview: true, terminal: cost}}",
     "controller.mpc.preview: set by"),
    ("controller: {tracking: ahead}", "controller.tracking: must be one of 'target', 'preview', 'feedforward'"),
    ("controller: {kind: lqr, tracking: preview}", "controller.tracking: 'preview' needs kind 'mpc'"),
    ("controller: {max_tilt: 1.6}", "controller.max_tilt: must be in (0, π/2)"),
    ("controller: {max_tilt: 0}", "controller.max_tilt: must be > 0"),
    ("path: {yaw: .nan}", "path.yaw: must be finite"),
    ("path: {yaw: .inf}", "path.yaw: must be finite"),
    ("target_yaw: .nan", "target_yaw: must be finite"),
    ("path: {shape: helix}\ntarget_yaw: 0.5", "target_yaw: only for a fixed target"),
    ("path: {profile: snappy}", "path.profile: must be one of 'bang_bang', 'smooth', 'min_snap'"),
])
def test_bad_tracking_settings_name_the_key_and_file(tmp_path, text, needle):
    f = tmp_path / "s.yaml"
    f.write_text(text + "\n")
    with pytest.raises(ConfigError) as info:
        Scenario.load(f)
    assert str(info.value).startswith(f"{f}: ") and needle in str(info.value), str(info.value)


def test_waypoints_min_snap_cannot_fit_are_a_path_error(tmp_path):
    waypoints = tmp_path / "w.csv"
    waypoints.write_text("0,0,0\n1,0,0\n1,0,0\n1.001,0,0\n2,1,0\n")  # the repeat is flown, the 1 mm step not
    scenario = Scenario(path=PathSpec(shape="file", file=str(waypoints), profile="min_snap"))
    with pytest.raises(ValueError, match="^path: waypoints: segment 2→3 is 0.001 m long"):
        check_scenario(scenario)
    with pytest.raises(ValueError, match="^path: waypoints: segment 2→3 is 0.001 m long"):
        build_closed_loop(scenario)


# -- the loops --------------------------------------------------------------------------------------

def test_feedforward_wires_the_tracking_reference_instead_of_the_target_selection():
    loop = build_closed_loop(Scenario(path=FIG8, controller=FF), loggers=False)
    names = {loop.diagram.GetSubsystemByName(n).get_name() for n in ("tracking_reference", "controller")}
    assert names == {"tracking_reference", "controller"} and loop.ots is None
    assert not loop.diagram.HasSubsystemNamed("target_selection")
    assert loop.controller.GetInputPort("x_ref").size() == 11 * 12
    preview = build_closed_loop(Scenario(path=FIG8,
                                         controller=ControllerSpec(tracking="preview", mpc=MpcConfig(horizon=10))),
                                loggers=False)
    assert preview.ots is not None and preview.controller.GetInputPort("u_ref").size() == 11 * 4


def test_a_yawed_path_starts_at_its_yaw_with_the_model_linearized_there():
    scenario = Scenario(path=PathSpec(shape="figure_eight", profile="min_snap", yaw=0.8), controller=FF,
                        discretization="zoh", duration=12.0)
    loop = build_closed_loop(scenario, log_plan=False)
    assert loop.initial_state[YAW] == 0.8 and loop.model.x_op[YAW] == 0.8
    result = simulate_loop(loop)
    e = np.linalg.norm(result.position - result.y_ref, axis=1)[result.t >= 2.0]
    assert e.max() < 0.01  # measured 4.1 mm (the start from rest)
    np.testing.assert_allclose(result.state[:, YAW], 0.8, atol=0.01)


def test_feedforward_to_a_fixed_target_is_a_hover_reference_with_its_yaw():
    result = simulate(Scenario(target=(1.0, -1.0, 0.5), target_yaw=0.6, controller=FF, duration=8.0,
                               disturbance=DisturbanceSpec(model="none")),  # no estimate to tilt against
                      log_plan=False)
    np.testing.assert_allclose(result.state[-1, :3], [1.0, -1.0, 0.5], atol=2e-3)
    assert result.state[-1, YAW] == pytest.approx(0.6, abs=2e-3) and result.state[0, YAW] == 0.0
    np.testing.assert_allclose(result.x_ref[:, 3:8], 0.0, atol=1e-12)  # a hover reference: no velocity or tilt


def test_lqr_tracks_the_first_stage_of_the_flat_reference():
    scenario = Scenario(path=FIG8, controller=ControllerSpec(kind="lqr", tracking="feedforward"),
                        discretization="zoh", duration=15.0)
    result = simulate(scenario, log_plan=False)
    target = simulate(scenario.replace(controller=ControllerSpec(kind="lqr", tracking="target")), log_plan=False)
    late = result.t >= 2.0
    rmse = lambda r: float(np.sqrt(np.mean(np.sum((r.position - r.y_ref)[late] ** 2, axis=1))))  # noqa: E731
    assert rmse(result) < 0.05 * rmse(target)  # measured 0.16 mm against 1.29 m


def test_feedforward_on_the_linear_plant_is_allowed():
    """The flat reference is the rigid body's; the linear plant is its linearization, so
    the reference is consistent to second order: measured 0.2 mm RMSE (zoh) on the
    figure-eight at 1 m/s, and the fixed target is reached."""
    result = simulate(Scenario(plant="linear", path=FIG8, controller=FF, discretization="zoh", duration=15.0),
                      log_plan=False)
    e = np.linalg.norm(result.position - result.y_ref, axis=1)[result.t >= 2.0]
    assert float(np.sqrt(np.mean(e**2))) < 0.005
    hover = simulate(Scenario(plant="linear", target=(1.0, 1.0, 1.0), controller=FF), log_plan=False)
    np.testing.assert_allclose(hover.state[-1, :3], 1.0, atol=1e-3)


def test_an_infeasible_reference_is_an_error_before_any_simulation():
    fast = Scenario(path=PathSpec(shape="circle", profile="min_snap", v_max=5.0, a_max=9.0), controller=FF)
    with pytest.raises(ValueError, match=r"^path: the reference needs (roll φ|pitch θ) = .* rad at t = .* s, "
                                         r"beyond controller\.max_tilt = 0\.349 rad"):
        check_scenario(fast)
    with pytest.raises(ValueError, match="^path: the reference needs"):
        build_closed_loop(fast)
    check_scenario(fast.replace(controller=ControllerSpec(tracking="feedforward", max_tilt=0.8,
                                                          mpc=MpcConfig(horizon=10, terminal="cost"))))
    check_scenario(fast.replace(controller=ControllerSpec(tracking="preview",
                                                          mpc=MpcConfig(horizon=10))))  # hover targets


# -- the command line -----------------------------------------------------------------------------

def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "drake_quad.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_fly_with_the_tracking_flags(tmp_path):
    out = tmp_path / "run"
    q = ["1"] * 3 + ["0.1"] * 9
    assert cli.main(["fly", "--path", "figure_eight", "--profile", "min_snap", "--tracking", "feedforward",
                     "--yaw", "0.3", "--max-tilt", "0.5", "--q-weight", *q, "--r-weight", "0.01",
                     "--horizon", "10", "--terminal", "cost", "--discretization", "zoh", "--duration", "6",
                     "--no-replay", "--no-plots", "--quiet", "--out", str(out)]) == 0
    result = SimulationResult.load(out / "result")
    c, p = result.scenario.controller, result.scenario.path
    assert c.tracking == "feedforward" and c.max_tilt == 0.5
    assert np.array_equal(c.mpc.Q, np.diag((1.0,) * 3 + (0.1,) * 9))
    assert p.profile == "min_snap" and p.yaw == 0.3 and result.scenario.discretization == "zoh"
    assert json.loads((out / "metrics.json").read_text())["contour_rmse"] < 0.01
    target = cli.scenario_from_args(cli.build_parser().parse_args(
        ["fly", "--out", "x", "--target", "1", "2", "3", "--yaw", "0.4"]))
    assert target.target_yaw == 0.4 and target.path is None


@pytest.mark.parametrize("args,needle", [
    (["--preview"], "unrecognized arguments: --preview"),  # the flag before --tracking preview: gone
    (["--tracking", "ahead"], "argument --tracking: invalid choice: 'ahead'"),
    (["--max-tilt", "2"], "--max-tilt: must be in (0, π/2)"),
    (["--q-weight", "1", "2"], "--q-weight: give one number or 12, got 2"),
    (["--r-weight", "1", "2", "3"], "--r-weight: give one number or 4, got 3"),
    (["--yaw", "nan"], "drake-quad fly: --yaw: must be finite"),
    (["--path", "circle", "--profile", "min_snap", "--tracking", "feedforward", "--v-max", "5", "--a-max", "9"],
     "path: the reference needs"),
])
def test_bad_tracking_flags_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, args, needle):
    # In-process (the subprocess form of these checks is test_cli's and the one below).
    assert cli.main(["fly", "--out", str(tmp_path / "x"), *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not (tmp_path / "x").exists()


def test_an_infeasible_reference_in_a_file_names_the_file(tmp_path):
    f = tmp_path / "fast.yaml"
    f.write_text("path: {shape: circle, profile: min_snap, v_max: 5, a_max: 9}\ncontroller: {tracking: feedforward}\n")
    proc = run_cli("fly", "--scenario", str(f), "--out", "x", cwd=tmp_path)
    assert proc.returncode == 2 and f"{f}: path: the reference needs" in proc.stderr
    assert not (tmp_path / "x").exists()

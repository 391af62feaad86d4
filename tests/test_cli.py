"""The drake-quad command: fly, diagrams, help, and its errors (exit code 2, one line)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from drake_quad.cli import main
from drake_quad.simulation.result import SimulationResult


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "drake_quad.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_fly_writes_replay_plots_and_metrics(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["fly", "--out", str(out), "--horizon", "5", "--terminal", "cost", "--duration", "3",
                 "--output-offset", "0", "0.5", "0", "--noise", "0.01", "--seed", "2"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "final position error" in printed and "files in" in printed
    names = {p.name for p in out.iterdir()}
    assert {"replay.html", "metrics.json", "result.npz", "result.json", "position.png", "inputs.png",
            "attitude.png", "disturbance.png", "solve_time.png", "path_3d.png"} <= names
    metrics = json.loads((out / "metrics.json").read_text())
    result = SimulationResult.load(out / "result")
    assert metrics["final_error"] == pytest.approx(result.metrics["final_error"])
    assert result.scenario.disturbance.output_offset == (0.0, 0.5, 0.0)
    assert result.scenario.controller.mpc.horizon == 5 and result.num_ticks == 31


def test_fly_a_scenario_file_with_flags_on_top(tmp_path):
    scenario = tmp_path / "s.yaml"
    scenario.write_text("plant: linear\ntarget: [0.5, 0.0, 0.2]\ncontroller: {mpc: {horizon: 4, terminal: cost}}\n")
    out = tmp_path / "run"
    assert main(["fly", "--scenario", str(scenario), "--out", str(out), "--duration", "2", "--horizon", "6",
                 "--no-replay", "--no-plots", "--quiet"]) == 0
    result = SimulationResult.load(out / "result")
    assert result.scenario.plant == "linear" and result.scenario.controller.mpc.horizon == 6
    np.testing.assert_allclose(result.y_ref[0], [0.5, 0.0, 0.2])
    assert not (out / "replay.html").exists()


def test_fly_a_path(tmp_path):
    out = tmp_path / "run"
    assert main(["fly", "--path", "zigzag", "--v-max", "3", "--a-max", "3", "--horizon", "5", "--terminal", "cost",
                 "--beta", "4", "--duration", "8", "--no-replay", "--no-plots", "--quiet", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert "contour_rmse" in metrics and metrics["contour_rmse"] < 0.5


@pytest.mark.parametrize("args,needle", [
    (["fly", "--out", "x", "--horizn", "5"], "unrecognized arguments: --horizn"),
    (["fly", "--out", "x", "--horizon", "five"], "argument --horizon: invalid int value: 'five'"),
    (["fly", "--out", "x", "--terminal", "both"], "argument --terminal: invalid choice: 'both'"),
    (["fly", "--out", "x", "--horizon", "0"], "horizon: must be an integer >= 1, got 0"),
    (["fly", "--out", "x", "--noise", "-1"], "--noise: must be >= 0"),
    (["fly", "--out", "x", "--target", "1", "1", "1", "--path", "helix"], "give --target or --path, not both"),
    (["fly"], "the following arguments are required: --out"),
])
def test_bad_flags_and_values_exit_2_with_one_line(args, needle, tmp_path):
    proc = run_cli(*args, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()  # nothing written before the error


def test_a_bad_scenario_file_names_the_key_and_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller: {horizn: 5}\n")
    proc = run_cli("fly", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert "bad.yaml: unknown key 'controller.horizn'" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_an_unwritable_output_folder_fails_before_flying(unwritable_folder):
    target = unwritable_folder / "drake_quad_out"
    proc = run_cli("fly", "--out", str(target), "--duration", "200")
    assert proc.returncode == 2
    assert f"--out '{target}'" in proc.stderr and "not writable" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_help_explains_every_flag_with_units_and_defaults():
    proc = run_cli("fly", "--help")
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())
    for needle in ("--horizon N", "--beta", "--noise STD", "m (default 0)", "--wind FX FY FZ", "N (default 0 0 0)",
                   "--duration S", "simulated time, s", "--seed", "--plant {nonlinear,linear}", "--out DIR"):
        assert needle in text, needle
    for cmd in ("diagrams", "reproduce"):
        assert run_cli(cmd, "--help").returncode == 0


def test_diagrams_command_writes_dot_files(tmp_path):
    assert main(["diagrams", "--out", str(tmp_path)]) == 0
    dots = sorted(p.name for p in tmp_path.glob("*.dot"))
    assert "offset_free_mpc.dot" in dots and len(dots) == 7  # block_diagrams.STANDARD_LOOPS
    text = (tmp_path / "offset_free_mpc.dot").read_text()
    for block in ("plant", "controller", "target_selection", "observer", "sensor"):
        assert block in text
    assert "log_" not in text


def test_diagrams_say_when_and_why_the_svgs_are_skipped(tmp_path, capsys, monkeypatch):
    """Issue 20: without Graphviz, `diagrams` silently wrote only .dot files."""
    import shutil
    assert main(["diagrams", "--out", str(tmp_path / "with")]) == 0
    has_dot = shutil.which("dot") is not None
    assert capsys.readouterr().err == "" if has_dot else "SVGs skipped" in capsys.readouterr().err
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no dot on it
    assert main(["diagrams", "--out", str(tmp_path / "without")]) == 0
    err = capsys.readouterr().err.strip()
    assert err == ("drake-quad diagrams: SVGs skipped: Graphviz's 'dot' program is not on the PATH; only the .dot "
                   "files were written (install Graphviz, e.g. apt-get install graphviz, to draw them)")
    assert len(list((tmp_path / "without").glob("*.dot"))) == 7 and not list((tmp_path / "without").glob("*.svg"))
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "dot").write_text("#!/bin/sh\necho 'Error: syntax error in line 1' >&2\nexit 1\n")
    (fake / "dot").chmod(0o755)
    monkeypatch.setenv("PATH", str(fake))
    assert main(["diagrams", "--out", str(tmp_path / "broken")]) == 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("drake-quad diagrams: SVGs skipped: Graphviz's dot") and "syntax error in line 1" in err
    assert "\n" not in err


def test_the_committed_diagrams_are_up_to_date(tmp_path):
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1] / "diagrams"
    main(["diagrams", "--out", str(tmp_path)])
    for dot in tmp_path.glob("*.dot"):
        assert (repo / dot.name).read_text() == dot.read_text(), f"diagrams/{dot.name} is stale: drake-quad diagrams"


# -- set-up failures are bad input (issue 20, item 6) ------------------------------------------------

@pytest.mark.parametrize("args,needle", [
    (["--q-weight", "0"], "drake-quad fly: --q-weight: leaves the Riccati equation (DARE) of the LQR without a "
                          "solution: (A, Q) is not detectable"),
    (["--q-weight", *["0"] * 3, *["1"] * 9], "drake-quad fly: --q-weight: leaves the Riccati equation (DARE)"),
    (["--controller", "lqr", "--q-weight", "0"], "drake-quad fly: --q-weight: leaves the Riccati equation"),
    (["--r-weight", "1e300"], "drake-quad fly: --r-weight: the controller cannot be set up with this value"),
    (["--dt", "1e6"], "drake-quad fly: --dt: 1e+06 s is longer than the flight (10 s, the default duration)"),
    (["--yaw", "1e20"], "drake-quad fly: --yaw: must be within ±2π rad (one turn), got 1e+20 rad"),
    (["--yaw", "90"], "drake-quad fly: --yaw: must be within ±2π rad (one turn), got 90 rad (90° is 1.571 rad)"),
    (["--path", "helix", "--yaw", "-7"], "drake-quad fly: --yaw: must be within ±2π rad"),
    (["--target", "1", "1", "1", "--v-max", "2"], "drake-quad fly: --v-max applies to a path, and the task is a "
                                                  "fixed target"),
    (["--target", "1", "1", "1", "--profile", "min_snap", "--a-max", "3"], "drake-quad fly: --profile, --a-max "
                                                                           "applies to a path"),
    (["--profile", "smooth"], "drake-quad fly: --profile applies to a path"),
])
def test_set_up_failures_and_flags_that_do_not_apply_are_exit_2_naming_the_flag(args, needle, tmp_path, capsys):
    """Issue 20: q_weight 0 (an undetectable DARE, a Drake assertion), an r_weight that breaks the
    QP set-up, dt beyond the flight exited 1 with "internal error" or flew; --yaw 1e20 ended in a
    body-rate runaway; path-only flags with a fixed target were dropped. Each is now one line,
    exit 2, naming the flag, before anything is flown or written."""
    assert main(["fly", "--out", str(tmp_path / "o"), "--quiet", "--no-replay", "--no-plots", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(needle) and "\n" not in err, err
    assert not (tmp_path / "o").exists()


def test_a_set_up_failure_in_a_scenario_file_names_the_file_and_the_field(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("controller: {mpc: {Q: 0.0}}\n")
    assert main(["fly", "--scenario", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"drake-quad: error: {f}: controller.mpc.Q: leaves the Riccati equation"), err


def test_the_controller_is_built_before_any_flight_and_a_sound_one_still_flies(tmp_path):
    from drake_quad.control.mpc_config import MpcConfig
    from drake_quad.simulation.preflight import check_setup
    from drake_quad.simulation.scenario import ControllerSpec, Scenario
    check_setup(Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))  # no error
    check_setup(Scenario(controller=ControllerSpec(kind="lqr"), target_yaw=6.2))
    assert main(["fly", "--out", str(tmp_path / "o"), "--quiet", "--no-replay", "--no-plots", "--duration", "1",
                 "--horizon", "3", "--terminal", "cost", "--yaw", "0.5"]) == 0


@pytest.mark.parametrize("raised,message", [
    # What the controller's own checks raise (ConfigError naming its field), however it names it.
    (lambda: __import__("drake_quad.io.typed_yaml", fromlist=["ConfigError"]).ConfigError("Q: too large"),
     "controller.mpc.Q: too large"),
    (lambda: ValueError("dt: DAQP cannot set up the condensed QP"), "dt: DAQP cannot set up the condensed QP"),
    (lambda: ValueError("controller.beta: too large"), "controller.beta: too large"),
    # Failures that name nothing: the field is found by putting the suspects back to their defaults.
    (lambda: SystemExit("Failure at external/drake+/math/x.cc:1 in F(): condition 'c' failed."),
     "controller.mpc.Q: the controller cannot be set up with this value (Failure at"),
    (lambda: RuntimeError("daqp: setup failed"), "controller.mpc.Q: the controller cannot be set up"),
])
def test_any_controller_set_up_failure_becomes_a_config_error_naming_the_field(monkeypatch, raised, message):
    from drake_quad.io.typed_yaml import ConfigError
    from drake_quad.simulation import preflight
    from drake_quad.simulation.scenario import ControllerSpec, Scenario
    real = preflight.make_controller
    from drake_quad.control.mpc_config import MpcConfig
    bad = Scenario(controller=ControllerSpec(mpc=MpcConfig(Q=7.0)))

    def fails_with_this_weight(scenario, params=None):
        if np.asarray(scenario.controller.mpc.Q).flat[0] == 7.0:
            raise raised()
        return real(scenario, params)

    monkeypatch.setattr(preflight, "make_controller", fails_with_this_weight)
    with pytest.raises(ConfigError) as e:
        preflight.check_setup(bad)
    assert str(e.value).startswith(message), str(e.value)

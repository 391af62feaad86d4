"""drake_quad/cli_fly.py (issue 19): the flags of the defaults, the preset and the vehicle, what fly
prints before and after a flight, and bad values, on the command line and in YAML (one line
naming the flag, field or file, exit 2, no output folder)."""

import argparse
import math
import re
import subprocess
import sys

import pytest

from drake_quad.cli import main
from drake_quad.cli_fly import add_fly_arguments, scenario_from_args


def parse(*args):
    p = argparse.ArgumentParser()
    add_fly_arguments(p)
    return scenario_from_args(p.parse_args(["--out", "unused", *args]))


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "drake_quad.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_preset_paper_on_the_command_line_and_a_flag_over_it():
    paper = parse("--preset", "paper", "--path", "helix").resolved()
    assert (paper.preset, paper.discretization, paper.disturbance.model, paper.observer_gain) == \
        ("paper", "euler", "output", 0.1)
    assert (paper.controller.tracking, paper.controller.model, paper.path.profile) == ("target", "hover", "bang_bang")
    over = parse("--preset", "paper", "--path", "helix", "--discretization", "zoh", "--profile", "min_snap").resolved()
    assert (over.discretization, over.path.profile, over.disturbance.model) == ("zoh", "min_snap", "output")
    # The MPC flags go onto the preset's MpcConfig (cost + set) or the defaults' (cost).
    assert parse("--preset", "paper", "--horizon", "7").resolved().controller.mpc.terminal == "cost+set"
    assert parse("--horizon", "7").resolved().controller.mpc.terminal == "cost"


def test_a_path_alone_gets_the_defaults_that_fly_best():
    s = parse("--path", "figure_eight", "--v-max", "3", "--a-max", "4").resolved()
    assert (s.path.profile, s.controller.tracking, s.controller.model, s.discretization) == \
        ("min_snap", "feedforward", "along_reference", "zoh")
    assert s.disturbance.model == "input" and s.disturbance.thrust_offset and s.estimator is not None
    # Feed-forward asked for without a profile flies min_snap (fly --help says so).
    assert parse("--path", "helix", "--tracking", "feedforward").resolved().path.profile == "min_snap"


def test_the_vehicle_flags():
    s = parse("--mass-scale", "1.3", "--inertia-scale", "0.8", "--initial-position", "0.5", "-1", "2",
              "--rotor-drag", "0.4", "0.4", "0.1", "--motor-time-constant", "0.03", "--input-delay", "0.05",
              "--state-noise", "0.005", "0.02", "0.005", "0.01", "--disturbance-rate-std", "0.2",
              "--model-error-std", "0.02")
    e = s.plant_errors
    assert (e.mass_scale, e.inertia_scale, e.rotor_drag, e.motor_time_constant, e.input_delay) == \
        (1.3, 0.8, (0.4, 0.4, 0.1), 0.03, 0.05)
    assert s.initial_position == (0.5, -1.0, 2.0) and s.state_noise_std == (0.005, 0.02, 0.005, 0.01)
    assert (s.estimator.disturbance_rate_std, s.estimator.model_error_std) == (0.2, 0.02)
    assert parse("--observer-gain", "0.5").resolved().estimator is None


def test_a_flight_prints_the_reference_peaks_first_and_the_rmse_with_its_window(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["fly", "--path", "helix", "--v-max", "3", "--a-max", "3", "--tracking", "feedforward",
                 "--duration", "3", "--no-replay", "--no-plots", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    first = next(i for i, line in enumerate(lines) if "reference:" in line)
    assert first < next(i for i, line in enumerate(lines) if "files in" in line)
    m = re.search(r"helix, min_snap, [\d.]+ s, peak speed ([\d.]+) m/s \(v_max 3\), peak acceleration ([\d.]+) "
                  r"m/s² \(a_max 3\)", lines[first])
    assert m, lines[first]
    speed, acceleration = float(m.group(1)), float(m.group(2))
    # The helix (radius 2 m) at a_max 3 turns at most at √(a·r) = 2.45 m/s horizontally, plus its climb: the
    # acceleration binds, the speed gets as close to v_max as that allows (the bang-bang profile peaked at 0.29).
    assert acceleration == pytest.approx(3.0, abs=0.01) and 2.45 < speed <= 3.0
    rmse = next(line for line in lines if "tracking RMSE (time-aligned)" in line)
    # The README's window: from 2 s to the reference's end (the flight ends first here: named).
    assert "from 2.0 s to" in rmse


def test_the_speed_reaches_v_max_where_a_max_allows():
    from drake_quad.simulation.flight_setup import build_trajectory, reference_peaks
    for v_max, a_max in ((1.0, 1.0), (2.0, 3.0)):
        speed, _ = reference_peaks(build_trajectory(parse("--path", "helix", "--v-max", str(v_max), "--a-max",
                                                          str(a_max)).resolved()))
        assert speed == pytest.approx(v_max, rel=1e-6)


@pytest.mark.parametrize("args,needle", [
    (["--preset", "papr"], "drake-quad fly: --preset: unknown preset 'papr'; known: paper"),
    (["--rotor-drag", "-0.1", "0", "0"], "drake-quad fly: --rotor-drag:"),
    (["--rotor-drag", "nan", "0", "0"], "drake-quad fly: --rotor-drag:"),
    (["--rotor-drag", "inf", "0", "0"], "drake-quad fly: --rotor-drag:"),
    (["--motor-time-constant", "-0.01"], "drake-quad fly: --motor-time-constant:"),
    (["--motor-time-constant", "nan"], "drake-quad fly: --motor-time-constant:"),
    (["--input-delay", "-0.02"], "drake-quad fly: --input-delay:"),
    (["--input-delay", "inf"], "drake-quad fly: --input-delay:"),
    (["--plant", "linear", "--input-delay", "0.05"], "drake-quad fly: --input-delay:"),
    (["--plant", "linear", "--motor-time-constant", "0.03"], "drake-quad fly: --motor-time-constant:"),
    (["--state-noise", "0.1", "0.1"], "argument --state-noise: expected 4 arguments"),
    (["--state-noise", "0.1", "0.1", "-1", "0"], "drake-quad fly: --state-noise:"),
    (["--state-noise", "0.1", "0.1", "nan", "0"], "drake-quad fly: --state-noise:"),
    (["--mass-scale", "0"], "drake-quad fly: --mass-scale:"),
    (["--inertia-scale", "-1"], "drake-quad fly: --inertia-scale:"),
    (["--disturbance-rate-std", "0"], "drake-quad fly: --disturbance-rate-std:"),
    (["--path", "circle", "--yaw=0,1,2"], "drake-quad fly: --yaw:"),
])
def test_bad_vehicle_and_preset_flags_exit_2_with_one_line_and_nothing_run(args, needle, tmp_path):
    proc = run_cli("fly", "--out", "run", "--duration", "1", *args, cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert needle in lines[0], lines[0]
    assert not (tmp_path / "run").exists() and proc.stdout == ""


@pytest.mark.parametrize("text,needle", [
    ("preset: papr\n", "preset: unknown preset 'papr'"),
    ("plant_errors: {rotor_drag: [-0.1, 0, 0]}\n", "plant_errors.rotor_drag"),
    ("plant_errors: {rotor_drag: [.nan, 0, 0]}\n", "plant_errors"),
    ("plant_errors: {rotor_drag: [0.1, 0.1]}\n", "plant_errors.rotor_drag"),
    ("plant_errors: {motor_time_constant: -0.01}\n", "plant_errors.motor_time_constant"),
    ("plant_errors: {motor_time_constant: .inf}\n", "plant_errors"),
    ("plant_errors: {input_delay: -0.02}\n", "plant_errors.input_delay"),
    ("plant: linear\nplant_errors: {input_delay: 0.05}\n", "plant_errors.input_delay"),
    ("state_noise_std: [0.1, 0.1, 0.1]\n", "state_noise_std"),
    ("state_noise_std: [0.1, 0.1, 0.1, -0.1]\n", "state_noise_std"),
    ("estimator: {measurement_std: [0.1]}\n", "estimator.measurement_std"),
    ("path: {shape: circle, yaw: [0.0, 1.0, 2.0]}\n", "path.yaw"),
])
def test_bad_vehicle_and_preset_fields_in_yaml_exit_2_naming_file_and_field(text, needle, tmp_path):
    (tmp_path / "s.yaml").write_text(text)
    proc = run_cli("fly", "--scenario", "s.yaml", "--out", "run", "--duration", "1", cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "s.yaml" in lines[0] and needle in lines[0], lines[0]
    assert not (tmp_path / "run").exists()


def test_a_delay_off_the_grid_is_flown_on_the_nonlinear_plant_and_named_with_its_multiples_on_the_linear():
    assert parse("--input-delay", "0.05").plant_errors.input_delay == 0.05  # exact delay line: any T_d
    from drake_quad.cli_fly import CliError
    with pytest.raises(CliError, match=r"--input-delay: .*0\.1"):
        parse("--plant", "linear", "--input-delay", "0.05")
    assert parse("--plant", "linear", "--input-delay", "0.3").plant_errors.input_delay == pytest.approx(0.3)
    assert math.isclose(parse("--plant", "linear", "--input-delay", "0.3", "--dt", "0.05").dt, 0.05)


def test_a_refused_reference_names_the_flags_that_would_pass(tmp_path):
    proc = run_cli("fly", "--out", "run", "--path", "circle", "--v-max", "5", "--a-max", "9", cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    line = proc.stderr.strip()
    assert re.search(r"path: the reference needs .* it passes with path\.a_max ≤ [\d.]+ m/s² \(--a-max; now 9\)",
                     line), line
    assert "--max-tilt; now 0.349" in line and not (tmp_path / "run").exists()


@pytest.mark.parametrize("args,files,line", [
    (["--path", "file", "--path-file", "."], {},
     "drake-quad fly: --path-file: path file '.': is a folder, not a regular file"),
    (["--path", "file", "--path-file", "same.csv"], {"same.csv": "1,1,1\n1,1,1\n1,1,1\n"},
     "drake-quad fly: --path-file same.csv: all waypoints coincide; fly a fixed target with --target X Y Z"),
    (["--dt", "1e6", "--duration", "0.5"], {},
     "drake-quad fly: --dt: a control period of 1e+06 s is longer than the flight (0.5 s); shorten --dt or "
     "lengthen --duration"),
    (["--model-error-std", "0"], {},
     "drake-quad fly: --model-error-std: must be > 0 when measurement_std is zero (no state noise): a noiseless "
     "measurement makes the Kalman gain L = I, trusting every step"),
], ids=["path_file_is_a_folder", "all_waypoints_coincide", "dt_longer_than_the_flight", "model_error_std_0"])
def test_hostile_inputs_found_weak_now_name_the_flag_to_change(args, files, line, tmp_path):
    """Cases that experiments/hostile_inputs.py classed weak (exit 2, but not naming the flag)."""
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    proc = run_cli("fly", "--out", "run", "--quiet", *args, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.strip() == line, proc.stderr
    assert not (tmp_path / "run").exists()

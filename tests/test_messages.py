"""Messages (issue 14, item 4): YAML numbers as users write them, non-finite numbers and
duplicate keys named, files named as what they are, long values cut, CLI errors that
name the flag, one line and no traceback for every input of the issue's lists."""

import os
import subprocess
import sys

import numpy as np
import numpy.lib.format as npy_format
import pytest

from drake_quad import QuadrotorParams
from drake_quad.cli import main
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.reference.paths import load_path
from drake_quad.simulation.scenario import ControllerSpec, Scenario


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "drake_quad.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


# -- YAML ----------------------------------------------------------------------------------

def test_yaml_numbers_in_every_form_users_write():
    s = Scenario.loads("simulator_config: {accuracy: 1e-6}\nduration: 1e3\ndt: .05\nseed: 0x1F\n"
                       "controller: {mpc: {beta: 4., Q: 1E-1}}\n")
    assert (s.simulator_config.accuracy, s.duration, s.dt, s.seed) == (1e-6, 1000.0, 0.05, 31)
    assert s.controller.mpc.beta == 4.0 and np.array_equal(s.controller.mpc.Q, 0.1 * np.eye(12))


@pytest.mark.parametrize("text,needle", [
    ("duration: .inf\n", "<yaml string>: duration: must be finite, got '.inf' (line 1)"),
    ("controller:\n  mpc:\n    beta: 1.0e+400\n",
     "<yaml string>: controller.mpc.beta: must be finite, got '1.0e+400', which overflows to infinity"),
    ("target: [1, .nan, 2]\n", "<yaml string>: target: must be finite, got '.nan'"),
])
def test_non_finite_numbers_are_refused_naming_the_key(text, needle):
    with pytest.raises(ConfigError) as e:
        Scenario.loads(text)
    assert str(e.value).startswith(needle)


def test_duplicate_keys_are_an_error_naming_the_key_and_both_lines():
    with pytest.raises(ConfigError, match=r"^<yaml string>: duplicate key 'controller\.horizon' at line 4 "
                                          r"\(first at line 2\)"):
        Scenario.loads("controller:\n  horizon: 5\n  terminal: cost\n  horizon: 7\n")
    with pytest.raises(ConfigError, match=r"duplicate key 'dt' at line 2 \(first at line 1\)"):
        Scenario.loads("dt: 0.1\ndt: 0.2\n")


def test_yaml_1_1_booleans_and_octals_are_not_guessed():
    with pytest.raises(ConfigError, match=r"saturate_rotors: expected true or false, got 'yes'"):
        Scenario.loads("saturate_rotors: yes\n")
    assert Scenario.loads("seed: 010\n").seed == 10  # YAML 1.2: decimal, not octal 8


def test_a_fifo_a_folder_and_non_utf8_are_named_as_what_they_are(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"pipe\.yaml: is a FIFO \(named pipe\), not a regular file"):
        Scenario.load(fifo)
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(ConfigError, match=r"dir\.yaml: is a folder, not a regular file"):
        Scenario.load(tmp_path / "dir.yaml")
    latin = tmp_path / "latin.yaml"
    latin.write_bytes("noise_std: 0.01 # σ in µm… no: m\n".encode("latin-1", errors="replace") + b"\xff\n")
    with pytest.raises(ConfigError, match=r"latin\.yaml: not UTF-8 text \(byte 0x\w\w at offset \d+\)"):
        Scenario.load(latin)
    pipe_csv = tmp_path / "pipe.csv"
    os.mkfifo(pipe_csv)
    with pytest.raises(ValueError, match=r"pipe\.csv': is a FIFO \(named pipe\), not a regular file"):
        load_path(pipe_csv)
    (tmp_path / "points.npy").mkdir()
    with pytest.raises(ValueError, match=r"points\.npy': is a folder, not a regular file"):
        load_path(tmp_path / "points.npy")


def test_long_bad_values_are_cut_in_messages():
    with pytest.raises(ConfigError) as e:
        Scenario.loads('noise_std: "' + "x" * 500_000 + '"\n')
    assert len(str(e.value)) < 300 and "(500,002 characters)" in str(e.value)
    with pytest.raises(ValueError) as e:
        Scenario(noise_std="y" * 10**6)
    assert len(str(e.value)) < 300 and str(e.value).startswith("noise_std: must be a real number, got 'yyy")


def test_a_zero_rotor_inertia_is_accepted_and_other_zeros_are_not():
    assert QuadrotorParams(rotor_inertia=0).rotor_inertia == 0.0
    for name in ("mass", "ix", "arm_length", "thrust_coefficient", "moment_coefficient", "gravity"):
        with pytest.raises(ValueError, match=rf"^{name}: must be > 0"):
            QuadrotorParams(**{name: 0.0})


# -- the command line ------------------------------------------------------------------------

@pytest.mark.parametrize("args,needle", [
    (["--path", "file"], "drake-quad fly: --path file needs --path-file FILE"),
    (["--path-file", "points.npy"], "drake-quad fly: --path-file applies to a path, and the task is a fixed target"),
    (["--path", "helix", "--path-file", "points.npy"], "drake-quad fly: --path-file: only used when shape is 'file'"),
    (["--duration", "1e9"], "drake-quad fly: --duration: 1e+09 s at dt = 0.1 s is 10,000,000,001 control ticks, "
                            "beyond the limit of 1,000,000 ticks"),
    (["--horizon", "0"], "drake-quad fly: --horizon: must be an integer >= 1, got 0"),
    (["--path", "zigzag", "--v-max", "1e-20"], "drake-quad fly: --v-max: a path of 62 m at v_max = 1e-20 m/s"),
    (["--target", "1e300", "0", "0"], "drake-quad fly: --target: a coordinate of 1e+300 m"),
])
def test_cli_errors_name_the_flag_the_user_typed(args, needle, tmp_path, capsys):
    assert main(["fly", "--out", str(tmp_path / "o"), "--quiet", *args]) == 2
    assert one_line(capsys.readouterr().err).startswith(needle)


def test_fly_help_states_each_default_once(capsys):
    with pytest.raises(SystemExit):
        main(["fly", "--help"])
    text = capsys.readouterr().out
    assert "(default: None)" not in text and "(default: False)" not in text
    assert text.count("default min_snap") == 1


def test_diagrams_with_a_negative_depth_is_a_clear_error():
    proc = run_cli("diagrams", "--depth", "-5", "--out", "unused")
    assert proc.returncode == 2
    assert one_line(proc.stderr) == ("drake-quad diagrams: argument --depth: must be an integer >= 0, got -5 "
                                     "(see drake-quad diagrams --help)")


def test_inputs_that_raised_tracebacks_are_one_line(tmp_path):
    with open(tmp_path / "liar.npy", "wb") as f:
        npy_format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": (10**12, 3)})
        f.write(b"\0" * 72)
    np.save(tmp_path / "far.npy", np.array([[0.0, 0, 0], [1e300, 0, 0], [1, 1, 1]]))
    (tmp_path / "strict.yaml").write_text("controller: {mpc: {horizon: 5, terminal: cost+set, fallback: strict}}\n")
    cases = {
        ("fly", "--path", "file", "--path-file", "liar.npy"): (2, "1,000,000,000,000 waypoints"),
        ("fly", "--path", "file", "--path-file", "far.npy"): (2, "a coordinate of 1e+300 m (waypoint 1)"),
        ("fly", "--scenario", "strict.yaml"): (3, "the strict controller stopped the flight (controller.fallback: "
                                                  "strict; no outputs written): MpcController: the solver reported "
                                                  "infeasible"),
    }
    for args, (code, needle) in cases.items():
        proc = run_cli(*args, "--out", "o", "--quiet", "--no-replay", "--no-plots", cwd=tmp_path)
        assert proc.returncode == code, (args, proc.stderr)
        assert needle in one_line(proc.stderr), args


def test_an_os_error_while_writing_is_one_line_exit_1(tmp_path, monkeypatch, capsys):
    import drake_quad.simulation.flight as flight

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "o" / "result.npz"))

    monkeypatch.setattr(flight, "fly", full_disk)
    assert main(["fly", "--out", str(tmp_path / "o"), "--quiet"]) == 1
    line = one_line(capsys.readouterr().err)
    assert line.startswith("drake-quad fly: error: ") and "No space left on device" in line


def test_the_strict_controller_in_python_still_raises():
    from drake_quad import simulate
    from drake_quad.control.mpc import MpcInfeasibleError
    with pytest.raises(MpcInfeasibleError):
        simulate(Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set", fallback="strict"))))

"""YAML as drake_quad/io/typed_yaml.py reads it: numbers as users write them, non-finite numbers and
duplicate keys named, YAML 1.1 guesses refused, files named as what they are, long values cut."""

import os

import numpy as np
import pytest

from drake_quad.io.typed_yaml import ConfigError
from drake_quad.reference.paths import load_path
from drake_quad.simulation.scenario import Scenario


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

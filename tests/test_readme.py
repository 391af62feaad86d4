"""The README's Python examples run as written, and its commands are the CI's."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_examples_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # result.save("flight") writes here
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 2
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)
    assert (tmp_path / "flight.npz").is_file()
    final = capsys.readouterr().out.strip().splitlines()[-1]
    # The composed loop settles at y_ref − d = [1, 0.5, 1], to within the measurement noise
    # (σ = 0.01 m; the observer filters it: 8 seeds gave deviations of at most 4 mm).
    position = [float(v) for v in re.findall(r"-?\d+\.\d*(?:e-?\d+)?", final)]
    assert len(position) == 3 and max(abs(a - b) for a, b in zip(position, [1.0, 0.5, 1.0])) < 0.01, final


def test_readme_opens_with_the_two_commands():
    blocks = re.findall(r"```(?:bash|sh)?\n(.*?)```", README.read_text(), re.S)
    assert blocks[0].strip() == "python -m pip install -e . && drake-quad reproduce"
    assert blocks[1].strip() == 'python -m pip install -e ".[test]" && python -m pytest'


def test_the_limit_example_runs_as_written(monkeypatch):
    """Issue 20: the README's DRAKE_QUAD_MAX_TICKS example was refused by the memory limit. It
    now passes every check a flight makes before it flies (and needs the raise it shows)."""
    import shlex

    import pytest

    from drake_quad import cli
    from drake_quad.io.work_limits import LimitError
    from drake_quad.simulation.preflight import check_setup

    match = re.search(r"`(DRAKE_QUAD_MAX_\w+)=(\d+) drake-quad fly ([^`]*)`", README.read_text())
    assert match, "the README's limit example"
    env, value, flags = match.groups()
    args = cli.build_parser().parse_args(["fly", *shlex.split(flags)])
    scenario = cli.scenario_from_args(args)
    monkeypatch.setenv(env, value)
    check_setup(scenario)
    monkeypatch.delenv(env)
    with pytest.raises(LimitError, match=env):
        check_setup(scenario)

"""simulation/flight.py: ``fly``, the library function behind ``drake-quad fly``."""

import json

import pytest

import drake_quad as dq
from drake_quad.simulation import closed_loop, flight


def test_fly_writes_the_outputs_and_returns_what_the_command_prints(tmp_path):
    out = tmp_path / "flight"
    scenario = dq.Scenario(duration=1.0, controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost")))
    record = dq.fly(scenario, out, replay=False)
    assert isinstance(record, dq.FlightRecord) and record.out == out
    assert sorted(p.name for p in record.files) == sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert {"result.npz", "result.json", "metrics.json"} <= {p.name for p in record.files}
    assert any(p.suffix == ".png" for p in record.files) and not (out / "replay.html").exists()
    assert record.verdict == record.result.metrics["verdict"] == json.loads((out / "metrics.json").read_text())[
        "verdict"]
    assert record.summary_lines() == flight.summary_lines(record.result)
    assert record.summary_lines()[0].split() == ["duration", "1.0", "s"]
    assert record.verdict_line().startswith(f"verdict: {record.verdict}")
    assert record.loop.scenario == scenario.resolved() == record.result.scenario


def test_fly_adds_the_path_metrics_for_a_path(tmp_path):
    record = dq.fly(dq.Scenario(path=dq.PathSpec(shape="zigzag", subsample=15), duration=2.0,
                                controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost"))),
                    tmp_path / "p", replay=False, plots=False)
    assert "contour_rmse" in record.result.metrics
    assert any(line.split()[:3] == ["contour", "RMSE", "/"] for line in record.summary_lines())


def test_fly_refuses_a_bad_scenario_before_it_touches_the_folder(tmp_path):
    out = tmp_path / "never"
    fast = dq.Scenario(path=dq.PathSpec(shape="circle", profile="min_snap", v_max=5.0, a_max=9.0),
                       controller=dq.ControllerSpec(tracking="feedforward"))
    with pytest.raises(ValueError, match="^path: the reference needs"):
        dq.fly(fast, out)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_library_names_what_each_function_runs():
    assert not hasattr(dq, "run") and not hasattr(closed_loop, "run")
    assert dq.simulate_loop is closed_loop.simulate_loop and dq.fly is flight.fly
    assert dq.check_scenario.__module__ == "drake_quad.simulation.flight_setup"

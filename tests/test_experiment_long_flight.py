"""experiments/long_flight.py: a short version of the long flight (closed laps, laps flown back to back,
its JSON written whole)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.simulation.scenario import ControllerSpec
from drake_quad_experiments import long_flight

# ----------------------------------------------------------------------------
# A short long flight
# ----------------------------------------------------------------------------


def test_a_closed_lap_lasts_a_whole_number_of_control_periods():
    from drake_quad.reference.paths import path_from_spec
    from drake_quad.reference.trajectories import bang_bang_profile

    for points in (path_from_spec("lissajous", every=4), [[0, 0, 1], [1, 0, 1], [1, 1, 1.5]],
                   [[0, 0, 0], [1, 0, 0], [0, 0, 0]]):
        lap = long_flight.closed_lap(points, dt=0.1)
        np.testing.assert_array_equal(lap.waypoints[0], lap.waypoints[-1])
        trajectory = bang_bang_profile(long_flight.repeated_waypoints(lap, 3), v_max=1.0, a_max=1.0)
        assert trajectory.duration == pytest.approx(3 * lap.ticks * 0.1, abs=1e-9)
        assert lap.duration == pytest.approx(lap.ticks * 0.1, abs=1e-12)


def test_laps_flown_back_to_back_agree_and_memory_does_not_grow():
    triangle = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.5]]
    report = long_flight.fly_laps(waypoints=triangle, num_laps=5,
                                  controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost+set")))
    checks = long_flight.check_laps(report, rss_growth_mib=4.0, solve_growth=3.0)
    assert checks["ok"], checks["problems"]
    assert checks["compared_laps"] == [1, 2, 3, 4]
    assert report.settings["lap_start_drift_s"] < 1e-9
    rows = report.laps
    # The laps after the first are the same manoeuvre: their numbers agree far
    # below the 1e-3 relative tolerance of the script.
    assert max(abs(r.rmse - rows[-1].rmse) for r in rows[2:]) < 1e-6
    assert all(r.fallbacks == rows[1].fallbacks for r in rows[1:])
    assert all(r.max_input_violation == 0.0 for r in rows)
    # The table's last line states the script's own checks, which include a wall-clock one (solve
    # time growth: a benchmark figure, not a test's business); it must say what they found.
    last = long_flight.format_table(report).splitlines()[-1]
    assert last == "OK" if report.checks["ok"] else last == "PROBLEMS: " + "; ".join(report.checks["problems"])


def test_the_long_flight_script_writes_its_json_atomically(tmp_path, capsys):
    out = tmp_path / "long.json"
    code = long_flight.main(["--laps", "2", "--shape", "zigzag", "--subsample", "15", "--horizon", "3",
                             "--terminal", "cost", "--plant", "linear", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "lap" in printed and "VmRSS" in printed
    data = json.loads(out.read_text())
    assert code == (0 if data["checks"]["ok"] else 1)
    assert len(data["laps"]) == 2 and data["settings"]["plant"] == "linear"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.json"]
    with pytest.raises(SystemExit):
        long_flight.main(["--laps", "2", "--out", str(tmp_path / "missing" / "x.json")])

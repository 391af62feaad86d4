"""experiments/defaults_study.py: its smoke runs fly the defaults and report refusals as rows."""

import json
import math

from drake_quad_experiments import defaults_study


def test_the_issue_part_flies_the_figure_eight_with_defaults_only(tmp_path):
    out = tmp_path / "numbers.json"
    assert defaults_study.main(["--smoke", "--part", "issue", "--out", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert (row["part"], row["path"], row["v_max"], row["a_max"]) == ("issue", "figure_eight", 3.0, 4.0)
    assert row["verdict"] == "ok" and 0.0 < row["tracking_rmse"] < 0.01  # the issue's 1 cm
    assert row["peak_speed"] <= 3.0 + 1e-9 and abs(row["peak_acceleration"] - 4.0) < 1e-6


def test_a_reference_the_feasibility_check_refuses_is_a_row_not_a_flight():
    from drake_quad.simulation.scenario import PathSpec, Scenario
    too_fast = Scenario(path=PathSpec(shape="figure_eight", v_max=30.0, a_max=60.0))
    fine = Scenario(path=PathSpec(shape="figure_eight", v_max=1.0, a_max=1.0))
    jobs, refused = defaults_study._feasible("issue", [("fast", {"path": "fast"}, too_fast),
                                                       ("fine", {"path": "fine"}, fine)])
    assert [key for key, _ in jobs] == ["fine"]
    (row,) = refused
    assert row["path"] == "fast" and row["verdict"] == "refused" and math.isnan(row["tracking_rmse"])
    assert row["message"]

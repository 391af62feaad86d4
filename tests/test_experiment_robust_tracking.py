"""Smoke test of experiments/robust_tracking.py (issue 19, item 7): one short flight per
condition of the smoke set and one campaign flight, in-process. Checks the files, the
committed references and campaign spec, the scenarios of each column and condition, the
table and the claims against the numbers."""

import json
import math

import numpy as np
import pytest

from drake_quad_experiments import robust_tracking as study
from drake_quad_experiments.common import StudyOutput
from drake_quad_experiments.reproduce import STUDIES


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust")
    output = StudyOutput(out, study.NAME, replays=out / "replays")
    result = study.run(output, smoke=True)
    saved = json.loads((out / study.NAME / "numbers.json").read_text())
    return out, output, result, saved


def test_registered_in_reproduce():
    assert STUDIES["robust_tracking"] == "robust_tracking"


def test_committed_references_are_the_generated_ones():
    for shape in study.SHAPES:
        for speed in study.SPEEDS:
            committed = np.loadtxt(study.reference_file(shape, speed), delimiter=",", skiprows=1)
            np.testing.assert_allclose(committed, study.reference_waypoints(shape, speed), atol=1e-8)
    assert len(study.SHAPES) * len(study.SPEEDS) >= 12 and min(study.SPEEDS) == 2.0 and max(study.SPEEDS) == 8.0


def test_references_reach_their_speed_within_a_max():
    # smallest radius of curvature: the ellipse's b²/a ≥ v²/a_max, the lemniscate's a/3 ≥ 0.5·v²/a_max
    for speed in study.SPEEDS:
        e = study.reference_waypoints("ellipse", speed)
        a, b = -e[:, 0].min() / 2, e[:, 1].max()
        assert b**2 / a >= speed**2 / study.A_MAX - 1e-9
        lemniscate = study.reference_waypoints("lemniscate", speed)
        assert lemniscate[:, 0].max() / 3 >= 0.5 * speed**2 / study.A_MAX - 1e-9


def test_scenarios_carry_each_mismatch_and_column():
    kw = {"duration": 3.0}
    d = study.scenario_for("ellipse", 2.0, "defaults", "combined", **kw).resolved()
    assert d.plant_errors.mass_scale == 1.3 and d.plant_errors.rotor_drag == study.DRAG
    assert d.plant_errors.motor_time_constant == 0.03 and d.plant_errors.input_delay == 0.05
    assert d.disturbance.wind_force[0] == pytest.approx(0.3 * 0.65 * 9.80665)
    assert d.state_noise_std == study.STATE_NOISE
    assert d.controller.tracking == "feedforward" and d.controller.model == "along_reference"
    assert d.controller.max_tilt == study.MAX_TILT
    h = study.scenario_for("ellipse", 2.0, "hover_ff", "nominal", **kw).resolved()
    assert (h.controller.tracking, h.controller.model) == ("feedforward", "hover")
    assert h.plant_errors.input_delay == 0.0 and h.state_noise_std == (0.0,) * 4
    p = study.scenario_for("ellipse", 2.0, "paper", "delay_20", **kw).resolved()
    assert p.preset == "paper" and p.path.profile == "min_snap" and p.disturbance.model == "output"
    assert p.controller.tracking == "target" and p.plant_errors.input_delay == 0.02
    for condition in study.CONDITIONS:
        study.scenario_for("lemniscate", 8.0, "defaults", condition, **kw)  # every one is a valid Scenario
    with pytest.raises(ValueError, match="column"):
        study.scenario_for("ellipse", 2.0, "nope", "nominal", **kw)


def test_campaign_spec_varies_the_same_mismatches():
    spec = study.load_spec(smoke=False)
    fields = {v.field for v in spec.vary}
    assert {"plant_errors.mass_scale", "plant_errors.rotor_drag", "plant_errors.motor_time_constant",
            "plant_errors.input_delay", "disturbance.wind_force", "state_noise_std"} <= fields
    assert spec.base.path.file.endswith("ellipse_4.csv")


def test_files_and_numbers(smoke):
    out, output, result, saved = smoke
    folder = out / study.NAME
    for name in ("numbers.json", "robust_tracking_campaign.png"):
        assert (folder / name).is_file() and (folder / name).stat().st_size > 0
    assert (out / "replays" / "robust_tracking_defaults_combined.html").is_file()
    assert saved["conditions"] == list(study.SMOKE_CONDITIONS) and saved["columns"] == list(study.SMOKE_COLUMNS)
    assert len(saved["flights"]) == len(study.SMOKE_CONDITIONS)
    for f in saved["flights"]:
        assert f["verdict"] in ("ok", "degraded", "failed")
    assert saved["campaign"]["count"] == study.SMOKE_CAMPAIGN and sum(saved["campaign"]["verdicts"].values()) == 1


def test_rows_and_claims_follow_the_flights(smoke):
    _, _, result, _ = smoke
    n = result.numbers
    for cond in n["conditions"]:
        flights = [f for f in n["flights"] if f["condition"] == cond and f["column"] == "defaults"]
        row = n["rows"][cond]["defaults"]
        finite = [f["tracking_rmse"] for f in flights if f["tracking_rmse"] is not None
                  and math.isfinite(f["tracking_rmse"])]
        if finite:
            assert row["mean_rmse"] == pytest.approx(np.mean(finite))
        assert row["crashed"] == sum(f["verdict"] == "failed" for f in flights)
    assert len(result.claims) == len(n["conditions"])
    for claim, cond in zip(result.claims, n["conditions"]):
        row = n["rows"][cond]["defaults"]
        expected = (row["crashed"] == 0 and row["with_rmse"] == row["flights"]
                    and 100 * row["mean_rmse"] <= study.TARGET_CM[cond])
        assert claim.holds is expected
    table = n["report_tables"][0]
    assert len(table["rows"]) == len(n["conditions"]) and len(table["columns"]) == 2 + len(n["columns"])

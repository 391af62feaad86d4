"""Smoke test of experiments/robustness.py (robustness to plant errors): the expected force, then the study
in-process in its smoke configuration: files, the table, physical values, claims."""


import numpy as np
import pytest
from study_checks import check_claims_of, check_files

from drake_quad.model.params import QuadrotorParams
from drake_quad_experiments import robustness
from drake_quad_experiments.common import StudyOutput


@pytest.fixture(scope="module")
def robust(tmp_path_factory):
    output = StudyOutput(tmp_path_factory.mktemp("out"), "robustness")
    return robustness.run(output, smoke=True), output


def test_expected_force():
    p = QuadrotorParams()
    np.testing.assert_allclose(robustness.expected_force("mass_0.8"), [0.0, 0.0, 0.2 * p.mass * p.gravity])
    np.testing.assert_allclose(robustness.expected_force("mass_1.2_wind"),
                               [0.5 / 1.2, -0.3 / 1.2, -0.2 * p.mass * p.gravity])


def test_robustness_files_and_table(robust):
    study, output = robust
    check_files(study, output, ["robustness.png", "numbers.json", "robustness_all_errors_force_model.html"])
    table = study.numbers["report_table"]
    assert {"title", "columns", "rows"} <= set(table)
    n = len(robustness.SMOKE_CONDITIONS) * len(robustness.MODELS)
    assert len(table["rows"]) == len(study.numbers["runs"]) == n
    assert all(len(row) == len(table["columns"]) for row in table["rows"])


def test_robustness_is_physical(robust):
    study, _ = robust
    rows = {(r["condition"], r["model"]): r for r in study.numbers["runs"]}
    p = QuadrotorParams()
    for (_cond, model), r in rows.items():
        assert r["fallback_count"] == 0 and r["max_angle_violation"] == 0.0
        if model == "output":
            # No offset and no noise on y: the output observer sees y − C·x = 0.
            assert np.all(np.asarray(r["final_d_hat"]) == 0.0)
    # The force model learns the missing weight and the wind (to a few % after 5 s).
    assert rows[("mass_1.2", "input")]["final_d_hat"][2] == pytest.approx(-0.2 * p.mass * p.gravity, rel=0.1)
    np.testing.assert_allclose(rows[("wind", "input")]["final_d_hat"][:2], [0.5, -0.3], rtol=0.1)
    # The output model leaves a visible offset under wind; the force model has less.
    assert rows[("wind", "output")]["final_error"] > 0.3
    assert rows[("wind", "input")]["final_error"] < rows[("wind", "output")]["final_error"]
    # An inertia error adds no steady force: the estimate stays near zero.
    assert np.max(np.abs(rows[("inertia_1.3", "input")]["final_d_hat"])) < 0.05


def test_robustness_claims(robust):
    study, _ = robust
    check_claims_of(study.claims, 0, ["nonlinear"])
    assert len(study.claims) == 4

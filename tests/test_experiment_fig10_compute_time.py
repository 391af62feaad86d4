"""Smoke test of experiments/fig10_compute_time.py (Fig. 10): in-process in its smoke configuration; files,
keys, the physics of the comparison and claims with verdicts."""


import pytest
from study_checks import check_claims_of, check_files

from drake_quad_experiments import fig10_compute_time
from drake_quad_experiments.common import StudyOutput


@pytest.fixture(scope="module")
def fig10(tmp_path_factory):
    output = StudyOutput(tmp_path_factory.mktemp("out"), "fig10_compute_time")
    return fig10_compute_time.run(output, smoke=True), output


def test_fig10_files_and_keys(fig10):
    study, output = fig10
    check_files(study, output, ["fig10_compute_time.png", "numbers.json", "fig10_beta_cost_disturbance.html"])
    assert set(study.numbers["methods"]) == set(fig10_compute_time.METHODS)
    for m in study.numbers["methods"].values():
        s = m["per_step"]
        assert s["samples"] > 0 and 0 < s["median_ms"] <= s["p95_ms"] <= s["max_ms"]
        assert m["fallback_count"] == 0 and m["non_optimal_steps"] == 0


def test_fig10_physics_of_the_comparison(fig10):
    study, _ = fig10
    n = study.numbers
    # The noisy d̂ moves the target at every tick (Algorithm 1 then recomputes the set).
    assert n["target_moved_fraction"] == 1.0
    # The set never binds in this flight: every method flies the same trajectory.
    for m in n["methods"].values():
        assert m["max_position_difference_vs_cost"] < 1e-6
    lv = n["level"]
    # Algorithm 2's box contains the ellipsoid, so its c is below the exact largest level;
    # neither changes when x_ref moves only in position.
    assert 0 < lv["vertices"]["c_max"] < lv["exact"]["c_min"]
    assert lv["exact_c_spread_over_flight"] == 0.0 and lv["vertices"]["c_min"] == lv["vertices"]["c_max"]
    # 240 rounds over 4096 vertices against one closed-form expression.
    assert lv["vertices"]["median_ms"] > 10 * lv["exact"]["median_ms"]
    assert n["methods"]["set_vertices"]["per_step"]["median_ms"] > n["methods"]["set_exact"]["per_step"]["median_ms"]


def test_fig10_claims(fig10):
    study, _ = fig10
    check_claims_of(study.claims, 4, ["nonlinear"])
    assert len(study.claims) == 2

"""Smoke tests of the studies of issue 7: compute time (Fig. 10), disturbance
rejection (Figs. 11–13) and robustness to plant errors. Each runs in-process in
its smoke configuration (a few seconds) and checks files, keys, physically
consistent values and claims with verdicts."""

import json
import math

import numpy as np
import pytest

from drake_quad.model.params import QuadrotorParams
from drake_quad_experiments import fig10_compute_time, fig11_13_disturbance, robustness
from drake_quad_experiments.common import StudyOutput

VERDICTS = (True, False, None)


def _check_claims(claims, number, plants):
    assert claims and all(c.number == number for c in claims)
    assert {c.plant for c in claims} == set(plants)
    for c in claims:
        assert c.holds in VERDICTS and c.measured and c.reason
        if number == 0:
            assert c.text  # the report prints the text of claims beyond the paper


def _check_files(study, output, names):
    on_disk = {p.name for p in output.files if p.exists() and p.stat().st_size > 0}
    assert set(names) <= on_disk
    saved = json.loads((output.folder / "numbers.json").read_text())
    assert set(study.numbers) <= set(saved)


@pytest.fixture(scope="module")
def fig10(tmp_path_factory):
    output = StudyOutput(tmp_path_factory.mktemp("out"), "fig10_compute_time")
    return fig10_compute_time.run(output, smoke=True), output


def test_fig10_files_and_keys(fig10):
    study, output = fig10
    _check_files(study, output, ["fig10_compute_time.png", "numbers.json", "fig10_beta_cost_disturbance.html"])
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
    _check_claims(study.claims, 4, ["nonlinear"])
    assert len(study.claims) == 2


@pytest.fixture(scope="module")
def fig11(tmp_path_factory):
    output = StudyOutput(tmp_path_factory.mktemp("out"), "fig11_13_disturbance")
    return fig11_13_disturbance.run(output, smoke=True), output


def test_noise_floor_matches_the_recursion():
    # e⁺ = (1 − L) e − L v, v ~ N(0, σ²): the stationary std is σ·sqrt(L/(2 − L)).
    sigma, L = 0.01, 0.1
    rng = np.random.default_rng(0)
    v = rng.normal(0.0, sigma, 200_000)
    e, out = 0.0, np.empty_like(v)
    for k, vk in enumerate(v):
        e = (1 - L) * e - L * vk
        out[k] = e
    assert fig11_13_disturbance.noise_floor(sigma, L) == pytest.approx(sigma * math.sqrt(L / (2 - L)))
    assert out[1000:].std() == pytest.approx(fig11_13_disturbance.noise_floor(sigma, L), rel=0.03)


def test_fig11_files_and_keys(fig11):
    study, output = fig11
    _check_files(study, output, ["fig11_tracking.png", "fig12_disturbance_error.png", "fig13_lyapunov.png",
                                 "numbers.json", "fig11_disturbance_rejection.html"])
    runs = study.numbers["runs"]
    assert len(runs) == len(fig11_13_disturbance.FLIGHTS)
    for r in runs:
        for key in ("final_disturbance_error", "steady_std_per_axis", "mean_output_error", "lyapunov_moving_target",
                    "lyapunov_fixed_target", "settling_time_to_yref_minus_d"):
            assert key in r
        assert r["fallback_count"] == 0 and r["max_angle_violation"] == 0.0


def test_fig11_estimation_and_offsets_are_physical(fig11):
    study, _ = fig11
    rows = {(r["plant"], r["noise_std"] > 0, r["terminal"]): r for r in study.numbers["runs"]}
    # The estimate sees only y − C·x = d + v: identical on both plants.
    assert rows[("nonlinear", True, "cost")]["final_disturbance_error"] == pytest.approx(
        rows[("linear", True, "cost")]["final_disturbance_error"], abs=1e-12)
    for plant in ("nonlinear", "linear"):
        clean = rows[(plant, False, "cost")]
        # Without noise e_k = (1 − L)^(k+1)·d exactly.
        assert clean["max_deviation_from_noiseless_transient"] < 1e-12
        assert clean["theoretical_std_per_axis"] == 0.0
    noisy = rows[("nonlinear", True, "cost")]
    assert noisy["theoretical_std_per_axis"] == pytest.approx(0.01 * math.sqrt(0.1 / 1.9))
    np.testing.assert_allclose(noisy["y_ref_minus_d"], [1.0, 0.5, 1.0])
    # The linear plant is the controller's model: with the target held fixed the decrease holds.
    assert rows[("linear", False, "cost")]["lyapunov_fixed_target"]["violations"] == 0
    assert rows[("linear", False, "cost")]["lyapunov_fixed_target"]["checked"] > 0
    # The terminal set never binds: cost and cost+set fly the same flight.
    assert study.numbers["cost_vs_cost_set_max_position_difference"] < 1e-6


def test_fig11_claims(fig11):
    study, _ = fig11
    _check_claims(study.claims, 5, ["nonlinear", "linear"])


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
    _check_files(study, output, ["robustness.png", "numbers.json", "robustness_all_errors_force_model.html"])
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
    _check_claims(study.claims, 0, ["nonlinear"])
    assert len(study.claims) == 4

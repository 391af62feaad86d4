"""Smoke test of experiments/fig11_13_disturbance.py (Figs. 11–13): the noise floor against its recursion,
then the study in-process in its smoke configuration: files, keys, physical estimates and offsets, claims."""

import math

import numpy as np
import pytest
from study_checks import check_claims_of, check_files

from drake_quad_experiments import fig11_13_disturbance
from drake_quad_experiments.common import StudyOutput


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
    check_files(study, output, ["fig11_tracking.png", "fig12_disturbance_error.png", "fig13_lyapunov.png",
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
    check_claims_of(study.claims, 5, ["nonlinear", "linear"])

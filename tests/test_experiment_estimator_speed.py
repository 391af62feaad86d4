"""experiments/estimator_speed.py: the metric against closed forms, the by-hand loop with the
vehicle's unmodelled dynamics wired in, and the study's smoke run."""

import json

import numpy as np
import pytest

from drake_quad_experiments import estimator_speed as study


def synthetic(estimate, truth=1.0, onset=0.0):
    t = np.arange(len(estimate)) * study.DT
    n = len(estimate)
    return study.Flight(t=t, estimate=np.asarray(estimate, float), truth=truth, onset=onset,
                        position_error=np.zeros(n), thrust=np.zeros(n))


def test_time_to_within_ten_percent_of_a_geometric_approach():
    k = np.arange(60)
    flight = synthetic(1.0 - 0.9**k)  # error 0.9^k: first ≤ 0.1 at k = 22 (0.9^22 = 0.098)
    assert study.time_to_estimate(flight) == pytest.approx(2.2)
    late = synthetic(1.0 - 0.9**k, onset=1.0)
    assert study.time_to_estimate(late) == pytest.approx(1.2)


def test_first_within_ten_percent_is_the_first_entry_even_if_it_leaves_again():
    estimate = np.ones(40)
    estimate[:5] = 0.0
    estimate[30] = 1.2
    assert study.time_to_first_reach(synthetic(estimate)) == pytest.approx(0.5)
    assert study.time_to_first_reach(synthetic(np.linspace(0.0, 0.85, 40))) is None


def test_an_excursion_after_settling_counts_and_never_settling_is_none():
    estimate = np.ones(40)
    estimate[:5] = 0.0
    estimate[30] = 1.2  # out again at 3.0 s
    assert study.time_to_estimate(synthetic(estimate)) == pytest.approx(3.1)
    assert study.time_to_estimate(synthetic(np.linspace(0.0, 0.85, 40))) is None
    assert study.time_to_estimate(synthetic(np.full(10, -0.95), truth=-1.0)) == 0.0


def test_the_designed_gain_comes_from_the_declared_noise():
    model = study.hover_linear_model(dt=study.DT, discretization="zoh")
    quiet = study.gain_for("designed", model, (0.0,) * 4)
    noisy = study.gain_for("designed", model, study.NOISE)
    assert np.all(np.diag(noisy) < np.diag(quiet))
    np.testing.assert_array_equal(study.gain_for("L = 0.5", model, study.NOISE), 0.5 * np.eye(3))


def test_the_loop_flies_with_drag_lag_and_delay_wired_in():
    # 20 ms + 30 ms: inside the loop's delay margin (50 ms + 10 ms is not; docs/choices.md)
    flight = study.fly("wind", 0.5, duration=2.5, rotor_drag=(0.4, 0.4, 0.1), motor_time_constant=0.03,
                       input_delay=0.02)
    assert np.all(np.isfinite(flight.estimate)) and flight.position_error.max() < 0.5
    assert abs(flight.estimate[-1] - study.WIND) < 0.1 * study.WIND


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("estimator_speed") / "rows.json"
    assert study.main(["--smoke", "--out", str(out)]) == 0
    return json.loads(out.read_text())


def test_smoke_run_writes_every_row(smoke, capsys):
    assert len(smoke) == len(study.DISTURBANCES) * 2 * len(study.GAINS)
    keys = {"disturbance", "state_noise_std", "gain", "gain_diagonal", "truth", "time_to_10_percent",
            "first_within_10_percent", "tail_rms_error", "estimate_rms_error", "position_rmse", "thrust_jitter"}
    assert all(set(row) == keys for row in smoke)
    mass = next(r for r in smoke if r["disturbance"] == "mass")
    assert mass["truth"] == pytest.approx(-0.1 * 0.65 * 9.80665)


def test_without_noise_the_designed_gain_is_the_fastest(smoke):
    for disturbance in study.DISTURBANCES:
        rows = {r["gain"]: r for r in smoke if r["disturbance"] == disturbance and not any(r["state_noise_std"])}
        assert rows["designed"]["time_to_10_percent"] is not None
        for other in ("L = 0.1", "L = 0.5"):
            assert rows["designed"]["estimate_rms_error"] < rows[other]["estimate_rms_error"]

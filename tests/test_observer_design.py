"""The designed force-observer gain: against independent DARE solves, the reduction from the
augmented model, the innovation covariance by Monte Carlo, stability, the observer taking
it, and bad input."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from drake_quad import ConfigError, InputDisturbanceObserver, hover_linear_model
from drake_quad.estimation.observer_design import (
    EstimatorSpec,
    design_observer_gain,
    disturbance_input_matrix,
    observer_noise_model,
)

MODELS = {d: hover_linear_model(dt=0.1, discretization=d) for d in ("euler", "zoh")}
NOISE = (0.005, 0.02, 0.005, 0.01)
SPECS = [EstimatorSpec(), EstimatorSpec(measurement_std=NOISE),
         EstimatorSpec(disturbance_rate_std=0.05, model_error_std=0.0, measurement_std=(0.01, 0.05, 0.01, 0.05)),
         EstimatorSpec(disturbance_rate_std=3.0, model_error_std=0.2, measurement_std=(0.0, 0.0, 0.02, 0.0))]
CASES = [(d, spec, offset) for d in MODELS for spec in SPECS for offset in (False, True)]


@pytest.mark.parametrize("disc, spec, thrust_offset", CASES)
def test_the_gain_matches_scipys_dare(disc, spec, thrust_offset):
    model = MODELS[disc]
    noise = observer_noise_model(model, spec, thrust_offset=thrust_offset)
    L = design_observer_gain(model, spec, thrust_offset=thrust_offset)
    # filter DARE: P = A P Aᵀ − A P Cᵀ(C P Cᵀ + R)⁻¹ C P Aᵀ + W with A = C = I
    P = solve_discrete_are(np.eye(3), np.eye(3), noise.W, noise.R)
    np.testing.assert_allclose(L, P @ np.linalg.inv(P + noise.R), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(P, P - P @ np.linalg.solve(P + noise.R, P) + noise.W, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("disc, spec, thrust_offset", CASES)
def test_the_error_dynamics_are_stable(disc, spec, thrust_offset):
    model = MODELS[disc]
    L = design_observer_gain(model, spec, thrust_offset=thrust_offset)
    E = disturbance_input_matrix(model, thrust_offset=thrust_offset)
    # e⁺ = (I − L·E⁺·E) e on the linear model
    radius = np.abs(np.linalg.eigvals(np.eye(3) - L @ np.linalg.pinv(E) @ E)).max()
    assert radius < 1.0
    assert np.all(np.linalg.eigvals(L).real > 0) and np.all(np.linalg.eigvals(L).real < 1)


@pytest.mark.parametrize("disc", list(MODELS))
@pytest.mark.parametrize("thrust_offset", [False, True])
def test_without_state_noise_it_is_the_kalman_filter_of_d_seen_through_the_whole_state(disc, thrust_offset):
    """With V = 0 and isotropic state process noise q·I₁₂, the filter of d from the
    12-vector x⁺ − A x − B u = E d + w_x (scipy, 3 states, 12 measurements) has the gain
    K_d; the designed L with σ_m² = q/c (EᵀE = c·I) gives L·E⁺ = K_d."""
    model = MODELS[disc]
    E = disturbance_input_matrix(model, thrust_offset=thrust_offset)
    gram = E.T @ E
    c = gram[0, 0]
    np.testing.assert_allclose(gram, c * np.eye(3), rtol=1e-12, atol=1e-12 * c)
    q = 1e-6
    spec = EstimatorSpec(disturbance_rate_std=0.4, model_error_std=float(np.sqrt(q / c)), measurement_std=(0,) * 4)
    L = design_observer_gain(model, spec, thrust_offset=thrust_offset)
    W = spec.disturbance_rate_std**2 * model.dt * np.eye(3)
    P = solve_discrete_are(np.eye(3), E.T, W, q * np.eye(12))  # a = Aᵀ, b = Cᵀ: the filter form
    K = P @ E.T @ np.linalg.inv(E @ P @ E.T + q * np.eye(12))
    np.testing.assert_allclose(L @ np.linalg.pinv(E), K, rtol=1e-7, atol=1e-9 * np.abs(K).max())


def test_the_innovation_covariance_matches_a_monte_carlo_of_the_state_noise():
    model = MODELS["zoh"]
    spec = EstimatorSpec(model_error_std=0.0, measurement_std=(0.01, 0.05, 0.01, 0.05))
    noise = observer_noise_model(model, spec, thrust_offset=True)
    rng = np.random.default_rng(4)
    sigma = np.repeat(spec.measurement_std, 3)
    v_now, v_before = sigma * rng.standard_normal((40000, 12)), sigma * rng.standard_normal((40000, 12))
    eta = (v_now - v_before @ np.asarray(model.A).T) @ noise.E_pinv.T
    np.testing.assert_allclose(np.cov(eta.T), noise.R, rtol=0.04, atol=0.04 * np.abs(noise.R).max())


def test_more_noise_slower_gain_faster_disturbance_faster_gain():
    model = MODELS["zoh"]
    quiet = design_observer_gain(model, EstimatorSpec(measurement_std=NOISE))
    loud = design_observer_gain(model, EstimatorSpec(measurement_std=tuple(3 * np.array(NOISE))))
    fast = design_observer_gain(model, EstimatorSpec(disturbance_rate_std=10.0, measurement_std=NOISE))
    assert np.all(np.diag(loud) < np.diag(quiet)) and np.all(np.diag(fast) > np.diag(quiet))


def test_measurement_std_none_is_filled_from_the_sensor():
    spec = EstimatorSpec()
    assert spec.measurement_std is None
    assert spec.with_measurement_std(NOISE).measurement_std == NOISE
    given = EstimatorSpec(measurement_std=(0.1, 0.1, 0.1, 0.1))
    assert given.with_measurement_std(NOISE) is given
    model = MODELS["zoh"]
    np.testing.assert_array_equal(design_observer_gain(model, spec),
                                  design_observer_gain(model, EstimatorSpec(measurement_std=(0.0,) * 4)))


def test_the_observer_takes_the_designed_gain():
    model = MODELS["zoh"]
    L = design_observer_gain(model, EstimatorSpec(measurement_std=NOISE), thrust_offset=True)
    observer = InputDisturbanceObserver(model, L, thrust_offset=True)
    np.testing.assert_array_equal(observer.L, L)
    # one noise-free tick of the linear model: the estimate moves by L times the error
    ctx = observer.CreateDefaultContext()
    x_prev, u = np.asarray(model.x_op), np.asarray(model.u_op)
    d_true = np.array([0.3, -0.2, -0.5])
    E = disturbance_input_matrix(model, thrust_offset=True)
    state = ctx.get_discrete_state(0).get_value().copy()
    state[:12], state[15] = x_prev, 1.0
    ctx.get_mutable_discrete_state(0).SetFromVector(state)
    observer.get_input_port_state().FixValue(ctx, model.step(x_prev, u) + E @ d_true)
    observer.get_input_port_u().FixValue(ctx, u)
    estimate = np.concatenate([observer.get_output_port_d_hat().Eval(ctx)[:2],
                               observer.get_output_port_input_disturbance().Eval(ctx)[:1]])
    np.testing.assert_allclose(estimate, L @ d_true, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    ({"disturbance_rate_std": 0.0}, "^disturbance_rate_std: must be > 0"),
    ({"disturbance_rate_std": np.inf}, "^disturbance_rate_std: must be finite"),
    ({"model_error_std": -0.1}, "^model_error_std: must be >= 0"),
    ({"model_error_std": np.nan}, "^model_error_std: must be finite"),
    ({"measurement_std": (0.1, 0.1, 0.1)}, "^measurement_std: must be 4 numbers"),
    ({"measurement_std": 0.1}, "^measurement_std: must be 4 numbers"),
    ({"measurement_std": (0.1, -0.1, 0.1, 0.1)}, "^measurement_std: every entry must be >= 0"),
    ({"measurement_std": (0.1, np.nan, 0.1, 0.1)}, "^measurement_std: every entry must be finite"),
])
def test_bad_specs_raise_a_config_error_naming_the_field(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        EstimatorSpec(**kwargs)


def test_a_noiseless_measurement_is_refused_and_so_are_wrong_types():
    spec = EstimatorSpec(model_error_std=0.0, measurement_std=(0.0,) * 4)
    with pytest.raises(ConfigError, match=r"^estimator\.model_error_std: must be > 0 when measurement_std is zero"):
        design_observer_gain(MODELS["zoh"], spec)
    # noise on the position alone is enough: the projection keeps its share
    design_observer_gain(MODELS["zoh"], EstimatorSpec(model_error_std=0.0, measurement_std=(0.01, 0, 0, 0)))
    with pytest.raises(ConfigError, match="^model: "):
        design_observer_gain("hover", EstimatorSpec())
    with pytest.raises(ConfigError, match="^estimator: "):
        design_observer_gain(MODELS["zoh"], {"disturbance_rate_std": 1.0})


def test_the_spec_loads_from_yaml_data_as_a_scenario_would_nest_it():
    from drake_quad.io.typed_yaml import config_from_dict
    spec = config_from_dict(EstimatorSpec, {"disturbance_rate_std": 0.2, "measurement_std": [0.01, 0.02, 0, 0]})
    assert spec == EstimatorSpec(disturbance_rate_std=0.2, measurement_std=(0.01, 0.02, 0.0, 0.0))
    with pytest.raises(ConfigError, match="^scenario.yaml: measurement_std: must be 4 numbers"):
        config_from_dict(EstimatorSpec, {"measurement_std": [0.01, 0.02]}, where="scenario.yaml")
    with pytest.raises(ConfigError, match="^scenario.yaml: unknown key 'gain'"):
        config_from_dict(EstimatorSpec, {"gain": 0.1}, where="scenario.yaml")

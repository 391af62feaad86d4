"""The force observer's gain, designed as a steady-state Kalman filter instead of hand-set.

``InputDisturbanceObserver`` estimates a disturbance d (3: the world force w, or, with the
thrust offset, [w_x, w_y, δT], all in N) of its augmented model

    x⁺ = A x + B u + c + E d + w_x,    d⁺ = d + w_d,    y = x + v,

with E = B_force (or [B_force e_x, B_force e_y, B e_u1]). It measures the whole state, so it
does not estimate x: its innovation is the one-step prediction error of the measured state,
and its update is d̂⁺ = d̂ + L·E⁺(y_t − A y_{t−1} − B u − c − E d̂). Projected by E⁺, that
prediction error is a measurement of d,

    z_t = E⁺(y_t − A y_{t−1} − B u − c) = d + η_t,    η_t = E⁺(w_x + v_t − A v_{t−1}),

and d is a random walk. The observer is therefore exactly the steady-state Kalman filter of

    d⁺ = d + w_d,   z = d + η,   W = cov(w_d) = σ_w²·dt·I₃,   R = cov(η) = E⁺(V + A V Aᵀ)E⁺ᵀ + σ_m²·I₃,

with V = diag(σ²) the state noise and σ_m the model error as a force, and its gain
L = P(P + R)⁻¹ from the filter DARE (Drake's ``DiscreteTimeSteadyStateKalmanFilter(I, I, W, R)``).

Why this is the augmented model's filter: with V = 0 and an isotropic state process noise
W_x = q·I₁₂, the Kalman filter of d observed through x⁺ − A x − B u − c = E d + w_x has the
gain K_d = P Eᵀ(E P Eᵀ + q I)⁻¹, and K_d = L·E⁺ exactly when R = q(EᵀE)⁻¹; on the hover
model EᵀE is a multiple of I₃ (the force enters each axis alike), so σ_m² I₃ is that noise
(tested against scipy's DARE of the 12-measurement filter). One simplification is stated:
η_t and η_{t−1} share v_{t−1}, so η is not white when V ≠ 0; the filter treats it as white
(the observer keeps no state for the correlation).

The error dynamics of the linear model are e⁺ = (I − L)e, inside the unit circle for
every W ≻ 0, R ≻ 0 (eigenvalues of L in (0, 1)).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.systems.estimators import DiscreteTimeSteadyStateKalmanFilter

from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel

__all__ = [
    "EstimatorSpec",
    "ObserverNoiseModel",
    "design_observer_gain",
    "disturbance_input_matrix",
    "observer_noise_model",
]

NUM_DISTURBANCES = 3


@dataclass(frozen=True)
class EstimatorSpec:
    """The noise intensities the force observer's Kalman gain is designed from (``estimator:``
    in a scenario; see the module docstring for the model).

    Fields:
        disturbance_rate_std: σ_w, N/√s: how fast each disturbance component (force, thrust
            offset) may wander, as the intensity of a random walk (per step σ_w²·dt). Larger:
            a faster, noisier estimate. Finite and > 0.
        model_error_std: σ_m, N: the one-step misfit of the controller's linear model,
            as a force, that no disturbance explains (linearization, discretization). Finite, ≥ 0.
        measurement_std: [σ_position (m), σ_velocity (m/s), σ_attitude (rad), σ_body_rate
            (rad/s)] of the state the observer reads, each finite and ≥ 0; None: the
            scenario's ``state_noise_std`` (the sensor's own figures; zero without noise).
        rotor_drag_memory: s (> 0): the memory of the rotor-drag identification
            (``disturbance.rotor_drag``; ``RotorDragEstimator``).
        rotor_drag_prior_std: 1/s (> 0): how far from zero the drag coefficients are expected;
            what the velocity does not excite stays at zero.

    The defaults were chosen by measurement (docs/choices.md, experiments/estimator_speed.py).
    Model error and measurement noise must not both be zero (the filter would trust every
    step completely: L = I). Bad values raise ConfigError naming the field.
    """

    disturbance_rate_std: float = 0.3
    model_error_std: float = 0.01
    measurement_std: Optional[tuple[float, ...]] = None
    rotor_drag_memory: float = 5.0
    rotor_drag_prior_std: float = 0.1

    def __post_init__(self):
        with v.as_config_error():
            object.__setattr__(self, "rotor_drag_memory", v.positive_finite("rotor_drag_memory",
                                                                            self.rotor_drag_memory))
            object.__setattr__(self, "rotor_drag_prior_std", v.positive_finite("rotor_drag_prior_std",
                                                                               self.rotor_drag_prior_std))
            object.__setattr__(self, "disturbance_rate_std",
                               v.positive_finite("disturbance_rate_std", self.disturbance_rate_std))
            object.__setattr__(self, "model_error_std", v.nonnegative_finite("model_error_std", self.model_error_std))
            if self.measurement_std is not None:
                if np.ndim(self.measurement_std) != 1 or len(self.measurement_std) != 4:
                    raise ValueError(f"measurement_std: must be 4 numbers [σ_position (m), σ_velocity (m/s), "
                                     f"σ_attitude (rad), σ_body_rate (rad/s)], got {v.cut(self.measurement_std)}")
                object.__setattr__(self, "measurement_std",
                                   v.nonnegative_vector("measurement_std", self.measurement_std, 4))

    def with_measurement_std(self, state_noise_std) -> EstimatorSpec:
        """This spec with ``measurement_std`` filled in from ``state_noise_std`` where it is None."""
        if self.measurement_std is not None:
            return self
        return dataclasses.replace(self, measurement_std=tuple(state_noise_std))


@dataclass(frozen=True, eq=False)
class ObserverNoiseModel:
    """The observer's own model: z = d + η, d⁺ = d + w_d.

    Attributes:
        E (12×3): the disturbance's input matrix; E_pinv (3×12) its pseudo-inverse.
        W (3×3): cov(w_d) per step, N².   R (3×3): cov(η), N².   V (12×12): the state noise.
    """

    E: np.ndarray
    E_pinv: np.ndarray
    W: np.ndarray
    R: np.ndarray
    V: np.ndarray


def disturbance_input_matrix(model: LinearModel, *, thrust_offset: bool) -> np.ndarray:
    """E (12×3) of the observer: B_force, or [B_force e_x, B_force e_y, B e_u1] with the
    thrust offset (the same matrix InputDisturbanceObserver builds on the hover model)."""
    Bf = np.asarray(model.B_force)
    return np.column_stack([Bf[:, :2], np.asarray(model.B)[:, 0]]) if thrust_offset else Bf


def _state_noise_covariance(measurement_std) -> np.ndarray:
    sigma = np.repeat(np.asarray(measurement_std, float), 3)
    return np.diag(sigma**2)


def observer_noise_model(model: LinearModel, spec: EstimatorSpec | None = None, *,
                         thrust_offset: bool = False) -> ObserverNoiseModel:
    """The covariances the gain is designed from (see the module docstring); a None
    ``measurement_std`` counts as no state noise."""
    if not isinstance(model, LinearModel):
        raise v.ConfigError(f"model: must be a LinearModel, got {type(model).__name__}")
    spec = EstimatorSpec() if spec is None else spec
    if not isinstance(spec, EstimatorSpec):
        raise v.ConfigError(f"estimator: must be an EstimatorSpec, got {type(spec).__name__}")
    E = disturbance_input_matrix(model, thrust_offset=thrust_offset)
    E_pinv = np.linalg.pinv(E)
    A = np.asarray(model.A)
    V = _state_noise_covariance(spec.measurement_std if spec.measurement_std is not None else (0.0,) * 4)
    R = E_pinv @ (V + A @ V @ A.T) @ E_pinv.T + spec.model_error_std**2 * np.eye(NUM_DISTURBANCES)
    R = 0.5 * (R + R.T)
    if np.linalg.eigvalsh(R).min() <= 1e-12 * max(1.0, np.abs(R).max()):
        raise v.ConfigError("estimator.model_error_std: must be > 0 when measurement_std is zero (no state "
                            "noise): a noiseless measurement makes the Kalman gain L = I, trusting every step")
    W = spec.disturbance_rate_std**2 * model.dt * np.eye(NUM_DISTURBANCES)
    return ObserverNoiseModel(E=E, E_pinv=E_pinv, W=W, R=R, V=V)


def design_observer_gain(model: LinearModel, spec: EstimatorSpec | None = None, *,
                         thrust_offset: bool = False) -> np.ndarray:
    """L (3×3) for ``InputDisturbanceObserver(model, L, thrust_offset=...)``: the steady-state
    Kalman gain of the observer's own model (module docstring), from Drake's
    ``DiscreteTimeSteadyStateKalmanFilter``. ``spec`` defaults to ``EstimatorSpec()``; a
    None ``measurement_std`` counts as no state noise (fill it in with
    ``spec.with_measurement_std(...)`` first). Raises ConfigError for a bad model or spec."""
    noise = observer_noise_model(model, spec, thrust_offset=thrust_offset)
    eye = np.eye(NUM_DISTURBANCES)
    return DiscreteTimeSteadyStateKalmanFilter(eye, eye, noise.W, noise.R)

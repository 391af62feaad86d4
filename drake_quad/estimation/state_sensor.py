"""StateSensor: the state the controller and the observers read, with seeded Gaussian noise.

    measured_state = state + σ ⊙ n_k,   σ = [σ_p·1₃, σ_v·1₃, σ_a·1₃, σ_ω·1₃],

n_k a unit Gaussian sample (12) drawn once per control tick k and held until the next.
Sample k is a pure function of (seed, k): the project's counter-based generator
(``estimation.noise.CounterGaussian``) on its own stream ``STATE_NOISE_STREAM`` of the seed,
so the same seed gives the same samples bit for bit, sample k does not depend on how many
samples came before it, and the state noise is independent of the output sensor's, which
shares the scenario's seed.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_quad._systems import weak_calc
from drake_quad.estimation.noise import CounterGaussian
from drake_quad.io import validation as v
from drake_quad.model.state import ATTITUDE, BODY_RATES, NUM_STATES, POSITION, VELOCITY

__all__ = [
    "STATE_NOISE_GROUPS",
    "STATE_NOISE_STREAM",
    "StateSensor",
    "per_state_std",
    "check_state_noise_std",
]

STATE_NOISE_GROUPS = ("position", "velocity", "attitude", "body_rate")  # m, m/s, rad, rad/s
_GROUP_SLICES = (POSITION, VELOCITY, ATTITUDE, BODY_RATES)
# Streams keep generators that share a seed apart (the scenario has one seed for every noise).
STATE_NOISE_STREAM = 2


def check_state_noise_std(value, field: str = "state_noise_std") -> tuple[float, float, float, float]:
    """``value`` as (σ_position m, σ_velocity m/s, σ_attitude rad, σ_body_rate rad/s), checked:
    four finite numbers, each ≥ 0. Raises ConfigError naming ``field``."""
    with v.as_config_error():
        if np.ndim(value) != 1 or len(value) != len(STATE_NOISE_GROUPS):
            raise ValueError(f"{field}: must be 4 numbers [σ_position (m), σ_velocity (m/s), σ_attitude (rad), "
                             f"σ_body_rate (rad/s)], got {v.cut(value)}")
        return v.nonnegative_vector(field, value, len(STATE_NOISE_GROUPS))


def per_state_std(sigma) -> np.ndarray:
    """The four group σ's spread over the 12 states (12,)."""
    out = np.zeros(NUM_STATES)
    for s, group in zip(sigma, _GROUP_SLICES, strict=True):
        out[group] = s
    return out


class StateSensor(LeafSystem):
    """The measured state, state + σ ⊙ n_k, a new sample n_k each tick (see the module docstring).

    .. pydrake_system::

        name: StateSensor
        input_ports:
        - state
        output_ports:
        - measured_state

    Input ports:
        state (12): the plant's state (m, m/s, rad, rad/s).

    Output ports:
        measured_state (12): state + σ ⊙ n_k (direct feedthrough of ``state``), for the
            controller's and the observers' ``state`` inputs.

    Discrete state: [k, n_k (12)], updated every ``period`` from t = 0 with the other
    discrete states, so the controller of tick k and the log at tick k both see sample k
    (Drake's RandomSource would draw before the tick's updates; see docs/choices.md).

    Args:
        state_noise_std (4,): [σ_position (m), σ_velocity (m/s), σ_attitude (rad),
            σ_body_rate (rad/s)], each finite and ≥ 0 (ConfigError naming
            ``state_noise_std`` otherwise); all zero: the state passes through unchanged.
        period: the control period dt, s (> 0).
        seed: integer ≥ 0; re-seed a context with ``set_seed``. The seed is an abstract
            parameter of the context holding the Python int, so every seed stays exact.

    A non-finite value on ``state`` raises ValueError naming the port.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, state_noise_std, *, period: float, seed: int = 0):
        super().__init__()
        self.state_noise_std = check_state_noise_std(state_noise_std)
        with v.as_config_error():
            self.period = v.positive_finite("period", period)
            seed = v.positive_int("seed", seed, minimum=0)
        self.sigma = per_state_std(self.state_noise_std)
        self._noisy = bool(np.any(self.sigma > 0))
        self._noise = CounterGaussian(NUM_STATES, stream=STATE_NOISE_STREAM)
        self._state = self.DeclareVectorInputPort("state", NUM_STATES)
        self._seed_idx = self.DeclareAbstractParameter(AbstractValue.Make(seed))
        self._noise_idx = self.DeclareDiscreteState(np.concatenate([[0.0], self._sample(seed, 0)]))
        self.DeclareVectorOutputPort("measured_state", NUM_STATES, weak_calc(self._calc_measured))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def get_input_port_state(self):
        return self._state

    def get_output_port_measured_state(self):
        return self.GetOutputPort("measured_state")

    def _sample(self, seed: int, k: int) -> np.ndarray:
        """n_k (12,): sample k of this sensor's stream of ``seed``."""
        return self._noise.sample(seed, k)

    def _calc_measured(self, context, output):
        x = v.finite_port_value("StateSensor", "state", self._state.Eval(context))
        if self._noisy:
            x = x + self.sigma * context.get_discrete_state(self._noise_idx).get_value()[1:]
        output.SetFromVector(x)

    def _update(self, context, discrete_state):
        seed = context.get_abstract_parameter(self._seed_idx).get_value()
        k = int(context.get_discrete_state(self._noise_idx).get_value()[0]) + 1
        discrete_state.get_mutable_vector(self._noise_idx).SetFromVector(
            np.concatenate([[k], self._sample(seed, k)]))

    def set_seed(self, context, seed: int) -> None:
        """Re-seed this system's ``context`` and restart its stream at sample 0."""
        with v.as_config_error():
            seed = v.positive_int("seed", seed, minimum=0)
        context.get_mutable_abstract_parameter(self._seed_idx).set_value(seed)
        context.get_mutable_discrete_state(self._noise_idx).SetFromVector(
            np.concatenate([[0.0], self._sample(seed, 0)]))

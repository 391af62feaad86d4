"""OutputSensor: y = C·x + d + v, the measurement of eq. (7)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel

__all__ = [
    "GaussianNoise",
    "OutputSensor",
    "gaussian_sample",
]


class _OffsetMeasurement(LeafSystem):
    """y = C·x + d(t) + σ ⊙ n with d(t) = d for t ≥ t_step (else 0) and n unit noise."""

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, C, offset, step_time, noise_std):
        super().__init__()
        self._C, self._d, self._t0, self._sigma = C, offset, step_time, noise_std
        self._x = self.DeclareVectorInputPort("state", C.shape[1])
        self._n = self.DeclareVectorInputPort("unit_noise", 3)
        self.DeclareVectorOutputPort("y", 3, weak_calc(self._calc_y))
        self.DeclareVectorOutputPort("d", 3, weak_calc(self._calc_d))

    def _calc_d(self, context, output):
        output.SetFromVector(self._offset(context.get_time()))

    def _offset(self, t):
        return self._d if t >= self._t0 else np.zeros(3)

    def _calc_y(self, context, output):
        x = v.finite_port_value("OutputSensor", "state", self._x.Eval(context))
        y = self._C @ x + self._offset(context.get_time())
        if self._n.HasValue(context):
            y = y + self._sigma * self._n.Eval(context)
        output.SetFromVector(y)


def gaussian_sample(seed: int, k: int, size: int = 3) -> np.ndarray:
    """The k-th unit Gaussian sample of stream ``seed``: a pure function of (seed, k)."""
    return np.random.default_rng([int(seed), int(k)]).standard_normal(size)


class GaussianNoise(LeafSystem):
    """Seeded unit Gaussian noise, a new sample every ``period`` (held in between).

    .. pydrake_system::

        name: GaussianNoise
        output_ports:
        - v

    Why not Drake's RandomSource: it draws with an unrestricted update, which Drake
    applies before the tick's discrete updates, so the controller of tick k would see
    a sample that the tick-k log does not show. Here the sample is discrete state
    updated with the other discrete states: tick k sees and logs sample k.

    Sample k is ``gaussian_sample(seed, k)``, so a flight is reproducible from
    (seed, k) alone, whatever else runs. The seed is a parameter of the context
    (an abstract one holding the Python int, so that every seed, however large,
    stays exact; a numeric parameter is a double and would merge seeds above 2⁵³):
    ``set_seed(context, seed)`` re-seeds and restarts the stream.

    Output ports:
        v (size): the current unit sample.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, size: int = 3, *, period: float, seed: int = 0):
        super().__init__()
        self.size, self._seed0 = size, v.positive_int("seed", seed, minimum=0)
        self._seed_idx = self.DeclareAbstractParameter(AbstractValue.Make(self._seed0))
        # [k, sample_k]
        self._state_idx = self.DeclareDiscreteState(np.concatenate([[0.0], gaussian_sample(self._seed0, 0, size)]))
        self.DeclareVectorOutputPort("v", size, weak_calc(self._calc))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def get_output_port_v(self):
        return self.GetOutputPort("v")

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state_idx).get_value()[1:])

    def _update(self, context, discrete_state):
        seed = context.get_abstract_parameter(self._seed_idx).get_value()
        k = int(context.get_discrete_state(self._state_idx).get_value()[0]) + 1
        discrete_state.get_mutable_vector(self._state_idx).SetFromVector(
            np.concatenate([[k], gaussian_sample(seed, k, self.size)]))

    def set_seed(self, context, seed: int) -> None:
        """Re-seed this system's ``context`` and restart its stream at sample 0."""
        seed = v.positive_int("seed", seed, minimum=0)
        context.get_mutable_abstract_parameter(self._seed_idx).set_value(seed)
        context.get_mutable_discrete_state(self._state_idx).SetFromVector(
            np.concatenate([[0.0], gaussian_sample(seed, 0, self.size)]))


class OutputSensor(Diagram):
    """The measured position y = C·x + d + v.

    .. pydrake_system::

        name: OutputSensor
        input_ports:
        - state
        output_ports:
        - y
        - d

    d is a constant offset (m) that appears at ``step_time`` (s; 0: from the start);
    v is Gaussian with standard deviation ``noise_std`` per axis (m), a new sample
    every ``sample_period`` (s), held in between, from a ``GaussianNoise`` stream
    seeded with ``seed`` (re-seed a context with ``set_seed``): the same seed gives
    the same noise, bit for bit.

    Input ports:
        state (12): plant state.

    Output ports:
        y (3): the measurement, m.
        d (3): the true offset d(t), m (for logs and metrics).

    Args:
        model: gives C (and the default sample period dt).
        offset (3,): d, m.
        step_time: when d appears, s (≥ 0).
        noise_std: σ, a scalar or (3,), m (≥ 0; 0 means no noise source).
        sample_period: s, default model.dt.
        seed: the noise stream (integer ≥ 0).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, *, offset=(0.0, 0.0, 0.0), step_time: float = 0.0, noise_std=0.0,
                 sample_period: float | None = None, seed: int = 0):
        super().__init__()
        offset = np.array(v.finite_vector("offset", offset, 3))
        step_time = v.nonnegative_finite("step_time", step_time)
        sigma = np.full(3, v.real_scalar("noise_std", noise_std)) if np.ndim(noise_std) == 0 else \
            np.array(v.finite_vector("noise_std", noise_std, 3))
        if not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
            raise ValueError(f"noise_std: must be finite and >= 0, got {noise_std!r}")
        period = model.dt if sample_period is None else v.positive_finite("sample_period", sample_period)
        self.noise_std, self.offset, self.step_time = sigma, offset, step_time

        builder = DiagramBuilder()
        measure = builder.AddNamedSystem(
            "measurement", _OffsetMeasurement(np.asarray(model.C), offset, step_time, sigma))
        self.noise = None
        if np.any(sigma > 0):
            self.noise = builder.AddNamedSystem("noise", GaussianNoise(3, period=period, seed=seed))
            builder.Connect(self.noise.get_output_port(), measure.GetInputPort("unit_noise"))
        builder.ExportInput(measure.GetInputPort("state"), "state")
        builder.ExportOutput(measure.GetOutputPort("y"), "y")
        builder.ExportOutput(measure.GetOutputPort("d"), "d")
        builder.BuildInto(self)

    def get_input_port_state(self):
        return self.GetInputPort("state")

    def get_output_port_y(self):
        return self.GetOutputPort("y")

    def get_output_port_d(self):
        return self.GetOutputPort("d")

    def set_seed(self, root_context, seed: int) -> None:
        """Re-seed the noise in the context of the root diagram that holds this sensor."""
        if self.noise is not None:
            self.noise.set_seed(self.noise.GetMyMutableContextFromRoot(root_context), seed)

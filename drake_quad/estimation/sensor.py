"""OutputSensor: y = C·x + d + v, the measurement of eq. (7)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from drake_quad._systems import weak_calc
from drake_quad.estimation.noise import GaussianNoise, gaussian_sample
from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel

__all__ = [
    "GaussianNoise",
    "OutputSensor",
    "gaussian_sample",
]


class _OffsetMeasurement(LeafSystem):
    """y = C·x + d(t) + σ ⊙ n with d(t) = d for t ≥ t_step (else 0) and n unit noise.

    The arithmetic runs in buffers made once (no arrays per tick); the order of the
    operations is the plain formula's, so y is the same to the last bit."""

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, C, offset, step_time, noise_std):
        super().__init__()
        self._C, self._d, self._t0, self._sigma = C, offset, step_time, noise_std
        self._zero = np.zeros(3)
        self._y_buf, self._noise_buf = np.empty(3), np.empty(3)
        self._x = self.DeclareVectorInputPort("state", C.shape[1])
        self._n = self.DeclareVectorInputPort("unit_noise", 3)
        self.DeclareVectorOutputPort("y", 3, weak_calc(self._calc_y))
        self.DeclareVectorOutputPort("d", 3, weak_calc(self._calc_d), prerequisites_of_calc={self.time_ticket()})

    def _calc_d(self, context, output):
        output.SetFromVector(self._offset(context.get_time()))

    def _offset(self, t):
        return self._d if t >= self._t0 else self._zero

    def _calc_y(self, context, output):
        x = v.finite_port_value("OutputSensor", "state", self._x.Eval(context))
        y = self._y_buf
        np.matmul(self._C, x, out=y)
        y += self._offset(context.get_time())
        if self._n.HasValue(context):
            y += np.multiply(self._sigma, self._n.Eval(context), out=self._noise_buf)
        output.SetFromVector(y)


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

"""InputDelay: a transport delay of the applied input, exact for a zero-order-held input.

The controller holds its input constant over each period [k·dt, (k+1)·dt) (discrete
state, updated at the ticks). Such a signal delayed by T_d = n·dt + δ (0 ≤ δ < dt) is
again piecewise constant, with its steps at k·dt + T_d, so a delay line is exact for any
T_d: a buffer sampled every dt at the offset δ, whose output is the sample taken n ticks
earlier,

    u_delayed(t) = u(t − T_d)    (u_init before t = T_d).

With δ = 0 (T_d a multiple of dt) the samples fall on the controller's ticks, where Drake
reads the value from before the tick's updates, u_{k−1}: the buffer then holds n samples;
with δ > 0 it samples u_k between the ticks and holds n + 1. Either way the output over
[k·dt + T_d, (k+1)·dt + T_d) is u_k.

Where the delay must be a multiple of dt: a plant that reads its input only at sample
times (the discrete ``LinearQuadrotorPlant`` reads it at (k + ½)·dt) would turn the
fraction δ into 0 or one whole period; ``input_delay_steps(..., require_multiple=True)``
refuses it there. For the continuous nonlinear plant every T_d ≥ 0 is exact; a fraction δ
adds one event per period at which the integrator stops.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.model.params import QuadrotorParams, params_or_default
from drake_quad.model.state import NUM_INPUTS

__all__ = [
    "InputDelay",
    "InputDelay_",
    "MAX_DELAY_PERIODS",
    "input_delay_steps",
]

MAX_DELAY_PERIODS = 10_000  # the buffer's bound: 1000 s at dt = 0.1 s, 10 s at dt = 1 ms
# T_d/dt within this (relative) of an integer is that integer: 0.3/0.1 = 2.9999999999999996.
_MULTIPLE_TOL = 1e-9


def input_delay_steps(delay, period, *, require_multiple: bool = False,
                      field: str = "input_delay") -> tuple[int, float]:
    """Split T_d = n·period + δ and check it: returns (n, δ) with 0 ≤ δ < period (δ = 0
    when T_d is within 1e-9 relative of a multiple).

    Raises ConfigError naming ``field``: T_d not finite or ≤ 0 (0 means no delay: leave the
    InputDelay out), more than ``MAX_DELAY_PERIODS`` periods, or, with ``require_multiple``
    (a plant that reads its input only at sample times), δ ≠ 0; the message then names the
    nearest multiples.
    """
    with v.as_config_error():
        period = v.positive_finite("dt", period)
        delay = v.real_scalar(field, delay)
        if delay == 0.0:
            raise ValueError(f"{field}: must be > 0; 0 means no delay: leave the InputDelay out of the diagram")
        delay = v.positive_finite(field, delay)
        ratio = delay / period
        if ratio > MAX_DELAY_PERIODS:
            raise ValueError(f"{field}: at most {MAX_DELAY_PERIODS} control periods ({MAX_DELAY_PERIODS * period:g} s "
                             f"at dt = {period:g} s), got {delay:g} s")
        n = round(ratio)
        if abs(ratio - n) <= _MULTIPLE_TOL * max(1.0, ratio):
            if n == 0:
                raise ValueError(f"{field}: {delay:g} s is too short to delay anything at dt = {period:g} s "
                                 f"(under 1e-9 of a period); leave the InputDelay out")
            return n, 0.0
        if require_multiple:
            below, above = math.floor(ratio) * period, math.ceil(ratio) * period
            options = f"{below:g} s or {above:g} s" if below > 0 else f"{above:g} s"
            raise ValueError(f"{field}: {delay:g} s is not a multiple of the control period dt = {period:g} s; "
                             f"this plant reads its input only once per period, so it would act as a whole "
                             f"number of periods: use {options}")
        n = math.floor(ratio)
        return n, delay - n * period


@TemplateSystem.define("InputDelay_")
def InputDelay_(T):
    class Impl(LeafSystem_[T]):
        """u_delayed(t) = u(t − T_d) for an input held constant between the ticks k·period
        (see the module docstring).

        .. pydrake_system::

            name: InputDelay
            input_ports:
            - u
            output_ports:
            - u_delayed

        Discrete state: the buffer of the last n (T_d a multiple of the period) or n + 1
        samples of u, oldest first, initially all ``initial_input``; updated every
        ``period`` at the offset δ = T_d − n·period.

        Input ports:
            u (4): the input [u1, u2, u3, u4] (N, N, N, N·m), held constant over each
                [k·period, (k+1)·period) (the controller's output).

        Output ports:
            u_delayed (4): u(t − T_d) (no direct feedthrough), for the plant's ``u`` input;
                before t = T_d, ``initial_input``, except that with δ = 0 the last period
                before T_d shows the input's value from before its first update at t = 0
                (the controller's u_op: the tick-0 sample reads the value before the tick).

        Args:
            delay: T_d, s, finite and > 0 (see ``input_delay_steps`` for the rules and errors).
            period: the controller's period dt, s.
            params: gives the default ``initial_input``, the hover input (default: the paper's).
            initial_input (4,): what the input was before t = 0.
            require_multiple: refuse a T_d that is not a multiple of the period (for a plant
                that samples its input).

        Supports scalar conversion to AutoDiffXd and symbolic Expression.
        """

        __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

        def _construct(self, delay, *, period, params: QuadrotorParams | None = None, initial_input=None,
                       require_multiple: bool = False, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            steps, offset = input_delay_steps(delay, period, require_multiple=require_multiple)
            self.delay, self.period, self.require_multiple = float(delay), float(period), bool(require_multiple)
            self.steps, self.offset = steps, offset
            params = params_or_default(params)
            self.params = params
            if initial_input is None:
                initial_input = params.hover_input
            with v.as_config_error():
                self.initial_input = np.array(v.finite_vector("initial_input", initial_input, NUM_INPUTS))
            # With δ > 0 the sample of tick k is taken after the controller's update: one more slot.
            self.buffer_length = steps + (1 if offset > 0.0 else 0)
            self._u = self.DeclareVectorInputPort("u", BasicVector_[T](NUM_INPUTS))
            self._buffer = self.DeclareDiscreteState(BasicVector_[T](np.tile(self.initial_input, self.buffer_length)))
            self.DeclareVectorOutputPort("u_delayed", BasicVector_[T](NUM_INPUTS), weak_calc(self._calc_delayed),
                                         {self.xd_ticket()})
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.offset, self._shift)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.delay, period=other.period, params=other.params,
                            initial_input=other.initial_input, require_multiple=other.require_multiple,
                            converter=converter)

        def _buffer_values(self, context):
            values = context.get_discrete_state(self._buffer)
            # float: a view, no copy; AutoDiffXd and Expression arrays can only be copied
            return values.get_value() if T is float else values.CopyToVector()

        def _calc_delayed(self, context, output):
            output.SetFromVector(self._buffer_values(context)[:NUM_INPUTS])

        def _shift(self, context, discrete_state):
            u = self._u.Eval(context)
            if T is float:
                v.finite_port_value("InputDelay", "u", u)
            buffer = self._buffer_values(context)
            discrete_state.get_mutable_vector(self._buffer).SetFromVector(
                np.concatenate([buffer[NUM_INPUTS:], u]))

        def get_input_port_u(self):
            return self._u

        def get_output_port_u_delayed(self):
            return self.GetOutputPort("u_delayed")

    return Impl


InputDelay = InputDelay_[None]

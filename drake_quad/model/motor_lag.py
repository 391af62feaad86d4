"""MotorLag: the first-order lag of each rotor's thrust behind its command.

A rotor cannot change its speed at once: its thrust T_i = K_f·Ω_i² follows the commanded
one with the motor's time constant τ,

    Ṫ_i = (T_cmd,i − T_i)/τ,    T_cmd = K_f·M⁻¹·u,    u_applied = M·T/K_f,

with M the mixer of eq. (1) (``QuadrotorParams.mixer``). Because M is linear and every
rotor has the same τ, u_applied follows u with the same lag in each of its four
components; the state is kept in rotor thrusts (N) so that it reads as what the motors do.
The lag is linear: rotor limits stay the plant's (``saturate_rotors``).

τ = 0 (no lag) is refused rather than bypassed: a zero time constant has no continuous
state, so the caller leaves the system out of the diagram (the scenario's default 0 means
no MotorLag block).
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
    "MotorLag",
    "MotorLag_",
    "check_motor_time_constant",
]


def check_motor_time_constant(tau, field: str = "motor_time_constant") -> float:
    """``tau`` (s) checked: finite and > 0. Raises ConfigError naming ``field``; for 0 it
    says to leave the lag out."""
    with v.as_config_error():
        value = v.real_scalar(field, tau)
        if value == 0.0:
            raise ValueError(f"{field}: must be > 0; 0 means no motor lag: leave the MotorLag out of the diagram")
        return v.positive_finite(field, value)


@TemplateSystem.define("MotorLag_")
def MotorLag_(T):
    class Impl(LeafSystem_[T]):
        """First-order lag of each rotor's thrust (see the module docstring).

        .. pydrake_system::

            name: MotorLag
            input_ports:
            - u
            output_ports:
            - u_applied

        Continuous state (4): the rotor thrusts T_1…T_4, N (K_f·Ω_i²); by default those of
        ``initial_input``.

        Input ports:
            u (4): the commanded input [u1, u2, u3, u4] of eq. (1) (N, N, N, N·m), e.g. the
                controller's held output.

        Output ports:
            u_applied (4): the input the rotors produce, M·T/K_f (N, N, N, N·m); no direct
                feedthrough (it is a function of the state), for the plant's ``u`` input.

        Args:
            time_constant: τ, s, finite and > 0 (ConfigError naming
                ``motor_time_constant`` otherwise; 0 is refused: leave the system out).
            params: the vehicle whose mixer maps u to rotor thrusts (default: the paper's).
            initial_input (4,): the applied input at the start, default params' hover input.

        Supports scalar conversion to AutoDiffXd and symbolic Expression. For float
        scalars a non-finite value on ``u`` raises ValueError naming the port.
        """

        __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

        def _construct(self, time_constant, *, params: QuadrotorParams | None = None, initial_input=None,
                       converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            params = params_or_default(params)
            self.time_constant = check_motor_time_constant(time_constant)
            self.params = params
            kf = params.thrust_coefficient
            self._to_thrusts = kf * params.mixer_inverse / self.time_constant  # u → T_cmd/τ
            self._to_input = params.mixer / kf  # T → u
            if initial_input is None:
                initial_input = params.hover_input
            with v.as_config_error():
                self.initial_input = np.array(v.finite_vector("initial_input", initial_input, NUM_INPUTS))
            self._u = self.DeclareVectorInputPort("u", BasicVector_[T](NUM_INPUTS))
            self.DeclareContinuousState(BasicVector_[T](self.thrusts_of(self.initial_input)))
            self.DeclareVectorOutputPort("u_applied", BasicVector_[T](NUM_INPUTS), weak_calc(self._calc_applied),
                                         {self.xc_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.time_constant, params=other.params, initial_input=other.initial_input,
                            converter=converter)

        def thrusts_of(self, u) -> np.ndarray:
            """The rotor thrusts K_f·M⁻¹·u (4,), N, of an input u (4,)."""
            return self._to_thrusts @ np.asarray(u) * self.time_constant

        def set_applied_input(self, context, u) -> None:
            """Set the lag's state in ``context`` (this system's) so that u_applied = u."""
            with v.as_config_error():
                u = np.array(v.finite_vector("u", u, NUM_INPUTS))
            context.SetContinuousState(self.thrusts_of(u))

        def DoCalcTimeDerivatives(self, context, derivatives):
            thrusts = context.get_continuous_state_vector().CopyToVector()
            u = self._u.Eval(context)
            if T is float and not math.isfinite(u.sum()):  # float only; AutoDiffXd and Expression stay as they are
                v.finite_port_value("MotorLag", "u", u)
            # Ṫ = (K_f·M⁻¹·u − T)/τ; numpy's matrix product serves float and object arrays alike.
            derivatives.get_mutable_vector().SetFromVector(self._to_thrusts @ u - thrusts / self.time_constant)

        def _calc_applied(self, context, output):
            output.SetFromVector(self._to_input @ context.get_continuous_state_vector().CopyToVector())

        def get_input_port_u(self):
            return self._u

        def get_output_port_u_applied(self):
            return self.GetOutputPort("u_applied")

    return Impl


MotorLag = MotorLag_[None]

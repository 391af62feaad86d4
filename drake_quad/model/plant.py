"""QuadrotorPlant: the nonlinear 12-state rigid body as a Drake LeafSystem."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_quad.io import validation as v
from drake_quad.model.dynamics import plant_constants, quadrotor_rhs
from drake_quad.model.params import QuadrotorParams, params_or_default
from drake_quad.model.scalar_ops import DRAKE_OPS, FLOAT_OPS
from drake_quad.model.state import NUM_INPUTS, NUM_STATES

__all__ = [
    "QuadrotorPlant",
    "QuadrotorPlant_",
    "hover_state",
]


@TemplateSystem.define("QuadrotorPlant_")
def QuadrotorPlant_(T):
    class Impl(LeafSystem_[T]):
        """The nonlinear quadrotor of eqs. (1)–(4), corrected as in docs/choices.md.

        .. pydrake_system::

            name: QuadrotorPlant
            input_ports:
            - u
            - external_force
            output_ports:
            - state

        Continuous state (12): [x, y, z, ẋ, ẏ, ż, φ, θ, ψ, p, q, r] — position (m) and
        velocity (m/s) in the world frame, ZYX Euler angles (rad), body rates (rad/s).
        The default state is hover at the origin (all zeros).

        Input ports:
            u (4): absolute input [u1, u2, u3, u4] of eq. (1): total thrust (N),
                roll and pitch thrust differences (N), yaw torque (N·m).
            external_force (3): force on the body in the world frame (N), e.g. wind.
                Optional: zero when not connected.

        Output ports:
            state (12): the continuous state.

        Args:
            params: the quadrotor (default: the paper's).
            saturate_rotors: clip every rotor's Ω² to [0, Ω_max²] before applying u
                (off by default: the paper's plant is ideal and applies any u).

        Supports scalar conversion to AutoDiffXd and symbolic Expression, so
        ``Linearize`` and ``ToSymbolic`` work on it.

        For float scalars the equations run on Python floats (``scalar_ops.FLOAT_OPS``:
        the same ``quadrotor_rhs`` as for AutoDiffXd and Expression, several times
        faster than through pydrake.math; docs/performance.md). A non-finite value on
        ``u`` or ``external_force`` raises ``ValueError`` naming the port (checked on
        the computed derivative, one sum per evaluation); a non-finite derivative from
        finite inputs (a diverged state) raises ``ValueError`` naming the state.
        """

        __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

        def _construct(self, params: QuadrotorParams | None = None, saturate_rotors: bool = False,
                       converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self.params = params = params_or_default(params)
            self.saturate_rotors = bool(saturate_rotors)
            self._constants = plant_constants(params)
            self._u_port = self.DeclareVectorInputPort("u", BasicVector_[T](NUM_INPUTS))
            self._force_port = self.DeclareVectorInputPort("external_force", BasicVector_[T](3))
            state_index = self.DeclareContinuousState(NUM_STATES)
            self.DeclareStateOutputPort("state", state_index)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, other.saturate_rotors, converter=converter)

        def _derivatives_float(self, context, derivatives):
            # Plain floats: lists from the ports (indexing a numpy array gives numpy scalars,
            # several times slower in arithmetic), math's functions, one array at the end.
            x = context.get_continuous_state_vector().CopyToVector().tolist()
            u = self._u_port.Eval(context).tolist()
            f_ext = self._force_port.Eval(context).tolist() if self._force_port.HasValue(context) else None
            try:
                xdot = quadrotor_rhs(FLOAT_OPS, x, u, f_ext, self._constants, self.saturate_rotors)
            except (ValueError, ZeroDivisionError):  # math.sin(inf), …: a non-finite input or state
                self._raise_non_finite(x, u, f_ext)
            # A non-finite input always makes some entry of ẋ non-finite, so one sum detects it.
            if not math.isfinite(sum(xdot)) and not all(math.isfinite(e) for e in xdot):
                self._raise_non_finite(x, u, f_ext)
            derivatives.SetFromVector(xdot)  # a list: no array made

        def _derivatives_generic(self, context, derivatives):
            x = context.get_continuous_state_vector().CopyToVector().tolist()
            u = self._u_port.Eval(context).tolist()
            f_ext = self._force_port.Eval(context).tolist() if self._force_port.HasValue(context) else None
            xdot = quadrotor_rhs(DRAKE_OPS, x, u, f_ext, self._constants, self.saturate_rotors)
            derivatives.get_mutable_vector().SetFromVector(np.array(xdot, dtype=object))

        # Chosen once per scalar type, when the class is made: no test per call.
        DoCalcTimeDerivatives = _derivatives_float if T is float else _derivatives_generic

        def _raise_non_finite(self, x, u, f_ext):
            v.finite_port_value("QuadrotorPlant", "u", u)
            if f_ext is not None:
                v.finite_port_value("QuadrotorPlant", "external_force", f_ext)
            raise ValueError(
                f"QuadrotorPlant: state: the time derivative is not finite at x = "
                f"{np.array2string(np.asarray(x, float), precision=4)} (u = "
                f"{np.array2string(np.asarray(u, float), precision=4)}); the flight diverged")

        def get_input_port_u(self):
            return self._u_port

        def get_input_port_external_force(self):
            return self._force_port

        def get_output_port_state(self):
            return self.GetOutputPort("state")

    return Impl


QuadrotorPlant = QuadrotorPlant_[None]


def hover_state() -> np.ndarray:
    """The hover state at the origin: zeros (12,)."""
    return np.zeros(NUM_STATES)

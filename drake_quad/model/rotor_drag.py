"""RotorDrag: the linear rotor drag of Faessler, Franchi and Scaramuzza (2018) as a force.

A rotor moving edgewise through the air tilts its thrust against the motion (blade
flapping, induced drag). Summed over the rotors this is, to first order, a force linear
in the body-frame velocity:

    a_drag = −R·diag(d)·Rᵀ·v,    f_drag = m·a_drag,

with R the body-to-world rotation of this package's ZYX convention
(``drake_quad.model.dynamics.rotation_matrix``), v the world-frame velocity, d = [dx, dy, dz]
(1/s) the drag coefficients along the body axes and m the vehicle's (true) mass. The
force acts at the centre of mass (the paper's rotor-drag torque is left out). It is an
output meant for the plant's ``external_force`` input, summed with the wind by an
``Adder``; the plant's ``state`` output has no direct feedthrough, so plant → drag →
plant is no algebraic loop.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.model.dynamics import rotation_matrix
from drake_quad.model.params import QuadrotorParams, params_or_default
from drake_quad.model.state import ATTITUDE, NUM_STATES, VELOCITY

__all__ = [
    "RotorDrag",
    "RotorDrag_",
    "add_rotor_drag",
    "check_rotor_drag",
]


def check_rotor_drag(drag, field: str = "rotor_drag") -> tuple[float, float, float]:
    """``drag`` as (dx, dy, dz), 1/s, checked: three finite numbers, each ≥ 0 (a negative
    one would push the vehicle along its motion). Raises ConfigError naming ``field``."""
    with v.as_config_error():
        return v.nonnegative_vector(field, drag, 3)


def _drag_force_float(x, mass: float, d) -> list[float]:
    """m·(−R·diag(d)·Rᵀ·v) in plain floats (x a float array): about 4× cheaper than the generic path."""
    vx, vy, vz, phi, theta, psi = x[3:9].tolist()
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    r00, r01, r02 = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
    r10, r11, r12 = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
    r20, r21, r22 = -st, sf * ct, cf * ct
    # body-frame velocity Rᵀv, scaled by −m·d
    b0 = -mass * d[0] * (r00 * vx + r10 * vy + r20 * vz)
    b1 = -mass * d[1] * (r01 * vx + r11 * vy + r21 * vz)
    b2 = -mass * d[2] * (r02 * vx + r12 * vy + r22 * vz)
    return [r00 * b0 + r01 * b1 + r02 * b2, r10 * b0 + r11 * b1 + r12 * b2, r20 * b0 + r21 * b1 + r22 * b2]


@TemplateSystem.define("RotorDrag_")
def RotorDrag_(T):
    class Impl(LeafSystem_[T]):
        """Linear rotor drag f = −m·R·diag(d)·Rᵀ·v (Faessler et al. 2018; see the module docstring).

        .. pydrake_system::

            name: RotorDrag
            input_ports:
            - state
            output_ports:
            - drag_force

        Input ports:
            state (12): the plant's state [x, y, z, ẋ, ẏ, ż, φ, θ, ψ, p, q, r] (m, m/s, rad,
                rad/s); the velocity and the attitude are read.

        Output ports:
            drag_force (3): the drag force in the world frame, N (direct feedthrough of
                ``state``), for the plant's ``external_force`` input.

        Args:
            drag: d = [dx, dy, dz] along the body axes, 1/s, each finite and ≥ 0
                (ConfigError naming ``rotor_drag`` otherwise).
            params: the vehicle whose mass scales the force (default: the paper's); the
                true one when the plant has mass errors.

        Supports scalar conversion to AutoDiffXd and symbolic Expression (``Linearize`` of
        a plant with drag works); float contexts use a plain-float path.
        """

        __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

        def _construct(self, drag=(0.0, 0.0, 0.0), *, params: QuadrotorParams | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            params = params_or_default(params)
            self.drag = check_rotor_drag(drag)
            self.params = params
            self._state = self.DeclareVectorInputPort("state", BasicVector_[T](NUM_STATES))
            self.DeclareVectorOutputPort("drag_force", BasicVector_[T](3), weak_calc(self._calc_drag),
                                         {self.input_port_ticket(self._state.get_index())})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.drag, params=other.params, converter=converter)

        def _calc_drag(self, context, output):
            x = self._state.Eval(context)
            if T is float:
                output.SetFromVector(_drag_force_float(x, self.params.mass, self.drag))
                return
            R = rotation_matrix(*x[ATTITUDE])
            body = R.T @ x[VELOCITY]
            scaled = np.array([-self.params.mass * self.drag[i] * body[i] for i in range(3)], dtype=object)
            output.SetFromVector(R @ scaled)

        def get_input_port_state(self):
            return self._state

        def get_output_port_drag_force(self):
            return self.GetOutputPort("drag_force")

    return Impl


RotorDrag = RotorDrag_[None]


def add_rotor_drag(builder, plant, wind_force, coefficients, *, params: QuadrotorParams):
    """Wire the wind (the OutputPort ``wind_force``, N) and, when any of ``coefficients`` is
    non-zero, a RotorDrag on the plant's state, summed by an Adder, into the plant's
    external_force; returns the RotorDrag, or None. The plant's state output has no
    feedthrough, so the loop is not algebraic."""
    if not any(coefficients):
        builder.Connect(wind_force, plant.get_input_port_external_force())
        return None
    from pydrake.systems.primitives import Adder

    drag = builder.AddNamedSystem("rotor_drag", RotorDrag(coefficients, params=params))
    total = builder.AddNamedSystem("external_force", Adder(2, 3))
    builder.Connect(plant.get_output_port_state(), drag.get_input_port_state())
    builder.Connect(wind_force, total.get_input_port(0))
    builder.Connect(drag.get_output_port_drag_force(), total.get_input_port(1))
    builder.Connect(total.get_output_port(), plant.get_input_port_external_force())
    return drag

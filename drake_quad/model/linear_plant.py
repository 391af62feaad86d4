"""LinearQuadrotorPlant: the published code's plant, x⁺ = A x + B u, as a Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel

__all__ = [
    "LinearQuadrotorPlant",
]


class LinearQuadrotorPlant(LeafSystem):
    """The controller's own linear model used as the plant (``plant: linear``):

    .. pydrake_system::

        name: LinearQuadrotorPlant
        input_ports:
        - u
        - external_force
        output_ports:
        - state

        x_{k+1} = x_op + A (x_k − x_op) + B (u_k − u_op) + B_force f_ext,

    for reproducing the paper exactly and for comparisons with the nonlinear plant.

    The update happens in the middle of each period, at (k + ½)·dt. Drake evaluates
    every discrete update of one tick from the values before that tick, so an update
    at k·dt would see the controller's previous input; at mid-period the held input
    is certainly u_k, and at every control tick the state is x_k.

    Input ports:
        u (4): absolute input (N, N, N, N·m), zero-order held by the controller.
        external_force (3): world-frame force, N (optional; zero when unconnected).

    Output ports:
        state (12): x_k, absolute (discrete state).

    A non-finite value on ``u`` or ``external_force`` raises ``ValueError`` naming
    the port, at the update that reads it.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel):
        super().__init__()
        self.model = model
        self._u = self.DeclareVectorInputPort("u", model.num_inputs)
        self._f = self.DeclareVectorInputPort("external_force", 3)
        idx = self.DeclareDiscreteState(np.asarray(model.x_op, float))
        self._state_idx = idx
        self.DeclareStateOutputPort("state", idx)
        self.DeclarePeriodicDiscreteUpdateEvent(model.dt, 0.5 * model.dt, self._update)

    def get_input_port_u(self):
        return self._u

    def get_input_port_external_force(self):
        return self._f

    def get_output_port_state(self):
        return self.GetOutputPort("state")

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state_idx).get_value()
        u = v.finite_port_value("LinearQuadrotorPlant", "u", self._u.Eval(context))
        f = v.finite_port_value("LinearQuadrotorPlant", "external_force", self._f.Eval(context)) \
            if self._f.HasValue(context) else None
        discrete_state.get_mutable_vector(self._state_idx).SetFromVector(self.model.step(x, u, f))

    def set_state(self, context, x) -> None:
        """Set x_0 (12,) in this system's context."""
        context.get_mutable_discrete_state(self._state_idx).SetFromVector(np.asarray(x, float))

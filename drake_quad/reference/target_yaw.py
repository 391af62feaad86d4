"""Hover targets that turn with the reference's yaw, and the hover models along that yaw.

The hover-target modes (``tracking: target`` and ``preview``) give the MPC steady states from
the target selection of eq. (8), computed with the hover model at one yaw ψ_op. When the
reference's yaw turns (``path.yaw: tangent`` or a list, ``reference/yaw.py``), each stage's
target must take the yaw ψ(t + k·dt) of the reference, and the prediction must use the hover
model at that yaw: the hover model at ψ is the one at ψ_op with the tilt's effect turned by
ψ − ψ_op (roll and pitch tilt the thrust along the yawed body axes), so a model frozen at ψ_op
predicts the tilt's push in the wrong direction once the yaw has turned (a quarter turn and
the position loop diverges).

* ``TargetYaw`` sets each stage's target yaw to the reference's and turns the target's
  roll and pitch with it, so that the tilted thrust keeps its direction in the world frame
  (with the force disturbance model the target leans into the estimated force; to first order
  the horizontal thrust is m·g·Rz(ψ)·[θ, −φ]).
* ``hover_along_yaw`` gives the hover state and input at the reference's yaw at given times,
  the rows of a ``ReferenceLinearization`` whose stage models are the hover model at the yaw
  of every stage (fed to ``MpcController``'s ``stage_model`` port; the MPC then needs
  ``preview`` and ``prediction_model: along_reference``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import NUM_STATES, PITCH, POSITION, ROLL, YAW

if TYPE_CHECKING:
    from drake_quad.reference.trajectories import ReferenceTrajectory

__all__ = ["TargetYaw", "hover_along_yaw", "turned_targets"]


def turned_targets(x_ref, yaw) -> np.ndarray:
    """Targets (S×12, absolute) turned to the yaws ``yaw`` (S,) rad: ψ set, (θ, −φ) turned by
    Rz(ψ_old − ψ_new) (the tilt's world-frame direction kept), everything else as it is."""
    x = np.array(x_ref, dtype=float).reshape(-1, NUM_STATES)
    new = np.broadcast_to(np.asarray(yaw, float), (len(x),))
    delta = x[:, YAW] - new
    c, s = np.cos(delta), np.sin(delta)
    theta, minus_phi = x[:, PITCH].copy(), -x[:, ROLL]
    x[:, PITCH] = c * theta - s * minus_phi
    x[:, ROLL] = -(s * theta + c * minus_phi)
    x[:, YAW] = new
    return x


class TargetYaw(LeafSystem):
    """Hover targets at the yaw of the reference, stage by stage (see the module docstring).

    .. pydrake_system::

        name: TargetYaw
        input_ports:
        - x_ref
        output_ports:
        - x_ref

    Input ports:
        x_ref (12·S): the targets of stages k = 0…S−1 (absolute, stage-major), e.g. from
            ``OptimalTargetSelection``.

    Output ports:
        x_ref (12·S): the same targets with stage k at the reference's yaw ψ(t + k·dt) and its
            roll and pitch turned with it (``turned_targets``). Direct feedthrough.

    Args:
        trajectory: the ReferenceTrajectory whose yaw the targets take.
        dt: the spacing of the stages, s (the control period).
        stages: S ≥ 1 (1 for ``tracking: target``, N + 1 for ``preview``).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, trajectory: ReferenceTrajectory, *, dt: float, stages: int = 1):
        super().__init__()
        if not hasattr(trajectory, "flat_outputs"):
            raise ValueError(f"trajectory: must be a ReferenceTrajectory, got {type(trajectory).__name__}")
        self.trajectory = trajectory
        self.dt = v.positive_finite("dt", dt)
        self.stages = v.positive_int("stages", stages)
        self._offsets = self.dt * np.arange(self.stages)
        self._x_ref_in = self.DeclareVectorInputPort("x_ref", NUM_STATES * self.stages)
        self._x_ref_out = self.DeclareVectorOutputPort("x_ref", BasicVector(NUM_STATES * self.stages),
                                                       weak_calc(self._calc))

    def yaws(self, t: float) -> np.ndarray:
        """The stages' target yaws at time t, (S,) rad."""
        return self.trajectory.yaw(t + self._offsets)

    def _calc(self, context, output):
        x_ref = self._x_ref_in.Eval(context)
        output.SetFromVector(turned_targets(x_ref, self.yaws(context.get_time())).ravel())

    def get_input_port_x_ref(self):
        return self._x_ref_in

    def get_output_port_x_ref(self):
        return self._x_ref_out


def hover_along_yaw(trajectory: ReferenceTrajectory, times, params: QuadrotorParams | None = None, *,
                    with_position: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(states (J×12), inputs (J×4)): hover at the reference's yaw ψ(t_j) (and its position,
    unless ``with_position`` is false) with the hover input, at the times (J,) s. Hover is an
    equilibrium at any yaw and position, so ``linearize_along`` of these rows is the hover
    model at ψ(t_j) with a zero one-step defect."""
    params = QuadrotorParams() if params is None else params
    t = np.asarray(times, float).reshape(-1)
    states = np.zeros((len(t), NUM_STATES))
    if with_position:
        states[:, POSITION] = trajectory.position(t)
    states[:, YAW] = trajectory.yaw(t)
    return states, np.tile(params.hover_input, (len(t), 1))

"""LqrController: the unconstrained comparison of §V.B, with the MPC's ports."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from drake_quad.control.controller_base import Fallback, HeldController, MpcStatus
from drake_quad.control.terminal import lqr
from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel

__all__ = ["LqrController", "LqrStep"]


@dataclass(frozen=True, eq=False)
class LqrStep:
    """One step of the LQR law u = u_ref + K(x − x_ref) (nothing is solved, nothing clipped).

    u (4,): absolute input. plan ((horizon+1)×12), input_plan (horizon×4): the linear
    model's prediction under the law. cost: the LQR cost-to-go (x − x_ref)ᵀP(x − x_ref),
    finite. solve_time: s. status is always UNCONSTRAINED, fallback NONE.
    """

    u: np.ndarray
    plan: np.ndarray
    input_plan: np.ndarray
    cost: float
    solve_time: float
    status: MpcStatus = MpcStatus.UNCONSTRAINED
    fallback: Fallback = Fallback.NONE
    plan_age: int = 0
    theta: None = None  # the plan is computed at the step


class LqrController(HeldController):
    """u = u_ref + K (x − x_ref), K from the DARE of (A, B, Q, R); no constraints.

    .. pydrake_system::

        name: LqrController
        input_ports:
        - state
        - x_ref
        - u_ref
        - disturbance_force
        - input_disturbance
        output_ports:
        - u
        - status
        - fallback
        - fallback_count
        - solve_time
        - cost
        - plan
        - input_plan

    Same ports as MpcController (units and shapes: HeldController), so either can be
    dropped into a diagram. ``status`` is always UNCONSTRAINED, ``cost`` is the LQR
    cost-to-go (x − x_ref)ᵀP(x − x_ref) (finite), and ``plan`` the prediction of the
    linear model under the law over ``horizon`` steps. The input is not clipped: this
    is the paper's unconstrained baseline.

    Args:
        model: the linear model.
        Q, R: weights (default the paper's 0.1·I and 0.01·I; forms as in MpcConfig).
        horizon: length of the predicted ``plan``, steps (≥ 1).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, *, Q=None, R=None, horizon: int = 20):
        horizon = v.positive_int("horizon", horizon)
        super().__init__(model, horizon=horizon, per_stage_references=False, initial_status=MpcStatus.UNCONSTRAINED)
        self.design = lqr(model, Q, R)

    def solve(self, x, x_ref, u_ref, *, disturbance_force=None, input_disturbance=None) -> LqrStep:
        """The LQR input and prediction for absolute x (12,), x_ref (12,), u_ref (4,)."""
        x = v.finite_port_value("LqrController", "state", x)
        x_ref = v.finite_port_value("LqrController", "x_ref", x_ref)
        u_ref = v.finite_port_value("LqrController", "u_ref", u_ref)
        w = np.zeros(3) if disturbance_force is None else v.finite_port_value(
            "LqrController", "disturbance_force", disturbance_force)
        du = None if input_disturbance is None else v.finite_port_value(
            "LqrController", "input_disturbance", input_disturbance)
        return self._law(x, x_ref, u_ref, w, du)

    def _step(self, context, x, x_ref, u_ref, w, du, age, index) -> LqrStep:
        x_ref = v.finite_port_value("LqrController", "x_ref", x_ref)
        u_ref = v.finite_port_value("LqrController", "u_ref", u_ref)
        return self._law(x, x_ref, u_ref, w, du)

    def _law(self, x, x_ref, u_ref, w, du=None) -> LqrStep:
        start = time.perf_counter()
        K, P = self.design.K, self.design.P
        plan, inputs = [x], []
        for _ in range(self.horizon):
            inputs.append(u_ref + K @ (plan[-1] - x_ref))
            plan.append(self.model.step(plan[-1], inputs[-1] if du is None else inputs[-1] + du, w))
        e = x - x_ref
        return LqrStep(u=inputs[0], plan=np.array(plan), input_plan=np.array(inputs), cost=float(e @ P @ e),
                       solve_time=time.perf_counter() - start)

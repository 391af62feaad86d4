"""LqrController: the unconstrained comparison of §V.B, with the MPC's ports."""

from __future__ import annotations

import time

import numpy as np

from . import _validation as v
from .linear_model import LinearModel
from .mpc import Fallback, HeldController, MpcSolution, MpcStatus
from .terminal import lqr

__all__ = [
    "LqrController",
]


class LqrController(HeldController):
    """u = u_ref + K (x − x_ref), K from the DARE of (A, B, Q, R); no constraints.

    Same ports as MpcController (state, x_ref, u_ref, disturbance_force in; u,
    status, fallback, fallback_count, solve_time, cost, plan, input_plan out), so
    either can be dropped into a diagram. ``status`` is always UNCONSTRAINED,
    ``cost`` is the LQR cost-to-go (x − x_ref)ᵀP(x − x_ref), and ``plan`` the
    prediction of the linear model under the law over ``horizon`` steps.
    The input is not clipped: this is the paper's unconstrained baseline.

    Args:
        model: the linear model.
        Q, R: weights (default the paper's 0.1·I and 0.01·I).
        horizon: length of the predicted ``plan``, steps (≥ 1).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, *, Q=None, R=None, horizon: int = 20):
        horizon = v.positive_int("horizon", horizon)
        super().__init__(model, horizon, False, MpcStatus.UNCONSTRAINED)
        self.design = lqr(model, Q, R)

    def solve(self, x, x_ref, u_ref, *, disturbance_force=None) -> MpcSolution:
        """The LQR input and prediction for absolute x (12,), x_ref (12,), u_ref (4,)."""
        x = v.finite_port_value("LqrController", "state", x)
        x_ref = v.finite_port_value("LqrController", "x_ref", x_ref)
        u_ref = v.finite_port_value("LqrController", "u_ref", u_ref)
        w = np.zeros(3) if disturbance_force is None else v.finite_port_value(
            "LqrController", "disturbance_force", disturbance_force)
        return self._step(x, x_ref, u_ref, w, None, 0, 0)

    def _step(self, x, x_ref, u_ref, w, prev_input_plan, age, index) -> MpcSolution:
        start = time.perf_counter()
        K, P = self.design.K, self.design.P
        plan, inputs = [x], []
        for _ in range(self.horizon):
            inputs.append(u_ref + K @ (plan[-1] - x_ref))
            plan.append(self.model.step(plan[-1], inputs[-1], w))
        e = x - x_ref
        return MpcSolution(u=inputs[0], plan=np.array(plan), input_plan=np.array(inputs), cost=float(e @ P @ e),
                           status=MpcStatus.UNCONSTRAINED, fallback=Fallback.NONE,
                           solve_time=time.perf_counter() - start)

"""What passes between the MPC problem and its back ends in one step: ``StepData`` in, ``QpOutcome`` out."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["NON_FINITE_DATA", "QpOutcome", "StepData"]

NON_FINITE_DATA = "the step's data is not finite"  # QpOutcome.detail of a back end that found it so


@dataclass(eq=False, slots=True)
class StepData:
    """The numbers of one step, in absolute values.

    x0 (12,): measured state. xs ((N+1)×12), us ((N+1)×4): references per stage (stage N's
    pair is the centre of the terminal set; its input is not applied). w (3,): force
    estimate ŵ, N; du (4,): input-disturbance estimate δû (N, N, N, N·m), added to the
    applied input in the prediction. disturbance (7,) = [ŵ, δû]; has_disturbance: it is not
    zero. level: the terminal level c (NaN without a terminal set). c_stages (N×12), B_force
    (12×3), B_stages (N×12×4): for ``offsets``.
    """

    x0: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    w: np.ndarray
    du: np.ndarray
    disturbance: np.ndarray
    has_disturbance: bool
    level: float
    c_stages: np.ndarray
    B_force: np.ndarray
    B_stages: np.ndarray

    @property
    def offsets(self) -> np.ndarray:
        """c_k + B_force ŵ + B_k δû (N×12), the dynamics' right-hand sides (computed when asked)."""
        if not self.has_disturbance:
            return self.c_stages
        return self.c_stages + self.B_force @ self.w + self.B_stages @ self.du


class QpOutcome(NamedTuple):
    """What a back end found.

    status (MpcStatus); plan ((N+1)×12 states) and input_plan (N×4 inputs): absolute, finite,
    None unless solved; cost V_N* (NaN unless solved); detail: the solver's words. A back end may
    leave the state plan to be computed when read: then plan is None, and ``prediction.states(theta,
    input_plan)`` gives it (theta = [x_0, ŵ, δû, 1], a copy owned by the outcome).
    """

    status: int
    plan: np.ndarray | None
    input_plan: np.ndarray | None
    cost: float
    detail: str
    theta: np.ndarray | None = None
    prediction: object | None = None

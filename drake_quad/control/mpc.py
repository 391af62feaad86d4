"""Linear MPC of eq. (6) (and eq. (11)) as a Drake discrete-time system: MpcController.

The optimal control problem is written once as a MathematicalProgram
(``mpc_problem.MpcProblem``) and solved by a back end compiled from it
(``mpc_backends``): DAQP on the condensed QP by default, a persistent OSQP workspace
on the sparse QP, or any Drake solver on the program (Clarabel when the terminal set
makes it conic). The settings are ``mpc_config.MpcConfig``; the Drake shell (ports,
held outputs, statuses) is ``controller_base.HeldController``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from drake_quad.control.constraints import project_input
from drake_quad.control.controller_base import NO_FORCE, Fallback, HeldController, MpcStatus
from drake_quad.control.mpc_config import (
    DRAKE_SOLVERS,
    FALLBACKS,
    MAX_HORIZON,
    PREDICTION_MODELS,
    SOLVERS,
    TERMINAL_MODES,
    MpcConfig,
)
from drake_quad.control.mpc_problem import MpcProblem
from drake_quad.control.mpc_step import NON_FINITE_DATA
from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel
from drake_quad.model.stage_models import stage_model_size, unpack_stage_models
from drake_quad.model.state import STATE_LABELS

_ndarray = np.ndarray

__all__ = [
    "DRAKE_SOLVERS",
    "FALLBACKS",
    "MAX_HORIZON",
    "PREDICTION_MODELS",
    "SOLVERS",
    "TERMINAL_MODES",
    "Fallback",
    "MpcConfig",
    "MpcController",
    "MpcInfeasibleError",
    "MpcSolution",
]


class MpcInfeasibleError(RuntimeError):
    """Raised in strict mode when a step cannot be solved; says what was infeasible."""


class MpcSolution:
    """The outcome of one MPC step (read-only by convention).

    u (4,): absolute input to apply (always finite and inside 𝕌).
    plan ((N+1)×12): predicted absolute states x_0 … x_N (computed when first read).
    input_plan (N×4): predicted absolute inputs u_0 … u_{N−1}.
    cost: optimal value V_N*(x) (NaN when a fallback was applied).
    status: MpcStatus; fallback: Fallback; solve_time: wall time of the step, s.
    level: the terminal level c used (NaN without a terminal set).
    plan_age: steps the stored input plan has been shifted (0: this step's own).
    theta: None, or [x_0, ŵ, δû, 1] when the plan is still to be computed from it (``prediction``).
    """

    __slots__ = ("u", "_plan", "input_plan", "cost", "status", "fallback", "solve_time", "level", "plan_age",
                 "detail", "theta", "prediction")

    def __init__(self, u, plan, input_plan, cost, status, fallback, solve_time, level=math.nan, plan_age=0,
                 detail="", theta=None, prediction=None):
        self.u, self._plan, self.input_plan, self.cost = u, plan, input_plan, cost
        self.status, self.fallback, self.solve_time, self.level = status, fallback, solve_time, level
        self.plan_age, self.detail, self.theta, self.prediction = plan_age, detail, theta, prediction

    @property
    def plan(self) -> np.ndarray:
        if self._plan is None:
            self._plan = self.prediction.states(self.theta, self.input_plan)
        return self._plan

    def __repr__(self) -> str:
        return (f"MpcSolution(u={self.u!r}, status={self.status!r}, fallback={self.fallback!r}, "
                f"cost={self.cost!r}, plan_age={self.plan_age})")


class MpcController(HeldController):
    """Linear MPC (eq. (6), or eq. (11) with β) with terminal cost and/or set.

    .. pydrake_system::

        name: MpcController
        input_ports:
        - state
        - x_ref
        - u_ref
        - disturbance_force
        - input_disturbance
        - stage_model (along_reference only)
        output_ports:
        - u
        - status
        - fallback
        - fallback_count
        - solve_time
        - cost
        - plan
        - input_plan

    A periodic discrete update every ``model.dt`` (first at t = 0) solves the
    problem from the values on its input ports; the outputs hold the result until
    the next update (zero-order hold). The ports are HeldController's (units and
    shapes there), plus, with ``prediction_model: along_reference``:

        stage_model (N·(12·12 + 12·4 + 12)): the prediction model of each stage k,
            x_{k+1} = A_k x_k + B_k u_k + c_k in absolute values, packed by
            ``stage_models.pack_stage_models`` (e.g. from ``ReferenceLinearization``).

    Args:
        model: the linear model at hover: its bounds, B_force, the LQR of the
            terminal cost and of the fallback, and (by default) the prediction.
        config: MpcConfig (default: MpcConfig()).

    Attributes:
        config: the MpcConfig. problem: the MpcProblem (its ``prog``, ``x_vars``,
            ``u_vars``, ``qp_data()``).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, config: MpcConfig | None = None):
        config = MpcConfig() if config is None else config
        if not isinstance(config, MpcConfig):
            raise ValueError(f"config: must be an MpcConfig, got {type(config).__name__}")
        super().__init__(model, horizon=config.horizon, per_stage_references=config.preview,
                         initial_status=MpcStatus.OPTIMAL)
        self.config = config
        self.problem = MpcProblem(model, config)
        condensed = getattr(self.problem.backend, "condensed", None)
        self._plan_prediction = None if condensed is None else condensed.prediction
        # DAQP's step tests θ = [x, ŵ, δû, 1] for finiteness itself (its cost's constant is a quadratic form
        # of θ): the state port is then checked only when that test fails.
        self.checks_state = condensed is not None
        self._box = None  # (lower, upper) of each input, interleaved, for the box of four inputs
        if config.input_constraints == "box" and model.num_inputs == 4:
            self._box = tuple(b for pair in zip(model.u_lower.tolist(), model.u_upper.tolist()) for b in pair)
        self._stage_model_port = None
        if config.prediction_model == "along_reference":
            self._stage_model_port = self.DeclareVectorInputPort(
                "stage_model", stage_model_size(config.horizon, model.num_states, model.num_inputs))

    def get_input_port_stage_model(self):
        """The per-stage prediction model (declared with prediction_model: along_reference)."""
        if self._stage_model_port is None:
            raise RuntimeError("MpcController: the stage_model port exists only with "
                               "prediction_model: 'along_reference'")
        return self._stage_model_port

    # -- the step --------------------------------------------------------------

    def solve(self, x, x_ref, u_ref, *, disturbance_force=None, input_disturbance=None, stage_model=None,
              previous: MpcSolution | None = None, solve_index: int | None = None) -> MpcSolution:
        """Solve one step from state ``x`` for the target (``x_ref``, ``u_ref``).

        Args:
            x (12,), x_ref (12,) or (N+1, 12), u_ref (4,) or (N+1, 4): absolute values.
            disturbance_force (3,): estimated world-frame force, N (default zero).
            input_disturbance (4,): estimated offset of the applied input (default zero).
            stage_model: with along_reference, the packed per-stage model (as on the
                ``stage_model`` port); default: keep the last one (at first, hover).
            previous: the last step's solution, for the shifted-plan fallback.
            solve_index: index of this solve (for fault injection); default: a
                counter of this controller's solves.
        """
        w = NO_FORCE if disturbance_force is None else v.finite_port_value(
            "MpcController", "disturbance_force", disturbance_force)
        du = None if input_disturbance is None else v.finite_port_value(
            "MpcController", "input_disturbance", input_disturbance)
        if stage_model is not None:
            self._set_stage_model(v.finite_port_value("MpcController", "stage_model", stage_model))
        prev_plan, age = None, self.config.horizon
        if previous is not None:
            prev_plan, age = previous.input_plan, previous.plan_age
        index = self.problem.num_solves if solve_index is None else solve_index
        return self._solve(x, x_ref, u_ref, w, du, prev_plan, age, index)

    def _set_stage_model(self, packed) -> None:
        if self._stage_model_port is None:
            raise ValueError("stage_model: given, but the controller predicts with the hover model "
                             "(prediction_model: 'hover')")
        A, B, c = unpack_stage_models(packed, self.config.horizon, self.model.num_states, self.model.num_inputs)
        self.problem.set_stage_models(A, B, c)

    def _step(self, context, x, x_ref, u_ref, w, du, age: int, index: int) -> MpcSolution:
        if self._stage_model_port is not None:
            self._set_stage_model(v.finite_port_value(
                "MpcController", "stage_model", self._stage_model_port.Eval(context)))
        return self._solve(x, x_ref, u_ref, w, du, lambda: self._held_input_plan(context), age, index)

    def _solve(self, x, x_ref, u_ref, w, du, previous, age: int, index: int) -> MpcSolution:
        """The step; ``previous``: the last input plan, None, or a function returning it (read only on a
        fallback)."""
        start = time.perf_counter()
        cfg, problem = self.config, self.problem
        xs, us = problem.stage_references(x_ref, u_ref)
        if type(x) is not _ndarray or not self.checks_state:
            x = v.finite_port_value("MpcController", "state", x)
        period = cfg.fault_injection_period
        if period and (index + 1) % period == 0:
            v.finite_port_value("MpcController", "state", x)
            problem.num_solves += 1
            problem.record_step(x, xs, us, w, du)
            status, detail, level = MpcStatus.SOLVER_FAILED, "injected fault", problem.last_level
        else:
            outcome = problem.solve(x, xs, us, w, du)
            status, detail, level = outcome.status, outcome.detail, problem.last_level
            if detail is NON_FINITE_DATA:  # the back end found θ non-finite: x, or values that overflow
                v.finite_port_value("MpcController", "state", x)
            if status <= MpcStatus.INACCURATE and outcome.input_plan is not None:
                return MpcSolution(self._applied(outcome.input_plan[0]), outcome.plan, outcome.input_plan,
                                   outcome.cost, status, Fallback.NONE, time.perf_counter() - start, level, 0, detail,
                                   outcome.theta, outcome.prediction)
        if cfg.fallback == "strict":
            raise MpcInfeasibleError(self.diagnose(x, xs, us, status, detail))
        N = cfg.horizon
        prev_input_plan = previous() if callable(previous) else previous
        if cfg.fallback == "shift_then_lqr" and prev_input_plan is not None and age + 1 < N:
            age += 1
            inputs = np.asarray(prev_input_plan, float).reshape(N, 4)[age:]
            fallback = Fallback.SHIFTED_PLAN
        else:
            age, inputs, fallback = N, np.zeros((0, 4)), Fallback.CLIPPED_LQR
        plan, input_plan = self._rollout(x, inputs, xs, us, w, du)
        # The stored plan keeps its original indexing so that ``age`` still points into it.
        stored = np.asarray(prev_input_plan, float).reshape(N, 4) if fallback == Fallback.SHIFTED_PLAN else input_plan
        return MpcSolution(u=input_plan[0], plan=plan, input_plan=stored, cost=np.nan, status=status,
                           fallback=fallback, solve_time=time.perf_counter() - start, level=level,
                           plan_age=age, detail=detail)

    def _applied(self, u0: np.ndarray) -> np.ndarray:
        """u_0 itself when it is inside the input box (the solver's own bounds), else its projection onto 𝕌."""
        box = self._box
        if box is not None:  # four floats compared in Python: cheaper than any array test
            a, b, c, d = u0.tolist()
            if box[0] <= a <= box[1] and box[2] <= b <= box[3] and box[4] <= c <= box[5] and box[6] <= d <= box[7]:
                return u0
        return project_input(self.model, u0, self.config.input_constraints)

    def _rollout(self, x, inputs, xs, us, w, du):
        """Predict (with the hover model) the given inputs, then the clipped LQR law; all inputs in 𝕌."""
        N, K, kind = self.config.horizon, self.problem.lqr.K, self.config.input_constraints
        plan, input_plan = [np.asarray(x, float)], []
        for k in range(N):
            if k < len(inputs):
                u = inputs[k]
            else:
                u = us[k] + K @ (plan[-1] - xs[k])
            u = project_input(self.model, u, kind)
            input_plan.append(u)
            plan.append(self.model.step(plan[-1], u if du is None else u + du, w))
        return np.array(plan), np.array(input_plan)

    def diagnose(self, x, xs, us, status, detail) -> str:
        """A sentence on why a step could not be solved (for strict mode)."""
        model, N = self.model, self.config.horizon
        if status == MpcStatus.SOLVER_FAILED and detail == "injected fault":
            return "MpcController: solve reported as failed by fault injection (fault_injection_period)"
        x1_free = model.step(x, model.u_op)
        for i in model.bounded_states:
            if not np.any(model.B[i]):  # x_1[i] does not depend on u_0
                if not (model.x_lower[i] <= x1_free[i] <= model.x_upper[i]):
                    return (f"MpcController: infeasible: {STATE_LABELS[i]} of the first predicted step is "
                            f"{x1_free[i]:.4g}, outside [{model.x_lower[i]:.4g}, {model.x_upper[i]:.4g}] "
                            f"whatever the input (start state x = {np.array2string(x, precision=3)})")
        if self.problem.state_set.violation(xs[N]) > 0 or self.problem.input_set.violation(us[N]) > 0:
            return "MpcController: infeasible: the target (x_ref, u_ref) itself violates the state or input bounds"
        if self.config.has_terminal_set and self.problem.terminal_level(xs[N], us[N]) <= 0:
            return "MpcController: infeasible: the terminal set is empty (level c = 0: the target lies on a bound)"
        what = "reported infeasible" if status == MpcStatus.INFEASIBLE else f"failed ({detail})"
        extra = " and reach the terminal set" if self.config.has_terminal_set else ""
        return (f"MpcController: the solver {what}: no input sequence keeps the state and input bounds{extra} "
                f"within N = {N} steps from x = {np.array2string(x, precision=3)}")


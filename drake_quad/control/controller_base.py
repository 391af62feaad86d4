"""The Drake side shared by MpcController and LqrController: ports, held outputs, step kinds.

A controller here is a discrete-time system: a periodic update every dt (first at
t = 0) reads the input ports, computes one *step* (``ControllerStep``), and stores
it in discrete state; the outputs are that state (zero-order hold), in the style
of Drake's own controllers (``DeclareStateOutputPort``).
"""

from __future__ import annotations

import enum
from typing import Protocol

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel

__all__ = ["ControllerStep", "Fallback", "HeldController", "MpcStatus", "OUTPUT_PORTS"]


class MpcStatus(enum.IntEnum):
    """What the step of a controller found (the ``status`` port carries the number)."""

    OPTIMAL = 0
    INACCURATE = 1  # the solver stopped at its tolerance limit; its solution is used
    INFEASIBLE = 2  # no admissible input sequence exists; a fallback is applied
    SOLVER_FAILED = 3  # iteration limit, numerical trouble, or an injected fault; fallback
    UNCONSTRAINED = 4  # the LQR baseline: nothing was solved


class Fallback(enum.IntEnum):
    """Where the applied input came from (the ``fallback`` port carries the number)."""

    NONE = 0  # this step's optimal solution
    SHIFTED_PLAN = 1  # the previous plan, shifted by one more step
    CLIPPED_LQR = 2  # u_ref + K(x − x_ref), projected onto 𝕌


class ControllerStep(Protocol):
    """What one update of a HeldController produces (MpcSolution, LqrStep).

    u (4,): absolute input to apply. plan ((N+1)×12), input_plan (N×4): the prediction.
    cost: the step's optimal value (NaN when a fallback was applied).
    status: MpcStatus; fallback: Fallback; solve_time: s; plan_age: steps the stored
    input plan has been shifted (N: none stored).
    """

    u: np.ndarray
    plan: np.ndarray
    input_plan: np.ndarray
    cost: float
    status: MpcStatus
    fallback: Fallback
    solve_time: float
    plan_age: int


INPUT_PORTS = ("state", "x_ref", "u_ref", "disturbance_force", "input_disturbance")
OUTPUT_PORTS = ("u", "status", "fallback", "fallback_count", "solve_time", "cost", "plan", "input_plan")


class HeldController(LeafSystem):
    """Shared Drake side of MpcController and LqrController: the ports, the held
    outputs, and a periodic update that validates the inputs and calls ``_step``. Its ports
are INPUT_PORTS and OUTPUT_PORTS (the subclasses' ``.. pydrake_system::`` blocks draw them).

    Input ports:
        state (12): measured plant state x, absolute.
        x_ref (12, or (N+1)·12 with per-stage references): target state(s), absolute.
        u_ref (4, or (N+1)·4 with per-stage references): target input(s), absolute (N, N, N, N·m).
        disturbance_force (3): estimated external force ŵ in the world frame, N,
            added to the prediction through B_force (the input-disturbance model).
            Optional: zero when not connected.
        input_disturbance (4): estimated offset δû of the applied input, (N, N, N, N·m): the
            plant is predicted to act on u + δû (a thrust deficit from an unknown mass, say).
            Optional: zero when not connected.

    Output ports (all held in discrete state, updated every dt from t = 0):
        u (4): absolute input [u1 (N), u2 (N), u3 (N), u4 (N·m)]; u_op before the first update.
        status (1): MpcStatus of the last step.
        fallback (1): Fallback used for the last input.
        fallback_count (1): number of steps so far that used a fallback.
        solve_time (1): wall time of the last step, s.
        cost (1): the last step's optimal value (NaN after a fallback, and before the first update).
        plan ((N+1)·12): predicted states x_0 … x_N, row-major.
        input_plan (N·4): predicted inputs u_0 … u_{N−1}, row-major.

    A non-finite value on an input port raises ValueError naming the port.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, *, horizon: int, per_stage_references: bool, initial_status: int):
        super().__init__()
        self.model = model
        N, n, m = horizon, model.num_states, model.num_inputs
        self.horizon = N
        self._state_port = self.DeclareVectorInputPort("state", n)
        self._xref_port = self.DeclareVectorInputPort("x_ref", n * (N + 1) if per_stage_references else n)
        self._uref_port = self.DeclareVectorInputPort("u_ref", m * (N + 1) if per_stage_references else m)
        self._force_port = self.DeclareVectorInputPort("disturbance_force", 3)
        self._input_disturbance_port = self.DeclareVectorInputPort("input_disturbance", m)

        u0 = np.asarray(model.u_op, float)
        self._u_idx = self.DeclareDiscreteState(u0)
        self._status_idx = self.DeclareDiscreteState(np.array([float(initial_status)]))
        self._fallback_idx = self.DeclareDiscreteState(np.zeros(1))
        self._count_idx = self.DeclareDiscreteState(np.zeros(1))
        self._time_idx = self.DeclareDiscreteState(np.zeros(1))
        self._cost_idx = self.DeclareDiscreteState(np.full(1, np.nan))
        self._plan_idx = self.DeclareDiscreteState(np.tile(np.asarray(model.x_op, float), N + 1))
        self._uplan_idx = self.DeclareDiscreteState(np.tile(u0, N))
        # [age of the stored input plan (N = none), number of steps so far]
        self._book_idx = self.DeclareDiscreteState(np.array([float(N), 0.0]))
        indices = (self._u_idx, self._status_idx, self._fallback_idx, self._count_idx, self._time_idx,
                   self._cost_idx, self._plan_idx, self._uplan_idx)
        for name, idx in zip(OUTPUT_PORTS, indices, strict=True):
            self.DeclareStateOutputPort(name, idx)
        self.DeclarePeriodicDiscreteUpdateEvent(model.dt, 0.0, self._update)

    # -- named port accessors (Drake style) ---------------------------------------

    def get_input_port_state(self):
        return self._state_port

    def get_input_port_x_ref(self):
        return self._xref_port

    def get_input_port_u_ref(self):
        return self._uref_port

    def get_input_port_disturbance_force(self):
        return self._force_port

    def get_input_port_input_disturbance(self):
        return self._input_disturbance_port

    def get_output_port_u(self):
        return self.GetOutputPort("u")

    def get_output_port_status(self):
        return self.GetOutputPort("status")

    def get_output_port_fallback(self):
        return self.GetOutputPort("fallback")

    def get_output_port_fallback_count(self):
        return self.GetOutputPort("fallback_count")

    def get_output_port_solve_time(self):
        return self.GetOutputPort("solve_time")

    def get_output_port_cost(self):
        return self.GetOutputPort("cost")

    def get_output_port_plan(self):
        return self.GetOutputPort("plan")

    def get_output_port_input_plan(self):
        return self.GetOutputPort("input_plan")

    # -- the update -----------------------------------------------------------------

    def _step(self, context, x, x_ref, u_ref, w, du, prev_input_plan, age: int, index: int) -> ControllerStep:
        raise NotImplementedError

    def _update(self, context, discrete_state):
        name = type(self).__name__
        x = v.finite_port_value(name, "state", self._state_port.Eval(context))
        x_ref = v.finite_port_value(name, "x_ref", self._xref_port.Eval(context))
        u_ref = v.finite_port_value(name, "u_ref", self._uref_port.Eval(context))
        w = self._force_port.Eval(context) if self._force_port.HasValue(context) else np.zeros(3)
        w = v.finite_port_value(name, "disturbance_force", w)
        du = None
        if self._input_disturbance_port.HasValue(context):
            du = v.finite_port_value(name, "input_disturbance", self._input_disturbance_port.Eval(context))
        age, index = context.get_discrete_state(self._book_idx).get_value()
        prev = context.get_discrete_state(self._uplan_idx).get_value()
        step = self._step(context, x, x_ref, u_ref, w, du, prev, int(age), int(index))
        count = context.get_discrete_state(self._count_idx).get_value()[0] + (step.fallback != Fallback.NONE)
        values = (
            (self._u_idx, step.u), (self._status_idx, [float(step.status)]),
            (self._fallback_idx, [float(step.fallback)]), (self._count_idx, [count]),
            (self._time_idx, [step.solve_time]), (self._cost_idx, [step.cost]),
            (self._plan_idx, step.plan.ravel()), (self._uplan_idx, step.input_plan.ravel()),
            (self._book_idx, [float(step.plan_age), index + 1.0]),
        )
        for idx, value in values:
            discrete_state.get_mutable_vector(idx).SetFromVector(np.asarray(value, float))

"""The Drake side shared by MpcController and LqrController: ports, held outputs, step kinds.

A controller here is a discrete-time system: a periodic update every dt (first at
t = 0) reads the input ports, computes one *step* (``ControllerStep``), and stores
it in discrete state; the outputs are that state (zero-order hold), in the style
of Drake's own controllers (``DeclareStateOutputPort``), except ``plan``, which is
computed from that state when read.
"""

from __future__ import annotations

import enum
from typing import Protocol

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel

__all__ = ["ControllerStep", "Fallback", "HeldController", "MpcStatus", "NO_FORCE", "OUTPUT_PORTS"]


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
    input plan has been shifted (N: none stored). theta: None, or θ = [x_0, ŵ, δû, 1] when
    the plan is ``_plan_prediction.states(theta, input_plan)`` (the controller's prediction).
    """

    u: np.ndarray
    plan: np.ndarray
    input_plan: np.ndarray
    cost: float
    status: MpcStatus
    fallback: Fallback
    solve_time: float
    plan_age: int
    theta: np.ndarray | None  # set when ``plan`` is computed from it (see HeldController._calc_plan)


NO_FORCE = np.zeros(3)  # the disturbance_force of a step without one (read-only; the MPC tests for it by identity)
NO_FORCE.setflags(write=False)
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

    Output ports (held in discrete state, updated every dt from t = 0; ``plan`` is computed from
    that state when read):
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
        self._uplan_idx = self.DeclareDiscreteState(np.tile(u0, N))
        # One group for what only this system reads, written once per update (each write through
        # pydrake costs as much as a small numpy operation): HELD_FIELDS, then θ = [x_0, ŵ, δû, 1] of
        # a step whose plan is left to ``_plan_prediction``, then the plan of a step that made its own.
        nv = n + np.shape(model.B_force)[1] + m + 1
        self._theta_part = slice(len(HELD_FIELDS), len(HELD_FIELDS) + nv)
        self._plan_part = slice(self._theta_part.stop, self._theta_part.stop + n * (N + 1))
        held = np.zeros(self._plan_part.stop)
        held[:len(HELD_FIELDS)] = (N, 0.0, 0.0, initial_status, Fallback.NONE, 0.0)
        held[self._plan_part] = np.tile(np.asarray(model.x_op, float), N + 1)
        self._held_idx = self.DeclareDiscreteState(held)
        self._held_scratch = held.copy()  # assembled here, then copied into the context's group
        self._scalar = np.zeros(1)
        self._plan_prediction = None  # set by a subclass whose steps leave their plan to be computed
        self.checks_state = False  # True in a subclass whose _step checks the state itself
        indices = (self._u_idx, self._status_idx, self._fallback_idx, self._count_idx, self._time_idx,
                   self._cost_idx, None, self._uplan_idx)
        for name, idx in zip(OUTPUT_PORTS, indices, strict=True):
            if idx is None:  # the plan: computed when read
                self.DeclareVectorOutputPort(name, n * (N + 1), weak_calc(self._calc_plan),
                                             prerequisites_of_calc={self.xd_ticket()})
            else:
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

    def _calc_plan(self, context, output):
        state = context.get_discrete_state()
        held = state.get_value(self._held_idx)
        if held[_LAZY]:
            inputs = state.get_value(self._uplan_idx)
            output.SetFromVector(self._plan_prediction.states(held[self._theta_part], inputs).ravel())
        else:
            output.SetFromVector(held[self._plan_part])

    def _held_input_plan(self, context) -> np.ndarray:
        """The input plan held in ``context`` (the previous step's), flat."""
        return context.get_discrete_state(self._uplan_idx).get_value()

    def _step(self, context, x, x_ref, u_ref, w, du, age: int, index: int) -> ControllerStep:
        """One step from the (checked) state x, disturbance estimates w (``NO_FORCE``: none) and du
        (None: none), and the references as read from their ports (unchecked); ``age``: of the held
        input plan (``_held_input_plan``), ``index``: of this step."""
        raise NotImplementedError

    def _update(self, context, discrete_state):
        name = type(self).__name__
        x = self._state_port.Eval(context)
        if not self.checks_state:
            x = v.finite_port_value(name, "state", x)
        x_ref = self._xref_port.Eval(context)  # checked by _step when they change
        u_ref = self._uref_port.Eval(context)
        w = NO_FORCE
        if self._force_port.HasValue(context):
            w = v.finite_port_value(name, "disturbance_force", self._force_port.Eval(context))
        du = None
        if self._input_disturbance_port.HasValue(context):
            du = v.finite_port_value(name, "input_disturbance", self._input_disturbance_port.Eval(context))
        age, index, _, status, fallback, count = context.get_discrete_state(self._held_idx).get_value()[
            :len(HELD_FIELDS)].tolist()
        step = self._step(context, x, x_ref, u_ref, w, du, int(age), int(index))
        theta = step.theta
        held = self._held_scratch
        if step.fallback:
            count += 1.0
        held[:len(HELD_FIELDS)] = (step.plan_age, index + 1.0, theta is not None, step.status, step.fallback, count)
        if theta is None:
            held[self._plan_part] = step.plan.ravel()
        else:
            held[self._theta_part] = theta
        # The discrete state arrives holding the current values: write only what changed.
        discrete_state.set_value(self._held_idx, held)
        discrete_state.set_value(self._u_idx, step.u)
        discrete_state.set_value(self._uplan_idx, step.input_plan.ravel())
        scalar = self._scalar
        for idx, value, changed in ((self._status_idx, step.status, step.status != status),
                                    (self._fallback_idx, step.fallback, step.fallback != fallback),
                                    (self._count_idx, count, step.fallback != Fallback.NONE),
                                    (self._time_idx, step.solve_time, True), (self._cost_idx, step.cost, True)):
            if changed:
                scalar[0] = value
                discrete_state.set_value(idx, scalar)


# The first entries of the held group (HeldController._held_idx).
HELD_FIELDS = ("age", "index", "lazy", "status", "fallback", "count")
_LAZY = HELD_FIELDS.index("lazy")

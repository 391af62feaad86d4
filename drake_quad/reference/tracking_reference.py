"""TrackingReference: the flat full-state reference of a trajectory, per MPC stage, offset-free.

For a trajectory (position and yaw; ``trajectories.ReferenceTrajectory``), the
reference of stage k = 0…N at control time t is the flat state and input
(``flatness.flat_state_input``) of the flat outputs at t + k·dt: position, velocity,
attitude, body rates, thrust and torques that make the nominal plant follow the
trajectory exactly. Outside the trajectory's time range the reference is held (its
first point before start_time, hover at its final point after end_time).

The law that keeps the loop offset-free, with the disturbance estimate d̂ (3) of this
tick held over the horizon:

* output model (d̂ in m; the sensor reads y = C·x + d): the true position must reach
  y_ref − d̂ for the measured output to reach y_ref, so every stage's position is
  p(t + k·dt) − d̂; nothing else changes (a constant offset needs no force);
* input (force) model (d̂ in N, a world-frame force on the body): every stage's
  thrust and attitude compensate it. Two laws (``force_law``):

  - "model" (the default): the flat reference of the nominal trajectory plus the
    steady-state shift that compensates d̂ in the controller's own linear model,
    (Δx, Δu) = M⁺ [B_force·d̂; 0] with M = [I − A, −B; C, 0] (what the target selection
    of eq. (8) adds for d̂: a tilt into the force and a thrust change, the output kept).
    The observer estimates d̂ with that same model, so at any steady state the
    reference is an equilibrium of the model the MPC predicts with, and the loop is
    offset-free (the standard argument of offset-free MPC); on a moving reference what
    remains is of second order (speed² × force; measured 0.2 mm on a 0.5 m/s circle in
    a 0.58 N wind).
  - "flat": the exact nonlinear compensation, flat_state_input(…, force = d̂): thrust
    vector m(p̈ + g·e3) − d̂. Exact if d̂ were the true force, but the hover model's
    observer biases d̂ by the model's own error at a tilted equilibrium, so the reference
    is not an equilibrium of the MPC's model: measured 3.4 mm of steady offset in hover
    and 4.4 mm on a 1 m/s circle, against 0.9 mm and 1.9 mm with "model". It is the law
    for a model linearized along the reference, where the two agree to first order.
    The vertical part of the force used is capped so that the thrust keeps pointing at
    least ``MIN_THRUST_FRACTION``·m·g upwards at every stage (an estimate that large only
    arises in a diverging flight, where the attitude would otherwise be undefined);
* none: d̂ is not used.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.model.disturbance_models import DISTURBANCE_MODELS
from drake_quad.model.linear_model import LinearModel
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import NUM_INPUTS, NUM_STATES, POSITION
from drake_quad.reference.flatness import FlatReference, flat_state_input
from drake_quad.reference.trajectories import ReferenceTrajectory

__all__ = [
    "FORCE_LAWS",
    "MIN_THRUST_FRACTION",
    "TrackingReference",
    "trajectory_reference",
]

MIN_THRUST_FRACTION = 0.1  # smallest vertical thrust (× m·g) the "flat" force compensation may leave
FORCE_LAWS = ("model", "flat")


def trajectory_reference(trajectory: ReferenceTrajectory, t, params: QuadrotorParams | None = None, *,
                         force=None) -> FlatReference:
    """The flat state and input of ``trajectory`` at time(s) t (s), held outside its range.

    state t.shape + (12,), input t.shape + (4,) (see ``flatness.FlatReference``); ``force``
    (3,) N is a constant world-frame force to compensate. This is what a controller that
    linearizes the plant along the reference needs: (x_ref, u_ref) at any times, e.g. once
    on the whole tick grid before the flight.
    """
    if not isinstance(trajectory, ReferenceTrajectory):
        raise ValueError(f"trajectory: must be a ReferenceTrajectory, got {type(trajectory).__name__}")
    derivs, yaw = trajectory.flat_outputs(t)
    return flat_state_input(derivs, yaw, params, force=force)


def _force_shift_matrix(model: LinearModel) -> np.ndarray:
    """(16×3): d̂ ↦ (Δx, Δu), the least-norm change of the model's steady state that
    compensates a force d̂ and keeps the output: [I − A, −B; C, 0] [Δx; Δu] = [B_force d̂; 0]."""
    n, m = model.num_states, model.num_inputs
    A, B, C, Bf = (np.asarray(a) for a in (model.A, model.B, model.C, model.B_force))
    M = np.block([[np.eye(n) - A, -B], [C, np.zeros((C.shape[0], m))]])
    return np.linalg.pinv(M)[:, :n] @ Bf


class TrackingReference(LeafSystem):
    """Per-stage flat references x_ref, u_ref for an MPC with preview (see the module docstring).

    .. pydrake_system::

        name: TrackingReference
        input_ports:
        - d_hat
        - input_disturbance
        output_ports:
        - x_ref
        - u_ref
        - y_ref

    Input ports:
        input_disturbance (4): an estimated offset δû of the applied input (N, N, N, N·m; e.g.
            the thrust deficit of an unknown mass): every stage's u_ref is lowered by it, so that
            the input the plant acts on, u + δû, is the flat one. Optional: zero when not
            connected.
        d_hat (3): disturbance estimate (m for the output model, N for the input model).
            Optional: zero when not connected.

    Output ports (direct feedthrough of time and d_hat; computed once per tick):
        x_ref ((N+1)·12): absolute states of stages k = 0…N, stage-major (entries
            12k…12k+11 are stage k: position m, velocity m/s, φ, θ, ψ rad, body rates rad/s).
        u_ref ((N+1)·4): absolute inputs of stages k = 0…N (N, N, N, N·m).
        y_ref (3): the trajectory's position at the context's time, m (for logging).

    Args:
        trajectory: the ReferenceTrajectory (any profile; min_snap is the one whose
            derivatives up to snap are continuous, so its reference is dynamically
            consistent everywhere; bang_bang's attitude jumps where its acceleration does).
        model: the controller's linear model: its params (the nominal quadrotor) give the
            flat reference, its dt the stage spacing, and its A, B, B_force, C the
            "model" force law.
        horizon: N ≥ 0 (N = 0: one stage, for a controller without preview, e.g. the LQR).
        disturbance_model: "output", "input" or "none" (how d_hat is used).
        force_law: "model" or "flat", for the input model (see the module docstring).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, trajectory: ReferenceTrajectory, model: LinearModel, *, horizon: int,
                 disturbance_model: str = "none", force_law: str = "model"):
        super().__init__()
        if not isinstance(trajectory, ReferenceTrajectory):
            raise ValueError(f"trajectory: must be a ReferenceTrajectory, got {type(trajectory).__name__}")
        if not isinstance(model, LinearModel):
            raise ValueError(f"model: must be a LinearModel, got {type(model).__name__}")
        self.trajectory, self.model = trajectory, model
        self.params = model.params
        self.dt = model.dt
        self.horizon = v.positive_int("horizon", horizon, minimum=0)
        self.disturbance_model = v.one_of("disturbance_model", disturbance_model, DISTURBANCE_MODELS)
        self.force_law = v.one_of("force_law", force_law, FORCE_LAWS)
        self._force_shift = _force_shift_matrix(model)
        self.stages = self.horizon + 1
        self._offsets = self.dt * np.arange(self.stages)
        self._stage_index = np.arange(self.stages)
        self._build_grid()
        self._key, self._value = None, None
        self._d_hat = self.DeclareVectorInputPort("d_hat", 3)
        self._input_disturbance = self.DeclareVectorInputPort("input_disturbance", NUM_INPUTS)
        self._x_ref = self.DeclareVectorOutputPort(
            "x_ref", BasicVector(NUM_STATES * self.stages), weak_calc(self._calc_x_ref))
        self._u_ref = self.DeclareVectorOutputPort(
            "u_ref", BasicVector(NUM_INPUTS * self.stages), weak_calc(self._calc_u_ref))
        self._y_ref = self.DeclareVectorOutputPort(
            "y_ref", BasicVector(3), weak_calc(self._calc_y_ref), prerequisites_of_calc={self.time_ticket()})

    def _calc_x_ref(self, context, output):
        output.SetFromVector(self._stages(context)[0])

    def _calc_u_ref(self, context, output):
        output.SetFromVector(self._stages(context)[1])

    def _calc_y_ref(self, context, output):
        output.SetFromVector(self.trajectory.position(context.get_time()))

    # -- the law ---------------------------------------------------------------------------

    def reference(self, t: float, d_hat=None, input_disturbance=None) -> tuple[np.ndarray, np.ndarray]:
        """The per-stage reference at time t (s) for the estimate d_hat (3; default zero) and
        the input offset δû (4; default zero): (x_ref (N+1, 12), u_ref (N+1, 4)), new arrays.

        On the control grid (t a multiple of dt, as at every tick) the nominal flat
        reference comes from a table computed once over the whole trajectory, so a tick
        costs a few microseconds; elsewhere, and for the "flat" force law (which depends on
        d̂ nonlinearly), the flat map is evaluated for the N + 1 stage times.
        """
        t = v.real_scalar("t", t)
        d_hat = np.zeros(3) if d_hat is None else v.finite_port_value("TrackingReference", "d_hat", d_hat)
        compensate = self.disturbance_model == "input" and d_hat.any()
        flat_law = compensate and self.force_law == "flat"
        rows = None if flat_law else self._grid_rows(t)
        if rows is not None:
            state, inputs = self._grid_state[rows], self._grid_input[rows]  # fancy indexing: copies
        else:
            derivs, yaw = self.trajectory.flat_outputs(t + self._offsets)
            force = self._capped_force(derivs[2], d_hat) if flat_law else None
            ref = flat_state_input(derivs, yaw, self.params, force=force)
            state, inputs = ref.state, ref.input
        if compensate and self.force_law == "model":
            shift = self._force_shift @ d_hat
            state += shift[:NUM_STATES]
            inputs += shift[NUM_STATES:]
        if self.disturbance_model == "output" and d_hat.any():
            state[:, POSITION] -= d_hat
        if input_disturbance is not None:
            inputs -= v.finite_port_value("TrackingReference", "input_disturbance", input_disturbance)
        return state, inputs

    def _build_grid(self):
        """The nominal flat reference at every grid time j·dt from just before start_time to
        just after end_time (held beyond: a tick's later stages clamp to the last row)."""
        traj, dt = self.trajectory, self.dt
        self._j0 = math.floor(traj.start_time / dt)
        self._j1 = math.ceil(traj.end_time / dt) + 1
        ref = trajectory_reference(traj, dt * np.arange(self._j0, self._j1 + 1), self.params)
        self._grid_state, self._grid_input = ref.state, ref.input
        self._grid_state.setflags(write=False)
        self._grid_input.setflags(write=False)

    def _grid_rows(self, t: float):
        """Table rows of the N + 1 stages at time t, or None when t is off the grid."""
        j = round(t / self.dt)
        if abs(t - j * self.dt) > 1e-9 * max(1.0, abs(t)):
            return None
        return np.clip(j + self._stage_index, self._j0, self._j1) - self._j0

    def _capped_force(self, acceleration: np.ndarray, d_hat: np.ndarray) -> np.ndarray:
        m, g = self.params.mass, self.params.gravity
        # t_z = m(p̈_z + g) − w_z ≥ MIN_THRUST_FRACTION·m·g at every stage.
        w_z_max = float(np.min(m * (acceleration[:, 2] + g))) - MIN_THRUST_FRACTION * m * g
        force = d_hat.copy()
        force[2] = min(force[2], w_z_max)
        return force

    def _stages(self, context):
        t = context.get_time()
        d_hat = self._d_hat.Eval(context) if self._d_hat.HasValue(context) else np.zeros(3)
        du = self._input_disturbance.Eval(context) if self._input_disturbance.HasValue(context) else None
        key = (t, d_hat.tobytes(), None if du is None else du.tobytes())
        if key != self._key:  # x_ref and u_ref share one evaluation per tick
            state, inputs = self.reference(t, d_hat, du)
            self._value = (state.ravel(), inputs.ravel())
            self._key = key
        return self._value

    # -- the table -----------------------------------------------------------------------------

    @property
    def grid_times(self) -> np.ndarray:
        """The control-grid times j·dt (s) of the precomputed nominal reference (J,): from the
        last grid time ≤ start_time to the first one after end_time. A model linearized along
        the reference (``ReferenceLinearization``) built on these rows sees exactly the
        reference this system serves."""
        return self.dt * np.arange(self._j0, self._j1 + 1)

    @property
    def grid_states(self) -> np.ndarray:
        """The nominal flat states at ``grid_times`` (J×12), read-only."""
        return self._grid_state

    @property
    def grid_inputs(self) -> np.ndarray:
        """The nominal flat inputs at ``grid_times`` (J×4), read-only."""
        return self._grid_input

    # -- ports -------------------------------------------------------------------------------

    def get_input_port_d_hat(self):
        return self._d_hat

    def get_input_port_input_disturbance(self):
        return self._input_disturbance

    def get_output_port_x_ref(self):
        return self._x_ref

    def get_output_port_u_ref(self):
        return self._u_ref

    def get_output_port_y_ref(self):
        return self._y_ref

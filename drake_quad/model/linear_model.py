"""The hover linearization of QuadrotorPlant, discretized by Drake (eq. (5)).

A and B are never typed by hand: Drake's ``Linearize`` differentiates the plant
with AutoDiffXd, and ``DiscreteTimeApproximation`` discretizes it, either by
one explicit-Euler step of length dt (eq. (5): A = I + dt·∂f/∂x, B = dt·∂f/∂u)
or exactly with a zero-order hold (matrix exponential).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pydrake.systems.analysis import DiscreteTimeApproximation, SimulatorConfig
from pydrake.systems.primitives import Linearize, LinearSystem

from drake_quad.io import validation as v
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.model.state import NUM_INPUTS, NUM_STATES, PITCH, ROLL, YAW

__all__ = [
    "DEFAULT_ANGLE_LIMIT",
    "DISCRETIZATIONS",
    "LinearModel",
    "hover_linear_model",
]

DISCRETIZATIONS = ("euler", "zoh")
DEFAULT_ANGLE_LIMIT = np.pi / 9  # rad: the paper's |φ|, |θ| ≤ 20°


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class LinearModel:
    """Discrete linear model about hover, in deviations from (x_op, u_op):

        x⁺ − x_op = A (x − x_op) + B (u − u_op) + B_force · f_ext,     y = C x.

    Attributes:
        A (12×12), B (12×4): the dynamics; B_force (12×3): world-frame force (N) input.
        C (3×12): picks the position (m) out of the state.
        x_op (12,), u_op (4,): the hover point (u_op = [m·g, 0, 0, 0]; x_op is zero
            but for its yaw, the ``yaw`` the model was linearized at).
        dt: sampling period, s.
        discretization: "euler" (eq. (5)) or "zoh".
        x_lower, x_upper (12,): state bounds (absolute; ±inf where unbounded);
            the paper bounds only roll and pitch, |φ|, |θ| ≤ π/9.
        du_lower, du_upper (4,): input bounds as deviations from u_op, from the
            rotor limit: [−m·g, −K_f·Ω_max², −K_f·Ω_max², −2·K_M·Ω_max²] to
            [4·K_f·Ω_max², K_f·Ω_max², K_f·Ω_max², 2·K_M·Ω_max²] (the published
            code's numbers; see docs/choices.md).
        params: the quadrotor the model was derived from.

    Arrays are read-only.
    """

    A: np.ndarray
    B: np.ndarray
    B_force: np.ndarray
    C: np.ndarray
    x_op: np.ndarray
    u_op: np.ndarray
    dt: float
    discretization: str
    x_lower: np.ndarray
    x_upper: np.ndarray
    du_lower: np.ndarray
    du_upper: np.ndarray
    params: QuadrotorParams

    @property
    def num_states(self) -> int:
        return self.A.shape[0]

    @property
    def num_inputs(self) -> int:
        return self.B.shape[1]

    @cached_property
    def u_lower(self) -> np.ndarray:
        """Absolute lower input bound, u_op + du_lower (read-only)."""
        return _frozen(self.u_op + self.du_lower)

    @cached_property
    def u_upper(self) -> np.ndarray:
        """Absolute upper input bound, u_op + du_upper (read-only)."""
        return _frozen(self.u_op + self.du_upper)

    @property
    def bounded_states(self) -> np.ndarray:
        """Indices of the states with a finite bound (roll and pitch by default)."""
        return np.flatnonzero(np.isfinite(self.x_lower) | np.isfinite(self.x_upper))

    def step(self, x, u, f_ext=None) -> np.ndarray:
        """One step of the model in absolute values: x⁺ for state x (12,), input u (4,)
        and an optional world-frame force f_ext (3,), N."""
        dx = self.A @ (np.asarray(x, float) - self.x_op) + self.B @ (np.asarray(u, float) - self.u_op)
        if f_ext is not None:
            dx = dx + self.B_force @ np.asarray(f_ext, float)
        return self.x_op + dx

    def controllability_matrix(self) -> np.ndarray:
        """[B, AB, A²B, …, A^(n−1)B], n × (n·m)."""
        blocks, ab = [], self.B
        for _ in range(self.num_states):
            blocks.append(ab)
            ab = self.A @ ab
        return np.hstack(blocks)

    @property
    def controllability_rank(self) -> int:
        """Numerical rank of the controllability matrix (SVD, relative tolerance 1e-10)."""
        s = np.linalg.svd(self.controllability_matrix(), compute_uv=False)
        return int(np.sum(s > 1e-10 * s[0]))

    @property
    def is_controllable(self) -> bool:
        return self.controllability_rank == self.num_states


def _hover_context(system, params: QuadrotorParams, x_op: np.ndarray):
    context = system.CreateDefaultContext()
    if context.num_continuous_states():
        context.SetContinuousState(x_op)
    else:
        context.SetDiscreteState(x_op)
    system.GetInputPort("u").FixValue(context, params.hover_input)
    system.GetInputPort("external_force").FixValue(context, np.zeros(3))
    return context


def _linearize(system, context, port_name: str):
    return Linearize(
        system,
        context,
        input_port_index=system.GetInputPort(port_name).get_index(),
        output_port_index=system.GetOutputPort("state").get_index(),
    )


def hover_linear_model(
    params: QuadrotorParams | None = None,
    dt: float = 0.1,
    discretization: str = "euler",
    *,
    angle_limit: float = DEFAULT_ANGLE_LIMIT,
    yaw: float = 0.0,
) -> LinearModel:
    """Linearize ``QuadrotorPlant(params)`` at hover and discretize it with period ``dt``.

    Args:
        params: the quadrotor (default: the paper's).
        dt: sampling period, s; finite and > 0.
        discretization: "euler" — one explicit-Euler step, eq. (5) — or "zoh" — exact
            zero-order hold.
        angle_limit: the bound on |φ| and |θ|, rad, in (0, π/2).
        yaw: the hover's yaw ψ_op, rad (finite; default 0). Hover is an equilibrium at
            any yaw, but the model is not the same: roll and pitch tilt the thrust along
            the yawed body axes, so a reference flown at a constant yaw ψ needs the model
            linearized at ψ.

    Raises:
        ValueError: naming the argument, for a bad dt, discretization or angle_limit.
    """
    params = QuadrotorParams() if params is None else params
    dt = v.positive_finite("dt", dt)
    v.one_of("discretization", discretization, DISCRETIZATIONS)
    angle_limit = v.positive_finite("angle_limit", angle_limit)
    if angle_limit >= np.pi / 2:
        raise ValueError(f"angle_limit: must be < π/2 (the Euler angles are singular there), got {angle_limit}")
    x_op = np.zeros(NUM_STATES)
    x_op[YAW] = v.real_scalar("yaw", yaw)

    plant = QuadrotorPlant(params)
    if discretization == "euler":
        config = SimulatorConfig(integration_scheme="explicit_euler", max_step_size=dt, use_error_control=False)
        discrete = DiscreteTimeApproximation(plant, dt, config)
        context = _hover_context(discrete, params, x_op)
        lin_u = _linearize(discrete, context, "u")
        A, B = lin_u.A(), lin_u.B()
        B_force = _linearize(discrete, context, "external_force").B()
    else:
        context = _hover_context(plant, params, x_op)
        lin_u = _linearize(plant, context, "u")
        lin_f = _linearize(plant, context, "external_force")
        both = LinearSystem(lin_u.A(), np.hstack([lin_u.B(), lin_f.B()]), lin_u.C(), np.zeros((NUM_STATES, 7)))
        zoh = DiscreteTimeApproximation(both, dt)
        A, B, B_force = zoh.A(), zoh.B()[:, :NUM_INPUTS], zoh.B()[:, NUM_INPUTS:]

    x_lower = np.full(NUM_STATES, -np.inf)
    x_upper = np.full(NUM_STATES, np.inf)
    x_lower[[ROLL, PITCH]] = -angle_limit
    x_upper[[ROLL, PITCH]] = angle_limit
    max_input = params.max_input
    du_lower = np.array([-params.mass * params.gravity, -max_input[1], -max_input[2], -max_input[3]])

    C = np.zeros((3, NUM_STATES))
    C[:, :3] = np.eye(3)
    return LinearModel(
        A=_frozen(A),
        B=_frozen(B),
        B_force=_frozen(B_force),
        C=_frozen(C),
        x_op=_frozen(x_op),
        u_op=_frozen(params.hover_input),
        dt=dt,
        discretization=discretization,
        x_lower=_frozen(x_lower),
        x_upper=_frozen(x_upper),
        du_lower=_frozen(du_lower),
        du_upper=_frozen(max_input),
        params=params,
    )

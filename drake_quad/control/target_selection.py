"""Optimal Target Selection, eq. (8) as corrected in docs/choices.md.

For an output reference y_ref and a disturbance estimate d̂, the target is the
smallest steady state (in deviations z = (x_r − x_op, u_r − u_op) from hover)

    min ½‖z‖²   s.t.   [I − A, −B; C, 0] z = [B_d d̂; y_ref − d_y − C x_op],   x_r ∈ 𝕏, u_r ∈ 𝕌

with, for the output-disturbance model (the paper's), B_d d̂ = 0 and d_y = d̂,
and for the input (force) model, B_d = B_force and d_y = 0.

The least-norm solution z* = M⁺b (an affine map of y_ref and d̂) is taken when it
satisfies the bounds; otherwise the QP (built once in a MathematicalProgram) is
solved. If no admissible steady state gives y_ref, the nearest admissible target
is returned instead: the admissible (x_r, u_r) that minimizes 10⁶·‖steady-state
residual‖² + ‖C x_r − y_target‖² + 10⁻⁶·‖z‖² (status UNREACHABLE), or, in strict
mode, an error (docs/choices.md says why).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolutionResult
from pydrake.systems.framework import LeafSystem

from drake_quad._systems import weak_calc
from drake_quad.control.constraints import INPUT_CONSTRAINTS, input_polytope, state_polytope
from drake_quad.io import validation as v
from drake_quad.model.disturbance_models import DISTURBANCE_MODELS
from drake_quad.model.linear_model import LinearModel

__all__ = [
    "DISTURBANCE_MODELS",
    "OptimalTargetSelection",
    "OtsStatus",
    "Target",
    "TargetSelector",
    "TargetUnreachableError",
]

_RESIDUAL_WEIGHT, _OUTPUT_WEIGHT, _NORM_WEIGHT = 1e6, 1.0, 1e-6


class OtsStatus(enum.IntEnum):
    EXACT = 0  # least-norm steady state, no bound active
    BOUNDED = 1  # a bound is active; the QP gave the target
    UNREACHABLE = 2  # no admissible steady state gives y_ref: nearest admissible target


class TargetUnreachableError(RuntimeError):
    """Raised by a strict OptimalTargetSelection when y_ref has no admissible steady state."""


@dataclass(frozen=True, eq=False)
class Target:
    """x_ref (12,), u_ref (4,) absolute; status OtsStatus; residual ‖C x_r − y_target‖ (m)."""

    x_ref: np.ndarray
    u_ref: np.ndarray
    status: OtsStatus
    residual: float


class TargetSelector:
    """Eq. (8) for one model, built once; ``select(y_ref, d_hat)`` per call."""

    def __init__(self, model: LinearModel, *, disturbance_model: str = "output",
                 input_constraints: str = "box", strict: bool = False, fast_path: bool = True):
        v.one_of("disturbance_model", disturbance_model, DISTURBANCE_MODELS)
        self.fast_path = bool(fast_path)
        v.one_of("input_constraints", input_constraints, INPUT_CONSTRAINTS)
        self.model, self.disturbance_model, self.strict = model, disturbance_model, bool(strict)
        n, m = model.num_states, model.num_inputs
        A, B, C = (np.asarray(a) for a in (model.A, model.B, model.C))
        self._M = np.block([[np.eye(n) - A, -B], [C, np.zeros((C.shape[0], m))]])
        self._M_pinv = np.linalg.pinv(self._M)
        if np.linalg.matrix_rank(self._M) < self._M.shape[0]:
            raise ValueError("model: [I − A, −B; C, 0] is not full row rank; no target for some y_ref")
        xs, us = state_polytope(model), input_polytope(model, input_constraints)
        # Admissible z: G z ≤ h.
        self._G = np.block([[xs.G, np.zeros((xs.G.shape[0], m))], [np.zeros((us.G.shape[0], n)), us.G]])
        self._h = np.concatenate([xs.h - xs.G @ model.x_op, us.h - us.G @ model.u_op])
        self._build_programs(n, m)
        self._build_affine_map()
        self._memo_key, self._memo = None, None

    def _build_affine_map(self) -> None:
        """The least-norm steady state as an affine map: z = y·Kyᵀ + d̂·Kdᵀ + z0 (rows of stages)."""
        n = self.model.num_states
        C, x_op = np.asarray(self.model.C), np.asarray(self.model.x_op)
        Ky = self._M_pinv[:, n:]  # z = M⁺b with b = [B_d d̂; y − C x_op − d_y]
        if self.disturbance_model == "output":
            Kd = -Ky
        elif self.disturbance_model == "input":
            Kd = self._M_pinv[:, :n] @ np.asarray(self.model.B_force)
        else:
            Kd = np.zeros_like(Ky)
        self.Ky_T, self.Kd_T = np.ascontiguousarray(Ky.T), np.ascontiguousarray(Kd.T)
        self.z0 = -Ky @ (C @ x_op)
        self.G_T = np.ascontiguousarray(self._G.T)
        self.h_tolerance = self._h + 1e-12  # a least-norm z with G z ≤ this is the QP's optimum

    def _build_programs(self, n, m):
        nz = n + m
        # The bounded QP of eq. (8).
        self._qp = MathematicalProgram()
        z = self._qp.NewContinuousVariables(nz, "z")
        self._qp.AddQuadraticCost(np.eye(nz), np.zeros(nz), z, is_convex=True)
        self._qp_eq = self._qp.AddLinearEqualityConstraint(self._M, np.zeros(self._M.shape[0]), z)
        self._qp.AddLinearConstraint(self._G, np.full(len(self._h), -np.inf), self._h, z)
        self._qp_z = z
        # The nearest admissible target (always feasible: only the bounds are hard).
        self._near = MathematicalProgram()
        z2 = self._near.NewContinuousVariables(nz, "z")
        wts = np.concatenate([np.full(n, _RESIDUAL_WEIGHT), np.full(self._M.shape[0] - n, _OUTPUT_WEIGHT)])
        H = 2 * (self._M.T * wts) @ self._M + 2 * _NORM_WEIGHT * np.eye(nz)
        self._near_wts = wts
        self._near_cost = self._near.AddQuadraticCost(H, np.zeros(nz), z2, is_convex=True)
        self._near.AddLinearConstraint(self._G, np.full(len(self._h), -np.inf), self._h, z2)
        self._near_z, self._near_H = z2, H
        self._solver = ClarabelSolver()

    def _rhs(self, y_ref, d_hat):
        n = self.model.num_states
        b = np.zeros(self._M.shape[0])
        y_target = np.asarray(y_ref, float) - np.asarray(self.model.C) @ self.model.x_op
        if self.disturbance_model == "output":
            y_target = y_target - d_hat
        elif self.disturbance_model == "input":
            b[:n] = np.asarray(self.model.B_force) @ d_hat
        b[n:] = y_target
        return b

    def select(self, y_ref, d_hat=None) -> Target:
        """The target (x_ref, u_ref) for output reference y_ref (3,), m, and estimate
        d_hat (3,) (m for the output model, N for the input model)."""
        y_ref = v.finite_port_value("OptimalTargetSelection", "y_ref", y_ref)
        d_hat = np.zeros(3) if d_hat is None else v.finite_port_value("OptimalTargetSelection", "d_hat", d_hat)
        key = (y_ref.tobytes(), d_hat.tobytes())
        if key == self._memo_key:
            return self._memo
        b = self._rhs(y_ref, d_hat)
        z = self._M_pinv @ b
        status = OtsStatus.EXACT
        if not self.fast_path or np.any(self._G @ z > self._h + 1e-12):
            z, status = self._solve_bounded(b)
            if status == OtsStatus.BOUNDED and np.all(self._G @ z < self._h - 1e-7):
                status = OtsStatus.EXACT  # the QP's bounds were not active after all
        n = self.model.num_states
        target = Target(x_ref=z[:n] + self.model.x_op, u_ref=z[n:] + self.model.u_op, status=status,
                        residual=float(np.linalg.norm(self._M[n:] @ z - b[n:])))
        self._memo_key, self._memo = key, target
        return target

    def _solve_bounded(self, b):
        self._qp_eq.evaluator().set_bounds(b, b)
        result = self._solver.Solve(self._qp)
        if result.get_solution_result() == SolutionResult.kSolutionFound:
            return result.GetSolution(self._qp_z), OtsStatus.BOUNDED
        if self.strict:
            raise TargetUnreachableError(
                f"OptimalTargetSelection: no steady state inside the state and input bounds gives "
                f"y_ref − d = {np.array2string(b[self.model.num_states:], precision=4)} "
                f"(disturbance model '{self.disturbance_model}')")
        linear = -2 * (self._M.T * self._near_wts) @ b
        self._near_cost.evaluator().UpdateCoefficients(self._near_H, linear)
        result = self._solver.Solve(self._near)
        z = result.GetSolution(self._near_z)
        if not np.all(np.isfinite(z)):
            z = np.zeros(self._M.shape[1])  # hover: always admissible
        return z, OtsStatus.UNREACHABLE


class OptimalTargetSelection(LeafSystem):
    """Eq. (8): the steady-state target for a reference and a disturbance estimate.

    .. pydrake_system::

        name: OptimalTargetSelection
        input_ports:
        - y_ref
        - d_hat
        output_ports:
        - x_ref
        - u_ref
        - status

    Outputs are direct feedthrough of the inputs, so in one tick the controller
    reads the target computed from this tick's estimate (one tick of the diagram is
    one pass of Algorithm 1).

    Input ports:
        y_ref (3·S): output reference(s), m; S = ``stages`` (S > 1: one per MPC stage).
        d_hat (3): disturbance estimate (m for the output model, N for the input model).
            Optional: zero when not connected.

    Output ports:
        x_ref (12·S): target state(s), absolute.
        u_ref (4·S): target input(s), absolute (N, N, N, N·m).
        status (1): the worst OtsStatus over the stages (0 exact, 1 bound active, 2 unreachable).

    Args:
        model: the controller's linear model.
        disturbance_model: "output" (y = Cx + d), "input" (x⁺ = Ax + Bu + B_force d)
            or "none" (d̂ ignored).
        input_constraints: "box" or "rotor", as in the MPC.
        stages: number of references per tick (1 without preview, N + 1 with).
        strict: raise TargetUnreachableError instead of returning the nearest target.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, *, disturbance_model: str = "output", input_constraints: str = "box",
                 stages: int = 1, strict: bool = False):
        super().__init__()
        self.stages = v.positive_int("stages", stages)
        self.selector = TargetSelector(model, disturbance_model=disturbance_model,
                                       input_constraints=input_constraints, strict=strict)
        n, m = model.num_states, model.num_inputs
        self._key = (None, None)
        S = self.stages
        self._Z, self._z_offset = np.zeros((S, n + m)), np.zeros(n + m)  # the targets as deviations from hover
        self._rows = np.zeros((S, len(self.selector.h_tolerance)))
        self._violated = np.zeros(self._rows.shape, dtype=bool)
        self._x_ref, self._u_ref = np.zeros((S, n)), np.zeros((S, m))
        self._yref = self.DeclareVectorInputPort("y_ref", 3 * self.stages)
        self._dhat = self.DeclareVectorInputPort("d_hat", 3)
        self.DeclareVectorOutputPort("x_ref", n * self.stages, weak_calc(self._calc_x_ref))
        self.DeclareVectorOutputPort("u_ref", m * self.stages, weak_calc(self._calc_u_ref))
        self.DeclareVectorOutputPort("status", 1, weak_calc(self._calc_status))

    def _calc_x_ref(self, context, output):
        output.SetFromVector(self._targets(context)[0])

    def _calc_u_ref(self, context, output):
        output.SetFromVector(self._targets(context)[1])

    def _calc_status(self, context, output):
        output.SetFromVector([self._targets(context)[2]])

    def get_input_port_y_ref(self):
        return self.GetInputPort("y_ref")

    def get_input_port_d_hat(self):
        return self.GetInputPort("d_hat")

    def get_output_port_x_ref(self):
        return self.GetOutputPort("x_ref")

    def get_output_port_u_ref(self):
        return self.GetOutputPort("u_ref")

    def get_output_port_status(self):
        return self.GetOutputPort("status")

    def _targets(self, context):
        y_ref = self._yref.Eval(context)
        d_hat = self._dhat.Eval(context) if self._dhat.HasValue(context) else _NO_ESTIMATE
        key = self._key
        if y_ref.tobytes() == key[0] and d_hat.tobytes() == key[1]:  # the three outputs share one selection
            return self._value
        y_ref = v.finite_port_value("OptimalTargetSelection", "y_ref", y_ref)
        d_hat = v.finite_port_value("OptimalTargetSelection", "d_hat", d_hat)
        self._select(y_ref, d_hat)
        self._key = (y_ref.tobytes(), d_hat.tobytes())
        return self._value

    def _select(self, y_ref, d_hat) -> None:
        """Every stage's target into the buffers: the least-norm steady states of all stages in three
        products; the few a bound excludes through ``TargetSelector.select``."""
        sel, Z, n = self.selector, self._Z, self.selector.model.num_states
        np.dot(d_hat, sel.Kd_T, out=self._z_offset)
        self._z_offset += sel.z0
        np.dot(y_ref.reshape(self.stages, 3), sel.Ky_T, out=Z)
        Z += self._z_offset
        np.dot(Z, sel.G_T, out=self._rows)
        np.greater(self._rows, sel.h_tolerance, out=self._violated)
        status = OtsStatus.EXACT
        if not sel.fast_path or self._violated.any():
            stages = range(self.stages) if not sel.fast_path else np.flatnonzero(self._violated.any(axis=1))
            for k in stages:
                t = sel.select(y_ref[3 * k:3 * k + 3], d_hat)
                Z[k, :n], Z[k, n:] = t.x_ref - sel.model.x_op, t.u_ref - sel.model.u_op
                status = max(status, t.status)
        np.add(Z[:, :n], sel.model.x_op, out=self._x_ref)
        np.add(Z[:, n:], sel.model.u_op, out=self._u_ref)
        self._value = (self._x_ref.ravel(), self._u_ref.ravel(), float(status))


_NO_ESTIMATE = np.zeros(3)
_NO_ESTIMATE.setflags(write=False)

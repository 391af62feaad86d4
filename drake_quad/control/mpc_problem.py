"""Eq. (6)/(11) written once as a MathematicalProgram; the back ends are compiled from it.

The program, in absolute values (as on the ports), for one model and config:

    decision variables  x_vars ((N+1)×12): x_0 … x_N,   u_vars (N×4): u_0 … u_{N−1}
    min  Σ_{k=0}^{N−1} (x_k − x_ref,k)ᵀQ(x_k − x_ref,k) + (u_k − u_ref,k)ᵀR(u_k − u_ref,k)
         + (x_N − x_ref,N)ᵀ βP (x_N − x_ref,N)                       (terminal cost)
    s.t. x_0 = x                                                     (the measured state)
         x_{k+1} = A_k x_k + B_k (u_k + δû) + c_k + B_force ŵ         (dynamics, per stage)
         u_k ∈ 𝕌 (k = 0…N−1),  x_k ∈ 𝕏 (k = 1…N)
         ‖Lᵀ(x_N − x_ref,N)‖ ≤ √c  with P = L·Lᵀ                      (terminal set, a Lorentz cone)

With the hover model every stage has A_k = A, B_k = B and c_k = x_op − A·x_op − B·u_op
(deviations from hover exist only inside the linear model). Along a reference
(``prediction_model: along_reference``) the stages get their own A_k, B_k, c_k, the
plant's discrete linearization at the reference (c_k carries its one-step defect).

Each binding is a named attribute (``initial_state``, ``state_costs``, ``input_costs``,
``terminal_cost``, ``dynamics``, ``input_bounds``/``input_rows``, ``state_bounds``,
``terminal_set``). A step changes only data: the bounds of ``initial_state``, the
error costs' targets, the dynamics' right-hand sides (ŵ) or their matrices (along a
reference), the cone's offset. The compiled back ends (``mpc_backends``) take those
vectors directly, so the hot path never touches the program; ``MpcProblem.prog``
writes the last step's data into the bindings when it is read, so that solving it with
any Drake solver gives the step's solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.solvers import MathematicalProgram

from drake_quad.control.condensed_qp import CondensedQp
from drake_quad.control.constraints import input_polytope, state_polytope
from drake_quad.control.controller_base import NO_FORCE
from drake_quad.control.mpc_backends import make_backend
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.control.mpc_step import QpOutcome, StepData
from drake_quad.control.sparse_qp import SparseQp, compile_sparse_qp
from drake_quad.control.terminal import exact_level, lqr, vertices_level
from drake_quad.control.well_posed import check_numbers
from drake_quad.io import validation as v
from drake_quad.io import work_limits as limits
from drake_quad.io.validation import ConfigError
from drake_quad.model.linear_model import LinearModel

__all__ = ["MpcProblem", "QpData"]

_F64 = np.dtype(float)


@dataclass(frozen=True, eq=False)
class QpData:
    """The compiled problem of the last step (see ``MpcProblem.qp_data``).

    sparse: ``sparse_qp.SparseQp`` over z = [x_0 … x_N, u_0 … u_{N−1}]:
        min ½zᵀPz + qᵀz + constant  s.t.  lower ≤ A z ≤ upper.
    condensed: ``condensed_qp.CondensedStep`` over U = [u_0 … u_{N−1}] (states eliminated),
        with its vectors for this step (H, f, A, lower, upper, constant).
    """

    sparse: object
    condensed: object | None


class MpcProblem:
    """Eq. (6)/(11) for one model and config as a MathematicalProgram, built once; ``solve`` per step.

    Attributes:
        x_vars ((N+1)×12), u_vars (N×4): the program's decision variables, per stage.
        lqr: the DARE solution of (A, B, Q, R) (terminal cost βP, fallback law K).
        input_set, state_set: 𝕌 and 𝕏 as polytopes.
        backend: the compiled solver ("daqp", "osqp", or a Drake solver on the program).
        num_solves: steps solved so far.
    """

    def __init__(self, model: LinearModel, config: MpcConfig):
        self.model, self.config = model, config
        n, m, N = model.num_states, model.num_inputs, config.horizon
        limits.check_mpc_memory(N, config.resolved_solver)  # before allocating anything
        self.num_states, self.num_inputs, self.horizon = n, m, N
        self.lqr = lqr(model, config.Q, config.R)
        self.input_set = input_polytope(model, config.input_constraints)
        self.state_set = state_polytope(model)
        self.terminal_weight = config.beta * self.lqr.P if config.has_terminal_cost else np.zeros((n, n))
        # Rows on e = x − x_ref for the level c (see terminal.py).
        self._level_F = np.vstack([self.state_set.G, self.input_set.G @ self.lqr.K])
        self._B_force = np.asarray(model.B_force)

        A, B = np.asarray(model.A), np.asarray(model.B)
        self.A_stages = np.repeat(A[None], N, axis=0)
        self.B_stages = np.repeat(B[None], N, axis=0)
        hover_offset = model.x_op - A @ model.x_op - B @ model.u_op
        self.c_stages = np.repeat(hover_offset[None], N, axis=0)
        self.time_varying = config.prediction_model == "along_reference"
        self._has_terminal_set = config.has_terminal_set

        self._build_program()
        qp = compile_sparse_qp(self._prog)
        check_numbers("the MPC's QP (its costs and dynamics)", (qp.P.data, qp.q, qp.A.data), **self.scales)
        self._step: StepData | None = None  # built from the buffers below when asked (last_step)
        self._recorded = None
        # θ = [x_0, ŵ, δû, 1]: the step's data in one buffer (the condensed back end's affine map reads it)
        self.theta = np.zeros(n + self._B_force.shape[1] + m + 1)
        self.theta[-1] = 1.0
        self._x0, self._disturbance = self.theta[:n], self.theta[n:-1]
        self._disturbed = False
        self.last_level = np.nan
        self._synced = {}  # what sync_program last wrote into the bindings
        self._models_version = 0
        self._synced_models_version = 0
        self._level_key, self._level = None, np.nan
        self._stage_key, self._stage_refs = (None, None), None
        self._same = None  # the masks of _same_models
        self.num_solves = 0
        self.backend = make_backend(config.resolved_solver, self)

    @property
    def scales(self) -> dict:
        """The weights, β and the model's dt, for ``well_posed``'s messages."""
        cfg = self.config
        return dict(Q=cfg.Q, R=cfg.R, beta=cfg.beta if cfg.has_terminal_cost else None, dt=self.model.dt)

    # -- the program ------------------------------------------------------------------

    def _build_program(self) -> None:
        model, config = self.model, self.config
        n, m, N = self.num_states, self.num_inputs, self.horizon
        prog = self._prog = MathematicalProgram()
        # One call per stage, so that the variables are stored stage-major: z = [x_0 … x_N, u_0 … u_{N−1}].
        self.x_vars = np.array([prog.NewContinuousVariables(n, f"x{k}") for k in range(N + 1)])
        self.u_vars = np.array([prog.NewContinuousVariables(m, f"u{k}") for k in range(N)])
        x_op, u_op = np.asarray(model.x_op, float), np.asarray(model.u_op, float)

        self.initial_state = prog.AddBoundingBoxConstraint(x_op, x_op, self.x_vars[0])
        self.state_costs = [prog.AddQuadraticErrorCost(config.Q, x_op, self.x_vars[k]) for k in range(N)]
        self.input_costs = [prog.AddQuadraticErrorCost(config.R, u_op, self.u_vars[k]) for k in range(N)]
        self.terminal_cost = (prog.AddQuadraticErrorCost(self.terminal_weight, x_op, self.x_vars[N])
                              if config.has_terminal_cost else None)
        self.dynamics = [
            prog.AddLinearEqualityConstraint(self._dynamics_matrix(k), self.c_stages[k],
                                             np.concatenate([self.x_vars[k], self.u_vars[k], self.x_vars[k + 1]]))
            for k in range(N)
        ]
        self.input_bounds, self.input_rows = None, []
        if config.input_constraints == "box":
            self.input_bounds = prog.AddBoundingBoxConstraint(
                np.tile(model.u_lower, N), np.tile(model.u_upper, N), self.u_vars.ravel())
        else:
            G, h = self.input_set.G, self.input_set.h
            self.input_rows = [prog.AddLinearConstraint(G, np.full(len(h), -np.inf), h, self.u_vars[k])
                               for k in range(N)]
        bounded = model.bounded_states
        self.state_bounds = None
        if len(bounded):
            self.state_bounds = prog.AddBoundingBoxConstraint(
                np.tile(model.x_lower[bounded], N), np.tile(model.x_upper[bounded], N),
                self.x_vars[1:, bounded].ravel())
        self.terminal_set = None
        if config.has_terminal_set:
            try:
                L = self.lqr.P_cholesky
            except np.linalg.LinAlgError:
                raise ConfigError("Q: the terminal set needs the DARE's P positive definite; with this state weight "
                                  "it is not (weight every state, or use terminal 'cost')") from None
            self._cone_A = np.vstack([np.zeros((1, n)), L.T])
            self.terminal_set = prog.AddLorentzConeConstraint(self._cone_A, np.zeros(n + 1), self.x_vars[N])

    def _dynamics_matrix(self, k: int) -> np.ndarray:
        """[−A_k, −B_k, I] on [x_k, u_k, x_{k+1}]: the stage's dynamics as rows = c_k + B_force ŵ + B_k δû."""
        return np.hstack([-self.A_stages[k], -self.B_stages[k], np.eye(self.num_states)])

    @property
    def prog(self) -> MathematicalProgram:
        """The MathematicalProgram, holding the last step's data (written into its bindings now)."""
        self.sync_program()
        return self._prog

    def sync_program(self) -> None:
        """Write the last step's data (and the current stage models) into the program's bindings."""
        step = self.last_step
        offsets = self.c_stages if step is None else step.offsets
        if self._synced_models_version != self._models_version:
            for k, binding in enumerate(self.dynamics):
                binding.evaluator().UpdateCoefficients(self._dynamics_matrix(k), offsets[k])
            self._synced_models_version = self._models_version
            self._synced["offsets"] = offsets.tobytes()
        if step is None:
            return
        self.initial_state.evaluator().set_bounds(step.x0, step.x0)
        # Only what changed: with a fixed target the costs stay, without ŵ the dynamics do.
        refs = (step.xs.tobytes(), step.us.tobytes())
        if refs != self._synced.get("refs"):
            Q, R, W = self.config.Q, self.config.R, self.terminal_weight
            for k, binding in enumerate(self.state_costs):
                _set_error_cost(binding, Q, step.xs[k])
            for k, binding in enumerate(self.input_costs):
                _set_error_cost(binding, R, step.us[k])
            if self.terminal_cost is not None:
                _set_error_cost(self.terminal_cost, W, step.xs[self.horizon])
            self._synced["refs"] = refs
        if offsets.tobytes() != self._synced.get("offsets"):
            for k, binding in enumerate(self.dynamics):
                binding.evaluator().set_bounds(offsets[k], offsets[k])
            self._synced["offsets"] = offsets.tobytes()
        if self.terminal_set is not None:
            cone = (step.xs[self.horizon].tobytes(), step.level)
            if cone != self._synced.get("cone"):
                self.terminal_set.evaluator().UpdateCoefficients(self._cone_A, self.cone_offset(step))
                self._synced["cone"] = cone

    # -- the data of a step ---------------------------------------------------------------

    def set_stage_models(self, A, B, c) -> None:
        """Replace the per-stage model x_{k+1} = A_k x_k + B_k u_k + c_k (absolute values):
        A (N×12×12), B (N×12×4), c (N×12). The back ends update in place (OSQP: the
        constraint matrix's values; DAQP: the condensed matrices are rebuilt)."""
        if not self.time_varying:
            raise ValueError("stage_model: the problem predicts with the hover model (prediction_model: 'hover')")
        N, n, m = self.horizon, self.num_states, self.num_inputs
        A, B, c = (np.asarray(a, float) for a in (A, B, c))
        if A.shape != (N, n, n) or B.shape != (N, n, m) or c.shape != (N, n):
            raise ValueError(f"stage_model: expected A {(N, n, n)}, B {(N, n, m)}, c {(N, n)}; "
                             f"got {A.shape}, {B.shape}, {c.shape}")
        if self._same_models(A, B, c):
            return
        self.A_stages[...] = A
        self.B_stages[...] = B
        self.c_stages[...] = c
        self._models_version += 1
        self.backend.update_models()

    def _same_models(self, A, B, c) -> bool:
        """Whether A, B, c equal the current stage models (compared into preallocated masks)."""
        same = self._same
        if same is None:
            same = self._same = tuple(np.zeros(a.shape, dtype=bool) for a in (self.A_stages, self.B_stages,
                                                                            self.c_stages))
        for new, old, mask in ((c, self.c_stages, same[2]), (B, self.B_stages, same[1]), (A, self.A_stages, same[0])):
            np.equal(new, old, out=mask)
            if not mask.all():
                return False
        return True

    def stage_references(self, x_ref, u_ref) -> tuple[np.ndarray, np.ndarray]:
        """(N+1)×12 and (N+1)×4 absolute targets from one target or from per-stage ones,
        flat (as on the ports) or stacked (stage N's pair is the centre of the terminal
        set; its input is not applied). The same (read-only) arrays are returned while the
        values do not change; new values are checked to be finite (ValueError naming the port)."""
        # Equal bytes of float arrays are equal values: the cheap test on the hot path, where the
        # references are float arrays that seldom change (anything else takes the slow path).
        key = self._stage_key
        try:
            if x_ref.tobytes() == key[0] and u_ref.tobytes() == key[1] and x_ref.dtype is _F64 \
                    and u_ref.dtype is _F64:
                return self._stage_refs
        except AttributeError:  # not arrays
            pass
        x_ref = np.asarray(x_ref, float)
        u_ref = np.asarray(u_ref, float)
        key = (x_ref.tobytes(), u_ref.tobytes())
        if key == self._stage_key:
            return self._stage_refs
        N = self.horizon
        # Own copies: the caller's buffers (e.g. a port's cache entry) may be reused.
        x_ref = v.finite_port_value("MpcController", "x_ref", x_ref).copy()
        u_ref = v.finite_port_value("MpcController", "u_ref", u_ref).copy()
        xs = np.broadcast_to(x_ref, (N + 1, 12)) if x_ref.size == 12 else x_ref.reshape(N + 1, 12)
        us = np.broadcast_to(u_ref, (N + 1, 4)) if u_ref.size == 4 else u_ref.reshape(N + 1, 4)
        xs.flags.writeable = us.flags.writeable = False
        self._stage_key, self._stage_refs = key, (xs, us)
        return xs, us

    def terminal_level(self, x_ref, u_ref) -> float:
        """c for the target (recomputed only when the target moved)."""
        key = (x_ref.tobytes(), u_ref.tobytes())
        if key != self._level_key:
            f = np.concatenate([
                self.state_set.h - self.state_set.G @ x_ref,
                self.input_set.h - self.input_set.G @ u_ref,
            ])
            if self.config.level_method == "exact":
                self._level = exact_level(self._level_F, f, self.lqr.P_inverse)
            else:
                self._level = vertices_level(self._level_F, f, self.lqr.P)
            self._level_key = key
        return self._level

    def cone_offset(self, step: StepData) -> np.ndarray:
        """b of the terminal cone A·x_N + b: [√c, −Lᵀ x_ref,N]."""
        return np.concatenate([[np.sqrt(step.level)], -self._cone_A[1:] @ step.xs[self.horizon]])

    def step_data(self, x, xs, us, w, du=None) -> StepData:
        """The data of one step (see StepData, new arrays); absolute x (12,), xs, us per stage,
        ŵ (3,), δû (4,; None: zero)."""
        level = self.terminal_level(xs[self.horizon], us[self.horizon]) if self._has_terminal_set else np.nan
        x, w = np.array(x, float), np.array(w, float)
        du = np.zeros(self.num_inputs) if du is None else np.array(du, float)
        disturbance = np.concatenate((w, du))
        return StepData(x0=x, xs=xs, us=us, w=w, du=du, disturbance=disturbance,
                        has_disturbance=bool(disturbance.dot(disturbance) != 0.0), level=level,
                        c_stages=self.c_stages, B_force=self._B_force, B_stages=self.B_stages)

    def _record(self, x, xs, us, w, du) -> np.ndarray | None:
        """Write the step's data into θ; return [ŵ, δû] (a view of θ), or None when both are zero."""
        self._x0[...] = x
        self._recorded, self._step = (xs, us), None
        if self._has_terminal_set:
            self.last_level = self.terminal_level(xs[self.horizon], us[self.horizon])
        d = self._disturbance
        if du is None and w is NO_FORCE:
            if self._disturbed:
                d[...] = 0.0
                self._disturbed = False
            return None
        d[:3] = w
        if du is None:
            d[3:] = 0.0
        else:
            d[3:] = du
        self._disturbed = True
        return d

    def solve(self, x, xs, us, w, du=None) -> QpOutcome:
        """One step from the measured x (12,) for the per-stage references xs, us (see
        ``stage_references``), the force estimate ŵ (3,), N (``NO_FORCE``: none), and the
        input-disturbance estimate δû (4,; None: zero)."""
        disturbance = self._record(x, xs, us, w, du)
        self.num_solves += 1
        return self.backend.solve(self._x0, xs, us, disturbance)

    def record_step(self, x, xs, us, w, du=None) -> None:
        """Remember a step's data without solving it (an injected fault), for ``prog``."""
        self._record(x, xs, us, w, du)

    @property
    def last_step(self) -> StepData | None:
        """The data of the last step solved or recorded (None before the first)."""
        if self._step is None and self._recorded is not None:
            xs, us = self._recorded
            d = self._disturbance
            self._step = StepData(x0=self._x0.copy(), xs=xs, us=us, w=d[:3].copy(), du=d[3:].copy(),
                                  disturbance=d.copy(), has_disturbance=bool(d.dot(d) != 0.0), level=self.last_level,
                                  c_stages=self.c_stages, B_force=self._B_force, B_stages=self.B_stages)
        return self._step

    def check_layout(self, qp: SparseQp) -> None:
        """Check a compiled program against what the back ends read: z = [x_0 … x_N, u_0 … u_{N−1}]
        and the bindings in the order ``_build_program`` adds them."""
        prog = self._prog
        order = np.concatenate([prog.FindDecisionVariableIndices(self.x_vars.ravel()),
                                prog.FindDecisionVariableIndices(self.u_vars.ravel())])
        if not np.array_equal(order, np.arange(qp.num_vars)):
            raise AssertionError("MpcProblem: the program's variables are not stored stage-major")
        first_box = prog.bounding_box_constraints()[0]
        if list(prog.FindDecisionVariableIndices(first_box.variables())) != list(range(self.num_states)):
            raise AssertionError("MpcProblem: the first bounding box must be initial_state")
        if len(qp.rows["linear_equality"]) != self.horizon:
            raise AssertionError("MpcProblem: the linear equalities must be the N dynamics stages")

    def condensed_qp(self) -> CondensedQp:
        """The condensed form (``condensed_qp.CondensedQp``): the back end's own with DAQP,
        else built now from the program (not available with a terminal set)."""
        if self.config.has_terminal_set:
            raise ValueError("condensed_qp: the terminal set is a cone; the condensed form is a QP")
        condensed = getattr(self.backend, "condensed", None)
        return condensed if condensed is not None else CondensedQp(self, compile_sparse_qp(self._prog))

    def qp_data(self) -> QpData:
        """The compiled QP of the last step (of a hover step at the origin before the first):
        the sparse form (always) and the condensed one (None with a terminal set)."""
        self.sync_program()
        sparse = compile_sparse_qp(self._prog)
        condensed = None
        if not self.config.has_terminal_set:
            step = self.last_step or self.step_data(np.asarray(self.model.x_op, float), *self.stage_references(
                self.model.x_op, self.model.u_op), np.zeros(3))
            condensed = self.condensed_qp().for_step(step)
        return QpData(sparse=sparse, condensed=condensed)



def _set_error_cost(binding, W, target) -> None:
    """(x − target)ᵀW(x − target) as ½xᵀ(2W)x + (−2W·target)ᵀx + targetᵀW·target."""
    Wt = W @ target
    binding.evaluator().UpdateCoefficients(2.0 * W, -2.0 * Wt, float(target @ Wt))

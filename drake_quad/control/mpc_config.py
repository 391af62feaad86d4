"""MpcConfig: the settings of the MPC, validated when built (bad values name the field)."""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.solvers import (
    ClarabelSolver,
    GurobiSolver,
    IpoptSolver,
    MosekSolver,
    OsqpSolver,
    ScsSolver,
    SnoptSolver,
)

from drake_quad.control.constraints import INPUT_CONSTRAINTS
from drake_quad.control.terminal import LEVEL_METHODS
from drake_quad.control.weights import DEFAULT_Q_WEIGHT, DEFAULT_R_WEIGHT, weight_matrix
from drake_quad.io import validation as v

__all__ = [
    "DAQP_ALONG_REFERENCE_MAX_HORIZON",
    "DAQP_MAX_HORIZON",
    "DRAKE_SOLVERS",
    "FALLBACKS",
    "MAX_HORIZON",
    "MpcConfig",
    "PREDICTION_MODELS",
    "QP_SOLVERS",
    "SOLVERS",
    "TERMINAL_MODES",
]

TERMINAL_MODES = ("none", "cost", "set", "cost+set")
MAX_HORIZON = 1000  # steps; beyond this the program is too large to be a real-time MPC
# The condensed QP is dense: (N·4)² Hessian entries and (N·12)×(N·4) prediction matrices.
# Beyond this horizon "auto" takes the sparse OSQP workspace instead of DAQP.
DAQP_MAX_HORIZON = 100
# With stage models that change every tick DAQP re-condenses where OSQP refactorizes its sparse
# KKT matrix; "auto" takes DAQP up to this horizon (the measured crossing: docs/performance.md).
DAQP_ALONG_REFERENCE_MAX_HORIZON = 40
FALLBACKS = ("shift_then_lqr", "lqr", "strict")
PREDICTION_MODELS = ("hover", "along_reference")
# Solved through MathematicalProgram by Drake's own solver classes.
DRAKE_SOLVERS = {
    "clarabel": ClarabelSolver,
    "scs": ScsSolver,
    "drake_osqp": OsqpSolver,
    "mosek": MosekSolver,
    "gurobi": GurobiSolver,
    "ipopt": IpoptSolver,
    "snopt": SnoptSolver,
}
# Compiled once into a persistent workspace of the solver's own Python package.
QP_SOLVERS = ("daqp", "osqp")
SOLVERS = ("auto", *QP_SOLVERS, *DRAKE_SOLVERS)


@dataclass(frozen=True, eq=False)
class MpcConfig:
    """Settings of the MPC (validated on construction; bad values raise ValueError
    naming the field; what also depends on the model is checked when MpcController is built).

    Fields:
        horizon: N prediction steps of the model's dt each, 1 ≤ N ≤ 1000.
        Q: state weight, 12×12 symmetric PSD; also a scalar s (s·I) or a diagonal
            (12,). Default 0.1·I (the paper's; ``weights.DEFAULT_Q_WEIGHT``). With the
            model, (A, Q) must be detectable (checked by MpcController: ``well_posed``).
        R: input weight, 4×4 symmetric positive definite (same forms). Default 0.01·I.
        terminal: "none", "cost" (β·V_f), "set" (x_N ∈ X_f) or "cost+set".
        beta: β ≥ 0, the scale of the terminal cost βP (eq. (11)).
        level_method: how c of X_f is found: "exact" (closed form, the largest
            admissible c) or "vertices" (the paper's Algorithm 2, corrected, run as
            written each time the target moves; for reproducing the paper).
        input_constraints: "box" (the paper's bounds) or "rotor" (0 ≤ Ω² ≤ Ω_max²).
        solver: "auto" — DAQP on the condensed QP (N ≤ 100, or N ≤ 40 along a reference; the
            sparse OSQP workspace beyond), Clarabel when the terminal set makes the problem conic — or
            "daqp", "osqp" (QPs only), or a Drake solver on the MathematicalProgram:
            "clarabel", "scs", "drake_osqp", "mosek", "gurobi", "ipopt", "snopt"
            (must be available here).
        eps_abs, eps_rel: OSQP's tolerances (> 0). DAQP (an active-set method) and the
            interior-point solvers use their own, tighter, defaults.
        max_iterations: the iteration limit of OSQP and DAQP (≥ 1).
        fallback: on a failed step, "shift_then_lqr" (the previous plan shifted by
            one step while it lasts, then the clipped LQR law), "lqr" (the clipped
            LQR law at once), or "strict" (raise MpcInfeasibleError).
        fault_injection_period: k ≥ 0; for tests, report every k-th solve as failed
            without solving it (0: never).
        preview: use a reference per stage k = 0…N (the x_ref and u_ref ports become
            (N+1)·12 and (N+1)·4 long) instead of one target per solve.
        prediction_model: "hover" (one model, linearized at hover: the paper's) or
            "along_reference" (A_k, B_k and an affine term per stage, from the plant
            linearized along the reference, read each tick from the ``stage_model``
            input port; needs ``preview`` and no terminal set, whose admissibility
            argument holds only for the hover model's LQR law).
    """

    horizon: int = 20
    Q: object = None
    R: object = None
    terminal: str = "cost+set"
    beta: float = 1.0
    level_method: str = "exact"
    input_constraints: str = "box"
    solver: str = "auto"
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iterations: int = 20000
    fallback: str = "shift_then_lqr"
    fault_injection_period: int = 0
    preview: bool = False
    prediction_model: str = "hover"

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)
        set_("horizon", v.positive_int("horizon", self.horizon))
        if self.horizon > MAX_HORIZON:
            raise ValueError(f"horizon: must be at most {MAX_HORIZON} steps, got {self.horizon}")
        set_("Q", weight_matrix("Q", self.Q, 12, default=DEFAULT_Q_WEIGHT, definite=False))
        set_("R", weight_matrix("R", self.R, 4, default=DEFAULT_R_WEIGHT, definite=True))
        v.one_of("terminal", self.terminal, TERMINAL_MODES)
        set_("beta", v.nonnegative_finite("beta", self.beta))
        v.one_of("level_method", self.level_method, LEVEL_METHODS)
        v.one_of("input_constraints", self.input_constraints, INPUT_CONSTRAINTS)
        v.one_of("solver", self.solver, SOLVERS)
        set_("eps_abs", v.positive_finite("eps_abs", self.eps_abs))
        set_("eps_rel", v.positive_finite("eps_rel", self.eps_rel))
        set_("max_iterations", v.positive_int("max_iterations", self.max_iterations))
        v.one_of("fallback", self.fallback, FALLBACKS)
        set_("fault_injection_period", v.positive_int("fault_injection_period", self.fault_injection_period, minimum=0))
        if not isinstance(self.preview, bool):
            raise ValueError(f"preview: must be true or false, got {self.preview!r}")
        v.one_of("prediction_model", self.prediction_model, PREDICTION_MODELS)
        if self.prediction_model == "along_reference":
            if not self.preview:
                raise ValueError("prediction_model: 'along_reference' needs a reference per stage (preview: true)")
            if self.has_terminal_set:
                raise ValueError(f"prediction_model: 'along_reference' cannot use terminal {self.terminal!r}: "
                                 f"the terminal set is admissible only for the hover model's LQR law "
                                 f"(use 'cost' or 'none')")
        if self.solver == "daqp" and self.horizon > DAQP_MAX_HORIZON:
            raise ValueError(
                f"solver: 'daqp' solves the condensed QP, whose matrices are dense ((4N)² and (12N)×(4N) entries): "
                f"horizon ≤ {DAQP_MAX_HORIZON}, got {self.horizon}; use 'osqp' (sparse) or 'auto'")
        if self.has_terminal_set and self.solver in ("daqp", "osqp", "drake_osqp"):
            raise ValueError(
                f"solver: {self.solver!r} solves QPs only; terminal {self.terminal!r} needs a conic solver "
                f"(clarabel, scs, mosek or gurobi) or 'auto'"
            )
        if self.resolved_solver in DRAKE_SOLVERS:
            solver = DRAKE_SOLVERS[self.resolved_solver]()
            if not (solver.available() and solver.enabled()):
                raise ValueError(f"solver: {self.resolved_solver!r} is not available or not licensed here")

    @property
    def has_terminal_cost(self) -> bool:
        return self.terminal in ("cost", "cost+set")

    @property
    def has_terminal_set(self) -> bool:
        return self.terminal in ("set", "cost+set")

    @property
    def resolved_solver(self) -> str:
        """The solver "auto" stands for: "clarabel" with a terminal set; else "daqp" up to
        N = DAQP_MAX_HORIZON (DAQP_ALONG_REFERENCE_MAX_HORIZON along a reference), "osqp" beyond."""
        if self.solver != "auto":
            return self.solver
        if self.has_terminal_set:
            return "clarabel"
        limit = DAQP_ALONG_REFERENCE_MAX_HORIZON if self.prediction_model == "along_reference" else DAQP_MAX_HORIZON
        return "daqp" if self.horizon <= limit else "osqp"

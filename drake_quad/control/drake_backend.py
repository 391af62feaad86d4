"""A Drake solver on the MPC's MathematicalProgram itself: ``DrakeBackend`` (Clarabel for the
terminal cone, or any solver of ``mpc_config.DRAKE_SOLVERS``)."""

from __future__ import annotations

import numpy as np
from pydrake.solvers import CommonSolverOption, SolutionResult, SolverOptions

from drake_quad.control.controller_base import MpcStatus
from drake_quad.control.mpc_config import DRAKE_SOLVERS
from drake_quad.control.mpc_step import QpOutcome

__all__ = ["DrakeBackend"]


class DrakeBackend:
    """A Drake solver (Clarabel, SCS, Drake's OSQP, …) on ``problem.prog`` itself."""

    def __init__(self, problem):
        self.problem = problem
        cfg = problem.config
        name = cfg.resolved_solver
        self._solver = DRAKE_SOLVERS[name]()
        self._options = SolverOptions()
        if name == "drake_osqp":
            sid = self._solver.solver_id()
            for key, value in (("eps_abs", cfg.eps_abs), ("eps_rel", cfg.eps_rel),
                               ("max_iter", cfg.max_iterations), ("polishing", 0)):
                self._options.SetOption(sid, key, value)
        self._options.SetOption(CommonSolverOption.kPrintToConsole, 0)
        self.last_update_time = 0.0

    def update_models(self) -> None:
        pass  # written into the program's dynamics by sync_program

    def solve(self, x0, xs, us, disturbance) -> QpOutcome:
        """One step (the problem has recorded its data: ``prog`` writes it into the bindings)."""
        p = self.problem
        prog = p.prog
        result = self._solver.Solve(prog, None, self._options)
        r = result.get_solution_result()
        if r == SolutionResult.kSolutionFound:
            status = MpcStatus.OPTIMAL
        elif r in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
            status = MpcStatus.INFEASIBLE
        else:
            status = MpcStatus.SOLVER_FAILED
        plan = result.GetSolution(p.x_vars)
        input_plan = result.GetSolution(p.u_vars)
        if status == MpcStatus.OPTIMAL and not (np.isfinite(plan).all() and np.isfinite(input_plan).all()):
            status = MpcStatus.SOLVER_FAILED
        if status != MpcStatus.OPTIMAL:
            return QpOutcome(status, None, None, np.nan, str(r))
        plan[0] = x0
        return QpOutcome(status, plan, input_plan, max(0.0, result.get_optimal_cost()), str(r))

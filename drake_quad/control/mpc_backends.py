"""The MPC's back ends, one per solver family, compiled once from ``MpcProblem``'s program:

* ``DaqpBackend`` (``daqp_backend``): DAQP on the condensed QP, hot-started;
* ``OsqpBackend`` (``osqp_backend``): a persistent OSQP workspace on the sparse QP;
* ``DrakeBackend`` (``drake_backend``): a Drake solver on the program itself.

Each has ``solve(step: StepData) -> QpOutcome`` (absolute plans, V_N* with the costs'
constants) and ``update_models()`` (after new stage models), and ``last_update_time`` (s).
"""

from __future__ import annotations

from drake_quad.control.daqp_backend import DaqpBackend
from drake_quad.control.drake_backend import DrakeBackend
from drake_quad.control.osqp_backend import OsqpBackend

__all__ = ["make_backend"]


def make_backend(name: str, problem):
    """The back end for a resolved solver name: "daqp", "osqp", or a Drake solver."""
    if name == "daqp":
        return DaqpBackend(problem)
    if name == "osqp":
        return OsqpBackend(problem)
    return DrakeBackend(problem)

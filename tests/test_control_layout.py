"""drake_quad.control as a package: short modules, imports only from the layers below it, and no
import cycle among its modules (imports inside functions count)."""

import ast
from pathlib import Path

import drake_quad

CONTROL = Path(drake_quad.__file__).parent / "control"
ALLOWED = ("drake_quad.control", "drake_quad.model", "drake_quad.io", "drake_quad._systems")


def _imports(path: Path) -> set[str]:
    """Every drake_quad module a file imports, at any depth of its code."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("drake_quad"):
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("drake_quad"))
    return out


def _graph() -> dict[str, set[str]]:
    modules = {f"drake_quad.control.{p.stem}": p for p in CONTROL.glob("*.py") if p.stem != "__init__"}
    return {name: {m for m in _imports(p) if m in modules and m != name} for name, p in modules.items()}


def test_control_modules_are_short_and_import_only_the_layers_below():
    for path in CONTROL.glob("*.py"):
        assert len(path.read_text().splitlines()) <= 600, path.name
        for module in _imports(path):
            assert module.startswith(ALLOWED), (path.name, module)


def test_no_import_cycle_among_the_control_modules():
    graph = _graph()
    done, active = set(), []

    def visit(name):
        if name in active:
            raise AssertionError(f"import cycle: {' -> '.join(active[active.index(name):] + [name])}")
        if name in done:
            return
        active.append(name)
        for other in graph[name]:
            visit(other)
        active.pop()
        done.add(name)

    for name in graph:
        visit(name)
    # The problem builds its back ends; the back ends only read the problem they are given.
    assert "drake_quad.control.mpc_backends" in graph["drake_quad.control.mpc_problem"]
    for backend in ("daqp_backend", "osqp_backend", "drake_backend", "condensed_qp", "sparse_qp"):
        assert "drake_quad.control.mpc_problem" not in graph[f"drake_quad.control.{backend}"]


def test_every_public_control_name_is_still_in_the_top_level_package():
    for name in ("MpcConfig", "MpcController", "MpcProblem", "MpcSolution", "MpcStatus", "Fallback",
                 "MpcInfeasibleError", "LqrController", "LqrStep", "Lqr", "SetCheck", "TerminalSet",
                 "terminal_level_set", "terminal_set", "Polytope", "input_polytope", "state_polytope",
                 "project_input", "OptimalTargetSelection", "OtsStatus", "Target", "TargetSelector",
                 "TargetUnreachableError", "DEFAULT_Q_WEIGHT", "DEFAULT_R_WEIGHT"):
        assert hasattr(drake_quad, name), name

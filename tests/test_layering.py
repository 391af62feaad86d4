"""What the evaluation and viz subpackages may import (docs/architecture.md): evaluation sits
below the simulation and never imports it; viz imports only model, io and _systems; neither
has an import cycle inside it (function-level imports count)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "drake_quad"


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at any level (function-level imports count)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
    return found


def _own(path: Path) -> set[str]:
    return {m for m in imported_modules(path) if m == "drake_quad" or m.startswith("drake_quad.")}


@pytest.mark.parametrize("path", sorted((PACKAGE / "evaluation").glob("*.py")), ids=lambda p: p.name)
def test_evaluation_never_imports_a_flight_or_what_flies_it(path):
    above = ("drake_quad.simulation", "drake_quad.campaign", "drake_quad.cli")
    bad = sorted(m for m in _own(path) if m.startswith(above) or m == "drake_quad")
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", sorted((PACKAGE / "viz").glob("*.py")), ids=lambda p: p.name)
def test_viz_imports_only_the_model_io_and_the_system_helpers(path):
    allowed = ("drake_quad.model", "drake_quad.io", "drake_quad._systems", "drake_quad.viz")
    bad = sorted(m for m in _own(path) if not m.startswith(allowed))
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("part", ["evaluation", "viz"])
def test_no_import_cycle_inside(part):
    modules = {p.stem: _own(p) for p in (PACKAGE / part).glob("*.py")}
    edges = {a: {b for b in modules if f"drake_quad.{part}.{b}" in imports} for a, imports in modules.items()}

    def reaches(start, goal, seen=()):
        return any(n == goal or (n not in seen and reaches(n, goal, (*seen, n))) for n in edges[start])

    assert [m for m in edges if reaches(m, m)] == []

"""The package's shape (docs/architecture.md): parts, the direction of imports, no cycles, short modules.

Every import inside drake_quad counts, at module level and inside functions, read from the source
with ``ast`` (nothing is imported to check it).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "drake_quad"

# Each part may import the parts listed for it (and itself); io and _systems are the base.
BASE = {"io", "_systems"}
ALLOWED = {
    "io": set(),
    "_systems": set(),
    "model": BASE,
    "control": BASE | {"model"},
    "estimation": BASE | {"model"},
    "reference": BASE | {"model"},
    "viz": BASE | {"model"},
    "evaluation": BASE | {"model", "control", "estimation", "reference", "viz"},
    "simulation": BASE | {"model", "control", "estimation", "reference", "viz", "evaluation"},
    "campaign": BASE | {"model", "control", "estimation", "reference", "viz", "evaluation", "simulation"},
}
# The package's facade, its command (cli: the commands; cli_fly: fly's flags), one Drake helper.
TOP_LEVEL = {"__init__", "cli", "cli_fly", "_systems"}
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The drake_quad modules that ``name`` imports (a name imported from a package counts as the
    module it names when there is one, else as the package)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                candidate = f"{target}.{alias.name}"
                out.add(candidate if candidate in MODULES else target)
        elif isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
    return {m for m in out if m in MODULES and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _part(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_no_module_imports_itself_through_others():
    cycles = []
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(GRAPH[node]):
            if _part(nxt) is None:  # the package facade re-exports everything; nothing imports it back
                continue
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for module in sorted(GRAPH):
        if module not in state and _part(module) is not None:
            visit(module, [module])
    assert not cycles, "import cycles: " + "; ".join(" → ".join(c) for c in cycles)


def test_parts_import_only_the_parts_below_them():
    wrong = []
    for module, targets in GRAPH.items():
        part = _part(module)
        if part in (None, "cli", "cli_fly", "__init__") or part not in ALLOWED:
            continue
        for target in targets:
            other = _part(target)
            if other is None:
                wrong.append(f"{module} imports the package facade drake_quad")
            elif other != part and other not in ALLOWED[part]:
                wrong.append(f"{module} ({part}) imports {target} ({other})")
    assert not wrong, "\n".join(sorted(wrong))


def test_every_part_is_a_known_subpackage_and_few_modules_stay_at_the_top():
    top = {p.stem for p in PACKAGE.glob("*.py")}
    assert top <= TOP_LEVEL | {"py"} and len(top) <= 6, sorted(top)
    parts = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert parts == set(ALLOWED) - {"_systems"}, sorted(parts)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_is_longer_than_600_lines(module):
    lines = len(MODULES[module].read_text().splitlines())
    assert lines <= MAX_LINES, f"{MODULES[module]}: {lines} lines"


def test_the_checker_reads_function_level_and_relative_imports(tmp_path):
    """The rules above can fail: imports inside functions and relative ones are found."""
    fake = tmp_path / "fake.py"
    fake.write_text("from . import work_limits\n"
                    "def f():\n    from drake_quad.simulation.scenario import Scenario\n")
    assert _imports("drake_quad.io.fake", fake) == {"drake_quad.io.work_limits", "drake_quad.simulation.scenario"}
    assert "simulation" not in ALLOWED["io"] and "simulation" not in ALLOWED["evaluation"]

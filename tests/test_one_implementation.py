"""One name per thing: the experiments under one import name, and one implementation each of
the figure factory, the progress bar, the machine probe, the timing summary, the contour error
and ``summarize``.

PENDING lists the copies that live in files of other parts, to be switched to the one
implementation when those parts are merged; an entry whose copy is gone fails the test, so
that the list only shrinks.
"""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = sorted([*(REPO / "drake_quad").rglob("*.py"), *(REPO / "experiments").glob("*.py")])

# (what, file relative to the repository) of the copies still to be switched.
PENDING: set = set()


def _relative(path: Path) -> str:
    return path.relative_to(REPO).as_posix()


def _trees():
    return {_relative(p): ast.parse(p.read_text()) for p in SOURCES}


def _calls(tree, name: str) -> bool:
    """Whether the tree calls ``name`` (a plain or attribute call)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            if (isinstance(f, ast.Name) and f.id == name) or (isinstance(f, ast.Attribute) and f.attr == name):
                return True
    return False


def _defines(tree, pattern: str) -> list[str]:
    return [n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.ClassDef))
            and re.fullmatch(pattern, n.name)]


def _machine_probe(tree) -> bool:
    text = ast.unparse(tree)
    return "/proc/cpuinfo" in text or "python_version()" in text


# what → (the one home, a test of a module's tree that says it holds its own copy)
ONE_HOME = {
    "figure": ("drake_quad/viz/figures.py", lambda tree: _calls(tree, "Figure")),
    "progress bar": ("drake_quad/viz/progress.py", lambda tree: bool(_defines(tree, r"\w*Progress\w*"))),
    "machine probe": ("drake_quad/evaluation/machine.py", _machine_probe),
    "timing summary": ("drake_quad/evaluation/timing.py",
                       lambda tree: bool(_defines(tree, r"timing_stats|_?stats_(ms|us|s)"))),
}


@pytest.mark.parametrize("what", sorted(ONE_HOME))
def test_one_implementation(what):
    home, holds_a_copy = ONE_HOME[what]
    trees = _trees()
    assert holds_a_copy(trees[home]), f"{home} should hold the {what}"
    copies = {f for f, tree in trees.items() if f != home and holds_a_copy(tree)}
    pending = {f for w, f in PENDING if w == what}
    assert copies - pending == set(), f"a second {what}: switch it to {home}"
    assert pending - copies == set(), f"switched to {home}: drop these from PENDING"


def test_every_contour_error_is_the_one_of_path_metrics():
    home = "drake_quad/evaluation/path_metrics.py"
    for file, tree in _trees().items():
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef) and "contour" in fn.name and file != home:
                assert _calls(fn, "contour_error") or _calls(fn, "contour_rmse"), f"{file}: {fn.name}"


def test_summarize_is_one_function():
    found = [(f, n) for f, tree in _trees().items() for n in _defines(tree, "summarize")]
    assert found == [("drake_quad/campaign/report.py", "summarize")]


def test_the_experiments_have_one_import_name():
    files = [*SOURCES, *(REPO / "tests").glob("*.py"), REPO / "README.md", *(REPO / "docs").glob("*.md")]
    other = re.compile(r"^\s*(from|import) experiments\b|python -m experiments\.", re.M)
    offenders = [_relative(p) for p in files if other.search(p.read_text())]
    assert offenders == []


def test_the_installed_experiments_are_found_outside_the_checkout(tmp_path):
    """``drake-quad reproduce`` imports drake_quad_experiments wherever it runs; the folder
    name ``experiments`` is not a second name for them."""
    code = ("import importlib.util, drake_quad_experiments.reproduce as r; "
            "print(r.__name__, importlib.util.find_spec('experiments') is None)")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["drake_quad_experiments.reproduce", "True"]

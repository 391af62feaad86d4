"""What every study shares: running many flights, writing outputs, stating claims.

Studies run their independent simulations through an executor of
``drake_quad.campaign.executors``: by default a ``concurrent.futures.ProcessPoolExecutor``
(spawned workers, one per core), a Dask cluster (``make_executor(scheduler=...)``
or ``local="dask"``), or in-process with ``workers=1``. A flight is a pure function
of its Scenario, so the numbers do not depend on the executor (tested, Dask
included).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_quad.campaign.executors import SerialExecutor, make_executor
from drake_quad.evaluation.metrics import position_errors
from drake_quad.io.result_files import atomic_write_bytes, jsonable
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import Scenario
from drake_quad.viz.figures import save_figure
from drake_quad.viz.progress import ProgressBar


def _fly(job: tuple[Scenario, bool]) -> SimulationResult:
    scenario, log_plan = job
    return simulate(scenario, log_plan=log_plan)


def run_many(scenarios: Sequence[Scenario], *, executor: cf.Executor | None = None, label: str = "flights",
             log_plan: bool = False) -> list[SimulationResult]:
    """Fly every scenario (through ``executor``; default in-process) and return the
    results in the order given."""
    return run_tasks(_fly, [(s, log_plan) for s in scenarios], executor=executor, label=label)


def run_tasks(fn: Callable, args: Iterable, *, executor: cf.Executor | None = None, label: str = "tasks") -> list:
    """``[fn(a) for a in args]`` through an executor, in order (fn must be a module-level function),
    with a progress bar on stderr."""
    executor = executor or SerialExecutor()
    futures = [executor.submit(fn, a) for a in args]
    index = {f: i for i, f in enumerate(futures)}
    out = [None] * len(futures)
    bar = ProgressBar(label)
    for done, f in enumerate(cf.as_completed(futures), 1):
        out[index[f]] = f.result()
        bar.count(done, len(futures))
    return out


@dataclass
class Claim:
    """One of the paper's claims (ERRATA.md's list) against what a study measured.

    number: 1…6 (ERRATA.md's numbering) or 0 for claims beyond the paper.
    text: the claim in the paper's words (short).
    plant: "nonlinear" or "linear".
    measured: the numbers, as one or two sentences with units.
    holds: True, False, or None (partly / not decidable), with ``reason``.
    """

    number: int
    text: str
    plant: str
    measured: str
    holds: bool | None
    reason: str = ""


@dataclass
class StudyResult:
    """What a study returns: its numbers (JSON-able), files written, and claims."""

    name: str
    numbers: dict
    files: list[Path] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    seconds: float = 0.0


class StudyOutput:
    """Where one study writes: ``<out>/<name>/`` for figures and JSON, and
    ``<replays>/`` for Meshcat replays. Every file is written whole or not at all.

    Made directly, it writes into those folders as they are (``reproduce`` makes it in
    its staging folders); :meth:`transaction` makes one whose folders are replaced
    only when the study has succeeded (a study run on its own)."""

    def __init__(self, out: str | os.PathLike, name: str, *, replays: str | os.PathLike | None = None):
        self.name = name
        self.folder = Path(out) / name
        self.folder.mkdir(parents=True, exist_ok=True)
        self.replays = Path(replays) if replays is not None else self.folder
        self.replays.mkdir(parents=True, exist_ok=True)
        self.files: list[Path] = []

    @classmethod
    @contextlib.contextmanager
    def transaction(cls, out: str | os.PathLike, name: str, *, replays: str | os.PathLike | None = None):
        """A StudyOutput writing into staging folders for ``<out>/<name>/`` (replaced as a
        whole) and ``replays`` (updated: the other replays are kept), moved into place when
        the ``with`` block ends normally (see drake_quad/io/output_folder.py); ``files`` then
        holds the final paths."""
        from drake_quad.io.output_folder import output_transaction
        folder = Path(out) / name
        with contextlib.ExitStack() as stack:
            staging = stack.enter_context(output_transaction(folder, what=f"{name} study"))
            staged_replays = None
            if replays is not None:
                staged_replays = stack.enter_context(output_transaction(
                    replays, what="replays", keep_old_files=True))
            output = cls(staging.parent, staging.name, replays=staged_replays)
            output.name = name
            yield output
        output.files = [Path(replays) / p.name if staged_replays is not None and p.parent == staged_replays
                        else folder / p.relative_to(staging) for p in output.files]
        output.folder = folder
        output.replays = Path(replays) if replays is not None else folder

    def figure(self, fig, filename: str, *, dpi: int = 110) -> Path:
        path = save_figure(fig, self.folder / filename, dpi=dpi)
        self.files.append(path)
        return path

    def json(self, data: dict, filename: str = "numbers.json") -> Path:
        path = atomic_write_bytes(self.folder / filename,
                                  json.dumps(jsonable(data), indent=2, sort_keys=True).encode())
        self.files.append(path)
        return path

    def replay(self, result: SimulationResult, filename: str, *, reference_path=None) -> Path:
        from drake_quad.viz.replay import save_replay
        path = self.replays / filename
        save_replay(result, path, reference_path=reference_path)
        self.files.append(path)
        return path


def benchmark_parser(doc: str, *, default_out: str, smoke: str):
    """A benchmark's argument parser with the flags every benchmark has: ``--out`` (its JSON
    file, default ``default_out``) and ``--smoke`` (``smoke`` says what the short run does)."""
    import argparse
    ap = argparse.ArgumentParser(description=doc.strip().split("\n")[0])
    ap.add_argument("--out", default=default_out, help=f"JSON output (default {default_out})")
    ap.add_argument("--smoke", action="store_true", help=smoke)
    return ap


def run_benchmark_into(out: str | os.PathLike, name: str, run: Callable[[], dict],
                       table: Callable[[dict], str]) -> int:
    """The end of a benchmark's ``main()``: the JSON file ``out`` is locked first (a second
    benchmark writing the same file is refused at once, not after minutes of timing), then
    ``run()`` gives the report, ``table(report)`` is printed and the report written as JSON
    (``jsonable``: inf as "inf", NaN as null), whole or not at all
    (drake_quad.io.output_folder.output_file). Returns the exit code: 0, or 2 with one line
    naming ``--out`` when the file cannot be written."""
    import sys

    from drake_quad.io.output_folder import OutputFolderError, output_file
    try:
        with output_file(out, what="benchmark", flag="--out") as tmp:
            report = run()
            print(table(report))
            Path(tmp).write_text(json.dumps(jsonable(report), indent=2) + "\n")
    except OutputFolderError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2
    print(f"[{name}] wrote {out}", file=sys.stderr, flush=True)
    return 0


def verdict_text(holds) -> str:
    """'holds', 'does not hold' or 'partly' for a Claim's verdict."""
    return {True: "holds", False: "does not hold", None: "partly"}[holds]


def study_main(run, name: str, doc: str, argv=None) -> int:
    """The thin ``main()`` of a study module: flags, an executor, the run, the verdicts."""
    import argparse
    p = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    p.add_argument("--out", default="results", help="output folder (a subfolder per study)")
    p.add_argument("--replays", default=None, help="folder for the HTML replay (default: the study's folder)")
    p.add_argument("--smoke", action="store_true", help="a tiny configuration, seconds")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="worker processes (default: the CPU count)")
    g.add_argument("--scheduler", default=None, help="a Dask scheduler's address, e.g. tcp://host:8786")
    a = p.parse_args(argv)
    executor = make_executor(a.workers, a.scheduler)
    try:
        with StudyOutput.transaction(a.out, name, replays=a.replays) as output:
            study = run(output, smoke=a.smoke, executor=executor)
    finally:
        executor.shutdown()
    for c in study.claims:
        print(f"claim {c.number} ({c.plant}): {verdict_text(c.holds)} — {c.text} {c.measured}".replace("  ", " "))
    return 0


def tracking_error(result: SimulationResult) -> np.ndarray:
    """‖p − y_ref‖ per tick, m: the paper's 'absolute tracking error'."""
    return position_errors(result.position, result.y_ref)

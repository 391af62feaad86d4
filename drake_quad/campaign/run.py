"""Running a campaign: every flight on an executor, a journal, resume, the outputs.

    spec = CampaignSpec.load("robustness.yaml")
    run = run_campaign(spec, "out/robustness", workers=2)       # a Dask LocalCluster of 2 workers
    run = run_campaign(spec, "out/robustness", scheduler="tcp://host:8786")
    run = run_campaign(spec, "out/robustness", workers=1)       # in-process, no Dask needed
    run.records[17]["verdict"], run.summary["success_rate"]

Order of work: every flight's Scenario is built and validated (spec.flights()),
the output folder is checked, the executor starts (a bad address or a missing Dask
fails here), the folder is locked, and the flights run. A flight that raises (or
whose worker dies) is recorded with its error and the verdict "failed"; the
campaign goes on. Each finished flight is appended to a
journal in the output folder's staging area, so that an interrupted campaign
(Ctrl-C, a killed process, a lost cluster) resumes with ``resume=True`` without
flying its finished flights again; the journal names the spec's fingerprint, and
resuming with another spec is refused. The output folder is one transaction
(drake_quad.io.output_folder): a reader sees the previous complete folder or the new
complete one.

A flight is a pure function of its Scenario, and its Scenario of (spec, index): the
records are identical for any number of workers, for a Dask cluster and for a
serial run, except the wall-clock measurements TIMING_FIELDS.
"""

from __future__ import annotations

import concurrent.futures as cf
import gc
import json
import math
import os
import shutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from drake_quad.campaign.executors import describe_executor, make_executor
from drake_quad.campaign.spec import CampaignSpec, Flight
from drake_quad.evaluation.verdict import VERDICTS  # best first
from drake_quad.io.typed_yaml import ConfigError

__all__ = [
    "CampaignRun",
    "FLIGHT_METRICS",
    "JOURNAL_NAME",
    "TIMING_FIELDS",
    "VERDICTS",
    "fly_campaign",
    "fly_flight",
    "read_journal",
    "run_campaign",
]

# The metrics of drake_quad.evaluation.metrics.summarize kept per flight (m, s, rad, counts).
FLIGHT_METRICS = (
    "final_error", "final_output_error", "rmse", "max_error", "settling_time", "max_tilt",
    "max_angle_violation", "max_input_violation", "solver_failures", "fallback_count",
    "solve_time_median", "solve_time_p99",
)
TIMING_FIELDS = ("solve_time_median", "solve_time_p99", "wall_time")  # measurements of the machine, s
JOURNAL_NAME = "journal.jsonl"
JOURNAL_FORMAT = 1
_ERROR_CHARS = 500  # of a flight's error message kept in the records
COLLECT_EVERY = 20  # flights per process between full garbage collections (see fly_flight)
_flown_here = 0


def fly_flight(index: int, scenario) -> dict:
    """Fly one scenario and return its record (module-level: workers import it).

    The record: index, every FLIGHT_METRICS value, verdict, reasons (codes) and
    reason_texts (sentences) from the flight's metrics (drake_quad.evaluation.verdict), error
    ("" or the exception that stopped the flight, which makes the verdict "failed",
    reason "raised"), wall_time (s).
    """
    from drake_quad.simulation.closed_loop import simulate

    start = time.perf_counter()
    try:
        metrics = simulate(scenario, log_plan=False).metrics
        record = {name: _number(metrics.get(name, math.nan)) for name in FLIGHT_METRICS}
        reasons = metrics.get("reasons", ())
        record.update(verdict=str(metrics["verdict"]), reasons=[_code(r) for r in reasons],
                      reason_texts=[_text(r) for r in reasons], error="")
    except Exception as e:  # a failed flight is a result, not the end of the campaign
        record = _failed_record(f"{type(e).__name__}: {e}", where=_where(e))
    record["index"] = int(index)
    record["wall_time"] = time.perf_counter() - start
    _collect_now_and_then()
    return record


def _collect_now_and_then() -> None:
    """A full garbage collection every COLLECT_EVERY flights of this process. A flown loop
    is garbage (docs/choices.md, Memory), but Python's collector visits the oldest
    generation ever more rarely as the heap grows: without this a worker's RSS crept
    up by ≈ 0.15 MB a flight over 200 flights (≈ 1.5 GB over a 10,000-flight campaign);
    with it, flat. One collection takes ≈ 50–80 ms, so ≈ 1 % of the flights' time."""
    global _flown_here
    _flown_here += 1
    if _flown_here % COLLECT_EVERY == 0:
        gc.collect()


def _code(reason) -> str:
    """A reason's short code (drake_quad.evaluation.verdict gives {code, severity, text})."""
    return str(reason.get("code", reason)) if isinstance(reason, dict) else str(reason)


def _text(reason) -> str:
    return str(reason.get("text", reason.get("code", ""))) if isinstance(reason, dict) else str(reason)


def _number(value):
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _where(e: BaseException) -> str:
    frames = traceback.extract_tb(e.__traceback__)
    return f"{os.path.basename(frames[-1].filename)}:{frames[-1].lineno}" if frames else ""


def _failed_record(error: str, *, where: str = "") -> dict:
    record = {name: math.nan for name in FLIGHT_METRICS}
    message = error if len(error) <= _ERROR_CHARS else error[:_ERROR_CHARS] + "…"
    error = message + (f" (at {where})" if where else "")
    record.update(verdict="failed", reasons=["raised"], reason_texts=[f"the flight raised {error}"], error=error)
    return record


@dataclass
class CampaignRun:
    """A finished campaign.

    spec: the CampaignSpec. records: one dict per flight, by index (see fly_flight).
    flights: the Flight of each record (its Scenario and varied values).
    seconds: wall time of this run, s (flights reused from a journal excluded).
    resumed: how many flights came from the journal of an interrupted run.
    executor: describe_executor's facts. out: the output folder. files: what was written.
    summary: campaign_report.summarize's numbers.
    """

    spec: CampaignSpec
    records: list[dict]
    flights: list[Flight]
    seconds: float
    resumed: int = 0
    executor: dict = field(default_factory=dict)
    out: Path | None = None
    files: list[Path] = field(default_factory=list)
    summary: dict = field(default_factory=dict)


# -- the journal ------------------------------------------------------------------------------

def _header(spec: CampaignSpec) -> dict:
    return {"journal_format": JOURNAL_FORMAT, "fingerprint": spec.fingerprint(), "count": spec.count}


def read_journal(path: Path, spec: CampaignSpec, *, flag: str = "resume") -> dict[int, dict]:
    """The finished flights of an interrupted run, by index ({} if there is no journal).
    A torn last line (a killed writer) is ignored; a journal of another spec is an error."""
    try:
        lines = Path(path).read_text().splitlines()
    except FileNotFoundError:
        return {}
    if not lines:
        return {}
    try:
        header = json.loads(lines[0])
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("journal_format") != JOURNAL_FORMAT:
        raise ConfigError(f"{flag}: {path} is not a campaign journal this version writes; "
                          "run without --resume to start over")
    if header.get("fingerprint") != spec.fingerprint():
        raise ConfigError(f"{flag}: the interrupted campaign was for another spec (fingerprint "
                          f"{str(header.get('fingerprint'))[:12]}…, this spec's {spec.fingerprint()[:12]}…); "
                          "run without --resume to start over")
    done = {}
    for line in lines[1:]:
        try:
            record = json.loads(line)
        except ValueError:
            continue  # the line a killed writer left half-written
        if isinstance(record, dict) and isinstance(record.get("index"), int) and 0 <= record["index"] < spec.count:
            done[record["index"]] = record
    return done


class _Journal:
    """Appends one JSON line per finished flight, flushed at once (a killed process
    loses at most the line it was writing)."""

    def __init__(self, path: Path, spec: CampaignSpec, *, fresh: bool):
        self.path = path
        exists = path.is_file() and path.stat().st_size > 0
        self._file = open(path, "w" if fresh or not exists else "a")
        if fresh or not exists:
            self._write(_header(spec))

    def _write(self, obj: dict) -> None:
        self._file.write(json.dumps(obj, allow_nan=True) + "\n")
        self._file.flush()

    def append(self, record: dict) -> None:
        self._write(record)

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


# -- running ------------------------------------------------------------------------------------

def _window(executor) -> int | None:
    """How many flights to keep submitted at once: enough to keep every worker busy,
    few enough that an interruption loses little and the journal keeps up (None: all)."""
    from drake_quad.campaign.executors import DaskExecutor, SerialExecutor

    if isinstance(executor, SerialExecutor):
        return 1
    if isinstance(executor, DaskExecutor):
        return max(4, 4 * executor.num_workers)
    if isinstance(executor, cf.ProcessPoolExecutor):
        return 2 * executor._max_workers
    return None


def _fly_all(todo: list[Flight], executor, on_record) -> list[dict]:
    window = _window(executor) or max(1, len(todo))
    queue = iter(todo)
    pending: dict[cf.Future, int] = {}
    records = []

    def fill():
        while len(pending) < window:
            flight = next(queue, None)
            if flight is None:
                return
            pending[executor.submit(fly_flight, flight.index, flight.scenario)] = flight.index

    try:
        fill()
        while pending:
            finished, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
            for future in finished:
                index = pending.pop(future)
                try:
                    record = future.result()
                except Exception as e:  # a worker died, the task was lost or cancelled
                    record = _failed_record(f"{type(e).__name__}: {e}")
                    record.update(index=index, wall_time=math.nan)
                records.append(record)
                on_record(record)
            fill()
    except BaseException:
        for future in pending:
            future.cancel()
        raise
    return records


def run_campaign(spec: CampaignSpec, out: str | os.PathLike, *, executor=None, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False, progress=None,
                 flag: str | None = None, figures: bool = True) -> CampaignRun:
    """Fly every flight of ``spec`` and write the campaign's outputs into ``out``.

    Args:
        spec: the campaign.
        out: the output folder (flights.csv, campaign.json, figures, worst.yaml),
            written whole or not at all.
        executor: a concurrent.futures-style executor to use (not shut down here);
            else one is made from ``workers``/``scheduler`` (drake_quad.campaign.executors:
            a Dask LocalCluster for workers > 1, default the CPU count) and shut down.
        resume: carry on from the journal of an interrupted run of the same spec
            into the same folder.
        progress: optional callable(done, total, failed) after each flight.
        flag: the command-line flag naming ``out``, for messages ("--out").
        figures: also draw the figures (PNG).

    Raises:
        ConfigError: an invalid flight (index and field named), or a resume of another spec.
        ExecutorError: no executor (Dask missing, scheduler unreachable; named).
        OutputFolderError: a bad or busy output folder.
    """
    from drake_quad.io.output_folder import check_output_folder

    flights = spec.flights()  # every Scenario validated before anything else
    check_output_folder(out, what="campaign", flag=flag)
    owned = executor is None
    if owned:
        executor = make_executor(workers, scheduler, local="dask")
    try:
        return _run(spec, flights, out, executor, resume=resume, progress=progress, flag=flag, figures=figures)
    finally:
        if owned:
            executor.shutdown(wait=True, cancel_futures=True)


def fly_campaign(spec: CampaignSpec, executor, *, flights: list[Flight] | None = None,
                 done: dict[int, dict] | None = None, progress=None, journal=None) -> CampaignRun:
    """Fly the flights of ``spec`` on ``executor`` and return the records, without
    writing anything (run_campaign adds the output folder, the journal and resume).

    Args:
        flights: spec.flights(), if already built.
        done: records already flown, by index (they are not flown again).
        progress: optional callable(done, total, failed) after each flight.
        journal: internal: where run_campaign appends each record.
    """
    flights = spec.flights() if flights is None else flights
    done = done or {}
    todo = [f for f in flights if f.index not in done]
    described = describe_executor(executor)
    failed = sum(r["verdict"] == "failed" for r in done.values())
    finished = len(done)
    if progress is not None:
        progress(finished, spec.count, failed)

    def on_record(record):
        nonlocal finished, failed
        finished += 1
        failed += record["verdict"] == "failed"
        if journal is not None:
            journal.append(record)
        if progress is not None:
            progress(finished, spec.count, failed)

    start = time.perf_counter()
    new = _fly_all(todo, executor, on_record)
    seconds = time.perf_counter() - start
    by_index = {**done, **{r["index"]: r for r in new}}
    return CampaignRun(spec=spec, records=[by_index[f.index] for f in flights], flights=flights, seconds=seconds,
                       resumed=len(done), executor=described)


def _run(spec, flights, out, executor, *, resume, progress, flag, figures) -> CampaignRun:
    from drake_quad.campaign.report import write_outputs
    from drake_quad.io.output_folder import output_transaction

    with output_transaction(out, what="campaign", flag=flag, resume=True) as staging:
        # resume=True keeps the staging folder (and its journal) when the run is
        # interrupted; a run without --resume starts from an empty one.
        journal_path = staging / JOURNAL_NAME
        if not resume:
            _empty(staging)
        done = read_journal(journal_path, spec, flag="--resume" if flag else "resume") if resume else {}
        journal = _Journal(journal_path, spec, fresh=not done)
        try:
            run = fly_campaign(spec, executor, flights=flights, done=done, progress=progress, journal=journal)
        finally:
            journal.close()
        run.out = Path(out)
        journal_path.unlink()
        written = write_outputs(staging, run, figures=figures)
    run.files = [Path(out) / p.relative_to(staging) for p in written]
    return run


def _empty(folder: Path) -> None:
    for entry in folder.iterdir():
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()

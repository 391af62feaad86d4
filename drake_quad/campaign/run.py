"""Running a campaign: every flight on an executor, isolated, journaled, resumable.

    spec = CampaignSpec.load("robustness.yaml")
    run = run_campaign(spec, "out/robustness", workers=2)       # a Dask LocalCluster of 2 workers
    run = run_campaign(spec, "out/robustness", scheduler="tcp://host:8786")
    run = run_campaign(spec, "out/robustness", workers=1)       # one flight process, no Dask needed
    run.records[17]["verdict"], run.summary["success_rate"]

Order of work: every flight's Scenario is built and validated (``spec.flights()``) and
checked as ``drake-quad fly`` checks one (``spec.check_flights()``: path files read,
references built, work limits, the controller set up), the output folder is checked, the
executor starts (a bad address, a missing Dask or more workers than cores fail here), the
folder is locked, and the flights run.

Every flight ends as a record (drake_quad.campaign.records), whatever happens to it: each
runs in a flight process of its worker (drake_quad.campaign.isolation), so an exception of
any kind (``SystemExit`` from a Drake assertion included), a process killed by a signal or
by the out-of-memory killer, or a flight beyond the per-flight time limit
(``work_limits.MAX_FLIGHT_SECONDS``, 600 s by default) is a "failed" record with its
reason, and the worker flies on. A Dask worker that dies is replaced by its nanny and its
flights are retried once, then recorded as "lost". No campaign waits forever: when no
flight has finished for twice the time limit plus ``isolation.STARTUP_SECONDS``, the
executor is asked for its workers; with none left the campaign stops (ExecutorError,
the finished flights kept for ``resume``), else the flights it holds are recorded as lost.

The journal: each finished flight is appended to ``journal.jsonl`` (one JSON line; the
first line names the spec's fingerprint) in the output folder's staging area, and the
journal stays in the output folder, so that the record of what was flown survives a kill
at any moment (during the flights, while the outputs are written, during the final swap).
``resume=True`` then carries on: an interrupted run of the same spec flies only its
missing flights; a finished campaign of the same spec in ``out`` flies nothing and is
left as it is; a journal (interrupted or finished) of another spec is refused, and so is
an output folder that holds a campaign without a journal. The output folder is one
transaction (drake_quad.io.output_folder): a reader sees the previous complete folder or
the new complete one. A failed write (a full disk) is an OSError naming the folder and
saying to resume.

A flight is a pure function of its Scenario, and its Scenario of (spec, index): the
records are identical for any number of workers, for a Dask cluster and for a serial
run, except the wall-clock measurements TIMING_FIELDS.
"""

from __future__ import annotations

import concurrent.futures as cf
import gc
import json
import math
import os
import pickle
import shutil
import time
from pathlib import Path

from drake_quad.campaign import isolation
from drake_quad.campaign.executors import DaskExecutor, SerialExecutor, describe_executor, make_executor
from drake_quad.campaign.records import (
    FLIGHT_METRICS,
    TIMING_FIELDS,
    VERDICTS,
    CampaignRun,
    failed_record,
    flight_record,
)
from drake_quad.campaign.report import summarize, write_outputs
from drake_quad.campaign.spec import CampaignSpec, Flight
from drake_quad.io import work_limits as limits
from drake_quad.io.output_folder import MARKER, check_output_folder, output_transaction, staging_folders
from drake_quad.io.typed_yaml import ConfigError

__all__ = [
    "CampaignRun",
    "FLIGHT_METRICS",
    "JOURNAL_NAME",
    "NoWorkersLeft",
    "TIMING_FIELDS",
    "VERDICTS",
    "fly_campaign",
    "fly_flight",
    "fly_isolated",
    "read_journal",
    "run_campaign",
]

JOURNAL_NAME = "journal.jsonl"
JOURNAL_FORMAT = 1
COLLECT_EVERY = 20  # flights per process between full garbage collections (see fly_flight)
_POLL_SECONDS = 5.0  # how often a waiting campaign looks at the clock
_flown_here = 0


class NoWorkersLeft(RuntimeError):
    """The executor has no workers left and no flight finishes (a cluster that lost them all)."""


# -- one flight ---------------------------------------------------------------------------------

def fly_flight(index: int, scenario) -> dict:
    """Fly one scenario and return its record (module-level: workers import it).

    The record: index, every FLIGHT_METRICS value, verdict, reasons (codes) and
    reason_texts (sentences) from the flight's metrics (drake_quad.evaluation.verdict),
    error ("" or what the flight raised: then the verdict is "failed", reason "raised"),
    wall_time (s). Anything the flight raises but an interrupt is its record.
    """
    from drake_quad.simulation.closed_loop import simulate

    start = time.perf_counter()
    try:
        record = flight_record(simulate(scenario, log_plan=False).metrics)
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # noqa: BLE001  (SystemExit from a Drake assertion is a failed flight too)
        record = failed_record(isolation._describe(e), reason="raised")
    record["index"] = int(index)
    record["wall_time"] = time.perf_counter() - start
    _collect_now_and_then()
    return record


def fly_isolated(index: int, scenario, time_limit: float, fly=fly_flight) -> dict:
    """``fly(index, scenario)`` in this worker's flight process (drake_quad.campaign.isolation):
    its record, or a failed record saying why there is none ("raised", "killed",
    "time_limit"). What executors run; ``fly`` must be a module-level function."""
    start = time.perf_counter()
    status, value = isolation.call_isolated(fly, (index, scenario), time_limit=time_limit)
    if status == "ok" and isinstance(value, dict) and value.get("verdict") in VERDICTS:
        return value
    if status == "ok":
        status, value = "raised", f"the flight function returned {type(value).__name__}, not a record"
    return failed_record(value, reason=status, index=index, wall_time=time.perf_counter() - start)


def _collect_now_and_then() -> None:
    """A full garbage collection every COLLECT_EVERY flights of this process. A flown loop
    is garbage (docs/choices.md, Memory), but Python's collector visits the oldest
    generation ever more rarely as the heap grows (docs/performance.md has the numbers)."""
    global _flown_here
    _flown_here += 1
    if _flown_here % COLLECT_EVERY == 0:
        gc.collect()


# -- the journal ------------------------------------------------------------------------------

def _header(spec: CampaignSpec) -> dict:
    return {"journal_format": JOURNAL_FORMAT, "fingerprint": spec.fingerprint(), "count": spec.count}


def _journal_header(path: Path) -> dict | None:
    """The first line of a journal, None if there is no (readable) journal."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            header = json.loads(f.readline())
    except (OSError, ValueError):
        return None
    return header if isinstance(header, dict) and header.get("journal_format") == JOURNAL_FORMAT else None


def _check_journal(header: dict | None, spec: CampaignSpec, flag: str, what: str) -> None:
    """ConfigError unless ``header`` is the first line of a journal of ``spec``."""
    if header is None:
        raise ConfigError(f"{flag}: {what} is not a campaign journal this version reads (damaged?); run without "
                          "--resume to start over, or choose another folder")
    if header.get("fingerprint") != spec.fingerprint():
        raise ConfigError(f"{flag}: {what} is of another spec (fingerprint {str(header.get('fingerprint'))[:12]}…, "
                          f"this spec's {spec.fingerprint()[:12]}…); run without --resume to start over, or choose "
                          "another folder")


def read_journal(path: Path, spec: CampaignSpec, *, flag: str = "resume") -> dict[int, dict]:
    """The finished flights of a journal, by index ({} if there is no journal).
    A torn last line (a killed writer) is ignored; a journal of another spec is an error."""
    try:
        lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        return {}
    if not lines:
        return {}
    _check_journal(_journal_header(path), spec, flag, f"the journal {path}")
    done = {}
    for line in lines[1:]:
        try:
            record = json.loads(line)
        except ValueError:
            continue  # the line a killed writer left half-written
        if (isinstance(record, dict) and isinstance(record.get("index"), int) and 0 <= record["index"] < spec.count
                and record.get("verdict") in VERDICTS):
            done[record["index"]] = record
    return done


class _Journal:
    """Appends one JSON line per finished flight, flushed at once (a killed process loses at
    most the line it was writing, which the next append first cuts off)."""

    def __init__(self, path: Path, spec: CampaignSpec, *, fresh: bool):
        self.path = path
        exists = path.is_file() and path.stat().st_size > 0
        if fresh or not exists:
            self._file = open(path, "w", encoding="utf-8")
            self._write(_header(spec))
        else:
            self._file = open(path, "r+", encoding="utf-8")
            data = self._file.read()
            self._file.seek(data.rfind("\n") + 1 if not data.endswith("\n") else len(data))
            self._file.truncate()

    def _write(self, obj: dict) -> None:
        self._file.write(json.dumps(obj, allow_nan=True) + "\n")
        self._file.flush()

    def append(self, record: dict) -> None:
        self._write(record)

    def close(self) -> None:
        if not self._file.closed:
            try:
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                self._file.close()


# -- running ------------------------------------------------------------------------------------

def _window(executor) -> int:
    """How many flights to keep submitted at once: enough to keep every worker busy, few
    enough that an interruption loses little and the journal keeps up."""
    if isinstance(executor, SerialExecutor):
        return 1
    if isinstance(executor, DaskExecutor):
        return max(4, 4 * executor.num_workers)
    if isinstance(executor, cf.ProcessPoolExecutor):
        return 2 * executor._max_workers
    return 64


def _workers(executor) -> int | None:
    """Workers the executor has now (None: it cannot say)."""
    try:
        return executor.num_workers if isinstance(executor, DaskExecutor) else None
    except Exception:  # a scheduler that stopped answering
        return 0


def _fly_all(todo: list[Flight], executor, on_record, *, time_limit: float, fly) -> list[dict]:
    window = _window(executor)
    queue = iter(todo)
    pending: dict[cf.Future, int] = {}
    records = []
    stall = _stall_seconds(time_limit)

    def fill():
        while len(pending) < window:
            flight = next(queue, None)
            if flight is None:
                return
            pending[executor.submit(fly_isolated, flight.index, flight.scenario, time_limit, fly)] = flight.index

    def finish(record):
        records.append(record)
        on_record(record)

    try:
        fill()
        last = time.monotonic()
        while pending:
            finished, _ = cf.wait(list(pending), timeout=min(_POLL_SECONDS, stall),
                                  return_when=cf.FIRST_COMPLETED)
            if not finished:
                if time.monotonic() - last > stall:
                    for record in _stalled(executor, pending, stall):
                        finish(record)
                    pending.clear()
                    fill()
                    last = time.monotonic()
                continue
            last = time.monotonic()
            for future in finished:
                index = pending.pop(future)
                try:
                    record = future.result()
                except (Exception, cf.CancelledError) as e:  # a worker died under it too often, a lost task
                    record = failed_record(f"{type(e).__name__}: {e}", reason="lost", index=index)
                finish(record)
            fill()
    except BaseException:
        for future in pending:
            future.cancel()
        raise
    return records


def _stall_seconds(time_limit: float) -> float:
    """How long a campaign waits for the next finished flight before it asks why: every
    flight ends within its time limit where it runs, plus a new flight process's start."""
    return 2.0 * time_limit + isolation.STARTUP_SECONDS


def _stalled(executor, pending: dict, stall: float) -> list[dict]:
    """No flight finished for ``stall`` s: stop if the executor has no workers, else record
    the flights it holds as lost (each flight ends within its time limit where it runs)."""
    workers = _workers(executor)
    if workers == 0:
        raise NoWorkersLeft(f"no worker is left to fly the campaign (no flight finished for {stall:g} s); the "
                            "finished flights are kept: resume once the cluster has workers again")
    for future in pending:
        future.cancel()
    return [failed_record(f"no result came back within {stall:g} s (twice the time limit plus the start-up "
                          f"allowance); the executor has {workers if workers is not None else 'an unknown number of'}"
                          " workers", reason="lost", index=index) for index in pending.values()]


def _time_limit(time_limit) -> float:
    if time_limit is None:
        return float(limits.MAX_FLIGHT_SECONDS.value())
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) or not (
            math.isfinite(time_limit) and time_limit > 0):
        raise ConfigError(f"time_limit: must be a finite number of seconds > 0, got {time_limit!r}")
    return float(time_limit)


def fly_campaign(spec: CampaignSpec, executor, *, flights: list[Flight] | None = None,
                 done: dict[int, dict] | None = None, progress=None, journal=None,
                 time_limit: float | None = None, fly=fly_flight) -> CampaignRun:
    """Fly the flights of ``spec`` on ``executor`` and return the records, without
    writing anything (run_campaign adds the checks, the output folder, the journal and resume).

    Args:
        flights: spec.flights(), if already built.
        done: records already flown, by index (they are not flown again).
        progress: optional callable(done, total, failed) after each flight.
        journal: internal: where run_campaign appends each record.
        time_limit: s of wall time per flight (default work_limits.MAX_FLIGHT_SECONDS).
        fly: the function that flies one flight, fly(index, scenario) → record (default
            fly_flight); module-level, so that flight processes can import it.
    """
    flights = spec.flights() if flights is None else flights
    time_limit = _time_limit(time_limit)
    try:
        pickle.dumps(fly)
    except Exception:  # a lambda or a local function: flight processes cannot import it
        raise ConfigError(f"fly: must be a module-level function (flight processes import it by name), got {fly!r}") \
            from None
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
    new = _fly_all(todo, executor, on_record, time_limit=time_limit, fly=fly)
    seconds = time.perf_counter() - start
    by_index = {**done, **{r["index"]: r for r in new}}
    return CampaignRun(spec=spec, records=[by_index[f.index] for f in flights], flights=flights, seconds=seconds,
                       resumed=len(done), executor=described)


def run_campaign(spec: CampaignSpec, out: str | os.PathLike, *, executor=None, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False, progress=None,
                 flag: str | None = None, figures: bool = True, time_limit: float | None = None,
                 oversubscribe: bool = False, fly=fly_flight) -> CampaignRun:
    """Fly every flight of ``spec`` and write the campaign's outputs into ``out``.

    Args:
        spec: the campaign.
        out: the output folder (flights.csv, campaign.json, journal.jsonl, figures,
            worst.yaml), written whole or not at all.
        executor: a concurrent.futures-style executor to use (not shut down here);
            else one is made from ``workers``/``scheduler`` (drake_quad.campaign.executors:
            a Dask LocalCluster for workers > 1, default the CPU count) and shut down.
        resume: carry on from the journal of an earlier run of the same spec into the same
            folder (see the module docstring).
        progress: optional callable(done, total, failed) after each flight.
        flag: the command-line flag naming ``out``, for messages ("--out").
        figures: also draw the figures (PNG).
        time_limit: s of wall time per flight (default work_limits.MAX_FLIGHT_SECONDS).
        oversubscribe: allow more local workers than the machine has cores.
        fly: see fly_campaign.

    Raises:
        ConfigError: an invalid flight (index and field named), a resume of another spec.
        ExecutorError: no executor (Dask missing, scheduler unreachable, too many workers;
            named).
        NoWorkersLeft: the executor lost every worker (the finished flights are kept).
        OutputFolderError: a bad or busy output folder.
        OSError: a failed write (the message names the folder and says to resume).
    """
    flights = spec.check_flights(spec.flights())  # every Scenario validated and set up before anything else
    time_limit = _time_limit(time_limit)
    check_output_folder(out, what="campaign", flag=flag)
    label = flag or "resume"
    if resume:
        complete = _complete_campaign(out, spec, flights, label)
        if complete is not None:
            return complete
    owned = executor is None
    if owned:
        executor = make_executor(workers, scheduler, local="dask", oversubscribe=oversubscribe)
    try:
        return _run(spec, flights, out, executor, resume=resume, progress=progress, flag=flag, figures=figures,
                    time_limit=time_limit, fly=fly)
    except OSError as e:
        if getattr(e, "errno", None) is None or isinstance(e, ValueError):  # OutputFolderError: a bad folder
            raise
        raise OSError(e.errno, f"writing the campaign into '{out}' failed: {e.strerror or e}; the flights finished "
                               f"so far are kept beside it: free the space and run again with "
                               f"{'--resume' if flag else 'resume=True'}", e.filename) from None
    finally:
        if owned:
            executor.shutdown(wait=True, cancel_futures=True)
        if isinstance(executor, SerialExecutor):
            isolation.shutdown_flight_processes()


def _complete_campaign(out, spec: CampaignSpec, flights: list[Flight], label: str) -> CampaignRun | None:
    """For resume: the campaign already complete in ``out`` (nothing to fly), or None to fly
    (an interrupted run of this spec, or nothing yet). A folder or an interrupted run of
    another spec, or a campaign folder without its journal, is a ConfigError."""
    staging = staging_folders(out)
    if staging:
        header = _journal_header(staging[-1] / JOURNAL_NAME)
        if header is not None and header.get("fingerprint") == spec.fingerprint():
            return None  # an interrupted run of this spec: carry on in the transaction
        if header is not None and not (staging[-1] / MARKER).exists():
            read_journal(staging[-1] / JOURNAL_NAME, spec, flag=label)  # raises: another spec's
    target = Path(out)
    journal = target / JOURNAL_NAME
    if not journal.exists():
        if (target / "campaign.json").exists() or (target / "flights.csv").exists():
            raise ConfigError(f"{label}: '{out}' holds a campaign without its journal ({JOURNAL_NAME}); run without "
                              "--resume to replace it, or choose another folder")
        return None
    _check_journal(_journal_header(journal), spec, label, f"the journal of the campaign in '{out}'")
    done = read_journal(journal, spec, flag=label)
    if len(done) < spec.count:
        return None
    files = sorted(p for p in target.iterdir() if not p.name.startswith("."))
    run = CampaignRun(spec=spec, records=[done[f.index] for f in flights], flights=flights, seconds=0.0,
                      resumed=spec.count, executor={"engine": "none"}, out=target, files=files)
    run.summary = summarize(run)
    return run


def _run(spec, flights, out, executor, *, resume, progress, flag, figures, time_limit, fly) -> CampaignRun:
    label = "--resume" if flag else "resume"
    with output_transaction(out, what="campaign", flag=flag, resume=True) as staging:
        # resume=True keeps the staging folder (and its journal) when the run is
        # interrupted; a run without --resume starts from an empty one.
        journal_path = staging / JOURNAL_NAME
        done, copied = ({}, False)
        if resume:
            header = _journal_header(journal_path)
            if header is not None and header.get("fingerprint") != spec.fingerprint() and (staging / MARKER).exists():
                _empty(staging)  # an old output folder left mid-delete, not an interrupted run
            done = read_journal(journal_path, spec, flag=label)
            if not done:  # the folder's own journal, if it has one of this spec (not complete: see above)
                done = read_journal(Path(out) / JOURNAL_NAME, spec, flag=label)
                copied = bool(done)
        if not done or copied:
            _empty(staging)
        journal = _Journal(journal_path, spec, fresh=not done or copied)
        try:
            for index in sorted(done) if copied else ():
                journal.append(done[index])
            run = fly_campaign(spec, executor, flights=flights, done=done, progress=progress, journal=journal,
                               time_limit=time_limit, fly=fly)
        finally:
            journal.close()
        run.out = Path(out)
        written = write_outputs(staging, run, figures=figures)
    run.files = sorted([Path(out) / p.relative_to(staging) for p in written] + [Path(out) / JOURNAL_NAME])
    return run


def _empty(folder: Path) -> None:
    for entry in folder.iterdir():
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()

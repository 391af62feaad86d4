"""Where independent flights run: in this process, a local process pool, or Dask.

    executor = make_executor()                            # a process pool, one worker per core
    executor = make_executor(workers=1)                   # in-process (no pickling, no workers)
    executor = make_executor(workers=4, local="dask")     # a Dask LocalCluster of 4 worker processes
    executor = make_executor(scheduler="tcp://host:8786") # an existing Dask cluster
    executor = make_executor(workers=64, oversubscribe=True)  # more workers than cores, on purpose
    futures = [executor.submit(fn, arg) for arg in args]
    executor.shutdown()

Every executor is a ``concurrent.futures.Executor`` (``submit`` returns a
``concurrent.futures.Future``, so ``concurrent.futures.as_completed`` works on all
of them). A flight is a pure function of its Scenario, so the numbers do not depend
on the executor (tested against a real 2-worker LocalCluster).

Dask (``dask[distributed]``) is optional: ``pip install -e ".[cluster]"``. Without it,
asking for a Dask executor raises an ExecutorError that says exactly that; the
serial executor and the process pool need nothing beyond the standard library.
Workers of a remote cluster must have drake_quad installed (the same version: the
tasks are pickled by reference to ``drake_quad`` functions).

More local workers than the machine's cores (those this process may run on) is refused
unless ``oversubscribe``: each worker flies one flight at a time on one core, so more
only share the cores and load the machine. A scheduler that cannot be used is an
ExecutorError within ``CONNECT_TIMEOUT`` (5 s) in all: nothing listening, an address
that does not resolve, a server that is not a Dask scheduler (or says nothing), a
scheduler without workers.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import multiprocessing
import os
import re
import socket
import threading
import time

__all__ = [
    "CONNECT_TIMEOUT",
    "DASK_INSTALL",
    "DaskExecutor",
    "ExecutorError",
    "LOCAL_ENGINES",
    "SerialExecutor",
    "available_cores",
    "describe_executor",
    "make_executor",
    "process_memory",
    "require_distributed",
]

DASK_INSTALL = 'pip install -e ".[cluster]"'
CONNECT_TIMEOUT = 5.0  # s: an unreachable scheduler is an error after this long, not a hang
LOCAL_ENGINES = ("processes", "dask")
_ADDRESS = re.compile(r"^(?:(tcp|tls|inproc|ucx|ws|wss)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+)(?::(\d{1,5}))?/?$")
# One BLAS thread per worker: the matrices are small and threads only fight over the
# cores (4–10× slower under load, measured on Algorithm 2).
_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class ExecutorError(ValueError):
    """An executor cannot be made: a bad worker count or address, Dask missing, or no
    scheduler at the address. ``field`` is the argument at fault ("workers",
    "scheduler"), ``reason`` the message without it."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field, self.reason = field, reason


class SerialExecutor(cf.Executor):
    """Runs each task at submit time in this process (no pickling, no workers)."""

    def submit(self, fn, /, *args, **kwargs):
        future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as e:  # the caller's .result() re-raises it
            future.set_exception(e)
        return future


class DaskExecutor(cf.Executor):
    """A ``concurrent.futures.Executor`` on a Dask distributed ``Client``.

    Tasks are submitted with ``pure=False`` (two equal scenarios are two flights, not
    one cached result). ``shutdown`` cancels what is pending and closes the client,
    and the LocalCluster if this executor started it.

    Attributes:
        client: the ``distributed.Client``.
        cluster: the ``LocalCluster`` this executor owns, or None for a remote scheduler.
        address: the scheduler's address.
    """

    def __init__(self, client, *, cluster=None):
        self.client, self.cluster = client, cluster
        self.address = client.scheduler.address
        self._executor = client.get_executor(pure=False)
        self._closed = False

    def submit(self, fn, /, *args, **kwargs):
        return self._executor.submit(fn, *args, **kwargs)

    @property
    def num_workers(self) -> int:
        """Workers connected to the scheduler now."""
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))

    def worker_memory(self) -> dict[str, int]:
        """Resident memory of each worker process and its flight processes, bytes, by worker address."""
        return self.client.run(process_memory)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False):
        if self._closed:
            return
        self._closed = True
        try:
            self._executor.shutdown(wait=wait and not cancel_futures)
        finally:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()


def process_memory() -> int:
    """Resident memory of this process and its children (its flight processes), bytes."""
    import psutil  # a dependency of distributed

    me = psutil.Process()
    total = me.memory_info().rss
    for child in me.children(recursive=True):
        try:
            total += child.memory_info().rss
        except psutil.Error:  # ended meanwhile
            pass
    return total


def require_distributed(what: str, field: str = "scheduler"):
    """Import ``distributed`` or raise ExecutorError saying what to install."""
    try:
        import distributed
    except ImportError:
        raise ExecutorError(field, f"{what} needs Dask distributed, which is not installed: {DASK_INSTALL} "
                                   "(or pip install \"dask[distributed]\")") from None
    return distributed


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity), else the CPU count."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _check_workers(workers, oversubscribe: bool) -> int | None:
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ExecutorError("workers", f"must be an integer >= 1, got {workers!r}")
    cores = available_cores()
    if workers > cores and not oversubscribe:
        raise ExecutorError("workers", f"{workers} workers is more than the {cores} cores of this machine; each "
                                       "worker flies on one core, so more only load the machine: give at most "
                                       f"{cores}, or oversubscribe (--oversubscribe) to run them anyway")
    return workers


def _check_address(scheduler) -> str:
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ExecutorError("scheduler", f"must be an address such as tcp://host:8786, got {scheduler!r}")
    address = scheduler.strip()
    m = _ADDRESS.match(address)
    if not m or (m.group(3) is not None and not 0 < int(m.group(3)) < 65536):
        raise ExecutorError("scheduler", f"'{address}' is not an address such as tcp://host:8786")
    return address if m.group(1) else f"tcp://{address}"


def _reachable(address: str, deadline: float, timeout: float) -> None:
    """For tcp:// addresses: the host resolves and something accepts a connection (a refused
    connection is an error at once, not after the timeout)."""
    scheme, _, rest = address.partition("://")
    if scheme != "tcp":
        return
    host, _, port = rest.rstrip("/").rpartition(":")
    host = host.strip("[]") or "localhost"
    try:
        with socket.create_connection((host, int(port or 8786)), timeout=max(0.1, deadline - time.monotonic())):
            pass
    except socket.gaierror as e:
        raise ExecutorError("scheduler", f"no Dask scheduler at {address}: the host '{host}' does not resolve "
                                         f"({e.strerror})") from None
    except TimeoutError:
        raise ExecutorError("scheduler", f"no Dask scheduler at {address}: nothing accepted a connection within "
                                         f"{timeout:g} s") from None
    except OSError as e:
        raise ExecutorError("scheduler", f"no Dask scheduler at {address}: {(e.strerror or str(e)).lower()}") from None


def _handshake(address: str, deadline: float, timeout: float) -> None:
    """Dask's own handshake with the address, within the deadline: a server that is not a
    Dask scheduler (an HTTP server that waits for a request, garbage that claims a 3 EiB
    message) fails here, in a thread of its own, before any Client exists."""
    from distributed.comm import connect

    async def probe():
        wait = max(0.1, deadline - time.monotonic() - 0.2)
        comm = await asyncio.wait_for(connect(address, timeout=wait), wait)
        await comm.close()

    outcome: list[BaseException | None] = []

    def target():
        try:
            asyncio.run(probe())
            outcome.append(None)
        except BaseException as e:  # noqa: BLE001  (MemoryError on garbage included)
            outcome.append(e)

    thread = threading.Thread(target=target, daemon=True, name="dask-handshake")
    thread.start()
    thread.join(max(0.1, deadline - time.monotonic()))
    if not outcome or isinstance(outcome[0], (TimeoutError, asyncio.TimeoutError)):
        raise ExecutorError("scheduler", f"no Dask scheduler at {address}: something accepted the connection but "
                                         f"did not answer as a scheduler within {timeout:g} s")
    if outcome[0] is not None:
        e = outcome[0]
        detail = " ".join(str(e).split())[:160] or type(e).__name__
        raise ExecutorError("scheduler", f"no Dask scheduler at {address}: what answered does not speak Dask's "
                                         f"protocol ({detail})")


def _connect(address: str, timeout: float) -> DaskExecutor:
    deadline = time.monotonic() + timeout
    distributed = require_distributed("a scheduler address")
    _reachable(address, deadline, timeout)
    _handshake(address, deadline, timeout)
    try:
        client = distributed.Client(address, timeout=max(0.5, deadline - time.monotonic()), set_as_default=False)
    except Exception as e:  # noqa: BLE001  (the handshake passed: a scheduler that failed in between)
        detail = " ".join(str(e).split())[:160] or type(e).__name__
        raise ExecutorError("scheduler", f"the Dask scheduler at {address} could not be used ({detail})") from None
    try:
        client.wait_for_workers(1, timeout=max(0.5, deadline - time.monotonic()))
    except Exception:  # noqa: BLE001
        client.close(timeout=2)
        raise ExecutorError("scheduler", f"the Dask scheduler at {address} has no workers "
                                         f"(none joined within {timeout:g} s)") from None
    return DaskExecutor(client)


def _local_cluster(workers: int) -> DaskExecutor:
    distributed = require_distributed("a local Dask cluster", field="workers")
    import logging

    import dask

    # One thread per worker process: a flight holds the GIL (Drake's Python systems). A task
    # whose worker died is retried once elsewhere (flights run in processes of their own, so
    # a worker dies of something else), then fails as KilledWorker: a "lost" flight.
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR,
                                           env=dict(_ONE_THREAD))
    try:
        client = distributed.Client(cluster, set_as_default=False)
    except BaseException:
        cluster.close()
        raise
    return DaskExecutor(client, cluster=cluster)


def make_executor(workers: int | None = None, scheduler: str | None = None, *, local: str = "processes",
                  connect_timeout: float | None = None, oversubscribe: bool = False) -> cf.Executor:
    """An executor for independent tasks.

    Args:
        workers: worker processes on this machine (default: the CPU count);
            1 runs every task in this process (SerialExecutor, no Dask needed).
        scheduler: the address of a running Dask scheduler (``tcp://host:8786``;
            ``host:8786`` means tcp). Exclusive with ``workers``.
        local: the engine for workers > 1: "processes" (a spawned
            ``ProcessPoolExecutor``) or "dask" (a Dask ``LocalCluster``).
        connect_timeout: s to wait for the scheduler (and for its first worker), in all;
            default CONNECT_TIMEOUT.
        oversubscribe: allow more workers than ``available_cores()``.

    Raises:
        ExecutorError (a ValueError) naming ``workers`` or ``scheduler``: a bad
        value, more workers than cores, Dask not installed (with what to install), or
        no scheduler (or no worker) answering within ``connect_timeout``.
    """
    workers = _check_workers(workers, oversubscribe)
    if local not in LOCAL_ENGINES:
        raise ValueError(f"local: must be one of {', '.join(map(repr, LOCAL_ENGINES))}; got {local!r}")
    if scheduler is not None:
        if workers is not None:
            raise ExecutorError("workers", "give workers or a scheduler address, not both (the cluster at "
                                           "the address has its own workers)")
        return _connect(_check_address(scheduler), CONNECT_TIMEOUT if connect_timeout is None else connect_timeout)
    if workers is None:
        workers = available_cores()
    if workers == 1:
        return SerialExecutor()
    if local == "dask":
        return _local_cluster(workers)
    # Spawned workers read the environment when they load numpy.
    for var, value in _ONE_THREAD.items():
        os.environ.setdefault(var, value)
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def describe_executor(executor) -> dict:
    """What ran the tasks, as JSON-able facts: engine, workers, scheduler address."""
    if isinstance(executor, SerialExecutor):
        return {"engine": "serial", "workers": 1}
    if isinstance(executor, DaskExecutor):
        return {"engine": "dask", "workers": executor.num_workers, "scheduler": executor.address,
                "local_cluster": executor.cluster is not None}
    if isinstance(executor, cf.ProcessPoolExecutor):
        return {"engine": "processes", "workers": executor._max_workers}
    return {"engine": type(executor).__name__}

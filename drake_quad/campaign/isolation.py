"""Flights in a process of their own: whatever a flight does, its worker lives on.

    status, value = call_isolated(fn, (index, scenario), time_limit=600.0)

``call_isolated`` runs ``fn(*args)`` in a *flight process*, a child of the calling process
(one per thread that calls it, started on first use and reused), and returns:

* ``("ok", value)``: what ``fn`` returned;
* ``("raised", text)``: ``fn`` raised, any ``BaseException`` (``SystemExit`` from a Drake
  assertion, ``KeyboardInterrupt``, ...): "Type: message (at file.py:line)";
* ``("killed", text)``: the flight process died: killed by a signal (SIGKILL is also what
  the kernel's out-of-memory killer sends) or it exited (``os._exit``);
* ``("time_limit", text)``: ``fn`` did not return within ``time_limit`` seconds of wall
  time; the flight process was killed.

After "killed" and "time_limit" the next call starts a new flight process. The calling
process, a campaign in this process or a Dask worker, never sees the flight's fault. The
flight process ignores Ctrl-C (it is in a session of its own: an interrupt is the
campaign's to handle) and exits when its parent dies.

The flight process is ``python -c`` on this module's ``_serve`` with the caller's
``sys.path``, so ``fn`` may be any module-level function the caller could import (it is
pickled by reference). Requests and replies are length-prefixed pickles on the child's
stdin and its original stdout (its ``print``\\ s go to stderr).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback

__all__ = ["STARTUP_SECONDS", "call_isolated", "shutdown_flight_processes"]

STARTUP_SECONDS = 180.0  # s for a new flight process to import drake_quad (≈ 3 s; more on a loaded machine)
_HEADER = struct.Struct("<Q")
_READY = b"ready"
# One BLAS thread per flight process: the matrices are small and threads only fight over the cores.
_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
_CHILD = (
    "import sys; sys.path[:0] = {path!r}; "
    "from drake_quad.campaign.isolation import _serve; _serve()"
)


def _write_message(stream, payload: bytes) -> None:
    stream.write(_HEADER.pack(len(payload)) + payload)
    stream.flush()


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes | None:
    """n bytes from fd, None at end of file; TimeoutError past ``deadline`` (time.monotonic)."""
    chunks, left = [], n
    while left:
        if deadline is not None:
            wait = deadline - time.monotonic()
            if wait <= 0 or not select.select([fd], [], [], wait)[0]:
                raise TimeoutError
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _read_message(fd: int, deadline: float | None) -> bytes | None:
    header = _read_exact(fd, _HEADER.size, deadline)
    if header is None:
        return None
    return _read_exact(fd, _HEADER.unpack(header)[0], deadline)


def _describe(e: BaseException) -> str:
    frames = traceback.extract_tb(e.__traceback__)
    where = f" (at {os.path.basename(frames[-1].filename)}:{frames[-1].lineno})" if frames else ""
    text = " ".join(str(e).split()) if not isinstance(e, SystemExit) else " ".join(str(e.code).split())
    return f"{type(e).__name__}: {text}{where}"


def _watch_parent(parent: int) -> None:
    """Exit when the parent dies (the child is then adopted: its parent id changes)."""
    while True:
        if os.getppid() != parent:
            os._exit(0)
        time.sleep(1.0)


def _serve() -> None:
    """The flight process: answer requests until the parent closes the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # the flight's prints go to stderr, not into the replies
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    import drake_quad.simulation.closed_loop  # noqa: F401  (the import that takes seconds, before any flight)

    _write_message(replies, _READY)
    requests = sys.stdin.buffer.fileno()
    while True:
        request = _read_message(requests, None)
        if request is None:
            return
        try:
            fn, args = pickle.loads(request)
            reply = ("ok", fn(*args))
        except BaseException as e:  # noqa: BLE001  (a flight's fault, whatever it is, is its result)
            reply = ("raised", _describe(e))
        try:
            data = pickle.dumps(reply)
        except Exception as e:  # an unpicklable result
            data = pickle.dumps(("raised", f"the flight's result cannot be sent back: {_describe(e)}"))
        _write_message(replies, data)


class _FlightProcess:
    """One flight process (see the module docstring)."""

    def __init__(self):
        env = {**os.environ, **{k: os.environ.get(k, v) for k, v in _ONE_THREAD.items()}}
        self.proc = subprocess.Popen([sys.executable, "-c", _CHILD.format(path=list(sys.path))],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                                     start_new_session=True, close_fds=True)
        self.ready = False

    def _wait_ready(self) -> None:
        try:
            message = _read_message(self.proc.stdout.fileno(), time.monotonic() + STARTUP_SECONDS)
        except TimeoutError:
            message = None
        if message != _READY:
            code = self.kill()
            raise RuntimeError(f"a flight process could not start ({_death(code)}; its error, if any, is on "
                               "stderr or in the worker's log)")
        self.ready = True

    def call(self, request: bytes, time_limit: float) -> tuple[str, object]:
        if not self.ready:
            self._wait_ready()
        try:
            _write_message(self.proc.stdin, request)
            reply = _read_message(self.proc.stdout.fileno(), time.monotonic() + time_limit)
        except (KeyboardInterrupt, SystemExit):  # the caller is interrupted: the flight with it
            self.kill()
            raise
        except TimeoutError:
            self.kill()
            return "time_limit", (f"the flight did not end within its time limit of {time_limit:g} s of wall time "
                                  "(--time-limit or DRAKE_QUAD_MAX_FLIGHT_SECONDS raise it); its process was killed")
        except (BrokenPipeError, OSError):
            reply = None
        if reply is None:
            return "killed", f"the flight's process {_death(self.kill())} before the flight ended"
        return pickle.loads(reply)

    def kill(self) -> int | None:
        """Kill the process (and anything it started) and reap it; its return code."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        for stream in (self.proc.stdin, self.proc.stdout):
            with contextlib.suppress(OSError):
                stream.close()
        try:
            return self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            return None

    def alive(self) -> bool:
        return self.proc.poll() is None


def _death(code: int | None) -> str:
    if code is None:
        return "did not answer"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        note = "; the kernel's out-of-memory killer sends it too" if -code == signal.SIGKILL else ""
        return f"was killed by {name} ({-code}{note})"
    return f"exited with code {code}"


_idle: list[_FlightProcess] = []
_lock = threading.Lock()


def call_isolated(fn, args: tuple, *, time_limit: float) -> tuple[str, object]:
    """Run ``fn(*args)`` in a flight process (see the module docstring); returns
    (status, value or text). Raises ValueError if ``fn`` or ``args`` cannot be pickled (``fn``
    must be a module-level function), RuntimeError if no flight process can be started."""
    try:
        request = pickle.dumps((fn, args))
    except Exception as e:  # a lambda, a local function, an open file in the arguments
        raise ValueError(f"fn: cannot be sent to a flight process ({type(e).__name__}: {e}); give a module-level "
                         "function and picklable arguments") from None
    with _lock:
        process = next((p for p in _idle if p.alive()), None)
        if process is not None:
            _idle.remove(process)
    if process is None:
        process = _FlightProcess()
    status, value = process.call(request, time_limit)
    if process.alive():
        with _lock:
            _idle.append(process)
    return status, value


def shutdown_flight_processes() -> None:
    """End this process's idle flight processes (they also end when it exits)."""
    with _lock:
        processes, _idle[:] = list(_idle), []
    for p in processes:
        p.kill()

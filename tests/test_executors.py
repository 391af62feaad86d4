"""drake_quad.campaign.executors: argument checks, Dask missing, unreachable or wrong schedulers."""

import socket
import struct
import sys
import threading
import time

import pytest

from drake_quad.campaign import executors
from drake_quad.campaign.executors import DASK_INSTALL, ExecutorError, SerialExecutor, describe_executor, make_executor
from drake_quad.cli import main

TINY = """
base: {duration: 2.0, controller: {mpc: {horizon: 5, terminal: cost}}}
count: 2
seed: 1
vary:
  plant_errors.mass_scale: {uniform: [0.9, 1.1]}
"""


@pytest.mark.parametrize("workers", [0, -2, 1.5, True, "2"])
def test_bad_worker_counts_are_named(workers):
    with pytest.raises(ExecutorError, match="workers: must be an integer >= 1") as e:
        make_executor(workers)
    assert e.value.field == "workers"


@pytest.mark.parametrize("address", ["", "   ", "http:/host", "tcp://host:99999", "tcp://ho st:8786", 8786])
def test_bad_scheduler_addresses_are_named(address):
    with pytest.raises(ExecutorError, match="scheduler: ") as e:
        make_executor(scheduler=address)
    assert e.value.field == "scheduler"


def test_workers_and_scheduler_are_exclusive():
    with pytest.raises(ExecutorError, match="workers: give workers or a scheduler address, not both"):
        make_executor(2, "tcp://127.0.0.1:8786")
    with pytest.raises(ValueError, match="local: must be one of 'processes', 'dask'"):
        make_executor(2, local="threads")


def test_serial_executor_runs_at_submit_and_keeps_exceptions():
    ex = make_executor(1, local="dask")  # one worker: in-process, whatever the engine
    assert isinstance(ex, SerialExecutor) and describe_executor(ex) == {"engine": "serial", "workers": 1}
    assert ex.submit(pow, 2, 10).result() == 1024
    with pytest.raises(ZeroDivisionError):
        ex.submit(divmod, 1, 0).result()


def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class _Server:
    """A TCP server on 127.0.0.1 that is not a Dask scheduler: it sends ``reply`` on each
    connection (b"" says nothing, like an HTTP server waiting for a request) and keeps it open."""

    def __init__(self, reply: bytes):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.reply, self.stop, self.conns = reply, threading.Event(), []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(conn)
            if self.reply:
                conn.sendall(self.reply)

    def close(self):
        self.stop.set()
        self.thread.join()
        for c in self.conns:
            c.close()
        self.sock.close()


# Garbage that claims a frame of 3 EiB (what an address in this sandbox answered), and HTTP.
GARBAGE = struct.pack("<Q", 1) + struct.pack("<Q", 3543824036068086856) + b"\xff" * 64
HTTP = b"HTTP/1.1 400 Bad Request\r\n\r\n" + b"\xff" * 64


@pytest.mark.parametrize("case,message", [
    ("refused", "no Dask scheduler at {address}: connection refused"),
    ("silent", "no Dask scheduler at {address}: something accepted the connection but did not answer as a "
               "scheduler within 5 s"),
    ("garbage", "no Dask scheduler at {address}: what answered does not speak Dask's protocol"),
    ("http", "no Dask scheduler at {address}: what answered does not speak Dask's protocol"),
    ("unresolvable", "no Dask scheduler at {address}: the host 'no-such-host.invalid' does not resolve"),
])
def test_a_scheduler_that_cannot_be_used_is_one_line_within_5_s_without_stray_tracebacks(case, message, capsys):
    """Issue 20: these took 14–16 s and ended with a Client.__del__ traceback (garbage), or hung
    (a server that says nothing). Each is now an ExecutorError within CONNECT_TIMEOUT = 5 s."""
    pytest.importorskip("distributed")
    import gc
    server = _Server({"silent": b"", "garbage": GARBAGE, "http": HTTP}[case]) if case in (
        "silent", "garbage", "http") else None
    address = (server.address if server else f"tcp://127.0.0.1:{_closed_port()}" if case == "refused"
               else "tcp://no-such-host.invalid:8786")
    try:
        start = time.perf_counter()
        with pytest.raises(ExecutorError) as e:
            make_executor(scheduler=address)
        elapsed = time.perf_counter() - start
    finally:
        if server:
            server.close()
    assert str(e.value).startswith("scheduler: " + message.format(address=address)), str(e.value)
    assert elapsed <= executors.CONNECT_TIMEOUT + 0.5, elapsed
    gc.collect()  # a half-made Client would print its __del__ traceback now
    time.sleep(0.5)
    gc.collect()
    assert capsys.readouterr().err == ""


def test_the_cli_names_an_unreachable_scheduler(tmp_path, capsys):
    pytest.importorskip("distributed")
    spec = tmp_path / "c.yaml"
    spec.write_text(TINY)
    address = f"tcp://127.0.0.1:{_closed_port()}"
    start = time.perf_counter()
    assert main(["campaign", "--spec", str(spec), "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    assert time.perf_counter() - start < 5.0  # the spec's check and a refused connection
    err = capsys.readouterr().err.strip()
    assert err == f"drake-quad campaign: --scheduler {address}: no Dask scheduler at {address}: connection refused"
    assert not (tmp_path / "out").exists()
    server = _Server(b"")
    try:
        start = time.perf_counter()
        assert main(["campaign", "--spec", str(spec), "--out", str(tmp_path / "out"), "--scheduler",
                     server.address]) == 2
        assert time.perf_counter() - start < 8.0  # the spec's check (≈ 1 s) and 5 s
    finally:
        server.close()
    err = capsys.readouterr().err.strip()
    assert "did not answer as a scheduler within 5 s" in err and "\n" not in err
    assert main(["reproduce", "--smoke", "--only", "fig03_terminal_set", "--out", str(tmp_path / "r"),
                 "--scheduler", address]) == 2
    assert f"drake-quad reproduce: --scheduler {address}: no Dask scheduler at {address}" in capsys.readouterr().err


def test_more_workers_than_cores_are_refused_unless_oversubscribed(tmp_path, capsys, monkeypatch):
    """Issue 20: --workers 1000 started 128 processes and loaded the machine to 80."""
    cores = executors.available_cores()
    with pytest.raises(ExecutorError) as e:
        make_executor(cores + 1, local="dask")
    assert e.value.field == "workers" and str(e.value).startswith(
        f"workers: {cores + 1} workers is more than the {cores} cores of this machine")
    pool = make_executor(cores + 1, local="processes", oversubscribe=True)  # spawns nothing until used
    assert describe_executor(pool) == {"engine": "processes", "workers": cores + 1}
    pool.shutdown()
    spec = tmp_path / "c.yaml"
    spec.write_text(TINY)
    started = []
    monkeypatch.setattr(executors, "_local_cluster", lambda n: started.append(n))
    assert main(["campaign", "--spec", str(spec), "--out", str(tmp_path / "out"), "--workers", "1000"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"drake-quad campaign: --workers 1000: 1000 workers is more than the {cores} cores of "
                          "this machine") and "--oversubscribe" in err and "\n" not in err
    assert started == [] and not (tmp_path / "out").exists()


def test_without_dask_the_cli_says_what_to_install_and_workers_1_still_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` now raises ImportError
    with pytest.raises(ExecutorError, match="scheduler: a scheduler address needs Dask distributed") as e:
        make_executor(scheduler="tcp://127.0.0.1:8786")
    assert DASK_INSTALL in str(e.value) and DASK_INSTALL == 'pip install -e ".[cluster]"'
    with pytest.raises(ExecutorError, match="workers: a local Dask cluster needs Dask distributed"):
        make_executor(2, local="dask")
    spec = tmp_path / "c.yaml"
    spec.write_text(TINY)
    out = tmp_path / "out"
    for flags in (["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:8786"]):
        assert main(["campaign", "--spec", str(spec), "--out", str(out)] + flags) == 2
        err = capsys.readouterr().err
        assert 'pip install -e ".[cluster]"' in err and flags[0] in err, err
    assert main(["reproduce", "--smoke", "--out", str(tmp_path / "r"), "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    assert 'pip install -e ".[cluster]"' in capsys.readouterr().err
    assert not out.exists()
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert (out / "flights.csv").is_file()

"""drake_quad.campaign.executors: argument checks, Dask missing, unreachable or wrong schedulers."""

import socket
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


def test_an_unreachable_scheduler_is_a_clear_error_within_the_timeout():
    pytest.importorskip("distributed")
    address = f"tcp://127.0.0.1:{_closed_port()}"
    start = time.perf_counter()
    with pytest.raises(ExecutorError) as e:
        make_executor(scheduler=address, connect_timeout=1.0)
    elapsed = time.perf_counter() - start
    assert f"scheduler: no Dask scheduler answered at {address} within 1 s" in str(e.value)
    assert elapsed < 10.0  # not a hang (the timeout is 1 s; generous for a loaded machine)


def test_something_that_is_not_a_scheduler_is_a_clear_error():
    """A TCP server that answers with garbage (not Dask's protocol)."""
    pytest.importorskip("distributed")
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    port = server.getsockname()[1]
    stop = threading.Event()

    def serve():
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n" + b"\xff" * 64)
            conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        with pytest.raises(ExecutorError, match=f"no Dask scheduler answered at tcp://127.0.0.1:{port}"):
            make_executor(scheduler=f"127.0.0.1:{port}", connect_timeout=1.0)  # host:port means tcp
    finally:
        stop.set()
        thread.join()
        server.close()


def test_the_cli_names_an_unreachable_scheduler(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT", 1.0)
    spec = tmp_path / "c.yaml"
    spec.write_text(TINY)
    address = f"tcp://127.0.0.1:{_closed_port()}"
    assert main(["campaign", "--spec", str(spec), "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"drake-quad campaign: --scheduler {address}: no Dask scheduler answered") and "\n" not in err
    assert not (tmp_path / "out").exists()
    assert main(["reproduce", "--smoke", "--only", "fig03_terminal_set", "--out", str(tmp_path / "r"),
                 "--scheduler", address]) == 2
    assert f"drake-quad reproduce: --scheduler {address}: no Dask scheduler answered" in capsys.readouterr().err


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

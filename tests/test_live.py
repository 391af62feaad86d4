"""``drake-quad fly --live`` (issue 14, item 7): Meshcat on localhost, its URL printed,
the flight at --rate, the page kept open until Ctrl-C; Drake's "Meshcat listening"
line only there (not in every flight)."""

import re
import signal
import subprocess
import sys
import time
import urllib.request

import pytest

from drake_quad.cli import main


def _read_line_with(proc, needle: str, timeout: float = 120.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        if needle in line:
            return line
    raise AssertionError(f"no line with {needle!r} (exit {proc.poll()}): {proc.stderr.read() if proc.poll() else ''}")


def test_live_view_serves_the_page_until_ctrl_c(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "drake_quad.cli", "fly", "--live", "--rate", "20", "--duration", "2", "--horizon", "5",
         "--out", str(tmp_path / "live"), "--no-replay", "--no-plots"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
    try:
        url = re.search(r"live view at (http://localhost:\d+)", _read_line_with(proc, "live view at")).group(1)
        with urllib.request.urlopen(url, timeout=30) as page:  # noqa: S310 (localhost)
            assert page.status == 200 and b"meshcat" in page.read().lower()
        start = time.monotonic()
        _read_line_with(proc, "the flight is over")
        # 2 simulated seconds at 20× real time: at least 0.1 s of wall time.
        assert time.monotonic() - start < 60
        with urllib.request.urlopen(url, timeout=30) as page:  # still served after the flight
            assert page.status == 200
        assert proc.poll() is None  # waiting for Ctrl-C
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    stderr = proc.stderr.read()
    assert code == 0, stderr  # the flight's own code: a 2 s flight is degraded, not failed
    assert "Meshcat listening" not in stderr and "Traceback" not in stderr
    assert (tmp_path / "live" / "metrics.json").exists()


def test_a_flight_without_live_starts_no_visible_meshcat(tmp_path, capfd):
    assert main(["fly", "--out", str(tmp_path / "o"), "--duration", "1", "--no-plots", "--quiet"]) == 0
    captured = capfd.readouterr()
    assert "Meshcat listening" not in captured.err + captured.out  # the replay's server is private
    assert (tmp_path / "o" / "replay.html").exists()


@pytest.mark.parametrize("args,needle", [
    (["--rate", "2"], "drake-quad fly: --rate needs --live"),
    (["--live", "--rate", "0"], "drake-quad fly: --rate: must be a finite number > 0, got 0"),
])
def test_rate_flag_errors(args, needle, tmp_path, capsys):
    assert main(["fly", "--out", str(tmp_path / "o"), *args]) == 2
    assert capsys.readouterr().err.strip() == needle

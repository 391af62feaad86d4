"""Output folders as transactions (drake_quad/io/output_folder.py): lock, staging, swap, roll-back."""

import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from drake_quad.io.output_folder import (
    MARKER,
    OutputFolderBusy,
    OutputFolderError,
    check_output_folder,
    output_file,
    output_transaction,
    writable_folder,
    writing_into,
)


def listing(folder: Path) -> dict:
    """{relative name: bytes} of every file under ``folder``."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def hidden_beside(folder: Path) -> list[str]:
    return sorted(e for e in os.listdir(folder.parent) if e.startswith("."))


def test_the_folder_is_exactly_what_the_last_run_wrote(tmp_path):
    out = tmp_path / "out"
    with output_transaction(out) as staging:
        assert staging.parent == tmp_path and staging.name.startswith(".out.staging-")
        (staging / "a.txt").write_text("first")
        (staging / "sub").mkdir()
        (staging / "sub" / "b.txt").write_text("first")
        assert not out.exists()  # nothing is visible before the commit
    assert listing(out).keys() == {MARKER, "a.txt", "sub/b.txt"}
    with output_transaction(out) as staging:
        (staging / "c.txt").write_text("second")
        assert (out / "a.txt").read_text() == "first"  # the old folder stays whole until the end
    assert listing(out).keys() == {MARKER, "c.txt"}
    assert hidden_beside(out) == []  # no lock, staging or old folder left


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_an_exception_leaves_the_old_folder_untouched_and_no_staging(tmp_path, error):
    out = tmp_path / "out"
    with output_transaction(out) as staging:
        (staging / "a.txt").write_text("old")
    before = listing(out)
    with pytest.raises(error):
        with output_transaction(out) as staging:
            (staging / "a.txt").write_text("new")
            (staging / "b.txt").write_text("new")
            raise error("stop")
    assert listing(out) == before
    assert hidden_beside(out) == []


def test_a_second_writer_is_refused_at_once_naming_the_folder_and_the_holder(tmp_path):
    out = tmp_path / "out"
    with output_transaction(out, flag="--out"):
        with pytest.raises(OutputFolderBusy) as e:
            with output_transaction(out, flag="--out"):
                pass
    message = str(e.value)
    assert f"--out '{out}'" in message and "busy" in message
    assert f"pid {os.getpid()}" in message and socket.gethostname() in message and "since" in message
    with output_transaction(out):  # free again
        pass


def test_the_mode_of_the_old_folder_is_kept(tmp_path):
    out = tmp_path / "out"
    with output_transaction(out):
        pass
    out.chmod(0o750)
    with output_transaction(out):
        pass
    assert out.stat().st_mode & 0o777 == 0o750


@pytest.mark.parametrize("make, needle", [
    (lambda p: None, "empty folder name"),
    (lambda p: p.write_text("x"), "is an existing file, not a folder"),
    (lambda p: os.mkfifo(p), "is a FIFO (named pipe), not a folder"),
])
def test_bad_folders_are_named_with_the_flag(tmp_path, make, needle):
    path = tmp_path / "target"
    make(path)
    folder = "" if needle.startswith("empty") else path
    with pytest.raises(OutputFolderError, match="^--out '.*': " + re.escape(needle)):
        with output_transaction(folder, flag="--out"):
            raise AssertionError("the body must not run")
    with pytest.raises(OutputFolderError, match=re.escape(needle)):
        check_output_folder(folder)


def test_the_current_folder_and_its_parents_are_refused(tmp_path, monkeypatch):
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    for folder in (".", "..", str(tmp_path), "/"):
        with pytest.raises(OutputFolderError, match="is the current folder or contains it"):
            with output_transaction(folder):
                pass


def test_a_foreign_folder_is_refused_and_so_is_an_unmarked_one_of_outputs(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("years of work")
    with pytest.raises(OutputFolderError, match="holds files drake_quad did not write \\('thesis.tex'\\)"):
        with output_transaction(home):
            pass
    assert (home / "thesis.tex").read_text() == "years of work"
    old = tmp_path / "old_run"
    old.mkdir()
    (old / "result.json").write_text("{}")
    (old / "position.png").write_bytes(b"png")
    with pytest.raises(OutputFolderError,
                       match="holds files drake_quad did not write \\('position.png', 'result.json'\\)"):
        with output_transaction(old):
            pass
    assert listing(old).keys() == {"position.png", "result.json"}


def test_a_symbolic_link_is_followed(tmp_path):
    real = tmp_path / "real"
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    with output_transaction(link) as staging:
        (staging / "a.txt").write_text("x")
    assert link.is_symlink() and (real / "a.txt").read_text() == "x"


def test_keep_old_files_updates_part_of_a_folder(tmp_path):
    out = tmp_path / "out"
    with output_transaction(out) as staging:
        (staging / "study_a").mkdir()
        (staging / "study_a" / "n.json").write_text("a1")
        (staging / "study_b").mkdir()
        (staging / "study_b" / "n.json").write_text("b1")
    with output_transaction(out, keep_old_files=True) as staging:
        assert listing(staging).keys() == {"study_a/n.json", "study_b/n.json"}
        import shutil
        shutil.rmtree(staging / "study_b")
        (staging / "study_b").mkdir()
        (staging / "study_b" / "n.json").write_text("b2")
    assert (out / "study_a" / "n.json").read_text() == "a1" and (out / "study_b" / "n.json").read_text() == "b2"


def test_resume_reuses_the_staging_folder_of_an_interrupted_run(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        with output_transaction(out, resume=True) as staging:
            (staging / "flight_0.json").write_text("done")
            raise KeyboardInterrupt
    assert not out.exists()
    with output_transaction(out, resume=True) as again:
        assert again == staging and (again / "flight_0.json").read_text() == "done"
        (again / "flight_1.json").write_text("done")
    assert listing(out).keys() == {MARKER, "flight_0.json", "flight_1.json"}
    with pytest.raises(KeyboardInterrupt):
        with output_transaction(out, resume=True) as staging:
            (staging / "x").write_text("partial")
            raise KeyboardInterrupt
    with output_transaction(out) as fresh:  # without resume: a fresh start, leftovers gone
        assert list(fresh.iterdir()) == []
    assert hidden_beside(out) == []


def test_writing_into_a_folder_holds_off_its_transactions_and_vice_versa(tmp_path):
    plain = tmp_path / "plain"
    plain.mkdir()
    with writing_into(plain):  # no transaction's folder: nothing held, no lock file made
        assert hidden_beside(plain) == []
    out = tmp_path / "out"
    with output_transaction(out):
        pass
    with writing_into(out):
        with pytest.raises(OutputFolderBusy, match="a process writing a file into it"):
            with output_transaction(out):
                pass
        with writing_into(out):  # shared: file writers do not exclude each other
            pass
    with output_transaction(out):
        with pytest.raises(OutputFolderBusy, match="replacing it"):
            with writing_into(out):
                pass
    assert hidden_beside(out) == []


def test_without_an_atomic_exchange_the_commit_is_two_renames(tmp_path, monkeypatch):
    import drake_quad.io.output_folder as of
    monkeypatch.setattr(of, "_exchange", lambda a, b: False)  # not Linux, or a file system without it
    out = tmp_path / "out"
    with output_transaction(out) as staging:
        (staging / "a.txt").write_text("first")
    with output_transaction(out) as staging:
        (staging / "b.txt").write_text("second")
    assert listing(out).keys() == {MARKER, "b.txt"} and hidden_beside(out) == []
    # Killed between the two renames: the old folder is aside, none in place; the next run
    # puts it back (here it then fails, and the old folder is what stays).
    out.rename(tmp_path / ".out.old-0123456789ab")
    with pytest.raises(RuntimeError):
        with output_transaction(out):
            raise RuntimeError("fails")
    assert listing(out).keys() == {MARKER, "b.txt"} and hidden_beside(out) == []


def test_output_file_is_whole_or_absent(tmp_path):
    path = tmp_path / "bench" / "bench.json"
    with output_file(path) as tmp:
        tmp.write_text('{"a": 1}')
        assert not path.exists()
    assert path.read_text() == '{"a": 1}'
    with pytest.raises(RuntimeError):
        with output_file(path) as tmp:
            tmp.write_text('{"a": 2')
            raise RuntimeError("full disk")
    assert path.read_text() == '{"a": 1}'
    assert sorted(os.listdir(path.parent)) == ["bench.json"]
    with pytest.raises(OutputFolderError, match="is a folder, not a file"):
        with output_file(tmp_path):
            pass


def test_writable_folder_names_what_is_wrong(tmp_path, unwritable_folder):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputFolderError, match="plot folder '.*f': is an existing file, not a folder"):
        writable_folder(tmp_path / "f", what="plot")
    with pytest.raises(OSError, match="does not exist"):  # also an OSError, for I/O handlers
        writable_folder(tmp_path / "missing")
    assert writable_folder(tmp_path / "new" / "deep", create=True).is_dir()
    with pytest.raises(OutputFolderError, match="is not writable"):
        writable_folder(unwritable_folder)


# -- real processes ---------------------------------------------------------------------------------

HOLDER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from drake_quad.io.output_folder import output_transaction
    with output_transaction(sys.argv[1], resume=len(sys.argv) > 2) as staging:
        (staging / "partial.txt").write_text("half of the new output")
        print("holding", flush=True)
        time.sleep(60)
""")


def start_holder(out: Path, *args) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(out), *args], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "holding"
    return p


def test_a_killed_holder_never_blocks_and_its_leftovers_go_with_the_next_run(tmp_path):
    out = tmp_path / "out"
    with output_transaction(out) as staging:
        (staging / "old.txt").write_text("old")
    before = listing(out)
    holder = start_holder(out)
    try:
        with pytest.raises(OutputFolderBusy) as e:
            with output_transaction(out, flag="--out"):
                pass
        assert f"pid {holder.pid}" in str(e.value) and "-c" in str(e.value)
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=10)
    finally:
        holder.kill()
    assert listing(out) == before  # the old folder, whole
    left = hidden_beside(out)
    assert any(".staging-" in e for e in left)  # a SIGKILL cannot clean up ...
    with output_transaction(out) as staging:  # ... the next run does, and is not blocked
        (staging / "new.txt").write_text("new")
    assert listing(out).keys() == {MARKER, "new.txt"} and hidden_beside(out) == []


def test_resume_after_a_killed_run_finds_its_files(tmp_path):
    out = tmp_path / "out"
    holder = start_holder(out, "resume")
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=10)
    with output_transaction(out, resume=True) as staging:
        assert (staging / "partial.txt").read_text() == "half of the new output"


# -- drake-quad fly --out: real processes --------------------------------------------------------------

FLY = [sys.executable, "-m", "drake_quad.cli", "fly", "--quiet"]
# Simulated seconds of a flight that is still running when a test signals it: a 60 s flight
# takes about 2 s of wall time, so a signal sent after a busy machine's interpreter start-up
# could land after the run (rc 0) or during its exit (rc −2). This one takes about 14 s.
LONG_FLIGHT = "1000"
# Wall time from the staging folder's appearance to the signal: the loop is built and flying.
MID_FLIGHT_WAIT = 2.0


def old_output(out: Path) -> dict:
    """A complete earlier output folder (written as one, so it carries the marker)."""
    with output_transaction(out) as staging:
        for name in ("result.npz", "result.json", "metrics.json", "replay.html", "position.png"):
            (staging / name).write_bytes(f"old {name}".encode())
    return listing(out)


def wait_for(predicate, what: str, timeout: float = 60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def staging_of(out: Path):
    return [e for e in os.listdir(out.parent) if e.startswith(f".{out.name}.staging-")]


def test_a_second_fly_into_a_busy_folder_exits_2_at_once_naming_the_holder(tmp_path):
    out = tmp_path / "out"
    first = subprocess.Popen([*FLY, "--out", str(out), "--duration", LONG_FLIGHT, "--no-replay", "--no-plots"],
                             stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: staging_of(out), "the first run's staging folder")
        start = time.monotonic()
        second = subprocess.run([*FLY, "--out", str(out), "--target", "2", "2", "2"], capture_output=True,
                                text=True, timeout=120)
        # the refusal comes before any flight (the interpreter's start-up is most of it)
        assert second.returncode == 2 and time.monotonic() - start < 30
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1, second.stderr
        assert f"--out '{out}'" in lines[0] and "busy" in lines[0]
        assert f"pid {first.pid}" in lines[0] and "fly --quiet --out" in lines[0] and "since" in lines[0]
        assert first.poll() is None  # still flying: the signal below interrupts it
    finally:
        first.send_signal(signal.SIGINT)
        first.wait(timeout=60)
    assert first.returncode == 130 and not out.exists() and hidden_beside(out) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_an_interrupted_flight_leaves_the_old_folder_whole(tmp_path, sig):
    out = tmp_path / "out"
    before = old_output(out)
    p = subprocess.Popen([*FLY, "--out", str(out), "--target", "2", "2", "2", "--duration", LONG_FLIGHT],
                         stderr=subprocess.PIPE, text=True)
    wait_for(lambda: staging_of(out), "the run's staging folder")
    # Into the flight itself (it takes about 14 s of wall time): a run that ended early, with an
    # error or otherwise, is reported with its stderr rather than mistaken for an interrupt.
    time.sleep(MID_FLIGHT_WAIT)
    if p.poll() is not None:
        raise AssertionError(f"the flight ended before the signal (rc {p.returncode}): {p.communicate()[1]}")
    p.send_signal(sig)
    err = p.communicate(timeout=60)[1]
    assert listing(out) == before  # the old folder, whole and unchanged
    if sig == signal.SIGINT:
        assert p.returncode == 130 and "interrupted" in err, err
        assert hidden_beside(out) == []  # cleaned up on the way out
    else:
        assert staging_of(out)  # a killed process cannot clean up ...
    done = subprocess.run([*FLY, "--out", str(out), "--duration", "0.5", "--no-replay", "--no-plots"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert hidden_beside(out) == []  # ... the next run does
    assert set(listing(out)) == {MARKER, "result.npz", "result.json", "metrics.json"}


def test_a_full_disk_is_one_line_exit_1_and_the_old_folder_stays(tmp_path):
    import resource
    out = tmp_path / "out"
    before = old_output(out)

    def small_files():  # files over 1 MB fail as on a full disk (the replay is ≈ 2.4 MB)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000))

    p = subprocess.run([*FLY, "--out", str(out), "--duration", "0.5", "--no-plots"], capture_output=True,
                       text=True, timeout=120, preexec_fn=small_files)
    lines = [line for line in p.stderr.strip().splitlines() if not line.startswith("INFO:drake:")]
    assert p.returncode == 1 and len(lines) == 1, p.stderr
    assert lines[0].startswith(f"drake-quad fly: error: writing '{out}' failed: File too large")
    assert "left as it was" in lines[0]
    assert listing(out) == before and hidden_beside(out) == []


# -- drake-quad fly --out: in process ------------------------------------------------------------------

def test_no_replay_and_no_plots_leave_no_stale_files(tmp_path, capsys):
    from drake_quad.cli import main
    out = tmp_path / "out"
    old_output(out)
    assert main(["fly", "--out", str(out), "--duration", "0.5", "--no-replay", "--no-plots"]) == 0
    assert set(listing(out)) == {MARKER, "result.npz", "result.json", "metrics.json"}
    assert "3 files in" in capsys.readouterr().out


@pytest.mark.parametrize("make, needle", [
    (None, "--out '': empty folder name"),
    ("file", "is an existing file, not a folder"),
    ("fifo", "is a FIFO (named pipe), not a folder"),
    ("foreign", "holds files drake_quad did not write ('notes.txt')"),
])
def test_bad_out_folders_are_one_line_exit_2_before_flying(tmp_path, capsys, make, needle):
    from drake_quad.cli import main
    target = tmp_path / "target"
    if make == "file":
        target.write_text("precious")
    elif make == "fifo":
        os.mkfifo(target)
    elif make == "foreign":
        target.mkdir()
        (target / "notes.txt").write_text("precious")
    assert main(["fly", "--out", "" if make is None else str(target), "--duration", "0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and err[0].startswith("drake-quad fly: --out")
    if make == "file":
        assert target.read_text() == "precious"
    if make == "foreign":
        assert os.listdir(target) == ["notes.txt"]
    assert hidden_beside(target) == []


def test_the_current_folder_is_refused(tmp_path, monkeypatch, capsys):
    from drake_quad.cli import main
    monkeypatch.chdir(tmp_path)
    assert main(["fly", "--out", ".", "--duration", "0.5"]) == 2
    assert "is the current folder" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []

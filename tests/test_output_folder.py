"""Output folders as transactions (drake_quad/output_folder.py): lock, staging, swap, roll-back."""

import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from drake_quad.output_folder import (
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


def test_a_foreign_folder_is_refused_a_legacy_one_accepted(tmp_path):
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
    with output_transaction(old, legacy_patterns=("result.*", "*.png")) as staging:
        (staging / "result.json").write_text("{}")
    assert listing(old).keys() == {MARKER, "result.json"}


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
    out = tmp_path / "out"
    out.mkdir()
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
    from drake_quad.output_folder import output_transaction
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

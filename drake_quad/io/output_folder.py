"""Output folders as transactions: a lock per folder, a staging folder, one atomic swap.

    with output_transaction("runs/a", what="output", flag="--out") as staging:
        ...write every file into staging...
    # runs/a is now exactly what was written into staging

What a reader of ``runs/a`` sees, at any moment: the previous complete folder or the new
complete one, never a mix, never a half-written file. In detail:

* **Lock.** ``<parent>/.<name>.lock`` (beside the folder, not in it, since the folder is
  swapped), taken with ``fcntl.flock`` before any work. A second writer is refused at once
  with :class:`OutputFolderBusy`, whose message names the folder and the holder (pid, host,
  command line, since when; the holder writes them into the lock file). The kernel releases
  the lock when its process dies, so a killed holder (SIGKILL, a power cut of a client)
  never blocks the folder; the holder removes the lock file when it finishes.
* **Staging.** The run writes into ``<parent>/.<name>.staging-<12 hex>`` (same file system,
  so the move is a rename, not a copy).
* **Commit** (the ``with`` body returned normally): if the folder exists, Linux's
  ``renameat2(RENAME_EXCHANGE)`` swaps the two folders in one step; the old one (now under
  the staging name) is then deleted. Where the exchange is unsupported (not Linux, an old
  kernel or a file system without it) the folder is renamed aside and the staging folder
  renamed into place: a reader may then, for that instant, find no folder at all, but never
  a mix (if the run is killed in that instant, the next run puts the old folder back). The
  new folder gets the old one's permission bits.
* **Roll-back** (an exception, ``KeyboardInterrupt`` included): the staging folder is
  deleted and the folder is left as it was. A run killed outright (SIGKILL) cannot clean
  up; the next run of the same folder deletes its leftovers (``.<name>.staging-*`` and
  ``.<name>.old-*``) under the lock, so they cannot belong to a live writer.
* **Resume** (``resume=True``): the staging folder of an interrupted run of the same folder
  is reused, not deleted, and it is also kept when the body raises; long work (a campaign's
  finished flights) can then carry on from what is already in it. Only complete files
  belong there: write each one whole (``atomic_write_bytes``). A later run without
  ``resume`` deletes it.
* **Safety.** Committing replaces the whole folder, so the folder must be one this module
  wrote: an existing, non-empty folder is accepted only if it holds the marker file
  ``.drake-quad-output`` (written into every committed folder).
  Anything else (a home folder given by mistake) is refused before any work, as are ``""``,
  the current folder or one containing it, a mount point, a file, a FIFO, and a parent in
  which nothing can be created.

Errors: :class:`OutputFolderError` (a ``ValueError`` and an ``OSError``, so that both
configuration-error and I/O-error handlers catch it) for a bad folder; a failure while
writing (a full disk) is the plain ``OSError`` of the write, after the roll-back.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import os
import re
import secrets
import shutil
import socket
import stat
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "FileLock",
    "MARKER",
    "OutputFolderBusy",
    "OutputFolderError",
    "check_output_folder",
    "output_file",
    "output_transaction",
    "staging_folders",
    "writing_into",
    "writable_folder",
]

MARKER = ".drake-quad-output"  # in every committed folder: "this module wrote it; it may be replaced"
_TOKEN = re.compile(r"[0-9a-f]{12}")
_STAGING = re.compile(r"\..+\.staging-[0-9a-f]{12}")
_MAX_HOLDER_TEXT = 300  # characters of the holder's command line quoted in a busy message


class OutputFolderError(OSError, ValueError):
    """A folder that cannot be an output folder, or cannot be written: the message names
    the folder (as the CLI flag when one is given) and what is wrong."""


class OutputFolderBusy(OutputFolderError):
    """Another writer holds the folder's lock; the message names the folder and the holder."""


def _label(folder, what: str, flag: str | None) -> str:
    return f"{flag} '{folder}'" if flag else f"{what} folder '{folder}'"


def _mode(path: Path, label: str) -> int | None:
    """``path``'s st_mode, None if it does not exist; OutputFolderError (naming ``label``) if it
    cannot be looked at."""
    try:
        return path.stat().st_mode
    except FileNotFoundError:
        return None
    except OSError as e:
        raise OutputFolderError(f"{label}: cannot be used: {e.strerror or e}") from None


def _folder_mode(path: Path, label: str) -> int | None:
    """As ``_mode``, and an OutputFolderError if ``path`` exists but is not a folder."""
    mode = _mode(path, label)
    if mode is not None and not stat.S_ISDIR(mode):
        raise OutputFolderError(f"{label}: is {_kind(mode)}, not a folder")
    return mode


def _kind(mode: int) -> str:
    if stat.S_ISREG(mode):
        return "an existing file"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a folder"


# -- plain folder checks ----------------------------------------------------------------------

def writable_folder(folder: str | os.PathLike, *, what: str = "output", create: bool = False,
                    flag: str | None = None) -> Path:
    """Check, before any work, that files can be created in ``folder`` (made first, with its
    parents, if ``create``). Raises :class:`OutputFolderError` naming the folder if it is
    missing (and not ``create``), is not a folder, or refuses new files. Returns the Path.

    This is the check for writing single files into a folder (a replay, a plot, a result);
    a whole output folder is written with :func:`output_transaction`."""
    label = _label(folder, what, flag)
    if os.fspath(folder) == "":
        raise OutputFolderError(f"{label}: empty folder name")
    folder = Path(folder)
    mode = _folder_mode(folder, label)
    if mode is None and not create:
        raise OutputFolderError(f"{label}: does not exist")
    try:
        if mode is None:
            folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".drake_quad.", suffix=".probe", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputFolderError(f"{label}: is not writable: {e.strerror or e}") from None
    return folder


def _target(folder, what: str, flag: str | None) -> Path:
    """The folder a transaction will replace (symbolic links followed), checked; its parent is
    created if missing."""
    label = _label(folder, what, flag)
    if os.fspath(folder) == "":
        raise OutputFolderError(f"{label}: empty folder name (name a folder, e.g. runs/first)")
    target = Path(os.path.realpath(folder))
    cwd = Path(os.path.realpath(os.getcwd()))
    if target == cwd or target in cwd.parents:
        raise OutputFolderError(f"{label}: is the current folder or contains it; an output folder is replaced "
                                "as a whole: name a folder of its own, e.g. runs/first")
    mode = _folder_mode(target, label)
    if mode is not None and os.path.ismount(target):
        raise OutputFolderError(f"{label}: is a mount point, which cannot be replaced; name a folder inside it")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputFolderError(f"{label}: its parent folder cannot be created: {e.strerror or e}") from None
    if not target.parent.is_dir():
        raise OutputFolderError(f"{label}: its parent '{target.parent}' is not a folder")
    return target


def _foreign_entries(target: Path) -> list[str]:
    """Entries of an existing folder that show it is not an output folder of ours (empty if
    it is missing, empty or marked)."""
    try:
        entries = sorted(os.listdir(target))
    except FileNotFoundError:
        return []
    except OSError as e:
        raise OutputFolderError(f"folder '{target}': cannot be read: {e.strerror or e}") from None
    if not entries or MARKER in entries:
        return []
    return entries


def check_output_folder(folder: str | os.PathLike, *, what: str = "output", flag: str | None = None) -> Path:
    """Every check :func:`output_transaction` makes before it takes the lock, without taking
    it: raises :class:`OutputFolderError` naming the folder; returns the resolved folder."""
    target = _target(folder, what, flag)
    foreign = _foreign_entries(target)
    if foreign:
        raise OutputFolderError(_foreign_message(folder, what, flag, foreign))
    return target


def _foreign_message(folder, what, flag, foreign) -> str:
    shown = ", ".join(repr(e) for e in foreign[:3]) + (", ..." if len(foreign) > 3 else "")
    return (f"{_label(folder, what, flag)}: exists and holds files drake_quad did not write ({shown}); an output "
            "folder is replaced as a whole: name a new or empty folder, or a previous output folder")


# -- locks ------------------------------------------------------------------------------------

def _holder_info(what: str) -> dict:
    command = " ".join([os.path.basename(sys.argv[0] or "python")] + sys.argv[1:]) if sys.argv else "python"
    return {"pid": os.getpid(), "host": socket.gethostname(), "command": command[:_MAX_HOLDER_TEXT],
            "since": time.strftime("%Y-%m-%d %H:%M:%S %z"), "what": what}


def _describe_holder(lock_path: Path) -> str:
    """The holder's info from its lock file (it writes it right after taking the lock)."""
    for _ in range(20):
        try:
            info = json.loads(lock_path.read_text(encoding="utf-8", errors="replace"))
            if isinstance(info, dict) and "pid" in info:
                return (f"pid {info.get('pid')} on {info.get('host')}, since {info.get('since')}, "
                        f"command: {str(info.get('command'))[:_MAX_HOLDER_TEXT]}")
        except (OSError, ValueError):
            pass
        time.sleep(0.01)  # taken an instant ago: the info is being written
    return "a process writing a file into it"  # shared holders (see writing_into) leave no info


class FileLock:
    """An ``fcntl.flock`` on a lock file that its holder deletes when done (``take`` it,
    ``release`` it); the kernel releases it if the process dies.

    Deleting lock files is safe because a lock counts only if, once taken, the path still
    names the locked file (checked with fstat/stat); otherwise it is taken again."""

    def __init__(self, path: Path, fd: int):
        self.path, self.fd = path, fd

    @classmethod
    def take(cls, path: Path, *, exclusive: bool = True, blocking: bool = False,
             create: bool = True) -> FileLock | None:
        """The lock, or None if another process holds it (and not ``blocking``), or if
        ``create`` is false and there is no lock file."""
        operation = (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | (0 if blocking else fcntl.LOCK_NB)
        while True:
            flags = (os.O_RDWR | os.O_CREAT) if create else os.O_RDONLY
            try:
                fd = os.open(path, flags | os.O_CLOEXEC, 0o666)
            except FileNotFoundError:
                if not create:
                    return None
                raise
            try:
                fcntl.flock(fd, operation)
            except BlockingIOError:
                os.close(fd)
                return None
            except BaseException:
                os.close(fd)
                raise
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(path))
            except FileNotFoundError:
                same = False
            if same:
                return cls(path, fd)
            os.close(fd)  # the holder before us deleted it: lock the current file
            if not create:
                return None

    def write_info(self, info: dict) -> None:
        data = json.dumps(info).encode()
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, data, 0)

    def release(self, *, remove: bool = True) -> None:
        """Unlock, deleting the lock file if ``remove`` and no one else holds it."""
        if self.fd < 0:
            return
        if remove:
            try:  # a shared holder deletes the file only if it is the last one
                fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                os.unlink(self.path)
            except OSError:
                pass
        os.close(self.fd)
        self.fd = -1


def _lock_folder(lock_path: Path, folder, what: str, flag: str | None) -> FileLock:
    label = _label(folder, what, flag)
    try:
        lock = FileLock.take(lock_path)
    except OSError as e:
        raise OutputFolderError(f"{label}: is not writable: its lock file cannot be created in "
                                f"'{lock_path.parent}': {e.strerror or e}") from None
    if lock is None:
        raise OutputFolderBusy(f"{label}: busy: another run is writing it ({_describe_holder(lock_path)}); "
                               "wait for it to finish or choose another folder")
    try:
        lock.write_info(_holder_info(what))
    except OSError as e:
        lock.release()
        raise OutputFolderError(f"{label}: cannot write its lock file {lock_path}: {e.strerror or e}") from None
    return lock


# -- the transaction ------------------------------------------------------------------------

def _names(target: Path) -> tuple[str, str, str]:
    """(lock, staging, old) name prefixes beside ``target``; long names are shortened with a
    hash so the hidden names stay within the file system's name limit."""
    name = target.name
    if len(name) > 200:
        import hashlib
        name = name[:100] + "-" + hashlib.sha256(target.name.encode()).hexdigest()[:16]
    return f".{name}.lock", f".{name}.staging-", f".{name}.old-"


def _leftovers(parent: Path, prefix: str) -> list[Path]:
    try:
        entries = os.listdir(parent)
    except OSError:
        return []
    return [parent / e for e in entries if e.startswith(prefix) and _TOKEN.fullmatch(e[len(prefix):])]


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
    with contextlib.suppress(FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError):
        os.unlink(path)  # a leftover that is a file or a link


def staging_folders(folder: str | os.PathLike) -> list[Path]:
    """The staging folders that interrupted transactions of ``folder`` left beside it, oldest
    first: the last is the one ``output_transaction(..., resume=True)`` carries on in. (One
    holding the marker file is a complete folder: a new one killed just before its swap, or
    an old one killed before it was deleted.)"""
    if os.fspath(folder) == "":
        return []
    target = Path(os.path.realpath(folder))
    _, staging_prefix, _ = _names(target)
    found = []
    for path in _leftovers(target.parent, staging_prefix):
        with contextlib.suppress(OSError):
            found.append((path.stat().st_mtime, path))
    return [p for _, p in sorted(found)]


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False if unsupported here."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # a C library without the wrapper (glibc < 2.28, musl)
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, f"cannot move the new folder into place: {os.strerror(code)}", str(b))


def _fsync_folder(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _commit(staging: Path, target: Path, old_prefix: str) -> None:
    """Move ``staging`` into place at ``target`` (see the module docstring)."""
    try:
        old_mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        old_mode = None
    if old_mode is None:
        os.rename(staging, target)
    else:
        os.chmod(staging, old_mode)
        if _exchange(staging, target):
            _remove_tree(staging)  # now the old folder
        else:
            old = target.parent / f"{old_prefix}{secrets.token_hex(6)}"
            os.rename(target, old)
            try:
                os.rename(staging, target)
            except BaseException:
                os.rename(old, target)
                raise
            _remove_tree(old)
    _fsync_folder(target.parent)


# Lock files, probes, temporaries and staging folders of this module's writers: never carried over.
_TRANSIENT = re.compile(r"\..+\.(lock|probe)|\..+\.(tmp|saving|staging|old)-[0-9a-f]{12}")


def _copy_links(source: Path, destination: Path) -> None:
    """Fill ``destination`` with ``source``'s entries as hard links (copies where links fail);
    safe because every writer of this package replaces files, never edits them in place."""
    def link(src, dst):
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)
    for entry in os.listdir(source):
        src, dst = source / entry, destination / entry
        if entry == MARKER or _TRANSIENT.fullmatch(entry):
            continue
        if src.is_dir() and not src.is_symlink():
            shutil.copytree(src, dst, symlinks=True, copy_function=link)
        elif src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            link(src, dst)


@contextlib.contextmanager
def output_transaction(folder: str | os.PathLike, *, what: str = "output", flag: str | None = None,
                       resume: bool = False, keep_old_files: bool = False) -> Iterator[Path]:
    """Write a whole output folder as one transaction (see the module docstring).

    Takes the folder's lock (refusing at once with :class:`OutputFolderBusy`), deletes the
    leftovers of killed runs, creates a staging folder beside ``folder`` and yields it. On a
    normal exit the staging folder replaces ``folder`` in one step; on an exception
    (``KeyboardInterrupt`` included) it is deleted and ``folder`` is untouched.

    Args:
        folder: the output folder (created if missing, with its parents); a symbolic link is
            followed and its target replaced.
        what: what the folder holds, for messages ("output", "replays", ...).
        flag: the command-line flag that named it ("--out"): messages then name the flag.
        resume: reuse the staging folder of an interrupted run of this folder, and keep the
            staging folder when the body raises, so that the work can carry on.
        keep_old_files: the staging folder starts as a copy (hard links) of the current
            folder's contents, for runs that update part of a folder (``reproduce --only``).

    Raises:
        OutputFolderError: a bad folder, before any work (the message names it).
        OutputFolderBusy: another writer holds the folder.
        OSError: the write or the final move failed (the folder is then untouched).
    """
    target = _target(folder, what, flag)
    lock_name, staging_prefix, old_prefix = _names(target)
    parent = target.parent
    lock = _lock_folder(parent / lock_name, folder, what, flag)
    try:
        foreign = _foreign_entries(target)
        if foreign:
            raise OutputFolderError(_foreign_message(folder, what, flag, foreign))
        olds = sorted(_leftovers(parent, old_prefix), key=lambda p: p.stat().st_mtime)
        if olds and not os.path.lexists(target):
            # killed between the two renames of the fallback commit: the old folder is still whole
            os.rename(olds.pop(), target)
        for old in olds:
            _remove_tree(old)
        previous = sorted(_leftovers(parent, staging_prefix), key=lambda p: p.stat().st_mtime)
        staging = previous.pop() if (resume and previous) else None
        for leftover in previous if resume else _leftovers(parent, staging_prefix):
            _remove_tree(leftover)
        if staging is None:
            staging = parent / f"{staging_prefix}{secrets.token_hex(6)}"
            try:
                os.mkdir(staging)
                if keep_old_files and target.is_dir():
                    _copy_links(target, staging)
            except OSError as e:
                _remove_tree(staging)
                raise OutputFolderError(f"{_label(folder, what, flag)}: cannot create its staging folder "
                                        f"{staging}: {e.strerror or e}") from None
        try:
            yield staging
            (staging / MARKER).write_text(f"drake_quad {what} folder: written as a whole by one run, and "
                                          "replaced as a whole by the next one\n")
            _commit(staging, target, old_prefix)
        except BaseException:
            if not resume:
                _remove_tree(staging)
            raise
    finally:
        lock.release()


@contextlib.contextmanager
def writing_into(folder: str | os.PathLike) -> Iterator[None]:
    """Hold ``folder`` against a transaction while files are written into it directly.

    A shared hold on the folder's transaction lock: transactions of that folder are refused
    (:class:`OutputFolderBusy`) while it lasts, and it is refused while a transaction runs,
    so that a file written into a folder is never lost by the folder being swapped under it.
    Only folders that transactions write (those with the marker file, or a lock file beside
    them) are held; where the lock file cannot be created (a read-only parent) no transaction
    can run either, and nothing is held."""
    target = Path(os.path.realpath(folder))
    lock_path = target.parent / _names(target)[0]
    if target.parent == target or _STAGING.fullmatch(target.name) or not (
            (target / MARKER).exists() or lock_path.exists()):
        # The root folder is never a transaction's, a staging folder is under its own lock, and a
        # folder without the marker or a lock file is no transaction's (no stray lock files beside
        # every folder a file is saved into).
        yield
        return
    try:
        lock = FileLock.take(lock_path, exclusive=False)
    except OSError:
        lock = None
    else:
        if lock is None:
            raise OutputFolderBusy(f"folder '{folder}': busy: another run is replacing it "
                                   f"({_describe_holder(lock_path)}); wait for it to finish")
        with contextlib.suppress(OSError):
            os.ftruncate(lock.fd, 0)  # no exclusive holder: any info in it is a killed one's
    try:
        yield
    finally:
        if lock is not None:
            lock.release()


@contextlib.contextmanager
def output_file(path: str | os.PathLike, *, what: str = "output", flag: str | None = None) -> Iterator[Path]:
    """Write one output file as a transaction: the file's lock (``.<name>.lock`` beside it;
    a second writer is refused at once with :class:`OutputFolderBusy`), a temporary name in
    the same folder yielded for writing, then a rename over ``path`` on a normal exit, or
    its removal on an exception. Temporaries of killed writers (``.<name>.tmp-<hex>``) are
    deleted by the next writer of the same file. The folder is created if missing."""
    path = Path(path)
    label = f"{flag} '{path}'" if flag else f"{what} file '{path}'"
    if os.fspath(path) in ("", "."):
        raise OutputFolderError(f"{label}: empty file name")
    mode = _mode(path, label)
    if mode is not None and not stat.S_ISREG(mode):
        raise OutputFolderError(f"{label}: is {'a folder' if stat.S_ISDIR(mode) else _kind(mode)}, not a file")
    folder = writable_folder(path.parent if str(path.parent) else Path("."), what=what, create=True)
    with writing_into(folder):
        lock = _lock_folder(folder / f".{path.name}.lock", path, what, flag)
        try:
            prefix = f".{path.name}.tmp-"
            for leftover in _leftovers(folder, prefix):
                _remove_tree(leftover)
            tmp = folder / f"{prefix}{secrets.token_hex(6)}"
            try:
                yield tmp
                with open(tmp, "rb+") as f:
                    os.fsync(f.fileno())
                os.replace(tmp, path)
                _fsync_folder(folder)
            except BaseException:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
                raise
        finally:
            lock.release()

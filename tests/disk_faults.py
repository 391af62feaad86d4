"""A disk that fills up: shared by the tests of result files and replays."""

import errno
import os


def full_disk_on_call(monkeypatch, n: int):
    """Make the n-th os.fsync (1-based) fail as a full disk does."""
    calls = []
    real = os.fsync

    def fsync(fd):
        calls.append(fd)
        if len(calls) == n:
            raise OSError(errno.ENOSPC, "No space left on device (simulated)")
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return calls

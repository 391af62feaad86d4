"""Small checks shared by every configuration class.

Each raises ``ValueError`` whose message starts with the field's name, so a user
can find the offending key at once (the messages are part of the tested API).
"""

from __future__ import annotations

import contextlib
import math
import os
import stat
from collections.abc import Iterable, Sequence

import numpy as np


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names the file and the key
    (public as ``drake_quad.ConfigError``, from ``yaml_io``)."""


@contextlib.contextmanager
def as_config_error():
    """Re-raise a ``ValueError`` of the checks inside the block as a ``ConfigError`` with
    the same message (which starts with the field), for constructors of systems whose
    arguments are scenario fields."""
    try:
        yield
    except ConfigError:
        raise
    except ValueError as e:
        raise ConfigError(str(e)) from None


def positive_finite(field: str, value) -> float:
    """Return ``value`` as a float after checking it is finite and > 0."""
    v = real_scalar(field, value)
    if not v > 0.0:
        raise ValueError(f"{field}: must be > 0, got {cut(value)}")
    return v


def nonnegative_finite(field: str, value) -> float:
    """Return ``value`` as a float after checking it is finite and >= 0."""
    v = real_scalar(field, value)
    if v < 0.0:
        raise ValueError(f"{field}: must be >= 0, got {cut(value)}")
    return v


def real_scalar(field: str, value) -> float:
    """Return ``value`` as a finite float (booleans are rejected)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{field}: must be a real number, got {cut(value)}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond the float range, e.g. 10**400
        v = math.inf
    if not math.isfinite(v):
        raise ValueError(f"{field}: must be finite, got {cut(value)}")
    return v


def positive_int(field: str, value, *, minimum: int = 1) -> int:
    """Return ``value`` as an int after checking it is an integer >= minimum."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{field}: must be an integer >= {minimum}, got {cut(value)}")
    if value < minimum:
        raise ValueError(f"{field}: must be an integer >= {minimum}, got {cut(value)}")
    return int(value)


def finite_vector(field: str, value, size: int | None = None) -> tuple[float, ...]:
    """Return ``value`` as a tuple of finite floats, of length ``size`` if given."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{field}: must be a list of numbers, got {cut(value)}") from None
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"{size} numbers" if size is not None else "a flat list of numbers"
        raise ValueError(f"{field}: must be {want}, got {cut(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: every entry must be finite, got {cut(value)}")
    return tuple(float(v) for v in arr)


def nonnegative_vector(field: str, value, size: int) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``size`` finite floats, each >= 0."""
    values = finite_vector(field, value, size)
    if min(values) < 0.0:
        raise ValueError(f"{field}: every entry must be >= 0, got {cut(value)}")
    return values


def finite_matrix(field: str, value, shape: tuple[int, int]) -> np.ndarray:
    """Return ``value`` as a float array of exactly ``shape`` with finite entries."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{field}: must be a {shape[0]}x{shape[1]} matrix of numbers") from None
    if arr.shape != shape:
        raise ValueError(f"{field}: must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: every entry must be finite")
    return arr


def points(field: str, value, *, min_rows: int = 1, finite: bool = True) -> np.ndarray:
    """``value`` as an (M, 3) float array of points (m), a copy, with M ≥ min_rows and,
    if ``finite``, every entry finite."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{field}: must be an M×3 array of numbers (m)") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{field}: must have shape (M, 3), got {arr.shape}")
    if arr.shape[0] < min_rows:
        raise ValueError(f"{field}: needs at least {min_rows} point(s), got {arr.shape[0]}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: every entry must be finite")
    return arr


def one_of(field: str, value, allowed: Iterable[str]) -> str:
    """Check that ``value`` is one of ``allowed`` (strings)."""
    allowed = tuple(allowed)
    if value not in allowed:
        raise ValueError(f"{field}: must be one of {', '.join(map(repr, allowed))}; got {cut(value)}")
    return value


def finite_port_value(system_name: str, port: str, value: Sequence[float]) -> np.ndarray:
    """Check a vector read from an input port; names the system and the port."""
    arr = np.asarray(value, dtype=float)
    # x·x is finite exactly when every entry is, unless an entry is beyond 1e154 (then
    # look at each): one BLAS call, four times cheaper than isfinite().all() on the hot path.
    square = arr.dot(arr) if arr.ndim == 1 else math.inf
    if not math.isfinite(square) and not np.isfinite(arr).all():
        raise ValueError(
            f"{system_name}: input port '{port}' has a non-finite value {np.array2string(arr, precision=4)}"
        )
    return arr


def file_kind_problem(path) -> str | None:
    """Why ``path`` cannot be read as a regular file ("does not exist", "is a folder,
    not a file", "is a FIFO (named pipe), not a file", ...), or None if it can be tried."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "does not exist"
    except NotADirectoryError:
        return "does not exist (a part of the path is not a folder)"
    except PermissionError as e:
        return f"cannot be read ({e.strerror})"
    except OSError as e:
        return f"cannot be read ({e.strerror or e})"
    if stat.S_ISREG(mode):
        return None
    for test, what in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return f"is {what}, not a regular file"
    return "is not a regular file"


def cut(value, limit: int = 80) -> str:
    """repr(value), cut to about ``limit`` characters with the full length said, so that
    a bad 50 MB value is not echoed whole in a message."""
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… ({len(text):,} characters)"

"""SimulationResult: the logs of one closed-loop flight, one row per control tick.

Saved as two files side by side, written to temporary names and renamed so that
a reader never sees half a result: ``<stem>.npz`` (the arrays, no pickles) and
``<stem>.json`` (metrics, the scenario, the format version).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .output_folder import writable_folder

__all__ = [
    "ARRAY_FIELDS",
    "FORMAT_VERSION",
    "OPTIONAL_ARRAY_FIELDS",
    "ResultFileError",
    "SimulationResult",
    "atomic_write_bytes",
    "jsonable",
    "result_fields",
    "writable_folder",
]

FORMAT_VERSION = 1
_UMASK = os.umask(0)
os.umask(_UMASK)

ARRAY_FIELDS = (
    "t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref",
    "status", "fallback", "solve_time", "cost", "plan",
)
# Arrays added later: saved with the others; missing from an older file, they load as NaN.
OPTIONAL_ARRAY_FIELDS = ("wind",)


class ResultFileError(ValueError):
    """A results file is missing, truncated, or from an unknown format version."""


@dataclass(eq=False)
class SimulationResult:
    """Arrays per control tick k = 0…T−1 at times t_k = k·dt.

    Row k holds the state x(t_k) the controller measured, and what it did with it:
        t (T,): s.
        state (T×12): true plant state at t_k (m, m/s, rad, rad/s).
        u (T×4): absolute input applied on [t_k, t_k+1) (N, N, N, N·m).
        y (T×3): measured output at t_k, m (position + disturbance + noise).
        y_ref (T×3): output reference at t_k, m.
        d (T×3): true output disturbance at t_k, m (zeros for the input model).
        d_hat (T×3): disturbance estimate used at tick k (m for the output model,
            N for the input/force model).
        x_ref (T×12), u_ref (T×4): the target that the controller tracked at tick k.
        status (T,): MpcStatus code of the solve at tick k (0 = optimal).
        fallback (T,): Fallback code of the input applied at tick k (0 = none).
        solve_time (T,): wall time of the controller's step, s.
        cost (T,): optimal value V_N*(x_k) of the solve at tick k; NaN on a tick that
            used a fallback (no optimal value exists). For the LQR, its cost-to-go
            (x_k − x_ref)ᵀP(x_k − x_ref).
        plan (T×(N+1)×12): predicted states x_0…x_N of the solve at tick k
            (empty second axis for the LQR).
        metrics: dict of scalar numbers (see metrics.py).
        scenario: the scenario as a plain dict (YAML-able), or None.
        wind (T×3): true external (wind) force on the body at t_k, world frame, N,
            as the wind source gave it; NaN when unknown (a file saved before it was
            logged).
    """

    t: np.ndarray
    state: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    d: np.ndarray
    d_hat: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    status: np.ndarray
    fallback: np.ndarray
    solve_time: np.ndarray
    cost: np.ndarray
    plan: np.ndarray
    metrics: dict = field(default_factory=dict)
    scenario: dict | None = None
    wind: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.t)
        if self.wind is None:
            self.wind = np.full((n, 3), np.nan)
        for name in ARRAY_FIELDS + OPTIONAL_ARRAY_FIELDS:
            arr = np.asarray(getattr(self, name))
            if arr.shape[:1] != (n,):
                raise ValueError(f"{name}: expected {n} rows (one per tick), got shape {arr.shape}")
            setattr(self, name, arr)

    @property
    def num_ticks(self) -> int:
        return len(self.t)

    @property
    def position(self) -> np.ndarray:
        """True position (T×3), m."""
        return self.state[:, :3]

    def save(self, path: str | os.PathLike) -> tuple[Path, Path]:
        """Write ``<path>.npz`` and ``<path>.json`` (a suffix on ``path`` is dropped).

        Both files are written to temporary names in the same folder and renamed
        only once both are complete, so a failed write (a full disk, an unwritable
        folder) leaves no partial file and no temporary file, and keeps a previous
        result of the same name. Returns both paths.
        Raises ``OSError`` (with the folder named) if the folder does not exist or
        is not writable, or the write fails.
        """
        stem = Path(path)
        if stem.suffix in (".npz", ".json"):
            stem = stem.with_suffix("")
        writable_folder(stem.parent if str(stem.parent) else Path("."), what="results")
        arrays = {name: getattr(self, name) for name in ARRAY_FIELDS + OPTIONAL_ARRAY_FIELDS}
        meta = {
            "format_version": FORMAT_VERSION,
            "num_ticks": self.num_ticks,
            "metrics": jsonable(self.metrics),
            "scenario": jsonable(self.scenario),
        }
        npz_path, json_path = stem.with_suffix(".npz"), stem.with_suffix(".json")
        # Both files are written to temporary names first and renamed only when both
        # are complete: a failure while writing (a full disk, say) changes nothing.
        tmp_npz = _write_temporary(npz_path, lambda f: np.savez_compressed(f, **arrays))
        try:
            text = json.dumps(meta, indent=2, sort_keys=True).encode()
            tmp_json = _write_temporary(json_path, lambda f: f.write(text))
        except BaseException:
            _remove(tmp_npz)
            raise
        try:
            os.replace(tmp_npz, npz_path)
        except BaseException:
            _remove(tmp_npz)
            _remove(tmp_json)
            raise
        try:
            os.replace(tmp_json, json_path)
        except BaseException:
            _remove(tmp_json)
            raise
        return npz_path, json_path

    @classmethod
    def load(cls, path: str | os.PathLike) -> SimulationResult:
        """Read a result written by ``save``. Raises ``ResultFileError`` naming the file
        when it is missing, truncated, or from a newer format version."""
        stem = Path(path)
        if stem.suffix in (".npz", ".json"):
            stem = stem.with_suffix("")
        npz_path, json_path = stem.with_suffix(".npz"), stem.with_suffix(".json")
        try:
            meta = json.loads(json_path.read_text())
        except FileNotFoundError:
            raise ResultFileError(f"{json_path}: no such results file") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ResultFileError(f"{json_path}: not a valid results file (truncated?): {e}") from None
        except OSError as e:  # a folder of that name, no permission, an I/O error
            raise ResultFileError(f"{json_path}: cannot be read: {e.strerror or e}") from None
        version = meta.get("format_version") if isinstance(meta, dict) else None
        if isinstance(version, bool) or not isinstance(version, int):
            raise ResultFileError(f"{json_path}: has no format_version; not a drake_quad results file")
        if version < 1:
            raise ResultFileError(f"{json_path}: format version {version} is not one drake_quad ever wrote")
        if version > FORMAT_VERSION:
            raise ResultFileError(
                f"{json_path}: format version {version} is newer than this drake_quad reads "
                f"({FORMAT_VERSION}); upgrade drake_quad"
            )
        try:
            with np.load(npz_path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in ARRAY_FIELDS}
                arrays.update({name: data[name] for name in OPTIONAL_ARRAY_FIELDS if name in data.files})
        except FileNotFoundError:
            raise ResultFileError(f"{npz_path}: no such results file") from None
        except (IsADirectoryError, PermissionError) as e:
            raise ResultFileError(f"{npz_path}: cannot be read: {e.strerror or e}") from None
        except KeyError as e:
            raise ResultFileError(f"{npz_path}: missing array {e}") from None
        except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError on truncation
            raise ResultFileError(f"{npz_path}: not a valid results file (truncated?): {e}") from None
        if len(arrays["t"]) != meta.get("num_ticks"):
            raise ResultFileError(
                f"{npz_path}: holds {len(arrays['t'])} ticks, {json_path} says {meta.get('num_ticks')}")
        metrics, scenario = meta.get("metrics") or {}, meta.get("scenario")
        if not isinstance(metrics, dict) or not (scenario is None or isinstance(scenario, dict)):
            raise ResultFileError(f"{json_path}: 'metrics' and 'scenario' must be mappings")
        try:
            return cls(**arrays, metrics=metrics, scenario=scenario)
        except ValueError as e:  # an array with the wrong number of rows
            raise ResultFileError(f"{npz_path}: inconsistent arrays: {e}") from None


def _remove(path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _write_temporary(path: Path, write) -> str:
    """Write through ``write(fileobj)`` to a new temporary file beside ``path``
    (flushed and synced) and return its name; on any failure the temporary file
    is removed and an ``OSError`` names the folder."""
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as e:
        raise OSError(e.errno, f"folder '{folder}' is not writable (for {path.name}): {e.strerror}",
                      str(folder)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file normal permissions
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as e:
        _remove(tmp)
        if isinstance(e, OSError) and e.errno is not None:
            raise OSError(e.errno, f"writing {path} failed: {e.strerror}", str(path)) from None
        raise
    return tmp


def _atomic_write(path: Path, write) -> None:
    """Write through ``write(fileobj)`` to a temporary file beside ``path``, then rename."""
    tmp = _write_temporary(path, write)
    try:
        os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole or not at all (temporary name + rename)."""
    path = Path(path)
    _atomic_write(path, lambda f: f.write(data))
    return path


def jsonable(obj):
    """Convert numpy scalars/arrays inside dicts and lists to plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None if np.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


def result_fields() -> tuple[str, ...]:
    """Names of every field of SimulationResult, in order."""
    return tuple(f.name for f in fields(SimulationResult))

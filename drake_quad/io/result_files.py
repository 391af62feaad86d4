"""Result files: the logs of one flight as a pair of files, arrays and dicts only.

A :class:`FlightLog` (the arrays of a flight, one row per control tick, its metrics and its
scenario as a plain dict) is saved as two files side by side: ``<stem>.npz`` (the arrays,
no pickles) and ``<stem>.json`` (metrics, the scenario, the format version, checksums).
This module knows nothing of flights: ``drake_quad.simulation.result.SimulationResult``
is the FlightLog whose scenario is a ``Scenario`` (it converts the dict itself).

Format 2 (the only one read):

* ``arrays_sha256``: the SHA-256 of the .npz file's bytes; ``sha256``: of the JSON's own
  content (its canonical form without this key). ``load`` verifies both, so a damaged
  file (one flipped bit) is a ``ResultFileError`` naming it, and a pair whose halves come
  from two different saves is never returned.
* Every array's shape is checked on load (``ARRAY_COLUMNS``: one row per tick, the
  documented columns), and so are the JSON's types; anything else, however malformed
  (a truncated or deeply nested JSON, a missing array, a row too few), is a
  ``ResultFileError`` naming the file.
* Non-finite floats in metrics are the strings ``"inf"``, ``"-inf"``, ``"nan"`` (strict
  JSON); ``load`` gives them back as floats (a string metric can therefore not take these
  three values).

Concurrent writers of one stem take turns on a lock file ``.<stem>.result.lock`` beside
the pair (``fcntl.flock``), and each writes both files to temporary names
(``.<stem>.npz.saving-<hex>``) before renaming them, so the pair on disk is always one
save's. ``load`` reads without a lock; when the arrays do not match the JSON (another
save replaced the pair between its two reads) it reads again, waiting for the writer's
lock, up to ``LOAD_ATTEMPTS`` times in all, then calls the pair damaged.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import secrets
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_quad.io import work_limits as limits
from drake_quad.io.output_folder import FileLock, writable_folder, writing_into

__all__ = [
    "ARRAY_COLUMNS",
    "ARRAY_FIELDS",
    "FORMAT_VERSION",
    "FlightLog",
    "LOAD_ATTEMPTS",
    "MAX_JSON_BYTES",
    "ResultFileError",
    "atomic_write_bytes",
    "check_arrays",
    "jsonable",
    "restore_floats",
    "writable_folder",
]

FORMAT_VERSION = 2  # checksums of both files, "nan" for NaN metrics
LOAD_ATTEMPTS = 3  # reads of a pair whose arrays do not match its JSON before it is called damaged
MAX_JSON_BYTES = 16 * 1024**2  # a result's JSON holds metrics and a scenario: a few kB

ARRAY_FIELDS = (
    "t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref",
    "status", "fallback", "solve_time", "cost", "plan", "wind", "measured_state",
)
# The shape of each array after its first axis (one row per tick); None: any length.
ARRAY_COLUMNS = {
    "t": (), "state": (12,), "u": (4,), "y": (3,), "y_ref": (3,), "d": (3,), "d_hat": (3,),
    "x_ref": (12,), "u_ref": (4,), "status": (), "fallback": (), "solve_time": (), "cost": (),
    "plan": (None, 12), "wind": (3,), "measured_state": (12,),
}


class ResultFileError(ValueError):
    """A results file is missing, truncated, damaged (a checksum that does not match), malformed,
    or of a format version this drake_quad does not read; the message names the file."""


def check_arrays(arrays: dict) -> int:
    """Check the arrays of a flight against ``ARRAY_COLUMNS``: numeric, one row per tick (as
    many as ``t``), the documented columns. Returns the number of ticks; a ValueError naming
    the array otherwise."""
    n = None
    for name in ARRAY_FIELDS:
        arr = arrays[name]
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"{name}: must hold numbers, got dtype {arr.dtype}")
        columns = ARRAY_COLUMNS[name]
        if arr.ndim != 1 + len(columns) or any(c is not None and c != s for c, s in zip(columns, arr.shape[1:])):
            want = "×".join(["T"] + ["any" if c is None else str(c) for c in columns])
            raise ValueError(f"{name}: expected shape {want} (one row per tick), got shape {arr.shape}")
        if n is None:
            n = len(arr)
        elif len(arr) != n:
            raise ValueError(f"{name}: expected {n} rows (one per tick, as t), got shape {arr.shape}")
    return n


@dataclass(eq=False)
class FlightLog:
    """Arrays per control tick k = 0…T−1 at times t_k = k·dt, and the flight's dicts.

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
        metrics: dict of scalar numbers (see drake_quad.evaluation.metrics).
        scenario: the scenario that was flown: a plain dict (as a file holds it), an object
            with ``to_dict()``, or None (``SimulationResult`` makes it a Scenario).
        wind (T×3): true external (wind) force on the body at t_k, world frame, N,
            as the wind source gave it; None when built means unknown (NaN).
        measured_state (T×12): the state the controller and the observers read at t_k
            (``state_noise_std``: the true state plus the StateSensor's noise); None when
            built means the true state (no state noise).

    Every array's shape is checked (``check_arrays``): a ValueError names the array.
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
    scenario: object = None
    wind: np.ndarray | None = None
    measured_state: np.ndarray | None = None

    def __post_init__(self):
        if self.wind is None:
            self.wind = np.full((len(np.asarray(self.t)), 3), np.nan)
        if self.measured_state is None:  # no state noise: the controller read the true state
            self.measured_state = np.array(self.state, dtype=float, copy=True)
        for name in ARRAY_FIELDS:
            setattr(self, name, np.asarray(getattr(self, name)))
        check_arrays({name: getattr(self, name) for name in ARRAY_FIELDS})

    @property
    def num_ticks(self) -> int:
        return len(self.t)

    @property
    def position(self) -> np.ndarray:
        """True position (T×3), m."""
        return self.state[:, :3]

    @property
    def scenario_dict(self) -> dict | None:
        """The scenario as a plain dict (YAML-able), or None."""
        if self.scenario is None or isinstance(self.scenario, dict):
            return self.scenario
        return self.scenario.to_dict()

    @staticmethod
    def scenario_from_dict(data: dict):
        """The scenario of a loaded file from its dict (here: the dict; a subclass converts it).
        A ValueError makes ``load`` refuse the file, naming it."""
        return data

    def save(self, path: str | os.PathLike) -> tuple[Path, Path]:
        """Write ``<path>.npz`` and ``<path>.json`` (a suffix .npz or .json on ``path`` is
        dropped; an existing folder means ``<folder>/result``). Returns both paths.

        Both files are written to temporary names in the same folder and renamed only once
        both are complete, under the stem's lock: concurrent saves to one name take turns,
        and the pair on disk is always one save's. A failed write (a full disk, an
        unwritable folder) leaves no partial file and keeps a previous result of the same
        name. Temporaries left by killed saves into this folder are deleted (only ones no
        live writer holds).
        Raises ``ValueError`` for an empty ``path``, ``OSError`` (with the folder named) if
        the folder does not exist or is not writable, or the write fails.
        """
        if os.fspath(path) == "":
            raise ValueError("path: empty; name the result's files, e.g. out/result (writes out/result.npz "
                             "and out/result.json)")
        stem = _stem(path)
        folder = stem.parent if str(stem.parent) else Path(".")
        writable_folder(folder, what="results")
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **{name: getattr(self, name) for name in ARRAY_FIELDS})
        data = buffer.getvalue()
        meta = {
            "format_version": FORMAT_VERSION,
            "num_ticks": self.num_ticks,
            "metrics": jsonable(self.metrics, nan_as_string=True),
            "scenario": jsonable(self.scenario_dict, nan_as_string=True),
            "arrays_sha256": hashlib.sha256(data).hexdigest(),
        }
        meta["sha256"] = _self_checksum(meta)
        text = json.dumps(meta, indent=2, sort_keys=True).encode()
        return _write_pair(stem, folder, data, text)

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read a result written by ``save``: ``path`` is the stem, either file, or a folder
        holding ``result.npz``/``result.json`` (a ``drake-quad fly --out`` folder).

        Raises ``ResultFileError`` naming the file when it is missing, truncated, damaged
        (a checksum does not match: the .json's own, or the .npz's as the .json records
        it), malformed (an array of the wrong shape, a JSON of the wrong types), or of
        another format version. A pair whose .npz does not match its .json is read again
        (a save may have replaced it between the two reads), up to ``LOAD_ATTEMPTS`` times,
        waiting for a writer's lock, before it is called damaged.
        """
        if os.fspath(path) == "":
            raise ResultFileError("path: empty; name a result's files (out/result) or a fly --out folder")
        stem = _stem(path)
        for attempt in range(LOAD_ATTEMPTS):
            try:
                return cls._load_once(stem, locked=attempt > 0)
            except _Mismatch as e:
                if attempt == LOAD_ATTEMPTS - 1:
                    raise ResultFileError(str(e)) from None
                time.sleep(0.01 * attempt)
        raise AssertionError("unreachable")

    @classmethod
    def _load_once(cls, stem: Path, *, locked: bool):
        npz_path, json_path = stem.with_suffix(".npz"), stem.with_suffix(".json")
        lock = FileLock.take(_lock_path(stem), exclusive=False, blocking=True, create=False) if locked else None
        try:
            text = _read(json_path, limit=MAX_JSON_BYTES)
            data = _read(npz_path)
        finally:
            if lock is not None:
                lock.release(remove=False)
        meta = _parse_meta(json_path, text)
        if meta.get("arrays_sha256") != hashlib.sha256(data).hexdigest():
            try:
                _parse_arrays(npz_path, data)
            except ResultFileError as e:  # truncated: say so
                raise _Mismatch(str(e)) from None
            raise _Mismatch(f"{npz_path}: damaged: its checksum does not match the one in {json_path} "
                            "(or the two files are from different saves)")
        arrays = _parse_arrays(npz_path, data)
        try:
            ticks = check_arrays(arrays)
        except ValueError as e:
            raise ResultFileError(f"{npz_path}: malformed: {e}") from None
        if ticks != meta["num_ticks"]:
            raise ResultFileError(f"{npz_path}: holds {ticks} ticks, {json_path} says {meta['num_ticks']}")
        try:
            metrics = restore_floats(meta["metrics"])
            scenario = None if meta["scenario"] is None else restore_floats(meta["scenario"])
        except RecursionError:
            raise ResultFileError(f"{json_path}: malformed: nested too deeply") from None
        try:
            scenario = None if scenario is None else cls.scenario_from_dict(scenario)
        except (ValueError, TypeError, RecursionError) as e:
            raise ResultFileError(f"{json_path}: its scenario is not a valid scenario: {e}") from None
        return cls(**arrays, metrics=metrics, scenario=scenario)


class _Mismatch(Exception):
    """The .npz does not match the .json's checksum of it (damage, or a save in between)."""


def _stem(path) -> Path:
    stem = Path(path)
    if stem.is_dir():
        return stem / "result"
    if stem.suffix in (".npz", ".json"):
        stem = stem.with_suffix("")
    return stem


def _lock_path(stem: Path) -> Path:
    return stem.with_name(f".{stem.name}.result.lock")


def _canonical(meta: dict) -> bytes:
    return json.dumps(meta, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def _self_checksum(meta: dict) -> str:
    return hashlib.sha256(_canonical({k: v for k, v in meta.items() if k != "sha256"})).hexdigest()


def _read(path: Path, *, limit: int | None = None) -> bytes:
    try:
        with open(path, "rb") as f:
            data = f.read() if limit is None else f.read(limit + 1)
    except FileNotFoundError:
        raise ResultFileError(f"{path}: no such results file") from None
    except OSError as e:  # a folder of that name, no permission, an I/O error
        raise ResultFileError(f"{path}: cannot be read: {e.strerror or e}") from None
    if limit is not None and len(data) > limit:
        raise ResultFileError(f"{path}: larger than {limits.format_bytes(limit)}; not a drake_quad results file "
                              "(its JSON holds metrics and a scenario, a few kB)")
    return data


def _parse_meta(json_path: Path, text: bytes) -> dict:
    """The JSON half: format version 2, its own checksum, and the types of its keys checked."""
    try:
        meta = json.loads(text.decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as e:  # JSONDecodeError is a ValueError
        detail = "nested too deeply" if isinstance(e, RecursionError) else str(e)
        raise ResultFileError(f"{json_path}: not a valid results file (truncated or damaged?): {detail}") from None
    if not isinstance(meta, dict) or "format_version" not in meta:
        raise ResultFileError(f"{json_path}: has no format_version; not a drake_quad results file")
    version = meta["format_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise ResultFileError(f"{json_path}: format_version must be the integer {FORMAT_VERSION}, got "
                              f"{type(version).__name__} {str(json.dumps(version))[:40]}")
    if version > FORMAT_VERSION:
        raise ResultFileError(
            f"{json_path}: format version {version} is newer than this drake_quad reads "
            f"({FORMAT_VERSION}); upgrade drake_quad")
    if version != FORMAT_VERSION:
        raise ResultFileError(f"{json_path}: format version {version} is not read by this drake_quad (it reads "
                              f"format {FORMAT_VERSION}, with checksums); fly the scenario again to write it")
    try:
        ok = meta.get("sha256") == _self_checksum(meta)
    except (ValueError, RecursionError):  # a non-finite number where none is written; too deep
        ok = False
    if not ok:
        raise ResultFileError(f"{json_path}: damaged: its checksum does not match its content")
    for key, kind, allowed in (("num_ticks", int, False), ("metrics", dict, False), ("scenario", dict, True),
                               ("arrays_sha256", str, False)):
        value = meta.get(key)
        if not (isinstance(value, kind) and not isinstance(value, bool) or (allowed and value is None)):
            raise ResultFileError(f"{json_path}: '{key}' must be {'a mapping' if kind is dict else kind.__name__}"
                                  f"{' or null' if allowed else ''}, got {type(value).__name__}")
    return meta


def _parse_arrays(npz_path: Path, data: bytes) -> dict:
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            claimed = sum(info.file_size for info in archive.infolist())
        limits.check(limits.MAX_MEMORY_BYTES, claimed, str(npz_path),
                     what=f"its arrays claim {claimed:,} bytes ({limits.format_bytes(claimed)}) once decompressed")
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            missing = [name for name in ARRAY_FIELDS if name not in npz.files]
            if missing:
                raise ResultFileError(f"{npz_path}: missing array {', '.join(map(repr, missing))}")
            arrays = {name: npz[name] for name in ARRAY_FIELDS}
    except ResultFileError:
        raise
    except limits.LimitError as e:
        raise ResultFileError(str(e)) from None
    except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError on truncation or an object array
        raise ResultFileError(f"{npz_path}: not a valid results file (truncated or damaged?): {e}") from None
    return arrays


def _remove(path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _write_pair(stem: Path, folder: Path, data: bytes, text: bytes) -> tuple[Path, Path]:
    """Both files to temporaries, then renamed, under the stem's lock (see the module docstring)."""
    npz_path, json_path = stem.with_suffix(".npz"), stem.with_suffix(".json")
    with writing_into(folder):
        lock = FileLock.take(_lock_path(stem), blocking=True)
        try:
            _remove_stale_temporaries(folder, own=stem.name)
            tmp_npz = _write_temporary(npz_path, data, kind="saving")
            try:
                tmp_json = _write_temporary(json_path, text, kind="saving")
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
        finally:
            lock.release()
    return npz_path, json_path


# Temporaries of save(): ".<stem>.npz.saving-<hex>", written only under the stem's lock.
_TEMPORARY = re.compile(r"\.(?P<stem>.+)\.(npz|json)\.saving-[0-9a-f]{12}")


def _remove_stale_temporaries(folder: Path, *, own: str) -> None:
    """Delete temporaries of saves killed in ``folder``: those of stem ``own`` (whose lock the
    caller holds) and of any stem whose lock is free; never a live writer's."""
    try:
        entries = os.listdir(folder)
    except OSError:
        return
    by_stem: dict[str, list[str]] = {}
    for entry in entries:
        m = _TEMPORARY.fullmatch(entry)
        if m is not None:
            by_stem.setdefault(m["stem"], []).append(entry)
    for stem, names in by_stem.items():
        lock = None if stem == own else FileLock.take(_lock_path(folder / stem))
        if stem != own and lock is None:
            continue  # a live writer of that stem
        try:
            for name in names:
                _remove(folder / name)
        finally:
            if lock is not None:
                lock.release()


def _write_temporary(path: Path, data: bytes, *, kind: str = "tmp") -> str:
    """Write ``data`` to a new temporary file ``.<name>.<kind>-<hex>`` beside ``path`` (flushed
    and synced) and return its name; on any failure the temporary file is removed and an
    ``OSError`` names the folder or the file."""
    folder = path.parent if str(path.parent) else Path(".")
    tmp = folder / f".{path.name}.{kind}-{secrets.token_hex(6)}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    except OSError as e:
        raise OSError(e.errno, f"folder '{folder}' is not writable (for {path.name}): {e.strerror}",
                      str(folder)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as e:
        _remove(tmp)
        if isinstance(e, OSError) and e.errno is not None:
            raise OSError(e.errno, f"writing {path} failed: {e.strerror}", str(path)) from None
        raise
    return str(tmp)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole or not at all (temporary name + rename)."""
    path = Path(path)
    tmp = _write_temporary(path, data)
    try:
        os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise
    return path


def jsonable(obj, *, nan_as_string: bool = False):
    """Convert numpy scalars/arrays inside dicts and lists to plain JSON types.

    Non-finite floats: inf and -inf become the strings "inf" and "-inf"; NaN becomes null,
    or the string "nan" with ``nan_as_string`` (what results files use, so that
    :func:`restore_floats` gives every non-finite float back)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v, nan_as_string=nan_as_string) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, nan_as_string=nan_as_string) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist(), nan_as_string=nan_as_string)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        if math.isnan(obj):
            return "nan" if nan_as_string else None
        return "inf" if obj > 0 else "-inf"
    return obj


_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def restore_floats(obj):
    """The inverse of ``jsonable(..., nan_as_string=True)`` for non-finite floats: the strings
    "inf", "-inf" and "nan" inside dicts and lists become floats again."""
    if isinstance(obj, dict):
        return {k: restore_floats(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [restore_floats(v) for v in obj]
    if isinstance(obj, str) and obj in _NON_FINITE:
        return _NON_FINITE[obj]
    return obj

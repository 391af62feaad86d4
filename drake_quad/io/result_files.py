"""SimulationResult: the logs of one closed-loop flight, one row per control tick.

Saved as a pair of files side by side: ``<stem>.npz`` (the arrays, no pickles) and
``<stem>.json`` (metrics, the scenario, the format version, checksums). Format 2:

* ``arrays_sha256``: the SHA-256 of the .npz file's bytes; ``sha256``: of the JSON's own
  content (its canonical form without this key). ``load`` verifies both, so a damaged
  file (one flipped bit) is a ``ResultFileError`` naming it, and a pair whose halves come
  from two different saves is never returned.
* Non-finite floats in metrics are the strings ``"inf"``, ``"-inf"``, ``"nan"`` (strict
  JSON); ``load`` gives them back as floats (a string metric can therefore not take these
  three values).

Concurrent writers of one stem take turns on a lock file ``.<stem>.result.lock`` beside
the pair (``fcntl.flock``), and each writes both files to temporary names before renaming
them, so the pair on disk is always one save's. ``load`` reads without a lock; when the
arrays do not match the JSON (another save replaced the pair between its two reads) it
reads again, waiting for the writer's lock, up to ``LOAD_ATTEMPTS`` times in all, then
calls the pair damaged. Format 1 files (no checksums, NaN metrics as null) still load.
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
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from drake_quad.io.output_folder import FileLock, writable_folder, writing_into

__all__ = [
    "ARRAY_FIELDS",
    "FORMAT_VERSION",
    "LOAD_ATTEMPTS",
    "OPTIONAL_ARRAY_FIELDS",
    "ResultFileError",
    "SimulationResult",
    "atomic_write_bytes",
    "jsonable",
    "restore_floats",
    "result_fields",
    "writable_folder",
]

FORMAT_VERSION = 2  # 2: checksums, "nan" for NaN metrics; 1: neither
LOAD_ATTEMPTS = 3  # reads of a pair whose arrays do not match its JSON before it is called damaged
_UMASK = os.umask(0)
os.umask(_UMASK)
_STALE_LEGACY_SECONDS = 600.0  # temporaries of format-1 writers (no lock) older than this are leftovers

ARRAY_FIELDS = (
    "t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref",
    "status", "fallback", "solve_time", "cost", "plan",
)
# Arrays added later: saved with the others; missing from an older file, they load as NaN.
OPTIONAL_ARRAY_FIELDS = ("wind", "measured_state")


class ResultFileError(ValueError):
    """A results file is missing, truncated, damaged (a checksum that does not match), or
    from an unknown format version; the message names the file."""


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
        scenario: the Scenario that was flown, or None (a plain dict given here is
            read as a Scenario; ``scenario_dict`` gives the dict).
        wind (T×3): true external (wind) force on the body at t_k, world frame, N,
            as the wind source gave it; NaN when unknown (a file saved before it was
            logged).
        measured_state (T×12): the state the controller and the observers read at t_k
            (``state_noise_std``: the true state plus the StateSensor's noise); the true
            state when there is no state noise.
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
    scenario: object = None  # Scenario | None
    wind: np.ndarray | None = None
    measured_state: np.ndarray | None = None

    def __post_init__(self):
        if isinstance(self.scenario, dict):
            from drake_quad.simulation.scenario import Scenario
            self.scenario = Scenario.from_dict(self.scenario)
        n = len(self.t)
        if self.wind is None:
            self.wind = np.full((n, 3), np.nan)
        if self.measured_state is None:  # no state noise (or a file saved before it was logged)
            self.measured_state = np.array(self.state, dtype=float, copy=True)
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

    @property
    def scenario_dict(self) -> dict | None:
        """The scenario as a plain dict (YAML-able), or None."""
        return None if self.scenario is None else self.scenario.to_dict()

    def save(self, path: str | os.PathLike) -> tuple[Path, Path]:
        """Write ``<path>.npz`` and ``<path>.json`` (a suffix on ``path`` is dropped; an
        existing folder means ``<folder>/result``). Returns both paths.

        Both files are written to temporary names in the same folder and renamed only once
        both are complete, under the stem's lock: concurrent saves to one name take turns,
        and the pair on disk is always one save's. A failed write (a full disk, an
        unwritable folder) leaves no partial file and keeps a previous result of the same
        name. Temporaries left by killed saves into this folder are deleted (only ones no
        live writer holds).
        Raises ``OSError`` (with the folder named) if the folder does not exist or is not
        writable, or the write fails.
        """
        stem = _stem(path)
        folder = stem.parent if str(stem.parent) else Path(".")
        writable_folder(folder, what="results")
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **{name: getattr(self, name)
                                       for name in ARRAY_FIELDS + OPTIONAL_ARRAY_FIELDS})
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

    @classmethod
    def load(cls, path: str | os.PathLike) -> SimulationResult:
        """Read a result written by ``save``: ``path`` is the stem, either file, or a folder
        holding ``result.npz``/``result.json`` (a ``drake-quad fly --out`` folder).

        Raises ``ResultFileError`` naming the file when it is missing, truncated, damaged
        (a checksum does not match: the .json's own, or the .npz's as the .json records
        it), or from a newer format version. A pair whose .npz does not match its .json is
        read again (a save may have replaced it between the two reads), up to
        ``LOAD_ATTEMPTS`` times, waiting for a writer's lock, before it is called damaged.
        """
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
    def _load_once(cls, stem: Path, *, locked: bool) -> SimulationResult:
        npz_path, json_path = stem.with_suffix(".npz"), stem.with_suffix(".json")
        lock = FileLock.take(_lock_path(stem), exclusive=False, blocking=True, create=False) if locked else None
        try:
            text = _read(json_path)
            data = _read(npz_path)
        finally:
            if lock is not None:
                lock.release(remove=False)
        meta = _parse_meta(json_path, text)
        version = meta["format_version"]
        if version >= 2 and meta.get("arrays_sha256") != hashlib.sha256(data).hexdigest():
            try:
                _parse_arrays(npz_path, data)
            except ResultFileError as e:  # truncated: say so
                raise _Mismatch(str(e)) from None
            raise _Mismatch(f"{npz_path}: damaged: its checksum does not match the one in {json_path} "
                            "(or the two files are from different saves)")
        arrays = _parse_arrays(npz_path, data)
        if len(arrays["t"]) != meta.get("num_ticks"):
            raise ResultFileError(
                f"{npz_path}: holds {len(arrays['t'])} ticks, {json_path} says {meta.get('num_ticks')}")
        metrics, scenario = meta.get("metrics") or {}, meta.get("scenario")
        if not isinstance(metrics, dict) or not (scenario is None or isinstance(scenario, dict)):
            raise ResultFileError(f"{json_path}: 'metrics' and 'scenario' must be mappings")
        metrics = restore_floats(metrics)
        if version == 1:  # format 1 wrote NaN metrics as null
            metrics = {k: (math.nan if v is None else v) for k, v in metrics.items()}
        if scenario is not None:
            from drake_quad.simulation.scenario import Scenario
            try:
                scenario = Scenario.from_dict(_current_scenario_keys(restore_floats(scenario)))
            except ValueError as e:
                raise ResultFileError(f"{json_path}: its scenario is not a valid Scenario: {e}") from None
        try:
            return cls(**arrays, metrics=metrics, scenario=scenario)
        except ValueError as e:  # an array with the wrong number of rows
            raise ResultFileError(f"{npz_path}: inconsistent arrays: {e}") from None


class _Mismatch(Exception):
    """The .npz does not match the .json's checksum of it (damage, or a save in between)."""


def _stem(path) -> Path:
    stem = Path(path)
    if stem.is_dir():
        return stem / "result"
    if stem.suffix in (".npz", ".json"):
        stem = stem.with_suffix("")
    return stem


def _current_scenario_keys(scenario: dict) -> dict:
    """A stored scenario with the keys renamed since it was written (the YAML loader refuses
    the old names): ``controller.preview`` (a bool, before issue 12) is ``controller.tracking``."""
    controller = scenario.get("controller")
    if isinstance(controller, dict) and "preview" in controller:
        controller = dict(controller)
        if controller.pop("preview") is True:
            controller.setdefault("tracking", "preview")
        scenario = {**scenario, "controller": controller}
    return scenario


def _lock_path(stem: Path) -> Path:
    return stem.with_name(f".{stem.name}.result.lock")


def _canonical(meta: dict) -> bytes:
    return json.dumps(meta, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def _self_checksum(meta: dict) -> str:
    return hashlib.sha256(_canonical({k: v for k, v in meta.items() if k != "sha256"})).hexdigest()


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise ResultFileError(f"{path}: no such results file") from None
    except OSError as e:  # a folder of that name, no permission, an I/O error
        raise ResultFileError(f"{path}: cannot be read: {e.strerror or e}") from None


def _parse_meta(json_path: Path, text: bytes) -> dict:
    """The JSON half, its format version and (format ≥ 2) its own checksum checked."""
    try:
        meta = json.loads(text.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ResultFileError(f"{json_path}: not a valid results file (truncated or damaged?): {e}") from None
    if not isinstance(meta, dict) or "format_version" not in meta:
        raise ResultFileError(f"{json_path}: has no format_version; not a drake_quad results file")
    version = meta["format_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise ResultFileError(f"{json_path}: format_version must be an integer (1, 2, ...), got "
                              f"{type(version).__name__} {str(json.dumps(version))[:40]}")
    if version < 1:
        raise ResultFileError(f"{json_path}: format version {version} is not one drake_quad ever wrote")
    if version > FORMAT_VERSION:
        raise ResultFileError(
            f"{json_path}: format version {version} is newer than this drake_quad reads "
            f"({FORMAT_VERSION}); upgrade drake_quad"
        )
    if version >= 2:
        try:
            ok = meta.get("sha256") == _self_checksum(meta)
        except ValueError:  # a non-finite number where none is written
            ok = False
        if not ok:
            raise ResultFileError(f"{json_path}: damaged: its checksum does not match its content")
    return meta


def _parse_arrays(npz_path: Path, data: bytes) -> dict:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in ARRAY_FIELDS}
            arrays.update({name: npz[name] for name in OPTIONAL_ARRAY_FIELDS if name in npz.files})
            return arrays
    except KeyError as e:
        raise ResultFileError(f"{npz_path}: missing array {e}") from None
    except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError on truncation
        raise ResultFileError(f"{npz_path}: not a valid results file (truncated or damaged?): {e}") from None


def _remove(path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


# Temporaries of save(): ".<stem>.npz.saving-<hex>" (written only under the stem's lock) and
# format-1 writers' ".<stem>.npz.<8 chars>.tmp" (no lock: removed once old, and a .json one only
# beside a .npz of the same stem, since atomic_write_bytes of format 1 wrote such names too).
_TEMPORARY = re.compile(r"\.(?P<stem>.+)\.(npz|json)\.saving-[0-9a-f]{12}")
_LEGACY_TEMPORARY = re.compile(r"\.(?P<stem>.+)\.(?P<kind>npz|json)\.[a-z0-9_]{8}\.tmp")


def _remove_stale_temporaries(folder: Path, *, own: str) -> None:
    """Delete temporaries of saves killed in ``folder``: those of stem ``own`` (whose lock the
    caller holds) and of any stem whose lock is free; never a live writer's."""
    try:
        entries = os.listdir(folder)
    except OSError:
        return
    by_stem: dict[str, list[str]] = {}
    now = time.time()
    for entry in entries:
        m = _TEMPORARY.fullmatch(entry)
        if m is None:
            m = _LEGACY_TEMPORARY.fullmatch(entry)
            if m is None or (m["kind"] == "json" and f"{m['stem']}.npz" not in entries):
                continue
            try:
                if now - os.stat(folder / entry).st_mtime < _STALE_LEGACY_SECONDS:
                    continue
            except OSError:
                continue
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


def result_fields() -> tuple[str, ...]:
    """Names of every field of SimulationResult, in order."""
    return tuple(f.name for f in fields(SimulationResult))

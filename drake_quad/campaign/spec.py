"""A campaign: many flights of one base Scenario with some fields drawn at random.

A campaign file (YAML; every key but ``count`` optional; a misspelt key is an error
naming the key and the file)::

    base:                       # a Scenario (see drake_quad/simulation/scenario.py), every key optional
      target: [1.0, 1.0, 1.0]
      duration: 15.0
      controller: {mpc: {horizon: 10, terminal: cost, beta: 4.0}}
      disturbance: {model: input}
    count: 200                  # flights (1 … MAX_FLIGHTS; with a grid: a multiple of its size)
    seed: 7                     # campaign seed (integer ≥ 0)
    vary:                       # dotted scenario fields -> distributions
      plant_errors.mass_scale: {uniform: [0.8, 1.2]}
      disturbance.wind_force: {normal: {mean: [0.0, 0.0, 0.0], std: [0.3, 0.3, 0.0]}}
      initial_position: {uniform: [[-1.0, -1.0, 0.0], [1.0, 1.0, 1.0]]}
      controller.mpc.horizon: {choice: [5, 10, 20]}
      disturbance.model: {grid: [output, input]}

Distributions (vectors are drawn per component):

* ``uniform: [low, high]`` — numbers or vectors, low ≤ high; integer fields draw
  integers in [low, high] inclusive;
* ``normal: {mean: m, std: s}`` — real fields only; std ≥ 0 (a vector, or one
  number for every component);
* ``choice: [v1, v2, …]`` — one value at random, equally likely; any field;
* ``grid: [v1, v2, …]`` or ``grid: {start: a, stop: b, num: n}`` (n values from a
  to b, real fields) — a full factorial instead of draws: with grids on several
  fields, flight i takes point ``i mod G`` of their product (G points, the first
  field varying slowest), so ``count`` must be a multiple of G (default: G).

Determinism: field f of flight i is drawn from ``np.random.default_rng([seed, i,
crc32(f)])``, so it depends only on the campaign seed, the flight's index and the
field's name: not on the other fields, on ``count``, on the order of execution or
on the machine. Adding a varied field does not change the others' draws.

Note ``seed`` (the campaign's) is not the scenario's noise seed ``base.seed``;
vary the noise with, e.g., ``seed: {uniform: [0, 1000000]}`` under ``vary``.

Every flight's Scenario is built and validated before any flight starts; an
invalid draw (a normal that left a field's range, say) names the flight index and
the field. ``check_flights`` then sets each distinct flight up as ``drake-quad fly``
would (path files read, references built, work limits, the controller built), so a
campaign that cannot fly fails before it starts, naming the flight. A relative path
file is relative to the campaign file's folder, under ``base`` and under ``vary``.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import os
import typing
import zlib
from dataclasses import dataclass

import numpy as np

from drake_quad.io.typed_yaml import (
    ConfigError,
    _unwrap_optional,
    config_fields,
    is_config_class,
    load_config_mapping,
    parse_yaml,
    read_yaml_file,
    replace_config,
)
from drake_quad.simulation.scenario import Scenario

__all__ = [
    "CampaignSpec",
    "DISTRIBUTIONS",
    "Flight",
    "MAX_FLIGHTS",
    "Vary",
    "scenario_fields",
]

DISTRIBUTIONS = ("uniform", "normal", "choice", "grid")
MAX_FLIGHTS = 100_000  # ≈ 4 h per worker at 0.15 s a flight; the spec's Scenarios are all held in memory
SPEC_KEYS = ("base", "count", "seed", "vary")
_REAL, _INT, _VECTOR, _OTHER = "real", "integer", "vector", "other"


@dataclass(frozen=True)
class _FieldInfo:
    path: tuple[str, ...]   # ("controller", "horizon")
    kind: str               # _REAL, _INT, _VECTOR or _OTHER (str, bool)


def scenario_fields() -> dict[str, str]:
    """Every leaf field of Scenario that a campaign can vary, dotted, with its kind
    ("real", "integer", "vector" or "other")."""
    return {".".join(info.path): info.kind for info in _leaf_fields(Scenario, ())}


def _kind(tp) -> str:
    tp = _unwrap_optional(tp) or tp
    if tp is float:
        return _REAL
    if tp is int:
        return _INT
    if typing.get_origin(tp) is tuple:
        return _VECTOR
    return _OTHER


def _leaf_fields(cls, prefix: tuple[str, ...]):
    for name, hint in config_fields(cls).items():  # a dataclass's or a Drake struct's (SimulatorConfig)
        tp = _unwrap_optional(hint) or hint
        if is_config_class(tp):
            yield from _leaf_fields(tp, prefix + (name,))
        else:
            yield _FieldInfo(prefix + (name,), _kind(hint))


_FIELDS = {".".join(i.path): i for i in _leaf_fields(Scenario, ())}
_GROUPS = {".".join(i.path[:k]) for i in _FIELDS.values() for k in range(1, len(i.path))}


def _plain(value):
    """numpy scalars/arrays and YAML lists as Python scalars and tuples."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist()) if value.ndim else _plain(value.item())
    if isinstance(value, (list, tuple)):
        return tuple(_plain(v) for v in value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _numbers(key: str, what: str, value, kind: str) -> np.ndarray:
    """``value`` as a float array: a number for real/integer fields, a flat list for vectors."""
    def bad(expected):
        return ValueError(f"{key}: {what} must be {expected}, got {_short(value)}")

    if kind == _VECTOR:
        if not isinstance(value, (list, tuple)) or not value or not all(_is_number(x) for x in value):
            raise bad("a list of numbers (the field is a vector)")
    elif not _is_number(value):
        raise bad("a number")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise bad("finite")
    return arr


def _short(value, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "…"


@dataclass(frozen=True)
class Vary:
    """One varied field: its dotted name, the distribution and its parameters.

    field: dotted Scenario field ("plant_errors.mass_scale").
    kind: "uniform", "normal", "choice" or "grid".
    low, high: uniform bounds (numbers or vectors). mean, std: normal's.
    values: choice's or grid's values.
    """

    field: str
    kind: str
    low: object = None
    high: object = None
    mean: object = None
    std: object = None
    values: tuple = ()

    @property
    def field_kind(self) -> str:
        return _FIELDS[self.field].kind

    def draw(self, seed: int, index: int):
        """This field's value for flight ``index`` (not for grids), a plain Python value."""
        rng = np.random.default_rng([seed, index, zlib.crc32(self.field.encode())])
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        if self.kind == "uniform":
            if self.field_kind == _INT:
                return int(rng.integers(self.low, self.high, endpoint=True))
            return _plain(rng.uniform(np.asarray(self.low, float), np.asarray(self.high, float)))
        if self.kind == "normal":
            return _plain(rng.normal(np.asarray(self.mean, float), np.asarray(self.std, float)))
        raise ValueError(f"{self.field}: a grid is not drawn (see CampaignSpec.values)")

    def to_dict(self) -> dict:
        if self.kind == "uniform":
            return {"uniform": [_listed(self.low), _listed(self.high)]}
        if self.kind == "normal":
            return {"normal": {"mean": _listed(self.mean), "std": _listed(self.std)}}
        return {self.kind: [_listed(v) for v in self.values]}


def _listed(value):
    return list(value) if isinstance(value, tuple) else value


@dataclass(frozen=True)
class Flight:
    """Flight ``index`` of a campaign: its Scenario and the values of the varied fields."""

    index: int
    scenario: Scenario
    values: dict


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign (see the module docstring for the YAML form).

    base: the Scenario every flight starts from.
    count: number of flights (1 … MAX_FLIGHTS; a multiple of the grid's size).
    seed: campaign seed, integer ≥ 0.
    vary: the varied fields, in the file's order.
    source: the file it was loaded from ("" if built in Python); errors name it.
    """

    base: Scenario
    count: int
    seed: int = 0
    vary: tuple[Vary, ...] = ()
    source: str = ""

    def __post_init__(self):
        where = self.source or "campaign"
        if not isinstance(self.base, Scenario):
            raise ConfigError(f"{where}: base: must be a Scenario, got {type(self.base).__name__}")
        seen = set()
        for v in self.vary:
            if not isinstance(v, Vary):
                raise ConfigError(f"{where}: vary: entries must be Vary, got {type(v).__name__}")
            if v.field in seen:
                raise ConfigError(f"{where}: vary.{v.field}: varied twice")
            seen.add(v.field)
            _check_vary(v, self.base, where)
        object.__setattr__(self, "vary", tuple(self.vary))
        object.__setattr__(self, "seed", _integer(where, "seed", self.seed, minimum=0))
        object.__setattr__(self, "count", _integer(where, "count", self.count, minimum=1, maximum=MAX_FLIGHTS))
        g = self.grid_size
        if self.count % g:
            raise ConfigError(f"{where}: count: must be a multiple of the grid's {g} points "
                              f"({' × '.join(str(len(v.values)) for v in self.grids)}), got {self.count}")

    # -- the flights ---------------------------------------------------------------------

    @property
    def grids(self) -> tuple[Vary, ...]:
        return tuple(v for v in self.vary if v.kind == "grid")

    @property
    def grid_size(self) -> int:
        """G, the number of points of the grids' full factorial (1 without a grid)."""
        return math.prod(len(v.values) for v in self.grids)

    def values(self, index: int) -> dict:
        """The varied fields' values of flight ``index`` (0 ≤ index < count), by field."""
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < self.count:
            raise ValueError(f"index: must be an integer in [0, {self.count}), got {index!r}")
        grids = self.grids
        point = ()
        if grids:
            # itertools.product order: the first grid field varies slowest.
            shape = [len(v.values) for v in grids]
            point = np.unravel_index(int(index) % self.grid_size, shape)
        grid_values = {v.field: v.values[int(k)] for v, k in zip(grids, point)}
        return {v.field: grid_values[v.field] if v.kind == "grid" else v.draw(self.seed, int(index))
                for v in self.vary}

    def scenario(self, index: int) -> Scenario:
        """Flight ``index``'s Scenario; a ValueError names the flight and the field."""
        try:
            return apply_values(self.base, self.values(index))
        except ValueError as e:
            raise ConfigError(f"{self.source or 'campaign'}: flight {index}: {e}") from None

    def flights(self, indices=None) -> list[Flight]:
        """Every flight (or those of ``indices``), each Scenario built and validated;
        the first invalid one raises a ConfigError naming its index and field."""
        indices = range(self.count) if indices is None else indices
        out = []
        for i in indices:
            values = self.values(i)
            try:
                scenario = apply_values(self.base, values)
            except ValueError as e:
                drawn = _describe(values)
                drawn = drawn if len(drawn) <= 200 else drawn[:200] + "…"
                raise ConfigError(f"{self.source or 'campaign'}: flight {i}: {e} (drawn: {drawn})") from None
            out.append(Flight(int(i), scenario, values))
        return out

    # -- files ---------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The spec as plain data (the campaign file's form, with the base in full)."""
        return {"base": self.base.to_dict(), "count": self.count, "seed": self.seed,
                "vary": {v.field: v.to_dict() for v in self.vary}}

    def fingerprint(self) -> str:
        """sha256 of the spec's plain data: two specs with the same fingerprint fly the same flights."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    @staticmethod
    def load(filename: str | os.PathLike) -> CampaignSpec:
        """Read a campaign file; a relative path file is relative to the file's folder, wherever
        it appears (``base.path.file`` and the values of a varied ``path.file``)."""
        where = str(filename)
        data = read_yaml_file(filename)
        folder = os.path.dirname(os.path.abspath(filename))
        if isinstance(data, dict):
            data = _resolve_path_files(data, folder)
        return CampaignSpec.from_dict(data, source=where)

    def check_flights(self, flights: list[Flight] | None = None) -> list[Flight]:
        """Every flight checked as ``drake-quad fly`` checks one before it flies
        (``simulation.preflight.check_setup``: its path file read, its reference built,
        the work limits, the controller set up), once per distinct set-up (flights that
        differ only in plant errors, wind, start, noise or seed share one); the first that
        fails raises a ConfigError naming the flight, the field and the drawn values.
        Returns the flights."""
        from drake_quad.simulation.preflight import check_setup

        flights = self.flights() if flights is None else flights
        checked = set()
        for flight in flights:
            key = _setup_key(flight.scenario)
            if key in checked:
                continue
            try:
                check_setup(flight.scenario)
            except ValueError as e:
                drawn = _describe(flight.values)
                drawn = f" (drawn: {drawn if len(drawn) <= 200 else drawn[:200] + '…'})" if drawn else ""
                raise ConfigError(f"{self.source or 'campaign'}: flight {flight.index}: "
                                  f"{' '.join(str(e).split())}{drawn}") from None
            checked.add(key)
        return flights

    @staticmethod
    def loads(text: str, *, source: str = "<yaml string>") -> CampaignSpec:
        """Read a campaign from YAML text; errors name ``source``."""
        return CampaignSpec.from_dict(parse_yaml(text, source), source=source)

    @staticmethod
    def from_dict(data, *, source: str = "campaign") -> CampaignSpec:
        """A CampaignSpec from plain data (as ``to_dict`` or a parsed YAML give)."""
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: the document must be a mapping with keys {', '.join(SPEC_KEYS)}")
        for key in data:
            if key not in SPEC_KEYS:
                hint = difflib.get_close_matches(str(key), SPEC_KEYS, n=1)
                raise ConfigError(f"{source}: unknown key '{key}'" + (f" (did you mean '{hint[0]}'?)" if hint else "")
                                  + f"; known keys: {', '.join(SPEC_KEYS)}")
        base = load_config_mapping(Scenario, data.get("base"), where=source, prefix="base.")
        raw_vary = data.get("vary") or {}
        if not isinstance(raw_vary, dict):
            raise ConfigError(f"{source}: vary: must be a mapping of dotted scenario fields to distributions")
        vary = tuple(_parse_vary(str(key), value, source) for key, value in raw_vary.items())
        count = data.get("count")
        if count is None:
            grid = math.prod(len(v.values) for v in vary if v.kind == "grid")
            if not any(v.kind == "grid" for v in vary):
                raise ConfigError(f"{source}: count: required (the number of flights)")
            count = grid
        return CampaignSpec(base=base, count=count, seed=data.get("seed", 0), vary=vary, source=source)


def _resolve_path_files(data: dict, folder: str) -> dict:
    """``data`` with every relative path file (base.path.file, and the values of a varied
    path.file) joined to ``folder``."""
    def resolve(value):
        return os.path.join(folder, value) if isinstance(value, str) and value and not os.path.isabs(value) else value

    data = dict(data)
    base = data.get("base")
    if isinstance(base, dict) and isinstance(base.get("path"), dict) and "file" in base["path"]:
        data["base"] = {**base, "path": {**base["path"], "file": resolve(base["path"]["file"])}}
    vary = data.get("vary")
    if isinstance(vary, dict) and isinstance(vary.get("path.file"), dict):
        draw = vary["path.file"]
        data["vary"] = {**vary, "path.file": {kind: [resolve(x) for x in values] if isinstance(values, list)
                                              else values for kind, values in draw.items()}}
    return data


# Fields that a flight's set-up (path, reference, work limits, controller) depends on; flights
# equal in all of them share one check_setup.
_SETUP_FIELDS = ("plant", "dt", "duration", "discretization", "target", "target_yaw", "path", "controller")


def _setup_key(scenario: Scenario) -> tuple:
    d = scenario.disturbance
    return tuple(getattr(scenario, name) for name in _SETUP_FIELDS) + (d.model, d.thrust_offset)


def _integer(where: str, key: str, value, *, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"{where}: {key}: must be an integer, got {_short(value)}")
    if value < minimum:
        raise ConfigError(f"{where}: {key}: must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{where}: {key}: at most {maximum} flights per campaign, got {value} "
                          "(split it into campaigns with different seeds)")
    return int(value)


def _describe(values: dict) -> str:
    def fmt(v):
        if isinstance(v, tuple):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return f"{v:.6g}" if isinstance(v, float) else str(v)
    return ", ".join(f"{k} = {fmt(v)}" for k, v in values.items())


# -- parsing and checking the vary entries ----------------------------------------------------

def _parse_vary(key: str, value, where: str) -> Vary:
    if key not in _FIELDS:
        if key in _GROUPS:
            example = next(k for k in _FIELDS if k.startswith(key + "."))
            raise ConfigError(f"{where}: vary.{key}: is a group of fields; vary its fields, e.g. '{example}'")
        hint = difflib.get_close_matches(key, list(_FIELDS), n=1)
        raise ConfigError(f"{where}: vary: unknown scenario field '{key}'"
                          + (f" (did you mean '{hint[0]}'?)" if hint else "")
                          + "; vary takes dotted Scenario fields such as plant_errors.mass_scale")
    if not isinstance(value, dict) or len(value) != 1:
        got = ", ".join(map(str, value)) if isinstance(value, dict) else _short(value)
        raise ConfigError(f"{where}: vary.{key}: must be one distribution, e.g. {{uniform: [low, high]}}; "
                          f"got {got or 'nothing'}")
    (kind, params), = value.items()
    if kind not in DISTRIBUTIONS:
        hint = difflib.get_close_matches(str(kind), DISTRIBUTIONS, n=1)
        raise ConfigError(f"{where}: vary.{key}: unknown distribution '{kind}'"
                          + (f" (did you mean '{hint[0]}'?)" if hint else "")
                          + f"; known: {', '.join(DISTRIBUTIONS)}")
    try:
        return _build_vary(key, kind, params)
    except ValueError as e:
        raise ConfigError(f"{where}: vary.{e}") from None


def _build_vary(key: str, kind: str, params) -> Vary:
    field_kind = _FIELDS[key].kind
    label = f"{key}: {kind}"
    if kind in ("uniform", "normal") and field_kind == _OTHER:
        raise ValueError(f"{label}: needs a numeric field; use choice or grid for {key}")
    if kind == "uniform":
        if not isinstance(params, (list, tuple)) or len(params) != 2:
            raise ValueError(f"{label}: must be [low, high], got {_short(params)}")
        low, high = (_numbers(key, f"uniform {w}", p, field_kind) for w, p in zip(("low", "high"), params))
        if field_kind == _INT and not all(isinstance(p, (int, np.integer)) for p in params):
            raise ValueError(f"{label}: bounds of the integer field must be integers, got {_short(params)}")
        return Vary(key, kind, low=_plain(params[0]), high=_plain(params[1]))
    if kind == "normal":
        if field_kind == _INT:
            raise ValueError(f"{label}: needs a real-valued field ({key} is an integer); use uniform, choice "
                             "or grid")
        if not isinstance(params, dict) or set(params) != {"mean", "std"}:
            raise ValueError(f"{label}: must be {{mean: m, std: s}}, got {_short(params)}")
        mean = _numbers(key, "normal mean", params["mean"], field_kind)
        std_kind = _VECTOR if isinstance(params["std"], (list, tuple)) else _REAL
        std = _numbers(key, "normal std", params["std"], std_kind)
        if np.any(std < 0):
            raise ValueError(f"{label}: std must be >= 0, got {_short(params['std'])}")
        if std.ndim and std.shape != mean.shape:
            raise ValueError(f"{label}: std has {std.size} components, mean {mean.size}")
        return Vary(key, kind, mean=_plain(params["mean"]), std=_plain(np.broadcast_to(std, mean.shape)))
    if kind == "grid" and isinstance(params, dict):
        if set(params) != {"start", "stop", "num"} or field_kind != _REAL:
            raise ValueError(f"{label}: the range form {{start, stop, num}} is for real fields; "
                             f"otherwise give the list of values, got {_short(params)}")
        start, stop = (_numbers(key, f"grid {w}", params[w], _REAL) for w in ("start", "stop"))
        num = params["num"]
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= MAX_FLIGHTS:
            raise ValueError(f"{label}: num must be an integer in [1, {MAX_FLIGHTS}], got {_short(num)}")
        return Vary(key, kind, values=tuple(float(x) for x in np.linspace(float(start), float(stop), num)))
    if not isinstance(params, (list, tuple)) or not params:
        raise ValueError(f"{label}: must be a non-empty list of values, got {_short(params)}")
    if len(params) > MAX_FLIGHTS:
        raise ValueError(f"{label}: at most {MAX_FLIGHTS} values, got {len(params)}")
    return Vary(key, kind, values=tuple(_plain(p) for p in params))


def _check_vary(v: Vary, base: Scenario, where: str) -> None:
    """The distribution's own rules, then its extreme or listed values applied to base."""
    prefix = f"{where}: vary."
    if v.field not in _FIELDS:
        raise ConfigError(f"{prefix}{v.field}: not a scenario field")
    if v.kind not in DISTRIBUTIONS:
        raise ConfigError(f"{prefix}{v.field}: unknown distribution '{v.kind}'; known: {', '.join(DISTRIBUTIONS)}")
    if v.kind == "uniform":
        low, high = np.asarray(v.low, float), np.asarray(v.high, float)
        if low.shape != high.shape:
            raise ConfigError(f"{prefix}{v.field}: uniform low and high have different sizes "
                              f"({low.size} and {high.size})")
        if np.any(low > high):
            raise ConfigError(f"{prefix}{v.field}: uniform bounds in the wrong order: low {_short(v.low)} > "
                              f"high {_short(v.high)}")
        probes = [("uniform low", v.low), ("uniform high", v.high)]
    elif v.kind == "normal":
        probes = [("normal mean", v.mean)]
    else:
        probes = [(f"{v.kind} value #{k + 1} ({_short(x)})", x) for k, x in enumerate(v.values)]
    if v.field.startswith("path.") and base.path is None:
        raise ConfigError(f"{prefix}{v.field}: the base scenario has no path (set base.path)")
    for what, value in probes:
        try:
            apply_values(base, {v.field: value})
        except ValueError as e:
            raise ConfigError(f"{prefix}{v.field}: {what} is not a valid value: {e}") from None


def apply_values(base: Scenario, values: dict) -> Scenario:
    """``base`` with the dotted fields of ``values`` replaced (validated once, bottom-up).
    A ``controller.mpc.*`` field varied on a base that leaves ``controller.mpc`` out goes onto
    the task's default MpcConfig (``presets.default_mpc``), as the keys left out of a YAML
    ``controller.mpc`` do."""
    if base.controller.mpc is None and any(key.startswith("controller.mpc.") for key in values):
        from drake_quad.simulation.presets import default_mpc
        base = base.replace(controller=dataclasses.replace(base.controller, mpc=default_mpc(base)))
    nested: dict = {}
    for key, value in values.items():
        node = nested
        *groups, name = key.split(".")
        for g in groups:
            node = node.setdefault(g, {})
        node[name] = _plain(value)
    return _replace(base, nested)


def _replace(obj, changes: dict):
    kwargs = {}
    for name, change in changes.items():
        if isinstance(change, dict):
            child = getattr(obj, name)
            if child is None:
                raise ValueError(f"{name}: not set in the base scenario")
            try:
                kwargs[name] = _replace(child, change)
            except ValueError as e:
                raise ValueError(f"{name}.{e}") from None
        else:
            kwargs[name] = change
    return replace_config(obj, **kwargs)

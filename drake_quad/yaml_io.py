"""Load frozen, validated dataclasses from YAML with pydrake's ``yaml_load_typed``.

``yaml_load_typed`` fills a default-constructed object by ``setattr``, which a
frozen dataclass forbids, and it would skip the validation in ``__post_init__``.
So the YAML is first checked for unknown keys (with the full dotted key, the
file, and a suggestion), then loaded into a mutable twin of the schema (same
fields; tuples become lists), and finally the frozen classes are built from the
twin's values, bottom-up, so that every validation error names its dotted key
and the file.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import os
import types
import typing
from pathlib import Path

from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

__all__ = [
    "ConfigError",
    "dump_dict",
    "load_config",
    "load_config_mapping",
]


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names the file and the key."""


def _unwrap_optional(tp):
    """T for Optional[T] / T | None, else None."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


def _twin_type(tp):
    opt = _unwrap_optional(tp)
    if opt is not None:
        return typing.Optional[_twin_type(opt)]
    if dataclasses.is_dataclass(tp):
        return _twin(tp)
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        return list[args[0]]
    return tp


@functools.cache
def _twin(cls):
    """A mutable dataclass with the same fields as ``cls`` (tuples as lists)."""
    hints = typing.get_type_hints(cls)
    specs = []
    for f in dataclasses.fields(cls):
        default = f.default
        if default is not dataclasses.MISSING and dataclasses.is_dataclass(default):
            value = default
            specs.append((f.name, _twin_type(hints[f.name]),
                          dataclasses.field(default_factory=lambda v=value: _to_twin(v))))
        elif default is not dataclasses.MISSING:
            if isinstance(default, tuple):
                specs.append((f.name, _twin_type(hints[f.name]),
                              dataclasses.field(default_factory=lambda d=default: list(d))))
            else:
                specs.append((f.name, _twin_type(hints[f.name]), dataclasses.field(default=default)))
        elif f.default_factory is not dataclasses.MISSING:
            factory = f.default_factory
            specs.append((f.name, _twin_type(hints[f.name]),
                          dataclasses.field(default_factory=lambda fac=factory: _to_twin(fac()))))
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: a loadable config needs a default for every field")
    return dataclasses.make_dataclass(f"_Mutable{cls.__name__}", specs)


def _to_twin(obj):
    if dataclasses.is_dataclass(obj):
        twin = _twin(type(obj))
        return twin(**{f.name: _to_twin(getattr(obj, f.name)) for f in dataclasses.fields(obj)})
    if isinstance(obj, tuple):
        return list(obj)
    return obj


def _from_twin(cls, twin, where: str, prefix: str):
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        value = getattr(twin, f.name)
        tp = _unwrap_optional(hints[f.name]) or hints[f.name]
        if value is not None and dataclasses.is_dataclass(tp):
            value = _from_twin(tp, value, where, f"{prefix}{f.name}.")
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    try:
        return cls(**kwargs)
    except ValueError as e:
        raise ConfigError(f"{where}: {prefix}{e}") from None


def _check_keys(cls, data, where: str, prefix: str = ""):
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'the document'} must be a mapping of keys to values")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key, value in data.items():
        if key not in names:
            hint = difflib.get_close_matches(str(key), names, n=1)
            suggestion = f" (did you mean '{prefix}{hint[0]}'?)" if hint else ""
            raise ConfigError(
                f"{where}: unknown key '{prefix}{key}'{suggestion}; known keys: {', '.join(names)}")
        optional = _unwrap_optional(hints[key])
        tp = optional or hints[key]
        if value is None:
            if optional is None:
                raise ConfigError(f"{where}: {prefix}{key}: needs a value")
        elif dataclasses.is_dataclass(tp):
            _check_keys(tp, value, where, f"{prefix}{key}.")
        else:
            _check_scalar_type(tp, value, where, f"{prefix}{key}")


_KIND = {float: ("a number", (int, float)), int: ("an integer", (int,)), str: ("a string", (str,)),
         bool: ("true or false", (bool,))}


def _check_scalar_type(tp, value, where: str, key: str):
    """Name the key when a YAML value has the wrong type (before yaml_load_typed does, less clearly)."""
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        if not isinstance(value, list):
            raise ConfigError(f"{where}: {key}: expected a list of numbers, got {value!r}")
        for x in value:
            _check_scalar_type(item, x, where, key)
        return
    if tp in _KIND:
        label, types_ = _KIND[tp]
        if not isinstance(value, types_) or (tp is not bool and isinstance(value, bool)):
            raise ConfigError(f"{where}: {key}: expected {label}, got {value!r}")
        if tp is float and isinstance(value, int) and abs(value) > 1.7976931348623157e308:
            raise ConfigError(f"{where}: {key}: must be finite, got an integer of {len(str(abs(value)))} digits")


def load_config(cls, *, filename: str | os.PathLike | None = None, data: str | None = None):
    """Load a frozen config dataclass ``cls`` from a YAML file or string.

    Raises ConfigError (a ValueError) naming the file and the dotted key for an
    unknown key, a value of the wrong type, or a value that fails validation.
    """
    if (filename is None) == (data is None):
        raise ValueError("load_config: give exactly one of filename= and data=")
    where = str(filename) if filename is not None else "<yaml string>"
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            raise ConfigError(f"{where}: no such file")
        try:
            text = path.read_text()
        except OSError as e:
            raise ConfigError(f"{where}: cannot be read ({e.strerror})") from None
    else:
        text = data
    try:
        raw = yaml_load(data=text) if text.strip() else {}
    except Exception as e:  # the YAML parser's own error types
        raise ConfigError(f"{where}: not valid YAML: {e}") from None
    _check_keys(cls, raw if raw is not None else {}, where)
    twin_cls = _twin(cls)
    try:
        twin = yaml_load_typed(schema=twin_cls, data=text if text.strip() else "{}",
                               defaults=_to_twin(cls()))
    except (RuntimeError, ValueError, TypeError) as e:
        raise ConfigError(f"{where}: {e}") from None
    return _from_twin(cls, twin, where, "")


def load_config_mapping(cls, data, *, where: str, prefix: str = ""):
    """Build ``cls`` from an already parsed YAML mapping ``data`` that sits under the
    dotted key ``prefix`` of the file ``where`` (e.g. a campaign file's ``base:``).
    Same checks and messages as load_config, with keys named ``<prefix><key>``."""
    data = {} if data is None else data
    _check_keys(cls, data, where, prefix)
    try:
        twin = yaml_load_typed(schema=_twin(cls), data=yaml_dump(data), defaults=_to_twin(cls()))
    except (RuntimeError, ValueError, TypeError) as e:
        raise ConfigError(f"{where}: {prefix}{e}") from None
    return _from_twin(cls, twin, where, prefix)


def dump_dict(obj) -> dict:
    """A config dataclass as plain dicts, lists and scalars (for JSON and YAML)."""
    def convert(value):
        if dataclasses.is_dataclass(value):
            return {f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (tuple, list)):
            return [convert(v) for v in value]
        return value
    return convert(obj)

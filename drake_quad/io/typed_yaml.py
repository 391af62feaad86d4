"""Load frozen, validated dataclasses from YAML.

A scenario is read in four steps, each of which names the file (and the dotted key,
or the line) in its error:

1. the file: a regular file (a folder, FIFO or device is named as what it is), at
   most ``limits.MAX_YAML_BYTES``, UTF-8 text;
2. the YAML: parsed as YAML 1.2 (core schema) with PyYAML, the parser pydrake's own
   ``yaml_load`` uses: ``1e-6``, ``1e3`` and ``.5`` are numbers (YAML 1.1, which
   PyYAML's SafeLoader follows, reads them as strings), ``yes``/``no``/``on``/``off``
   are strings, ``0o17`` and ``0x1F`` are integers; a duplicate key is an error with
   both lines (a plain YAML loader keeps the last one silently); a non-finite number
   (``.inf``, ``.nan``, or ``1.0e+400``, which overflows to inf) is an error naming the
   key; nesting beyond ``limits.MAX_YAML_DEPTH`` and more than ``limits.MAX_YAML_NODES``
   values (aliases expanded) are refused before anything is built;
3. the keys: an unknown key is an error with the full dotted key and a suggestion;
   a value of the wrong type names its key;
4. the values: the frozen classes are built bottom-up from the checked data, so that
   every validation error of their ``__post_init__`` names its dotted key.

A field typed ``Union[float, tuple[float, ...]]`` takes one number or a list of
numbers: the dataclass gets a float (one number, also a one-element list) or a tuple. A
field typed ``object`` (MpcConfig's weights Q and R) takes a number, a list of numbers
or a list of lists of numbers (a matrix); the class checks the shape.

A config may nest a Drake struct, a C++ class bound with ``DefAttributesUsingSerialize``
(``pydrake.systems.analysis.SimulatorConfig``): its keys and value types are checked
here like a dataclass's, from its ``__fields__``, and it is then built by Drake's own
``pydrake.common.yaml.yaml_load_typed``, merging the given keys into the field's default
(keys left out keep the project's default, not Drake's). The whole document is not
loaded with ``yaml_load_typed``: it reads with YAML 1.1's resolver, keeps the last of
duplicate keys, accepts ``.inf``/``.nan``, has no size limits, does not name the file,
and sets attributes on default-constructed objects, which frozen, validated dataclasses
refuse (and which would skip their checks).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import os
import re
import types
import typing
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump, yaml_load_typed

from drake_quad.io import validation as v
from drake_quad.io import work_limits as limits
from drake_quad.io.validation import ConfigError

__all__ = [
    "ConfigError",
    "config_fields",
    "config_from_dict",
    "config_key",
    "dump_dict",
    "is_config_class",
    "load_config",
    "load_config_mapping",
    "parse_yaml",
    "read_yaml_file",
    "replace_config",
]


# -- YAML 1.2 core schema on PyYAML ------------------------------------------------------------

class _Loader(yaml.SafeLoader):
    """PyYAML's SafeLoader with the YAML 1.2 core schema's null, bool, int and float."""


# YAML 1.1's implicit types go (yes/no booleans, sexagesimal and octal 0777 integers,
# timestamps, "=" values); only the merge key "<<" is kept.
_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag == "tag:yaml.org,2002:merge"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_CORE = (
    ("tag:yaml.org,2002:null", r"^(?:~|null|Null|NULL|)$", ["~", "n", "N", ""]),
    ("tag:yaml.org,2002:bool", r"^(?:true|True|TRUE|false|False|FALSE)$", list("tTfF")),
    ("tag:yaml.org,2002:int", r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", list("-+0123456789")),
    ("tag:yaml.org,2002:float",
     r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$",
     list("-+.0123456789")),
)
for _tag, _regexp, _first in _CORE:
    _Loader.add_implicit_resolver(_tag, re.compile(_regexp), _first)


def _core_int(loader, node):
    text = loader.construct_scalar(node)
    if text.startswith("0o"):
        return int(text[2:], 8)
    if text.startswith("0x"):
        return int(text[2:], 16)
    return int(text)


def _float_of(text: str) -> float:
    text = text.strip().lower()
    if text.lstrip("+-") == ".inf":
        return -math.inf if text.startswith("-") else math.inf
    if text == ".nan":
        return math.nan
    return float(text)  # 1.0e+400 → inf: refused by the walk, which has the key


def _core_float(loader, node):
    return _float_of(loader.construct_scalar(node))


_Loader.add_constructor("tag:yaml.org,2002:int", _core_int)
_Loader.add_constructor("tag:yaml.org,2002:float", _core_float)

_INT_TAG, _FLOAT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"


def _line(node) -> int:
    return node.start_mark.line + 1


def _scan_depth(text: str, where: str) -> None:
    """Refuse nesting beyond MAX_YAML_DEPTH from the event stream (iterative, so a
    deep document cannot exhaust the parser's recursion first)."""
    max_depth = limits.MAX_YAML_DEPTH.value()
    depth = 0
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > max_depth:
                limits.check(limits.MAX_YAML_DEPTH, depth, f"{where}: line {event.start_mark.line + 1}",
                             what=f"nesting deeper than {max_depth} levels")
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1


def _walk(root, where: str) -> None:
    """Check every node (aliases expanded, counted against MAX_YAML_NODES): duplicate
    mapping keys, and non-finite numbers, each named by its dotted key."""
    max_nodes = limits.MAX_YAML_NODES.value()
    count = 0
    stack = [(root, "")]
    while stack:
        node, key = stack.pop()
        count += 1
        if count > max_nodes:
            limits.check(limits.MAX_YAML_NODES, count, where, what=f"more than {max_nodes:,} values (aliases expanded)")
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for k, value in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else f"<{k.id} key>"
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    if name in seen:
                        dotted = f"{key}.{name}" if key else name
                        raise ConfigError(f"{where}: duplicate key '{dotted}' at line {_line(k)} (first at line "
                                          f"{seen[name]}); give each key once")
                    seen[name] = _line(k)
                stack.append((value, f"{key}.{name}" if key else str(name)))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((item, key) for item in node.value)
        elif isinstance(node, yaml.ScalarNode) and node.tag == _FLOAT_TAG:
            number = _float_of(node.value)
            if not math.isfinite(number):
                spelled = node.value.strip().lower().lstrip("+-") in (".inf", ".nan")
                why = "" if spelled else ", which overflows to infinity (beyond ±1.8e308)"
                raise ConfigError(f"{where}: {key or 'the document'}: must be finite, got {v.cut(node.value, 40)}"
                                  f"{why} (line {_line(node)})")


def parse_yaml(text: str, where: str = "<yaml string>"):
    """Parse YAML text as described in the module docstring; returns plain Python data
    (dicts, lists, str, int, float, bool, None). Raises ConfigError naming ``where``."""
    size = len(text.encode("utf-8", errors="replace"))
    limits.check(limits.MAX_YAML_BYTES, size, where)
    if not text.strip():
        return {}
    try:
        _scan_depth(text, where)
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return {}
            _walk(node, where)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        at = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        what = " ".join(str(x) for x in (e.context, e.problem) if x)
        raise ConfigError(f"{where}: not valid YAML: {at}{what}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{where}: not valid YAML: {' '.join(str(e).split())}") from None


def _read_text(filename, where: str) -> str:
    problem = v.file_kind_problem(filename)
    if problem:
        raise ConfigError(f"{where}: {'no such file' if problem == 'does not exist' else problem}")
    limits.check(limits.MAX_YAML_BYTES, os.stat(filename).st_size, where)
    try:
        raw = Path(filename).read_bytes()
    except OSError as e:
        raise ConfigError(f"{where}: cannot be read ({e.strerror})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{where}: not UTF-8 text (byte {raw[e.start]:#04x} at offset {e.start}); save the "
                          "scenario as UTF-8") from None


# -- the schema ----------------------------------------------------------------------------------

def _unwrap_optional(tp):
    """T for Optional[T] / T | None, else None."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


def _is_number_or_list(tp) -> bool:
    """True for Union[float, tuple[float, ...]] (in either order)."""
    if typing.get_origin(tp) not in (typing.Union, types.UnionType):
        return False
    args = set(typing.get_args(tp))
    return args == {float, tuple[float, ...]}


def _is_drake_struct(tp) -> bool:
    """True for a C++ class bound with DefAttributesUsingSerialize (e.g. SimulatorConfig)."""
    return isinstance(tp, type) and not dataclasses.is_dataclass(tp) and isinstance(
        getattr(tp, "__fields__", None), tuple)


def is_config_class(tp) -> bool:
    """True for a class this module loads as a mapping: a dataclass or a Drake struct."""
    return isinstance(tp, type) and (dataclasses.is_dataclass(tp) or _is_drake_struct(tp))


def config_fields(cls) -> dict:
    """{field name: type} of a config class, in declaration order: a dataclass's fields
    (ClassVars left out), or a Drake struct's ``__fields__`` (as ``yaml_load_typed`` reads them)."""
    if dataclasses.is_dataclass(cls):
        hints = typing.get_type_hints(cls)
        return {f.name: hints[f.name] for f in dataclasses.fields(cls)}
    if _is_drake_struct(cls):
        return {f.name: f.type for f in cls.__fields__}
    raise TypeError(f"{cls!r} is neither a dataclass nor a Drake struct with __fields__")


def replace_config(obj, **changes):
    """A copy of the config ``obj`` with some fields changed: ``dataclasses.replace`` for a
    dataclass (validated again), a copy with the attributes set for a Drake struct (a
    value of the wrong type is a ValueError naming the field)."""
    if dataclasses.is_dataclass(obj):
        return dataclasses.replace(obj, **changes)
    names = config_fields(type(obj))
    out = copy.copy(obj)
    for name, value in changes.items():
        if name not in names:
            raise ValueError(f"{name}: not a field of {type(obj).__name__} (fields: {', '.join(names)})")
        try:
            setattr(out, name, value)
        except TypeError:
            raise ValueError(f"{name}: expected {names[name].__name__}, got {v.cut(value)}") from None
    return out


def _nested_match(key: str, hints: dict) -> list[str]:
    """["group.field"] for a key that belongs one level down (``horizon`` for ``mpc.horizon``)."""
    for name, tp in hints.items():
        tp = _unwrap_optional(tp) or tp
        if is_config_class(tp):
            match = difflib.get_close_matches(key, list(config_fields(tp)), n=1)
            if match:
                return [f"{name}.{match[0]}"]
    return []


def _check_keys(cls, data, where: str, prefix: str = ""):
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'the document'} must be a mapping of keys to values")
    hints = config_fields(cls)
    names = list(hints)
    for key, value in data.items():
        if key not in names:
            hint = difflib.get_close_matches(str(key), names, n=1) or _nested_match(str(key), hints)
            suggestion = f" (did you mean '{prefix}{hint[0]}'?)" if hint else ""
            shown = key if len(str(key)) <= 60 else f"{str(key)[:60]}…"
            raise ConfigError(f"{where}: unknown key '{prefix}{shown}'{suggestion}; known keys: {', '.join(names)}")
        optional = _unwrap_optional(hints[key])
        tp = optional or hints[key]
        if value is None:
            if optional is None:
                raise ConfigError(f"{where}: {prefix}{key}: needs a value")
        elif is_config_class(tp):
            _check_keys(tp, value, where, f"{prefix}{key}.")
        else:
            _check_scalar_type(tp, value, where, f"{prefix}{key}")


_KIND = {float: ("a number", (int, float)), int: ("an integer", (int,)), str: ("a string", (str,)),
         bool: ("true or false", (bool,))}


def _check_scalar_type(tp, value, where: str, key: str):
    """Name the key when a value has the wrong type."""
    if tp is object:  # a weight: a number, a list of numbers or a list of lists of numbers
        rows = value if isinstance(value, list) else [value]
        items = [x for row in rows for x in (row if isinstance(row, list) else [row])]
        if not items or any(isinstance(x, (list, dict)) for x in items):
            raise ConfigError(f"{where}: {key}: expected a number, a list of numbers or a list of lists of "
                              f"numbers (a matrix), got {v.cut(value)}")
        for x in items:
            _check_scalar_type(float, x, where, key)
        return
    if _is_number_or_list(tp):
        if isinstance(value, list):
            if not value:
                raise ConfigError(f"{where}: {key}: expected a number or a list of numbers, got an empty list")
            for x in value:
                _check_scalar_type(float, x, where, key)
        else:
            _check_scalar_type(float, value, where, key)
        return
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: {key}: expected a list of numbers, got {v.cut(value)}")
        for x in value:
            _check_scalar_type(item, x, where, key)
        return
    if tp in _KIND:
        label, types_ = _KIND[tp]
        if not isinstance(value, types_) or (tp is not bool and isinstance(value, bool)):
            raise ConfigError(f"{where}: {key}: expected {label}, got {v.cut(value)}")
        if tp is float and isinstance(value, int) and abs(value) > 1.7976931348623157e308:
            raise ConfigError(f"{where}: {key}: must be finite, got an integer of {len(str(abs(value)))} digits")
        if tp is float and isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{where}: {key}: must be finite, got {value}")


def _tuples(value):
    return tuple(_tuples(x) for x in value) if isinstance(value, list) else value


def _field_default(f):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _build_drake_struct(cls, data: dict, default, where: str, prefix: str):
    """A Drake struct from checked data by Drake's yaml_load_typed, merged into ``default``."""
    defaults = copy.copy(default) if isinstance(default, cls) else cls()
    try:
        return yaml_load_typed(schema=cls, data=yaml_dump(data), defaults=defaults)
    except (RuntimeError, TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {prefix.rstrip('.')}: {' '.join(str(e).split())}") from None


def _build(cls, data: dict, where: str, prefix: str):
    """cls from checked data (missing keys keep their defaults), bottom-up."""
    hints = config_fields(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        tp = _unwrap_optional(hints[f.name]) or hints[f.name]
        if value is not None and dataclasses.is_dataclass(tp):
            value = _build(tp, value, where, f"{prefix}{f.name}.")
        elif value is not None and _is_drake_struct(tp):
            value = _build_drake_struct(tp, value, _field_default(f), where, f"{prefix}{f.name}.")
        elif _is_number_or_list(hints[f.name]) and isinstance(value, list) and len(value) == 1:
            value = value[0]  # one number in a list is that number
        elif isinstance(value, list):
            value = _tuples(value)
        kwargs[f.name] = value
    try:
        return cls(**kwargs)
    except ValueError as e:
        raise ConfigError(f"{where}: {prefix}{e}") from None


def config_from_dict(cls, data: dict, *, where: str = "<dict>"):
    """A frozen config dataclass ``cls`` from plain data (as ``dump_dict`` or a parsed
    YAML document give); errors as ``load_config``'s."""
    _check_keys(cls, data if data is not None else {}, where)
    return _build(cls, data or {}, where, "")


def load_config(cls, *, filename: str | os.PathLike | None = None, data: str | None = None):
    """Load a frozen config dataclass ``cls`` from a YAML file or string.

    Raises ConfigError (a ValueError; ``limits.LimitError`` for a limit) naming the
    file and the dotted key or line: see the module docstring.
    """
    if (filename is None) == (data is None):
        raise ValueError("load_config: give exactly one of filename= and data=")
    where = str(filename) if filename is not None else "<yaml string>"
    text = _read_text(filename, where) if filename is not None else data
    if not isinstance(text, str):
        raise ConfigError(f"{where}: expected YAML text, got {type(text).__name__}")
    return config_from_dict(cls, parse_yaml(text, where), where=where)


def load_config_mapping(cls, data, *, where: str, prefix: str = ""):
    """Build ``cls`` from an already parsed YAML mapping ``data`` that sits under the
    dotted key ``prefix`` of the file ``where`` (e.g. a campaign file's ``base:``).
    Same checks and messages as load_config, with keys named ``<prefix><key>``."""
    _check_keys(cls, data if data is not None else {}, where, prefix)
    return _build(cls, data or {}, where, prefix)


def read_yaml_file(filename: str | os.PathLike):
    """Read and parse a YAML file with load_config's checks (steps 1 and 2 of the module
    docstring); returns the plain data. Raises ConfigError naming the file."""
    where = str(filename)
    return parse_yaml(_read_text(filename, where), where)


def dump_dict(obj) -> dict:
    """A config (dataclasses, Drake structs, arrays) as plain dicts, lists and scalars (for
    JSON and YAML)."""
    def convert(value):
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if _is_drake_struct(type(value)):
            return {name: convert(getattr(value, name)) for name in config_fields(type(value))}
        if isinstance(value, np.ndarray):
            return convert(value.tolist())
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, (tuple, list)):
            return [convert(v) for v in value]
        return value
    return convert(obj)


def config_key(obj):
    """A hashable value that two configs share exactly when they dump to the same data
    (``dump_dict``): equality and hashing for configs that hold arrays or Drake structs,
    which compare by identity."""
    def freeze(value):
        if isinstance(value, dict):
            return tuple((k, freeze(x)) for k, x in value.items())
        if isinstance(value, list):
            return tuple(freeze(x) for x in value)
        return value
    return freeze(dump_dict(obj))

"""What a scenario's unset fields become.

Some fields of ``Scenario`` and its parts are typed ``Optional[...] = None``, where None
means "not given" (``RESOLVED_FIELDS``, dotted). ``resolve(scenario)`` fills each unset
one from ``defaults(scenario)``; a field given explicitly is never changed.
``Scenario.resolved()`` calls it, and so do ``build_closed_loop`` and ``check_scenario``
before anything else: the resolved scenario is what flies, what ``ClosedLoop.scenario``
and a result file hold.

This is where a named preset goes (issue 19, ``preset: paper``): its table of dotted
fields is laid over ``defaults(scenario)`` for the fields the scenario leaves unset, so
that any field given explicitly still wins.
"""

from __future__ import annotations

import dataclasses

__all__ = ["DEFAULTS", "RESOLVED_FIELDS", "defaults", "resolve", "unset_fields"]

# dotted field → its value when the scenario does not give it (the paper's settings)
DEFAULTS = {
    "discretization": "euler",
    "observer_gain": 0.1,
    "controller.tracking": "target",
    "controller.model": "hover",
    "disturbance.model": "output",
    "disturbance.thrust_offset": False,
    "path.profile": "bang_bang",
}
RESOLVED_FIELDS = tuple(DEFAULTS)


def defaults(scenario) -> dict:
    """{dotted field: value} for the fields ``scenario`` leaves unset. Today the same for
    every task; a default that depends on the task (a path or a target) is decided here."""
    return dict(DEFAULTS)


def _get(obj, dotted: str):
    """The value at ``dotted``, or the sentinel ``_ABSENT`` when a group on the way is None
    (``path.profile`` of a scenario without a path)."""
    for name in dotted.split("."):
        if obj is None:
            return _ABSENT
        obj = getattr(obj, name)
    return obj


_ABSENT = object()


def unset_fields(scenario) -> list[str]:
    """The dotted fields of RESOLVED_FIELDS that ``scenario`` leaves unset (None)."""
    return [name for name in RESOLVED_FIELDS if _get(scenario, name) is None]


def _replace(obj, changes: dict, prefix: str = ""):
    kwargs = {}
    for name, change in changes.items():
        kwargs[name] = _replace(getattr(obj, name), change, f"{prefix}{name}.") if isinstance(change, dict) else change
    try:
        return dataclasses.replace(obj, **kwargs)
    except ValueError as e:  # name the group: "controller.model: ..."
        raise ValueError(f"{prefix}{e}") from None


def resolve(scenario):
    """``scenario`` with every unset field of RESOLVED_FIELDS filled (the same object when
    none is unset). Raises ValueError naming the dotted field if the filled-in values do
    not go with the given ones (e.g. ``controller.model: along_reference`` with the
    default tracking)."""
    missing = unset_fields(scenario)
    if not missing:
        return scenario
    values = defaults(scenario)
    nested: dict = {}
    for dotted in missing:
        *groups, name = dotted.split(".")
        node = nested
        for group in groups:
            node = node.setdefault(group, {})
        node[name] = values[dotted]
    return _replace(scenario, nested)

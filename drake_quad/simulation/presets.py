"""What a scenario's unset fields become: the defaults that fly best, or a named preset.

Some fields of ``Scenario`` and its parts are typed ``Optional[...] = None``, where None
means "not given" (``RESOLVED_FIELDS``, dotted). ``resolve(scenario)`` fills each unset
one from ``defaults(scenario)``; a field given explicitly is never changed.
``Scenario.resolved()`` calls it, and so do ``build_closed_loop`` and ``check_scenario``
before anything else: the resolved scenario is what flies, what ``ClosedLoop.scenario``
and a result file hold.

Without a preset the defaults are the settings the project's measurements show best for
the task (docs/choices.md, "Defaults that fly best"):

* a path: a min-snap reference (``path.profile``), fed forward per stage
  (``controller.tracking: feedforward``), predicted with the plant linearized along it
  (``controller.model: along_reference``) and the exact ZOH discretization, the force
  disturbance model with its thrust offset, and the force observer's Kalman gain designed
  from ``estimator`` (``EstimatorSpec()``);
* a fixed target: ``TARGET_DEFAULTS`` (hover targets, ZOH, the force model with the
  designed gain; measured by ``experiments/defaults_study.py``);
* for both, ``controller.mpc`` is ``MpcConfig(terminal="cost")`` (``DEFAULT_MPC``): the
  terminal cost without the terminal set, whose admissibility holds for the hover
  model only and which changed no fixed-target flight of the study.

``preset: paper`` gives the paper's configuration instead (``PAPER``): Euler's model,
hover targets, the output disturbance model with L = 0.1·I, bang-bang paths, and the
MpcConfig defaults (N = 20, terminal cost and set, β = 1). A field given explicitly
overrides the preset too.

A default that would contradict a given field takes the choice that goes with it: the
model along the reference only with kind "mpc", tracking "feedforward", no terminal set
and the nonlinear plant (the linear plant *is* the hover model), else "hover"; the thrust
offset only with the force model and feed-forward tracking; the designed gain only for
the force observer (the output model's observer takes ``observer_gain``, 0.1).
"""

from __future__ import annotations

import dataclasses

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.estimation.observer_design import EstimatorSpec

__all__ = [
    "PAPER",
    "DEFAULT_MPC",
    "PRESETS",
    "RESOLVED_FIELDS",
    "TARGET_DEFAULTS",
    "default_mpc",
    "defaults",
    "mpc_defaults",
    "resolve",
    "unset_fields",
]

PRESETS = ("paper",)
# The paper's configuration: dotted field → value.
PAPER = {
    "path.profile": "bang_bang",
    "controller.mpc": MpcConfig(),
    "controller.tracking": "target",
    "discretization": "euler",
    "disturbance.model": "output",
    "controller.model": "hover",
    "disturbance.thrust_offset": False,
    "disturbance.rotor_drag": False,
    "observer_gain": 0.1,
}
# The MpcConfig fields the defaults change (keys left out of a YAML ``controller.mpc`` take them
# too): the terminal cost without the terminal set. The model along the reference needs it; for
# a fixed target the set never changed a flight of the study and costs a conic solve (Clarabel,
# 70x the DAQP step).
DEFAULT_MPC = {"terminal": "cost"}
# A fixed target without a preset (experiments/defaults_study.py; docs/choices.md).
TARGET_DEFAULTS = {
    "controller.tracking": "target",
    "discretization": "zoh",
    "disturbance.model": "input",
}
PAPER_OBSERVER_GAIN = 0.1  # L = 0.1·I, also the output model's gain without a preset
# Every field resolve may fill, in the order it decides them (later ones depend on earlier).
RESOLVED_FIELDS = ("path.profile", "controller.mpc", "controller.tracking", "discretization", "disturbance.model",
                   "controller.model", "disturbance.thrust_offset", "disturbance.rotor_drag", "observer_gain",
                   "estimator")


def _get(obj, dotted: str):
    """The value at ``dotted``, or the sentinel ``_ABSENT`` when a group on the way is None
    (``path.profile`` of a scenario without a path)."""
    for name in dotted.split("."):
        if obj is None:
            return _ABSENT
        obj = getattr(obj, name)
    return obj


_ABSENT = object()


def mpc_defaults(preset: str | None) -> dict:
    """The MpcConfig fields (over ``MpcConfig()``'s) of the default ``controller.mpc``:
    ``DEFAULT_MPC`` without a preset, none under ``paper``."""
    return dict(DEFAULT_MPC) if preset is None else {}


def default_mpc(scenario) -> MpcConfig:
    """The ``controller.mpc`` a scenario gets when it gives none (``mpc_defaults``)."""
    return MpcConfig(**mpc_defaults(scenario.preset))


def _choose(scenario, dotted: str, chosen: dict):
    """The default of ``dotted`` given the fields decided so far (``chosen``, or given)."""
    def value(name):
        return chosen[name] if name in chosen else _get(scenario, name)

    controller = scenario.controller
    if scenario.preset == "paper":
        if dotted == "estimator":
            return None
        if dotted == "observer_gain":
            given_design = scenario.estimator is not None
            return None if value("disturbance.model") == "none" or given_design else PAPER_OBSERVER_GAIN
        return PAPER[dotted]
    path = scenario.path is not None
    if dotted == "path.profile":
        return "min_snap"
    if dotted == "controller.mpc":
        return default_mpc(scenario)
    if dotted == "controller.tracking":
        return "feedforward" if path else TARGET_DEFAULTS["controller.tracking"]
    if dotted == "discretization":
        return "zoh" if path else TARGET_DEFAULTS[dotted]
    if dotted == "disturbance.model":
        return "input" if path else TARGET_DEFAULTS[dotted]
    if dotted == "controller.model":
        along = (controller.kind == "mpc" and value("controller.tracking") == "feedforward"
                 and not value("controller.mpc").has_terminal_set and scenario.plant == "nonlinear")
        return "along_reference" if along else "hover"
    if dotted == "disturbance.thrust_offset":
        return value("disturbance.model") == "input" and value("controller.tracking") == "feedforward"
    if dotted == "disturbance.rotor_drag":
        return value("disturbance.model") == "input" and value("controller.model") == "along_reference"
    force = value("disturbance.model") == "input"
    if dotted == "observer_gain":
        needs = value("disturbance.model") != "none" and scenario.estimator is None
        return PAPER_OBSERVER_GAIN if needs and not force else None
    if dotted == "estimator":
        return EstimatorSpec() if force and scenario.observer_gain is None else None
    raise KeyError(dotted)


def defaults(scenario) -> dict:
    """{dotted field: value} for the fields ``scenario`` leaves unset, each the task's
    default given the fields given and those decided before it (module docstring)."""
    chosen = {}
    for dotted in RESOLVED_FIELDS:
        current = _get(scenario, dotted)
        if current is _ABSENT or current is not None:
            continue
        value = _choose(scenario, dotted, chosen)
        if value is not None:
            chosen[dotted] = value
    return chosen


def unset_fields(scenario) -> list[str]:
    """The dotted fields of RESOLVED_FIELDS that ``scenario`` leaves unset and that
    ``resolve`` fills (``observer_gain`` and ``estimator``: the one the observer uses)."""
    return list(defaults(scenario))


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
    not go with the given ones."""
    values = defaults(scenario)
    if not values:
        return scenario
    nested: dict = {}
    for dotted, value in values.items():
        *groups, name = dotted.split(".")
        node = nested
        for group in groups:
            node = node.setdefault(group, {})
        node[name] = value
    return _replace(scenario, nested)

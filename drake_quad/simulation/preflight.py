"""Everything that can make a flight fail before it flies, checked before it flies.

    check_setup(scenario)     # ConfigError naming the field, or None

``check_setup`` runs ``closed_loop.check_scenario`` (the path and its file, the reference,
the work limits), checks the control period against the flight's duration, and builds
the controller (the MPC's DARE, terminal ingredients and QP set-up, or the LQR): a value
that makes any of them fail is a ``ConfigError`` whose message starts with the scenario
field (``controller.q_weight: ...``, ``dt: ...``), never a Drake assertion
(``SystemExit: Failure at ...``) or a traceback later. When the failure does not name
its field, the field is found by putting the suspects back to their defaults one at a
time (weights, dt, horizon, β, the tilt bound, the terminal ingredients).
"""

from __future__ import annotations

import dataclasses
import math

from drake_quad.control.weights import DEFAULT_Q_WEIGHT, DEFAULT_R_WEIGHT
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.model.params import QuadrotorParams
from drake_quad.simulation.flight_setup import (
    build_trajectory,
    check_scenario,
    controller_model,
    flight_duration,
    make_controller,
)
from drake_quad.simulation.scenario import DEFAULT_MAX_TILT, Scenario

__all__ = ["check_setup"]

# Fields of the controller's configuration as its errors name them, and the scenario field.
_MPC = "controller.mpc."
_FIELD = {"q_weight": _MPC + "Q", "Q": _MPC + "Q", "r_weight": _MPC + "R", "R": _MPC + "R",
          "horizon": _MPC + "horizon", "beta": _MPC + "beta", "terminal": _MPC + "terminal",
          "solver": _MPC + "solver", "max_tilt": "controller.max_tilt", "angle_limit": "controller.max_tilt",
          "dt": "dt", "discretization": "discretization"}
# Suspects for a failure that names no field: the field, and the scenario with it at its default.
_SUSPECTS = (
    (_MPC + "Q", lambda s: _mpc(s, Q=DEFAULT_Q_WEIGHT)),
    (_MPC + "R", lambda s: _mpc(s, R=DEFAULT_R_WEIGHT)),
    ("dt", lambda s: s.replace(dt=0.1, duration=None if s.duration is None else max(s.duration, 0.1))),
    (_MPC + "horizon", lambda s: _mpc(s, horizon=20)),
    (_MPC + "beta", lambda s: _mpc(s, beta=1.0)),
    ("controller.max_tilt", lambda s: _controller(s, max_tilt=DEFAULT_MAX_TILT)),
    (_MPC + "terminal", lambda s: _mpc(s, terminal="cost")),
)


def _controller(scenario: Scenario, **changes) -> Scenario:
    return scenario.replace(controller=dataclasses.replace(scenario.controller, **changes))


def _mpc(scenario: Scenario, **changes) -> Scenario:
    return _controller(scenario, mpc=dataclasses.replace(scenario.controller.mpc, **changes))


def _failure(scenario: Scenario, params) -> BaseException | None:
    """The exception building the controller raises, or None. A Drake assertion arrives as
    SystemExit("Failure at ..."); anything but an interrupt counts."""
    try:
        make_controller(scenario, controller_model(scenario, QuadrotorParams() if params is None else params))
    except (KeyboardInterrupt, GeneratorExit):
        raise
    except BaseException as e:  # noqa: BLE001  (SystemExit from Drake, RuntimeError, LinAlgError, ...)
        return e
    return None


def _text(e: BaseException) -> str:
    text = str(e.code) if isinstance(e, SystemExit) else str(e)
    text = " ".join(text.split()) or type(e).__name__
    if "IsDetectable" in text:  # Drake's DARE: the weight, whatever else is wrong
        return (_MPC + "Q: leaves the Riccati equation (DARE) of the LQR without a solution: (A, Q) "
                "is not detectable; give every state a positive weight, at least the position's")
    return text if len(text) <= 300 else text[:300] + "…"


def _named(text: str) -> str | None:
    """The scenario field a message starts with ("q_weight: ..." → controller.q_weight), or None."""
    head = text.split(":", 1)[0].strip()
    if head.startswith("controller.") or head in ("dt", "discretization"):
        return head
    return _FIELD.get(head)


def _check_controller(scenario: Scenario, params) -> None:
    failure = _failure(scenario, params)
    if failure is None:
        return
    text = _text(failure)
    field = _named(text)
    if field is not None:
        rest = text.split(":", 1)[1].strip() if ":" in text else text
        raise ConfigError(f"{field}: {rest}")
    for field, at_default in _SUSPECTS:
        try:
            candidate = at_default(scenario)
        except ValueError:
            continue
        if candidate != scenario and _failure(candidate, params) is None:
            raise ConfigError(f"{field}: the controller cannot be set up with this value ({text})")
    raise ConfigError(f"controller: cannot be set up for this scenario ({text})")


def check_setup(scenario: Scenario, *, params: QuadrotorParams | None = None) -> None:
    """Raise ConfigError (a ValueError) naming the scenario field if the flight cannot be set
    up: ``check_scenario``'s checks, dt longer than the flight, a controller that cannot be
    built (see the module docstring)."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: must be a Scenario, got {type(scenario).__name__}")
    scenario = scenario.resolved()
    check_scenario(scenario, params=params)
    duration = flight_duration(scenario, build_trajectory(scenario))
    what = "duration" if scenario.duration is not None else "the default duration"
    if scenario.dt > duration or not math.isfinite(duration):
        raise ConfigError(f"dt: {scenario.dt:g} s is longer than the flight ({duration:g} s, {what}); give a "
                          "shorter dt or a longer duration")
    _check_controller(scenario, params)

"""What a flight was asked to do, as plain data: the part of its scenario a verdict reads.

The caller that knows the scenario builds the record, e.g.
``flight_task(scenario.to_dict())``; :func:`flight_task` also reads the ``scenario``
dict of a result file. Nothing here imports the simulation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["FlightTask", "flight_task"]

# Terminal ingredients (ControllerSpec.terminal) that include a terminal set.
_WITH_TERMINAL_SET = ("set", "cost+set")


@dataclass(frozen=True)
class FlightTask:
    """What a flight was asked to do. The defaults are the default Scenario's.

    Attributes:
        follows_path: the reference is a path (else a fixed target).
        disturbance_model: the observer's disturbance model: "output" (an offset on
            the measured output, m), "input" (a force, N) or "none".
        departures: what makes the flight differ from the nominal one, in words
            (e.g. "wind", "measurement noise"); empty for a nominal flight.
        terminal_set: the MPC has a terminal set.
    """

    follows_path: bool = False
    disturbance_model: str = "output"
    departures: tuple[str, ...] = ()
    terminal_set: bool = True

    @property
    def nominal(self) -> bool:
        """No offset, wind, noise, plant error or injected solver fault."""
        return not self.departures


def flight_task(scenario: Mapping | None) -> FlightTask:
    """The task of a scenario given in its dict form (``Scenario.to_dict()``, or the
    ``scenario`` of a result file; missing entries take the default Scenario's values).

    Also accepts None (the default Scenario's task) or an object with a ``to_dict()``
    method, so that a SimulationResult's ``scenario`` can be passed as it is.
    """
    if scenario is None:
        return FlightTask()
    if not isinstance(scenario, Mapping):
        scenario = scenario.to_dict()
    controller = scenario.get("controller") or {}
    disturbance = scenario.get("disturbance") or {}
    return FlightTask(
        follows_path=scenario.get("path") is not None,
        disturbance_model=str(disturbance.get("model", FlightTask.disturbance_model)),
        departures=_departures(scenario, controller, disturbance),
        terminal_set=controller.get("terminal", "cost+set") in _WITH_TERMINAL_SET,
    )


def _departures(scenario: Mapping, controller: Mapping, disturbance: Mapping) -> tuple[str, ...]:
    errors = scenario.get("plant_errors") or {}
    found = []
    if any(disturbance.get("output_offset") or ()):
        found.append("a measurement offset")
    if any(disturbance.get("wind_force") or ()):
        found.append("wind")
    if float(scenario.get("noise_std") or 0.0) > 0:
        found.append("measurement noise")
    if float(errors.get("mass_scale", 1.0)) != 1.0 or float(errors.get("inertia_scale", 1.0)) != 1.0:
        found.append("plant errors")
    if controller.get("fault_injection_period"):
        found.append("injected solver faults")
    return tuple(found)

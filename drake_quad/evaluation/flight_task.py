"""What a flight was asked to do, as plain data: the part of its scenario a verdict reads.

The caller that knows the scenario builds the record, e.g.
``flight_task(scenario.to_dict())``; :func:`flight_task` also reads the ``scenario``
dict of a result file. Nothing here imports the simulation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["HOVER_TARGET_MODES", "FlightTask", "flight_task", "force_with_output_model", "output_model_hint"]

# Terminal ingredients (ControllerSpec.terminal) that include a terminal set.
_WITH_TERMINAL_SET = ("set", "cost+set")

HOVER_TARGET_MODES = ("target", "preview")
"""Tracking modes (ControllerSpec.tracking) that give the controller hover targets (rest
points) from the reference, the paper's way: such a flight follows the path's shape and
lags the reference in time by design. "feedforward" gives it the reference's full state
and input: such a flight is asked to be where the reference is, when it is there."""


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
        tracking: how the reference reaches the controller (ControllerSpec.tracking):
            "target", "preview" (hover targets) or "feedforward".
        unmodelled_forces: the constant forces on the vehicle that the controller's
            model leaves out, in words (e.g. "wind_force [0.5, -0.3, 0] N"): what the
            output model cannot reject (``output_model_hint``).
    """

    follows_path: bool = False
    disturbance_model: str = "output"
    departures: tuple[str, ...] = ()
    terminal_set: bool = True
    tracking: str = "target"
    unmodelled_forces: tuple[str, ...] = ()

    @property
    def nominal(self) -> bool:
        """No offset, wind, noise, plant error or injected solver fault."""
        return not self.departures

    @property
    def tracks_in_time(self) -> bool:
        """A path flight given the reference's full state (``tracking: feedforward``):
        it is asked to be where the reference is when it is there. Hover targets
        (``HOVER_TARGET_MODES``) lag it by design."""
        return self.follows_path and self.tracking not in HOVER_TARGET_MODES


def flight_task(scenario: Mapping | None) -> FlightTask:
    """The task of a scenario given in its dict form (``Scenario.to_dict()``, or the
    ``scenario`` of a result file; missing entries take the default Scenario's values).

    Also accepts None (the default Scenario's task) or an object with a ``to_dict()``
    method, so that a SimulationResult's ``scenario`` can be passed as it is.
    """
    if scenario is None:
        return FlightTask()
    if not isinstance(scenario, Mapping):
        resolved = getattr(scenario, "resolved", None)  # a Scenario: what its unset fields became
        scenario = (resolved() if resolved is not None else scenario).to_dict()
    controller = scenario.get("controller") or {}
    mpc = controller.get("mpc") or {}
    disturbance = scenario.get("disturbance") or {}
    return FlightTask(
        follows_path=scenario.get("path") is not None,
        disturbance_model=str(disturbance.get("model") or FlightTask.disturbance_model),
        departures=_departures(scenario, mpc, disturbance),
        terminal_set=mpc.get("terminal", "cost+set") in _WITH_TERMINAL_SET,
        tracking=str(controller.get("tracking") or FlightTask.tracking),
        unmodelled_forces=_unmodelled_forces(scenario, disturbance),
    )


def _vector_text(values) -> str:
    return "[" + ", ".join(f"{float(x):.3g}" for x in values) + "]"


def _unmodelled_forces(scenario: Mapping, disturbance: Mapping) -> tuple[str, ...]:
    """The constant forces the controller's model leaves out: a wind, and a mass error
    (at hover a weight the nominal thrust does not hold)."""
    found = []
    wind = disturbance.get("wind_force") or ()
    if any(float(x) != 0.0 for x in wind):
        found.append(f"wind_force {_vector_text(wind)} N")
    mass = float((scenario.get("plant_errors") or {}).get("mass_scale", 1.0))
    if mass != 1.0:
        found.append(f"plant_errors.mass_scale {mass:g}")
    return tuple(found)


def force_with_output_model(scenario: Mapping | FlightTask | None) -> bool:
    """True when the flight meets a force (wind, a mass error) with the output
    disturbance model, which cannot reject it (``output_model_hint``). Accepts what
    ``flight_task`` accepts, or a FlightTask."""
    task = scenario if isinstance(scenario, FlightTask) else flight_task(scenario)
    return task.disturbance_model == "output" and bool(task.unmodelled_forces)


def output_model_hint(scenario: Mapping | FlightTask | None) -> str | None:
    """One line for the user when ``force_with_output_model`` holds, else None:

    "disturbance.model: the output model cannot reject wind_force [0.5, -0.3, 0] N (the
    state is measured, so its estimate stays 0 and a steady offset remains); the force
    model (disturbance.model: input, --disturbance-model input) rejects it"
    """
    task = scenario if isinstance(scenario, FlightTask) else flight_task(scenario)
    if not force_with_output_model(task):
        return None
    forces = " and ".join(task.unmodelled_forces)
    return (f"disturbance.model: the output model cannot reject {forces} (the state is measured, so its "
            "estimate stays 0 and a steady offset remains); the force model (disturbance.model: input, "
            "--disturbance-model input) rejects it")


def _departures(scenario: Mapping, mpc: Mapping, disturbance: Mapping) -> tuple[str, ...]:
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
    # The vehicle's unmodelled dynamics (issue 19), read where the scenario has them.
    if any(float(x) != 0.0 for x in errors.get("rotor_drag") or ()):
        found.append("rotor drag")
    if float(errors.get("motor_time_constant") or 0.0) > 0:
        found.append("motor lag")
    if float(errors.get("input_delay") or 0.0) > 0:
        found.append("input delay")
    if any(float(x) != 0.0 for x in scenario.get("state_noise_std") or ()):
        found.append("state noise")
    if mpc.get("fault_injection_period"):
        found.append("injected solver faults")
    return tuple(found)

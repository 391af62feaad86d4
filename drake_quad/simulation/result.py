"""SimulationResult: the logs of one closed-loop flight, with the Scenario it flew.

    result = dq.simulate(scenario)
    result.save("out/run")                      # out/run.npz + out/run.json
    back = SimulationResult.load("out/run")     # back.scenario is a Scenario again

The arrays, the file format and its checks are drake_quad.io.result_files' FlightLog
(which knows arrays and dicts only); this class adds the one thing a file cannot
know: that its scenario dict is a ``Scenario``.
"""

from __future__ import annotations

from drake_quad.io.result_files import FlightLog
from drake_quad.simulation.scenario import Scenario

__all__ = ["SimulationResult"]


class SimulationResult(FlightLog):
    """A FlightLog (arrays per control tick, metrics; see drake_quad.io.result_files.FlightLog)
    whose ``scenario`` is the ``Scenario`` that was flown, or None. A plain dict given as
    the scenario (or read from a file) is converted with ``Scenario.from_dict``;
    ``scenario_dict`` gives the dict."""

    def __post_init__(self):
        if isinstance(self.scenario, dict):
            self.scenario = Scenario.from_dict(self.scenario)
        elif self.scenario is not None and not isinstance(self.scenario, Scenario):
            raise ValueError(f"scenario: must be a Scenario, a dict or None, got {type(self.scenario).__name__}")
        super().__post_init__()

    @staticmethod
    def scenario_from_dict(data: dict) -> Scenario:
        return Scenario.from_dict(data)

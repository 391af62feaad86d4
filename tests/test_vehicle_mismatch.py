"""Issue 19, item 3 beyond each system's own tests: the vehicle's mismatches (plant_errors.rotor_drag,
motor_time_constant, input_delay, state_noise_std) as campaign ``vary`` fields, flown, and the
systems they put into the loop, in the built diagram and in the committed block diagrams."""

import csv
from pathlib import Path

import pytest

from drake_quad.campaign.executors import SerialExecutor
from drake_quad.campaign.run import run_campaign
from drake_quad.campaign.spec import CampaignSpec
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.simulation.block_diagrams import STANDARD_LOOPS
from drake_quad.simulation.closed_loop import build_closed_loop
from drake_quad.simulation.scenario import PlantErrors, Scenario

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
VEHICLE_SYSTEMS = {"RotorDrag": "rotor_drag", "MotorLag": "motor_lag", "InputDelay": "input_delay",
                   "StateSensor": "state_sensor"}

SPEC = """
base:
  duration: 1.0
  target: [0.2, 0.0, 0.2]
  controller: {mpc: {horizon: 5, terminal: cost}}
count: 4
seed: 3
vary:
  plant_errors.rotor_drag: {uniform: [[0.0, 0.0, 0.0], [0.5, 0.5, 0.2]]}
  plant_errors.motor_time_constant: {choice: [0.01, 0.03]}
  plant_errors.input_delay: {grid: [0.0, 0.02]}
  plant_errors.mass_scale: {uniform: [0.9, 1.3]}
  state_noise_std: {choice: [[0.0, 0.0, 0.0, 0.0], [0.005, 0.02, 0.005, 0.01]]}
"""


def test_a_campaign_varies_every_mismatch_and_flies_them(tmp_path):
    spec = CampaignSpec.loads(SPEC)
    flights = spec.flights()
    errors = [f.scenario.plant_errors for f in flights]
    assert [e.input_delay for e in errors] == [0.0, 0.02, 0.0, 0.02]
    assert {e.motor_time_constant for e in errors} <= {0.01, 0.03}
    for e in errors:
        assert all(0.0 <= d <= hi for d, hi in zip(e.rotor_drag, (0.5, 0.5, 0.2))) and 0.9 <= e.mass_scale <= 1.3
        assert any(e.rotor_drag)
    assert len({e.rotor_drag for e in errors}) == 4  # drawn per flight
    assert spec.flights() == flights  # seeded: the same draws again
    out = tmp_path / "campaign"
    run_campaign(spec, out, executor=SerialExecutor(), figures=False)
    with open(out / "flights.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and all(r["error"] == "" for r in rows), rows
    assert {"plant_errors.rotor_drag[0]", "plant_errors.input_delay"} <= set(rows[0])
    assert all(r["verdict"] in ("ok", "degraded") for r in rows)


@pytest.mark.parametrize("vary,needle", [
    ("plant_errors.input_delay: {choice: [-0.01]}", "plant_errors.input_delay"),
    ("plant_errors.motor_time_constant: {uniform: [-0.1, 0.0]}", "plant_errors.motor_time_constant"),
    ("plant_errors.rotor_drag: {choice: [[0.1, 0.1]]}", "plant_errors.rotor_drag"),
    ("state_noise_std: {choice: [[0.1, 0.1, 0.1]]}", "state_noise_std"),
])
def test_a_bad_mismatch_in_vary_names_the_field_before_any_flight(vary, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        CampaignSpec.loads(f"count: 2\nvary:\n  {vary}\n").flights()


def test_each_mismatch_puts_its_system_into_the_loop_and_none_is_there_by_default():
    def systems(scenario):
        loop = build_closed_loop(scenario, loggers=False)
        return {type(s).__name__.split("_")[0] for s in loop.diagram.GetSystems()}

    plain = systems(Scenario(duration=1.0))
    assert not plain & set(VEHICLE_SYSTEMS)
    full = systems(Scenario(duration=1.0, state_noise_std=(0.005, 0.02, 0.005, 0.01),
                            plant_errors=PlantErrors(rotor_drag=(0.4, 0.4, 0.1), motor_time_constant=0.03,
                                                     input_delay=0.05)))
    assert set(VEHICLE_SYSTEMS) <= full


def test_the_committed_block_diagrams_show_the_vehicle_systems():
    (name,) = [n for n, s in STANDARD_LOOPS.items() if any(s.plant_errors.rotor_drag)]
    dot = (DIAGRAMS / f"{name}.dot").read_text()
    for cls, system in VEHICLE_SYSTEMS.items():
        assert cls in dot and f"name={system}\n" in dot, cls
    assert "drag_force" in dot and "external_force" in dot

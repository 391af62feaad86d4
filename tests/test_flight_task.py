"""What a flight was asked to do, as the verdict reads it (evaluation/flight_task.py)."""

import dataclasses
import types

import numpy as np
import pytest

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation import verdict as vd
from drake_quad.evaluation.flight_task import FlightTask, flight_task
from drake_quad.evaluation.lyapunov import lyapunov_check
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, PlantErrors, Scenario


def test_the_default_task_is_the_default_scenarios():
    assert flight_task(None) == FlightTask() == flight_task({})
    assert flight_task(Scenario().to_dict()) == FlightTask()
    assert FlightTask().nominal


@pytest.mark.parametrize("scenario, departure", [
    (Scenario(disturbance=DisturbanceSpec(output_offset=(0.0, 0.5, 0.0))), "a measurement offset"),
    (Scenario(disturbance=DisturbanceSpec(wind_force=(0.2, 0.0, 0.0), model="input")), "wind"),
    (Scenario(noise_std=0.01), "measurement noise"),
    (Scenario(plant_errors=PlantErrors(mass_scale=1.2)), "plant errors"),
    (Scenario(plant_errors=PlantErrors(inertia_scale=0.8)), "plant errors"),
    (Scenario(controller=ControllerSpec(mpc=MpcConfig(fault_injection_period=7))), "injected solver faults"),
])
def test_each_departure_from_the_nominal_flight_is_named(scenario, departure):
    task = flight_task(scenario.resolved().to_dict())  # a result file holds the resolved scenario
    assert task.departures == (departure,) and not task.nominal
    assert flight_task(scenario) == task  # a Scenario itself is read through its dict


def test_the_task_reads_the_path_the_disturbance_model_and_the_terminal_set():
    path = flight_task(Scenario(path=PathSpec(shape="zigzag")).to_dict())
    assert path.follows_path and not FlightTask().follows_path
    assert flight_task(Scenario(disturbance=DisturbanceSpec(model="input")).to_dict()).disturbance_model == "input"
    for terminal, has_set in (("cost", False), ("none", False), ("set", True), ("cost+set", True)):
        sc = Scenario(controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal=terminal)))
        assert flight_task(sc.to_dict()).terminal_set is has_set


@pytest.fixture(scope="module")
def offset_flight():
    """A flight whose scenario changes the verdict: the offset moves the goal to y_ref − d."""
    return simulate(Scenario(preset="paper", duration=6.0, disturbance=DisturbanceSpec(output_offset=(0.0, 0.5, 0.0)),
                             controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))


def test_judge_gives_one_verdict_for_a_scenario_its_dict_and_the_task_built_by_the_caller(offset_flight):
    task = flight_task(offset_flight.scenario.to_dict())
    as_given = vd.judge(offset_flight)
    # A plain record with the scenario as a dict (as a result file holds it).
    fields = {f.name: getattr(offset_flight, f.name) for f in dataclasses.fields(offset_flight)}
    from_dict = vd.judge(types.SimpleNamespace(**{**fields, "scenario": offset_flight.scenario.to_dict()}))
    explicit = vd.judge(offset_flight, task=task)
    assert as_given == from_dict == explicit
    assert as_given.verdict == "ok", as_given.reasons
    # The same arrays judged as a flight without the offset: the goal is y_ref, 0.5 m away.
    unaware = vd.judge(offset_flight, task=FlightTask(disturbance_model="none", terminal_set=False))
    assert unaware.verdict != "ok" and unaware != as_given


def test_the_lyapunov_check_is_skipped_off_the_nominal_flight_saying_why(offset_flight):
    check, why = lyapunov_check(offset_flight, flight_task(offset_flight.scenario))
    assert check is None and why == "not a nominal flight (a measurement offset)"
    check, why = lyapunov_check(offset_flight, FlightTask(follows_path=True))
    assert check is None and why == "the target moves (a path)"
    nominal = simulate(Scenario(preset="paper", duration=4.0,  # the output observer: the target settles
                                controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))
    check, why = lyapunov_check(nominal, flight_task(nominal.scenario))
    assert why == "" and check["checked"] > 0 and np.isfinite(check["min_decrease_ratio"])
    assert check == nominal.metrics["lyapunov"]

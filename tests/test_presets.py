"""simulation/presets.py: what a scenario's unset fields become (issue 19, item 1): the defaults
that fly best per task, ``preset: paper``, and a given field always winning."""

import numpy as np
import pytest

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.estimation.observer_design import EstimatorSpec
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.simulation import presets
from drake_quad.simulation.scenario import Scenario


def _at(scenario, dotted):
    obj = scenario
    for name in dotted.split("."):
        obj = getattr(obj, name)
    return _plain(obj) if isinstance(obj, MpcConfig) else obj


def _plain(config: MpcConfig):
    """An MpcConfig as comparable data (its weights are arrays, which == compares elementwise)."""
    return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(config).items()}


# What each task resolves to without a preset, and under preset paper (the issue's lists).
PATH_DEFAULTS = {"path.profile": "min_snap", "controller.tracking": "feedforward",
                 "controller.model": "along_reference", "discretization": "zoh", "disturbance.model": "input",
                 "disturbance.thrust_offset": True, "observer_gain": None, "estimator": EstimatorSpec(),
                 "controller.mpc": _plain(MpcConfig(terminal="cost"))}
TARGET_DEFAULTS = {"controller.tracking": "target", "controller.model": "hover", "discretization": "zoh",
                   "disturbance.model": "input", "disturbance.thrust_offset": False, "observer_gain": None,
                   "estimator": EstimatorSpec(), "controller.mpc": _plain(MpcConfig(terminal="cost"))}
PAPER = {"controller.tracking": "target", "controller.model": "hover", "discretization": "euler",
         "disturbance.model": "output", "disturbance.thrust_offset": False, "observer_gain": 0.1,
         "estimator": None, "controller.mpc": _plain(MpcConfig())}


def test_a_path_with_nothing_else_gets_the_tracking_defaults():
    r = Scenario(path=dq.PathSpec(shape="figure_eight")).resolved()
    for dotted, value in PATH_DEFAULTS.items():
        assert _at(r, dotted) == value, dotted
    assert presets.unset_fields(r) == [] and r.resolved() is r


def test_a_fixed_target_gets_the_target_defaults():
    r = Scenario(target=(1.0, 0.0, 1.0)).resolved()
    for dotted, value in TARGET_DEFAULTS.items():
        assert _at(r, dotted) == value, dotted
    assert Scenario().resolved() == Scenario(target=(1.0, 1.0, 1.0)).resolved().replace(target=None)


@pytest.mark.parametrize("task", [{}, {"path": dq.PathSpec(shape="helix")}])
def test_preset_paper_is_the_papers_configuration(task):
    r = Scenario(preset="paper", **task).resolved()
    for dotted, value in PAPER.items():
        assert _at(r, dotted) == value, dotted
    assert r.controller.mpc.has_terminal_set and r.controller.mpc.horizon == 20 and r.controller.mpc.beta == 1.0
    if task:
        assert r.path.profile == "bang_bang"
    assert r.preset == "paper"


@pytest.mark.parametrize("given,dotted,value", [
    ({"discretization": "zoh"}, "discretization", "zoh"),
    ({"observer_gain": 0.3}, "observer_gain", 0.3),
    ({"disturbance": dq.DisturbanceSpec(model="input")}, "disturbance.model", "input"),
    ({"controller": dq.ControllerSpec(tracking="preview")}, "controller.tracking", "preview"),
    ({"controller": dq.ControllerSpec(mpc=MpcConfig(horizon=7, terminal="cost"))}, "controller.mpc.horizon", 7),
])
def test_a_field_given_explicitly_overrides_the_preset_and_the_rest_stays_the_papers(given, dotted, value):
    r = Scenario(preset="paper", **given).resolved()
    assert _at(r, dotted) == value
    for other, paper_value in PAPER.items():
        if not dotted.startswith(other) and other not in ("observer_gain", "estimator", "controller.mpc"):
            assert _at(r, other) == paper_value, other


def test_a_field_given_explicitly_overrides_the_path_defaults():
    path = dq.PathSpec(shape="circle", profile="smooth")
    r = Scenario(path=path, discretization="euler", disturbance=dq.DisturbanceSpec(thrust_offset=False)).resolved()
    assert (r.path.profile, r.discretization, r.disturbance.thrust_offset) == ("smooth", "euler", False)
    assert (r.controller.tracking, r.controller.model, r.disturbance.model) == ("feedforward", "along_reference",
                                                                                 "input")
    # The defaults that would contradict a given field take the choice that goes with it.
    hover_targets = Scenario(path=path, controller=dq.ControllerSpec(tracking="target")).resolved()
    assert hover_targets.controller.model == "hover" and hover_targets.disturbance.thrust_offset is False
    output = Scenario(path=path, disturbance=dq.DisturbanceSpec(model="output")).resolved()
    assert output.observer_gain == 0.1 and output.estimator is None and output.disturbance.thrust_offset is False
    with_set = Scenario(path=path, controller=dq.ControllerSpec(mpc=MpcConfig(terminal="cost+set"))).resolved()
    assert with_set.controller.model == "hover"
    linear = Scenario(path=path, plant="linear").resolved()
    assert linear.controller.model == "hover"
    fixed_gain = Scenario(path=path, observer_gain=0.5).resolved()
    assert fixed_gain.estimator is None and fixed_gain.observer_gain == 0.5


def test_yaml_preset_and_keys_left_out_of_mpc():
    paper = Scenario.loads("preset: paper\npath: {shape: helix}\n")
    assert paper == Scenario(preset="paper", path=dq.PathSpec(shape="helix"))
    # Keys left out of a YAML controller.mpc take the task's default MpcConfig: without a preset the
    # terminal cost without the set, under paper the paper's cost and set.
    assert _plain(Scenario.loads("controller: {mpc: {horizon: 8}}\n").controller.mpc) == _plain(
        MpcConfig(horizon=8, terminal="cost"))
    assert _plain(Scenario.loads("preset: paper\ncontroller: {mpc: {horizon: 8}}\n").controller.mpc) == _plain(
        MpcConfig(horizon=8))
    assert Scenario.loads("preset: paper\ndiscretization: zoh\n").resolved().discretization == "zoh"


@pytest.mark.parametrize("preset", ["Paper", "best", "", 3])
def test_an_unknown_preset_names_the_field(preset):
    with pytest.raises(ValueError, match=r"^preset: unknown preset .*known: paper"):
        Scenario(preset=preset)


def test_an_unknown_preset_in_yaml_names_the_file_and_field():
    with pytest.raises(ConfigError, match=r"^<yaml string>: preset: unknown preset 'papr'"):
        Scenario.loads("preset: papr\n")


def test_a_flight_records_the_resolved_scenario_with_its_preset():
    s = Scenario(preset="paper", duration=0.3, controller=dq.ControllerSpec(mpc=MpcConfig(horizon=3)))
    r = dq.simulate(s)
    assert r.scenario == s.resolved() and r.scenario.discretization == "euler"
    assert r.scenario.disturbance.model == "output" and r.scenario.observer_gain == 0.1


def test_the_issues_flights_with_defaults_only_fly_as_the_right_settings_did():
    """Issue 19's table: the figure-eight at 3 m/s (111 cm with the old defaults; 0.05 cm with five
    settings by hand) and the 5 m/s circle under wind + 10 % mass with the model along the
    reference and the force model (33 cm; 1.5 cm with the thrust offset, L = 0.5 and ZOH by hand),
    now with nothing but the path (and the circle's disturbance) given."""
    fig8 = dq.simulate(Scenario(path=dq.PathSpec(shape="figure_eight", v_max=3.0, a_max=4.0)), log_plan=False)
    assert fig8.metrics["tracking_rmse"] < 0.01 and fig8.metrics["verdict"] == "ok"
    circle = dq.simulate(Scenario(path=dq.PathSpec(shape="circle", v_max=5.0, a_max=9.0),
                                  controller=dq.ControllerSpec(model="along_reference", max_tilt=0.8),
                                  disturbance=dq.DisturbanceSpec(wind_force=(0.5, -0.3, 0.0), model="input"),
                                  plant_errors=dq.PlantErrors(mass_scale=1.1)), log_plan=False)
    assert circle.metrics["tracking_rmse"] < 0.015 and circle.metrics["verdict"] == "ok"

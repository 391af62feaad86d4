"""simulation/scenario.py and presets.py: the nested configs (controller.mpc, Drake's
SimulatorConfig), their YAML, and the fields that are "not given" until resolved."""

import copy
import pickle

import numpy as np
import pytest
from pydrake.systems.analysis import SimulatorConfig

import drake_quad as dq
from drake_quad.campaign.spec import CampaignSpec, scenario_fields
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.simulation import presets
from drake_quad.simulation.closed_loop import build_closed_loop, make_simulator, simulate_loop
from drake_quad.simulation.scenario import DEFAULT_SIMULATOR_CONFIG, INTEGRATION_SCHEMES, Scenario


def test_the_default_simulator_config_is_the_documented_one():
    config = Scenario().simulator_config
    for key, value in DEFAULT_SIMULATOR_CONFIG.items():
        assert getattr(config, key) == value, key
    assert dq.default_simulator_config() is not dq.default_simulator_config()  # a new one each time


def _flown_integrator(config):
    loop = build_closed_loop(Scenario(duration=0.5, simulator_config=config), log_plan=False)
    simulator = make_simulator(loop)
    simulate_loop(loop, simulator=simulator)
    return simulator.get_integrator()


def test_the_simulator_config_is_applied_to_the_simulator():
    rk5 = _flown_integrator(SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-9, max_step_size=0.05))
    assert rk5.get_target_accuracy() == 1e-9 and rk5.get_maximum_step_size() == 0.05
    assert not rk5.get_fixed_step_mode() and rk5.get_largest_step_size_taken() <= 0.05 + 1e-12
    # Dormand–Prince takes 6 derivative evaluations per step (7, the first shared): RK2 takes 2.
    assert rk5.get_num_derivative_evaluations() >= 6 * rk5.get_num_steps_taken()
    rk2 = _flown_integrator(SimulatorConfig(integration_scheme="runge_kutta2", max_step_size=0.01,
                                            use_error_control=False))
    assert rk2.get_fixed_step_mode() and rk2.get_maximum_step_size() == 0.01
    assert rk2.get_num_derivative_evaluations() <= 2 * rk2.get_num_steps_taken() + 2
    assert rk2.get_num_steps_taken() >= 50  # 0.5 s in steps of 0.01 s


def test_yaml_keys_left_out_keep_the_projects_default_not_drakes():
    s = Scenario.loads("simulator_config: {accuracy: 1.0e-9}\n")
    assert s.simulator_config.accuracy == 1e-9
    assert s.simulator_config.integration_scheme == DEFAULT_SIMULATOR_CONFIG["integration_scheme"]
    s = Scenario.loads("simulator_config: {integration_scheme: runge_kutta2, use_error_control: false}\n")
    assert (s.simulator_config.integration_scheme, s.simulator_config.use_error_control) == ("runge_kutta2", False)
    assert s.simulator_config.accuracy == DEFAULT_SIMULATOR_CONFIG["accuracy"]


@pytest.mark.parametrize("text,needle", [
    ("simulator_config: {acuracy: 1e-6}", "unknown key 'simulator_config.acuracy' (did you mean "
                                          "'simulator_config.accuracy'?)"),
    ("simulator_config: {accuracy: fine}", "simulator_config.accuracy: expected a number, got 'fine'"),
    ("simulator_config: {accuracy: -1.0}", "simulator_config.accuracy: must be > 0"),
    ("simulator_config: {accuracy: .nan}", "simulator_config.accuracy: must be finite"),
    ("simulator_config: {max_step_size: 0}", "simulator_config.max_step_size: must be > 0"),
    ("simulator_config: {integration_scheme: runge_kutta4}", "simulator_config.integration_scheme: must be one of"),
    ("simulator_config: {integration_scheme: cenic}", "simulator_config.integration_scheme: must be one of"),
    ("simulator_config: {start_time: 1.0}", "simulator_config.start_time: must be 0"),
    ("simulator_config: {use_error_control: yes}", "simulator_config.use_error_control: expected true or false"),
    ("simulator_config: {target_realtime_rate: -1.0}", "simulator_config.target_realtime_rate: must be >= 0"),
    ("simulator_config: 5", "simulator_config must be a mapping"),
    ("simulator_config: {accuracy: 1e-6}\nsimulator_config: {accuracy: 1e-7}", "duplicate key 'simulator_config'"),
])
def test_a_bad_simulator_config_names_the_key_and_the_file(tmp_path, text, needle):
    f = tmp_path / "s.yaml"
    f.write_text(text + "\n")
    with pytest.raises(ConfigError) as info:
        Scenario.load(f)
    assert str(info.value).startswith(f"{f}: ") and needle in str(info.value), str(info.value)


def test_every_scheme_offered_flies():
    assert "runge_kutta5" in INTEGRATION_SCHEMES and "cenic" not in INTEGRATION_SCHEMES
    for scheme in INTEGRATION_SCHEMES:
        config = SimulatorConfig(integration_scheme=scheme, accuracy=1e-4, max_step_size=0.02)
        r = dq.simulate(Scenario(duration=0.3, simulator_config=config,
                                 controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost"))))
        assert r.num_ticks == 4 and np.all(np.isfinite(r.state)), scheme


def test_the_scenario_keeps_its_own_simulator_config():
    config = SimulatorConfig(accuracy=1e-7)
    s = Scenario(simulator_config=config)
    config.accuracy = 1e-3  # the caller's object changes; the scenario's does not
    assert s.simulator_config.accuracy == 1e-7


def test_scenarios_compare_hash_copy_and_pickle_by_value():
    config = SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-9)
    a = Scenario(simulator_config=config, controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=7, Q=[1.0] * 12)))
    b = Scenario(simulator_config=SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-9),
                 controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=7, Q=1.0)))
    assert a == b and hash(a) == hash(b) and a != Scenario()
    assert a != b.replace(simulator_config=SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-8))
    for c in (pickle.loads(pickle.dumps(a)), copy.deepcopy(a), Scenario.from_dict(a.to_dict())):
        assert c == a and c.simulator_config.accuracy == 1e-9


def test_the_controller_nests_mpc_config_and_sets_its_per_stage_fields():
    spec = Scenario(controller=dq.ControllerSpec(tracking="feedforward", model="along_reference",
                                                 mpc=dq.MpcConfig(horizon=8, terminal="cost"))).controller
    config = spec.mpc_config()
    assert config.preview and config.prediction_model == "along_reference" and config.horizon == 8
    assert not spec.mpc.preview and spec.mpc.prediction_model == "hover"  # the user's own config is kept
    with pytest.raises(ValueError, match="^mpc.preview: set by tracking"):
        dq.ControllerSpec(mpc=dq.MpcConfig(preview=True))
    with pytest.raises(ValueError, match="not resolved; use Scenario.resolved()"):
        dq.ControllerSpec().mpc_config()


def test_unset_fields_stay_unset_until_resolved():
    s = Scenario(path=dq.PathSpec(shape="helix"))
    designed = [f for f in presets.RESOLVED_FIELDS if f != "observer_gain"]  # the force model's designed gain
    assert presets.unset_fields(s) == designed
    assert s.discretization is None and s.controller.tracking is None and s.path.profile is None
    r = s.resolved()
    assert presets.unset_fields(r) == [] and r.resolved() is r
    for dotted, value in presets.defaults(s).items():
        obj = r
        for name in dotted.split("."):
            obj = getattr(obj, name)
        assert obj.terminal == value.terminal if dotted == "controller.mpc" else obj == value, dotted
    # A field given explicitly, even with the default's value, is never replaced; replace() keeps the rest unset.
    given = s.replace(discretization="euler")
    assert presets.unset_fields(given) == [f for f in designed if f != "discretization"]
    assert Scenario.loads("discretization: euler\n").discretization == "euler"
    assert Scenario.loads("observer_gain: null\n").observer_gain is None
    # A target has no path: path.profile is not a field to resolve there.
    assert "path.profile" not in presets.unset_fields(Scenario())


def test_a_flight_flies_and_records_the_resolved_scenario():
    s = Scenario(duration=0.3, controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost")))
    r = dq.simulate(s)
    assert r.scenario == s.resolved() and r.scenario.disturbance.model == "input"  # a target's default
    assert build_closed_loop(s, loggers=False).scenario == s.resolved()


def test_a_default_chosen_by_the_resolution_reaches_the_flight(monkeypatch):
    # What a preset does (issue 19): change what an unset field becomes, never what is given.
    monkeypatch.setitem(presets.TARGET_DEFAULTS, "disturbance.model", "none")
    s = Scenario(duration=0.3, controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost")))
    assert s.resolved().disturbance.model == "none" and s.resolved().estimator is None
    assert build_closed_loop(s, loggers=False).observer is None  # model "none": no observer
    assert Scenario(observer_gain=0.2).resolved().observer_gain == 0.2


def test_a_combination_refused_once_resolved_names_the_dotted_field():
    with pytest.raises(ValueError, match=r"^controller\.model: 'along_reference' needs kind 'mpc' and tracking"):
        Scenario(controller=dq.ControllerSpec(model="along_reference", mpc=dq.MpcConfig(terminal="cost")))
    with pytest.raises(ConfigError, match=r"^<yaml string>: controller\.model: 'along_reference' needs"):
        Scenario.loads("controller: {model: along_reference, mpc: {terminal: cost}}\n")


def test_a_campaign_varies_the_nested_fields():
    assert scenario_fields()["controller.mpc.horizon"] == "integer"
    assert scenario_fields()["simulator_config.accuracy"] == "real"
    spec = CampaignSpec.loads("count: 4\nbase: {duration: 1.0, simulator_config: {integration_scheme: runge_kutta5}}\n"
                              "vary:\n  simulator_config.accuracy: {choice: [1.0e-6, 1.0e-8]}\n"
                              "  controller.mpc.horizon: {grid: [3, 5]}\n")
    flights = spec.flights()
    assert {f.scenario.simulator_config.accuracy for f in flights} == {1e-6, 1e-8}
    assert {f.scenario.simulator_config.integration_scheme for f in flights} == {"runge_kutta5"}
    assert [f.scenario.controller.mpc.horizon for f in flights] == [3, 5, 3, 5]
    with pytest.raises(ConfigError, match=r"simulator_config\.accuracy: choice value #1 \(-1\.0\) is not a valid"):
        CampaignSpec.loads("count: 2\nvary:\n  simulator_config.accuracy: {choice: [-1.0]}\n")

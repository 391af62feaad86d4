"""Campaign files: parsing, deterministic draws, grids, and every kind of bad input."""

import dataclasses
import textwrap

import numpy as np
import pytest

from drake_quad.campaign.spec import MAX_FLIGHTS, CampaignSpec, Vary, apply_values, scenario_fields
from drake_quad.io.typed_yaml import ConfigError
from drake_quad.simulation.scenario import Scenario

ISSUE_EXAMPLE = """
base:
  target: [1.0, 1.0, 1.0]
  duration: 15.0
  controller: {mpc: {horizon: 10, terminal: cost, beta: 4.0}}
  disturbance: {model: input}
count: 200
seed: 7
vary:
  plant_errors.mass_scale: {uniform: [0.8, 1.2]}
  disturbance.wind_force: {normal: {mean: [0.0, 0.0, 0.0], std: [0.3, 0.3, 0.0]}}
  initial_position: {uniform: [[-1.0, -1.0, 0.0], [1.0, 1.0, 1.0]]}
  controller.mpc.horizon: {choice: [5, 10, 20]}
"""


def _write(tmp_path, text, name="campaign.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _spec(vary: str = "", *, count: int = 20, seed: int = 1, base: str = "{duration: 2.0}") -> CampaignSpec:
    return CampaignSpec.loads(f"base: {base}\ncount: {count}\nseed: {seed}\nvary:\n{textwrap.indent(vary, '  ')}"
                              if vary else f"base: {base}\ncount: {count}\nseed: {seed}\n")


def test_the_issue_example_loads_and_every_flight_is_a_valid_scenario(tmp_path):
    spec = CampaignSpec.load(_write(tmp_path, ISSUE_EXAMPLE))
    assert spec.count == 200 and spec.seed == 7 and spec.grid_size == 1
    assert spec.base.controller.mpc.horizon == 10 and spec.base.disturbance.model == "input"
    flights = spec.flights()
    assert [f.index for f in flights] == list(range(200))
    mass = np.array([f.scenario.plant_errors.mass_scale for f in flights])
    assert mass.min() >= 0.8 and mass.max() <= 1.2 and mass.std() > 0.08  # uniform on [0.8, 1.2]: σ = 0.115
    start = np.array([f.scenario.initial_position for f in flights])
    assert np.all(start >= [-1, -1, 0]) and np.all(start <= [1, 1, 1])
    wind = np.array([f.scenario.disturbance.wind_force for f in flights])
    np.testing.assert_array_equal(wind[:, 2], 0.0)  # std 0: exactly the mean
    assert 0.22 < wind[:, 0].std() < 0.38  # σ = 0.3 from 200 draws (±25 % covers > 99.9 %)
    assert {f.scenario.controller.mpc.horizon for f in flights} == {5, 10, 20}
    # Everything that is not varied is the base's.
    assert {f.scenario.duration for f in flights} == {15.0}
    assert {f.scenario.controller.mpc.beta for f in flights} == {4.0}
    # The varied values are those of the Scenario.
    f = flights[17]
    assert f.values["plant_errors.mass_scale"] == f.scenario.plant_errors.mass_scale
    assert f.values["initial_position"] == f.scenario.initial_position


def test_draws_depend_only_on_seed_index_and_field():
    vary = "plant_errors.mass_scale: {uniform: [0.8, 1.2]}\ncontroller.mpc.horizon: {choice: [5, 10, 20]}\n"
    a = _spec(vary, count=50)
    # Another count, another field added before them: flight i's draws are unchanged.
    b = _spec("noise_std: {uniform: [0.0, 0.1]}\n" + vary, count=7)
    for i in range(7):
        for key in ("plant_errors.mass_scale", "controller.mpc.horizon"):
            assert a.values(i)[key] == b.values(i)[key]
    assert a.values(3) == a.values(3)  # a pure function
    # Another seed gives other draws; flights differ from each other.
    c = _spec(vary, count=50, seed=2)
    assert a.values(0)["plant_errors.mass_scale"] != c.values(0)["plant_errors.mass_scale"]
    assert len({a.values(i)["plant_errors.mass_scale"] for i in range(50)}) == 50
    # The documented stream: default_rng([seed, index, crc32(field)]).
    import zlib
    rng = np.random.default_rng([1, 4, zlib.crc32(b"plant_errors.mass_scale")])
    assert a.values(4)["plant_errors.mass_scale"] == rng.uniform(0.8, 1.2)


def test_integer_uniform_is_inclusive_and_choice_is_equally_likely():
    spec = _spec("controller.mpc.horizon: {uniform: [3, 5]}\nseed: {choice: [11, 22]}\n", count=600)
    horizons = [spec.values(i)["controller.mpc.horizon"] for i in range(600)]
    assert set(horizons) == {3, 4, 5} and all(isinstance(h, int) for h in horizons)
    seeds = [spec.values(i)["seed"] for i in range(600)]
    assert abs(seeds.count(11) - 300) < 60  # binomial(600, 0.5): σ ≈ 12


def test_grid_is_a_full_factorial_repeated_over_count():
    spec = _spec("disturbance.model: {grid: [output, input]}\n"
                 "plant_errors.mass_scale: {grid: {start: 0.8, stop: 1.2, num: 3}}\n"
                 "noise_std: {uniform: [0.0, 0.01]}\n", count=12)
    assert spec.grid_size == 6
    points = [(spec.values(i)["disturbance.model"], spec.values(i)["plant_errors.mass_scale"]) for i in range(12)]
    expected = [(m, s) for m in ("output", "input") for s in (0.8, 1.0, 1.2)]
    assert [m for m, _ in points[:6]] == [m for m, _ in expected]
    np.testing.assert_allclose([s for _, s in points[:6]], [s for _, s in expected], rtol=0, atol=1e-15)
    assert points[6:] == points[:6]  # i mod G
    assert spec.values(0)["noise_std"] != spec.values(6)["noise_std"]  # random fields still drawn per flight
    # Without count, a grid flies each point once.
    only = CampaignSpec.loads("vary:\n  controller.mpc.horizon: {grid: [5, 10]}\n")
    assert only.count == 2 and [f.scenario.controller.mpc.horizon for f in only.flights()] == [5, 10]


def test_vectors_and_strings_apply_to_nested_fields():
    s = apply_values(Scenario(), {"disturbance.wind_force": (0.1, 0.2, 0.3), "disturbance.model": "input",
                                  "plant_errors.mass_scale": 1.1, "controller.mpc.horizon": 7})
    assert s.disturbance == dataclasses.replace(s.disturbance, wind_force=(0.1, 0.2, 0.3), model="input")
    assert s.plant_errors.mass_scale == 1.1 and s.controller.mpc.horizon == 7
    assert "plant_errors.mass_scale" in scenario_fields() and "controller" not in scenario_fields()


def test_spec_round_trips_through_its_dict_and_fingerprint(tmp_path):
    spec = CampaignSpec.load(_write(tmp_path, ISSUE_EXAMPLE))
    again = CampaignSpec.from_dict(spec.to_dict())
    assert again.fingerprint() == spec.fingerprint()
    assert [again.values(i) for i in range(5)] == [spec.values(i) for i in range(5)]
    assert dataclasses.replace(spec, seed=8).fingerprint() != spec.fingerprint()


def test_relative_path_file_is_relative_to_the_campaign_file(tmp_path):
    folder = tmp_path / "sub"
    folder.mkdir()
    np.save(folder / "square.npy", np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1.0]]))
    spec = CampaignSpec.load(_write(folder, "base: {path: {shape: file, file: square.npy}}\ncount: 1\n"))
    assert spec.base.path.file == str(folder / "square.npy")


# -- bad input: each names the key, field, flight or file ------------------------------------------

@pytest.mark.parametrize("text, message", [
    ("count: 3\nsead: 1\n", "unknown key 'sead' (did you mean 'seed'?)"),
    ("count: 3\nbase: {duraton: 2.0}\n", "unknown key 'base.duraton' (did you mean 'base.duration'?)"),
    ("count: 3\nbase: {controller: {mpc: {horizon: 0}}}\n", "base.controller.mpc.horizon"),
    ("count: 3\nbase: {duration: fast}\n", "base.duration: expected a number"),
    ("count: 3\nvary:\n  plant_errors.mas_scale: {uniform: [0.8, 1.2]}\n",
     "vary: unknown scenario field 'plant_errors.mas_scale' (did you mean 'plant_errors.mass_scale'?)"),
    ("count: 3\nvary:\n  controller: {choice: [1]}\n", "vary.controller: is a group of fields"),
    ("count: 3\nvary:\n  noise_std: {unifrom: [0.0, 0.1]}\n",
     "vary.noise_std: unknown distribution 'unifrom' (did you mean 'uniform'?); known: uniform, normal, choice, grid"),
    ("count: 3\nvary:\n  noise_std: {poisson: 3}\n", "vary.noise_std: unknown distribution 'poisson'"),
    ("count: 3\nvary:\n  noise_std: {uniform: [0.1, 0.0]}\n",
     "vary.noise_std: uniform bounds in the wrong order: low 0.1 > high 0.0"),
    ("count: 3\nvary:\n  initial_position: {uniform: [[0, 0, 1], [1, 1, 0]]}\n",
     "vary.initial_position: uniform bounds in the wrong order"),
    ("count: 3\nvary:\n  noise_std: {uniform: [-0.1, 0.1]}\n",
     "vary.noise_std: uniform low is not a valid value: noise_std: must be >= 0"),
    ("count: 3\nvary:\n  disturbance.model: {choice: [output, wind]}\n",
     "vary.disturbance.model: choice value #2 ('wind') is not a valid value: disturbance.model: must be one of"),
    ("count: 3\nvary:\n  controller.mpc.horizon: {choice: [5, 0]}\n",
     "vary.controller.mpc.horizon: choice value #2 (0) is not a valid value: controller.mpc.horizon"),
    ("count: 3\nvary:\n  plant_errors.mass_scale: {choice: []}\n", "must be a non-empty list of values"),
    ("count: 3\nvary:\n  controller.mpc.horizon: {normal: {mean: 10, std: 2}}\n",
     "vary.controller.mpc.horizon: normal: needs a real-valued field"),
    ("count: 3\nvary:\n  noise_std: {normal: {mean: 0.01, std: -1}}\n", "vary.noise_std: normal: std must be >= 0"),
    ("count: 3\nvary:\n  noise_std: {normal: {mean: 0.01}}\n", "vary.noise_std: normal: must be {mean: m, std: s}"),
    ("count: 3\nvary:\n  disturbance.model: {uniform: [a, b]}\n", "vary.disturbance.model: uniform: needs a numeric"),
    ("count: 3\nvary:\n  controller.mpc.horizon: {uniform: [2.5, 9]}\n",
     "bounds of the integer field must be integers"),
    ("count: 3\nvary:\n  initial_position: {uniform: [0.0, 1.0]}\n",
     "vary.initial_position: uniform low must be a list of numbers"),
    ("count: 3\nvary:\n  initial_position: {uniform: [[0, 0], [1, 1]]}\n",
     "vary.initial_position: uniform low is not a valid value: initial_position: must be 3 numbers"),
    ("count: 3\nvary:\n  noise_std: {uniform: [0.0, 0.1], normal: {mean: 0, std: 1}}\n",
     "vary.noise_std: must be one distribution"),
    ("count: 3\nvary:\n  path.v_max: {uniform: [0.5, 1.0]}\n", "vary.path.v_max: the base scenario has no path"),
    ("count: 3\nvary: [noise_std]\n", "vary: must be a mapping"),
    ("count: 0\n", "count: must be >= 1, got 0"),
    ("count: -5\n", "count: must be >= 1"),
    (f"count: {MAX_FLIGHTS + 1}\n", f"count: at most {MAX_FLIGHTS} flights per campaign"),
    ("count: 100000000000000000000\n", "count: at most"),
    ("count: 2.5\n", "count: must be an integer"),
    ("count: true\n", "count: must be an integer"),
    ("seed: 1\n", "count: required"),
    ("count: 3\nseed: -1\n", "seed: must be >= 0"),
    ("count: 3\nvary:\n  disturbance.model: {grid: [output, input]}\n", "count: must be a multiple of the grid's 2"),
    ("- 1\n- 2\n", "the document must be a mapping"),
    ("count: [1\n", "not valid YAML"),
])
def test_bad_campaign_files_name_the_file_and_the_key(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        CampaignSpec.load(path)
    assert str(e.value).startswith(f"{path}: "), str(e.value)
    assert message in str(e.value), str(e.value)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml: no such file"):
        CampaignSpec.load(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="is a folder, not a regular file"):
        CampaignSpec.load(tmp_path)


def test_an_invalid_draw_names_the_flight_index_and_the_field():
    # A normal around 0.02 with σ = 0.05 gives negative noise_std for some flights.
    spec = _spec("noise_std: {normal: {mean: 0.02, std: 0.05}}\n", count=40)
    bad = next(i for i in range(40) if spec.values(i)["noise_std"] < 0)
    with pytest.raises(ConfigError) as e:
        spec.flights()
    text = str(e.value)
    assert f"flight {bad}: noise_std: must be >= 0" in text and "drawn: noise_std = -" in text
    with pytest.raises(ConfigError, match=f"flight {bad}: noise_std"):
        spec.scenario(bad)
    # A nested field is named with its dotted path.
    spec = _spec("plant_errors.mass_scale: {normal: {mean: 0.1, std: 0.2}}\n", count=40)
    with pytest.raises(ConfigError, match=r"flight \d+: plant_errors\.mass_scale: must be > 0"):
        spec.flights()


def test_specs_built_in_python_are_checked_too():
    with pytest.raises(ConfigError, match="vary.noise_std: uniform bounds in the wrong order"):
        CampaignSpec(base=Scenario(), count=3, vary=(Vary("noise_std", "uniform", low=0.2, high=0.1),))
    with pytest.raises(ConfigError, match="vary.noise_std: varied twice"):
        v = Vary("noise_std", "uniform", low=0.0, high=0.1)
        CampaignSpec(base=Scenario(), count=3, vary=(v, v))
    with pytest.raises(ConfigError, match="base: must be a Scenario"):
        CampaignSpec(base={"duration": 2.0}, count=3)
    with pytest.raises(ValueError, match=r"index: must be an integer in \[0, 3\)"):
        CampaignSpec(base=Scenario(), count=3).values(3)


# -- validation before any flight (issue 20, items 6 and 7) -------------------------------------------

def test_a_relative_path_file_under_vary_is_relative_to_the_campaign_file_too(tmp_path, monkeypatch):
    """It resolved against the current folder while the same string under base resolved
    against the spec's folder."""
    folder = tmp_path / "specs"
    folder.mkdir()
    for name, z in (("low.csv", 0.5), ("high.csv", 1.5)):
        (folder / name).write_text(f"0,0,0\n1,0,{z}\n2,1,{z}\n")
    path = _write(folder, """
        base: {path: {shape: file, file: low.csv}, duration: 2.0, controller: {mpc: {horizon: 5, terminal: cost}}}
        count: 2
        vary:
          path.file: {grid: [low.csv, high.csv]}
    """)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    spec = CampaignSpec.load(path)
    files = [f.scenario.path.file for f in spec.check_flights()]
    assert files == [str(folder / "low.csv"), str(folder / "high.csv")]
    assert spec.base.path.file == str(folder / "low.csv")


def test_every_path_file_a_spec_can_draw_is_read_before_any_flight(tmp_path, monkeypatch):
    """A base path file that cannot be read (a device behind a .npy name) passed validation and
    every flight raised; one bad file among a choice's values is named with the flight that draws it."""
    from drake_quad.campaign import isolation
    from drake_quad.campaign.run import run_campaign
    from drake_quad.cli import main

    (tmp_path / "good.csv").write_text("0,0,0\n1,0,0.5\n2,1,0.5\n")
    (tmp_path / "broken.csv").write_text("0,0,0\nnot,a,number\n")
    (tmp_path / "zero.npy").symlink_to("/dev/zero")
    monkeypatch.setattr(isolation, "call_isolated", lambda *a, **k: pytest.fail("a flight was flown"))
    base = "base: {path: {shape: file, file: %s}, duration: 2.0, controller: {mpc: {horizon: 5, terminal: cost}}}\n"
    device = _write(tmp_path, base % "zero.npy" + "count: 3\n", name="device.yaml")
    with pytest.raises(ConfigError, match=rf"^{device}: flight 0: path file '{tmp_path / 'zero.npy'}': is a "
                                          r"(character )?device"):
        run_campaign(CampaignSpec.load(device), tmp_path / "out", workers=1)
    drawn = _write(tmp_path, base % "good.csv" + "count: 6\nseed: 3\nvary:\n  path.file: {choice: [good.csv, "
                   "good.csv, broken.csv]}\n", name="drawn.yaml")
    spec = CampaignSpec.load(drawn)
    first_bad = next(f.index for f in spec.flights() if f.scenario.path.file.endswith("broken.csv"))
    with pytest.raises(ConfigError, match=rf"^{drawn}: flight {first_bad}: path file '.*broken.csv'.*\(drawn: "
                                          r"path.file = .*broken.csv\)"):
        run_campaign(spec, tmp_path / "out", workers=1)
    assert main(["campaign", "--spec", str(drawn), "--out", str(tmp_path / "out"), "--workers", "1"]) == 2
    assert not (tmp_path / "out").exists()


def test_set_up_failures_are_named_with_the_flight_before_any_flight(tmp_path, monkeypatch, capsys):
    """A controller that cannot be set up (q_weight 0: Drake's DARE assertion, which killed Dask
    workers) in the base or in one drawn value is a ConfigError naming the flight and the field."""
    from drake_quad.campaign import isolation
    from drake_quad.campaign.run import run_campaign
    from drake_quad.cli import main
    from drake_quad.simulation import preflight

    monkeypatch.setattr(isolation, "call_isolated", lambda *a, **k: pytest.fail("a flight was flown"))
    base = _write(tmp_path, "base: {duration: 2.0, controller: {mpc: {horizon: 5, terminal: cost, Q: 0.0}}}\n"
                            "count: 4\n", name="base.yaml")
    assert main(["campaign", "--spec", str(base), "--out", str(tmp_path / "out"), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"drake-quad campaign: {base}: flight 0: controller.mpc.Q: leaves the "
                          "Riccati equation (DARE)") and "\n" not in err, err
    drawn = _write(tmp_path, "base: {duration: 2.0, controller: {mpc: {horizon: 5, terminal: cost}}}\n"
                             "count: 8\nseed: 0\nvary:\n  controller.mpc.Q: {choice: [0.1, 0.0]}\n"
                             "  plant_errors.mass_scale: {uniform: [0.9, 1.1]}\n", name="drawn.yaml")
    spec = CampaignSpec.load(drawn)
    first_bad = next(f.index for f in spec.flights() if not np.any(f.scenario.controller.mpc.Q))
    built = []
    real = preflight.check_setup
    monkeypatch.setattr(preflight, "check_setup", lambda s, **k: built.append(s) or real(s, **k))
    with pytest.raises(ConfigError, match=rf"^{drawn}: flight {first_bad}: controller.mpc.Q: .*\(drawn: "
                                          r"controller.mpc.Q = 0(\.0)?, plant_errors.mass_scale = "):
        run_campaign(spec, tmp_path / "out", workers=1)
    assert len(built) == 2  # one set-up per distinct controller, not one per flight

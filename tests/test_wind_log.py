"""The true wind force is logged with every flight (issue 14, item 6), and result files
saved before it was logged still load (their wind is NaN: unknown)."""

import json

import numpy as np

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.result_files import SimulationResult
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, Scenario


def test_the_wind_source_output_is_logged_per_tick(tmp_path):
    r = dq.simulate(Scenario(duration=4.0, controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost")),
                             disturbance=DisturbanceSpec(wind_force=(0.5, -0.3, 0.0), wind_step_time=2.0,
                                                         model="input")))
    assert r.wind.shape == (41, 3)
    np.testing.assert_array_equal(r.wind[r.t < 2.0 - 1e-9], 0.0)
    np.testing.assert_array_equal(r.wind[r.t >= 2.0 - 1e-9], np.tile([0.5, -0.3, 0.0], (21, 1)))
    r.save(tmp_path / "run")
    np.testing.assert_array_equal(SimulationResult.load(tmp_path / "run").wind, r.wind)


def test_a_result_file_without_the_wind_array_still_loads(tmp_path):
    """A format-1 file (written before checksums and the wind array) still loads."""
    r = dq.simulate(Scenario(duration=1.0, controller=ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))))
    npz, json_path = r.save(tmp_path / "old")
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files if k != "wind"}
    np.savez_compressed(npz, **arrays)
    meta = json.loads(json_path.read_text())
    meta = {k: v for k, v in meta.items() if "sha256" not in k}
    meta["format_version"] = 1
    json_path.write_text(json.dumps(meta))
    old = SimulationResult.load(tmp_path / "old")
    assert old.wind.shape == (11, 3) and np.all(np.isnan(old.wind))
    np.testing.assert_array_equal(old.state, r.state)

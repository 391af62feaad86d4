"""The true wind force is logged with every flight (issue 14, item 6), and result files
saved before it was logged still load (their wind is NaN: unknown)."""


import numpy as np

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.simulation.result import SimulationResult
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



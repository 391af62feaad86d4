"""The experiments' framework (experiments/common.py): the numbers do not depend on the executor."""

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, Scenario
from drake_quad_experiments.common import SerialExecutor, make_executor, run_many


def _flights():
    return [Scenario(duration=1.5, controller=ControllerSpec(mpc=MpcConfig(horizon=4, terminal="cost")),
                     disturbance=DisturbanceSpec(output_offset=(0, 0.5, 0)), noise_std=0.01, seed=s) for s in (1, 2, 3)]


def test_numbers_do_not_depend_on_the_executor():
    serial = run_many(_flights(), executor=SerialExecutor())
    pool = make_executor(2)
    try:
        parallel = run_many(_flights(), executor=pool)
    finally:
        pool.shutdown()
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.u, b.u)
    assert not np.array_equal(serial[0].y, serial[1].y)  # the seeds differ

"""experiments/compose_by_hand.py: the closed loop composed by hand flies offset-free with either controller."""

import numpy as np

from drake_quad_experiments.compose_by_hand import fly_by_hand


def test_composing_by_hand_swaps_the_controller():
    mpc = fly_by_hand(controller="mpc", duration=12.0, noise_std=0.0)
    lqr = fly_by_hand(controller="lqr", duration=12.0, noise_std=0.0)
    for logs in (mpc, lqr):
        # Offset-free: the true position goes to y_ref − d, d̂ to d.
        np.testing.assert_allclose(logs["state"][-1, :3], [1.0, 0.5, 1.0], atol=0.02)
        np.testing.assert_allclose(logs["d_hat"][-1], [0.0, 0.5, 0.0], atol=0.01)
        assert logs["u"].shape[1] == 4
    assert not np.allclose(mpc["u"], lqr["u"])

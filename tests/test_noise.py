"""The counter-based noise: sample k of a stream is a pure function of (seed, k), one generator per
block of samples, and the same seed gives the same flight logs bit for bit."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.estimation import noise as noise_module
from drake_quad.estimation.noise import BLOCK, CounterGaussian, GaussianNoise, gaussian_sample
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import ControllerSpec, Scenario


def test_a_sample_depends_on_seed_and_index_only_not_on_what_was_drawn_before():
    ks = [0, 1, BLOCK - 1, BLOCK, BLOCK + 1, 5 * BLOCK + 7, 3]
    forward = CounterGaussian(3)
    first = {k: forward.sample(11, k) for k in ks}
    # Another generator, asked in reverse order, interleaved with another stream.
    other = CounterGaussian(3)
    for k in reversed(ks):
        other.sample(12, k)
        np.testing.assert_array_equal(other.sample(11, k), first[k])
        np.testing.assert_array_equal(gaussian_sample(11, k), first[k])
    assert len({tuple(v) for v in first.values()}) == len(ks)  # all different


def test_streams_differ_for_different_and_for_huge_seeds():
    a, b, c = (gaussian_sample(s, 5) for s in (0, 1, 2**80))
    assert not np.allclose(a, b) and not np.allclose(b, c)
    assert not np.allclose(gaussian_sample(2**80, 5), gaussian_sample(2**80 + 1, 5))  # exact, not a double


def test_one_generator_per_block_not_per_sample(monkeypatch):
    made = []
    real = np.random.Philox

    def counting(*args, **kwargs):
        made.append(kwargs.get("counter"))
        return real(*args, **kwargs)

    monkeypatch.setattr(noise_module.np.random, "Philox", counting)
    gen = CounterGaussian(3)
    out = np.empty(3)
    for k in range(3 * BLOCK):
        gen.sample_into(4, k, out)
    assert len(made) == 3


def test_samples_are_unit_gaussian_and_uncorrelated():
    samples = np.vstack([CounterGaussian(3).block(9, b) for b in range(20)])  # 5120 × 3
    np.testing.assert_allclose(samples.mean(axis=0), 0.0, atol=4 / np.sqrt(len(samples)))
    np.testing.assert_allclose(samples.std(axis=0), 1.0, rtol=0.05)
    assert abs(np.corrcoef(samples[:-1, 0], samples[1:, 0])[0, 1]) < 0.05
    assert abs(np.corrcoef(samples[:, 0], samples[:, 1])[0, 1]) < 0.05


def test_the_system_publishes_sample_k_at_tick_k_and_reseeds():
    noise = GaussianNoise(3, period=0.1, seed=4)
    ctx = noise.CreateDefaultContext()
    np.testing.assert_array_equal(noise.get_output_port_v().Eval(ctx), gaussian_sample(4, 0))
    sim = Simulator(noise, ctx)
    sim.AdvanceTo(0.1 * (BLOCK + 2) + 0.05)  # across a block boundary
    np.testing.assert_array_equal(noise.get_output_port_v().Eval(ctx), gaussian_sample(4, BLOCK + 3))
    noise.set_seed(ctx, 2**70)
    np.testing.assert_array_equal(noise.get_output_port_v().Eval(ctx), gaussian_sample(2**70, 0))
    with pytest.raises(ValueError, match="^seed:"):
        noise.set_seed(ctx, -1)


@pytest.fixture(scope="module")
def noisy_flights():
    controller = ControllerSpec(mpc=MpcConfig(horizon=5, terminal="cost"))
    scenario = Scenario(duration=3.0, noise_std=0.01, controller=controller)
    return [simulate(scenario.replace(seed=s), log_plan=False) for s in (3, 3, 4)]


def test_the_same_seed_gives_the_same_logs_bit_for_bit(noisy_flights):
    a, b, c = noisy_flights
    for name in ("y", "state", "u", "d_hat"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.y, c.y)
    # The measurement noise of tick k is sample k of the seed's stream.
    noise = (a.y - a.state[:, :3] - a.d) / 0.01
    expected = np.array([gaussian_sample(3, k) for k in range(len(a.t))])
    np.testing.assert_allclose(noise, expected, atol=1e-10)

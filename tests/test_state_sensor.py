"""StateSensor: ports, the held per-tick sample, reproducibility from (seed, k), the noise's
statistics per group, and bad input."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_quad import ConfigError
from drake_quad.estimation.noise import CounterGaussian
from drake_quad.estimation.state_sensor import STATE_NOISE_STREAM, StateSensor, per_state_std


def counter_gaussian(seed, k, size, *, stream=STATE_NOISE_STREAM):
    return CounterGaussian(size, stream=stream).sample(seed, k)

SIGMA = (0.01, 0.05, 0.002, 0.03)
DT = 0.1
X = np.arange(12, dtype=float) / 10


def run(sigma=SIGMA, *, seed=0, ticks=30, times_per_tick=3):
    """The measured state at several times inside each of ``ticks`` periods."""
    builder = DiagramBuilder()
    state = builder.AddNamedSystem("state", ConstantVectorSource(X))
    sensor = builder.AddNamedSystem("state_sensor", StateSensor(sigma, period=DT, seed=seed))
    builder.Connect(state.get_output_port(), sensor.get_input_port_state())
    log = LogVectorOutput(sensor.get_output_port_measured_state(), builder, DT)
    simulator = Simulator(builder.Build())
    ctx = simulator.get_context()
    sensor_ctx = sensor.GetMyContextFromRoot(ctx)
    inside = []
    for k in range(ticks):
        inside.append([])
        for j in range(times_per_tick):
            simulator.AdvanceTo((k + (j + 0.5) / times_per_tick) * DT)
            inside[-1].append(sensor.get_output_port_measured_state().Eval(sensor_ctx).copy())
    return np.array(inside), log.FindLog(ctx).data().T


def test_ports_and_feedthrough():
    sensor = StateSensor(SIGMA, period=DT)
    assert sensor.num_input_ports() == 1 and sensor.num_output_ports() == 1
    assert sensor.get_input_port_state().get_name() == "state" and sensor.get_input_port_state().size() == 12
    assert sensor.get_output_port_measured_state().get_name() == "measured_state"
    assert sensor.get_output_port_measured_state().size() == 12
    assert sensor.HasDirectFeedthrough(0, 0)


def test_a_sample_per_tick_held_in_between_and_logged_at_its_tick():
    inside, logged = run(ticks=10)
    sigma = per_state_std(SIGMA)
    for k in range(10):
        # tick k's sample (the update at k·dt stores sample k + 1; the initial state holds sample 0)
        expected = X + sigma * counter_gaussian(0, k + 1, 12)
        for value in inside[k]:
            np.testing.assert_array_equal(value, expected)
    # the log at t_k reads the value before the tick's update: sample k, what the tick-k controller reads
    for k in range(10):
        np.testing.assert_array_equal(logged[k], X + sigma * counter_gaussian(0, k, 12))


def test_same_seed_same_noise_bit_for_bit_and_another_seed_differs():
    a, _ = run(seed=7, ticks=8)
    b, _ = run(seed=7, ticks=8)
    c, _ = run(seed=8, ticks=8)
    np.testing.assert_array_equal(a, b)
    assert np.all(a[:, 0] != c[:, 0])


def test_sample_k_depends_only_on_the_seed_and_k():
    first = counter_gaussian(3, 50, 12)
    for k in range(50):
        counter_gaussian(3, k, 12)
    np.testing.assert_array_equal(counter_gaussian(3, 50, 12), first)
    assert not np.array_equal(counter_gaussian(3, 51, 12), first)
    assert not np.array_equal(counter_gaussian(3, 50, 12, stream=1), first)
    # a huge seed is exact, not rounded to a float
    assert not np.array_equal(counter_gaussian(2**80, 0, 12), counter_gaussian(2**80 + 1, 0, 12))


def test_set_seed_restarts_the_stream():
    sensor = StateSensor(SIGMA, period=DT, seed=0)
    ctx = sensor.CreateDefaultContext()
    sensor.get_input_port_state().FixValue(ctx, X)
    sensor.set_seed(ctx, 11)
    np.testing.assert_array_equal(sensor.get_output_port_measured_state().Eval(ctx),
                                  X + per_state_std(SIGMA) * counter_gaussian(11, 0, 12))


def test_each_group_has_its_standard_deviation_and_samples_are_uncorrelated():
    n = np.array([counter_gaussian(5, k, 12) for k in range(4000)])
    # unit Gaussian: mean 0 ± 4σ/√N, std 1 within 5 %, lag-one correlation within 4/√N
    assert np.all(np.abs(n.mean(axis=0)) < 4 / np.sqrt(len(n)))
    np.testing.assert_allclose(n.std(axis=0), 1.0, atol=0.05)
    lag_one = np.mean(n[1:] * n[:-1], axis=0)
    assert np.all(np.abs(lag_one) < 4 / np.sqrt(len(n)))
    cross = np.corrcoef(n.T) - np.eye(12)
    assert np.abs(cross).max() < 4 / np.sqrt(len(n))
    inside, _ = run(ticks=400, times_per_tick=1)
    noise = inside[:, 0] - X
    for group, sigma in zip((slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)), SIGMA, strict=True):
        np.testing.assert_allclose(noise[:, group].std(axis=0), sigma, rtol=0.15)


def test_zero_noise_passes_the_state_through():
    inside, _ = run(sigma=(0.0, 0.0, 0.0, 0.0), ticks=3)
    np.testing.assert_array_equal(inside.reshape(-1, 12), np.tile(X, (9, 1)))


@pytest.mark.parametrize("bad, what", [
    ((0.01, 0.02, 0.03), "4 numbers"),
    ((0.01,) * 5, "4 numbers"),
    (0.01, "4 numbers"),
    ((0.01, -0.02, 0.0, 0.0), ">= 0"),
    ((0.01, np.nan, 0.0, 0.0), "finite"),
    ((0.01, np.inf, 0.0, 0.0), "finite"),
])
def test_bad_noise_vectors_raise_a_config_error_naming_the_field(bad, what):
    with pytest.raises(ConfigError, match=f"^state_noise_std: .*{what}"):
        StateSensor(bad, period=DT)


def test_bad_period_seed_and_state_are_refused():
    with pytest.raises(ConfigError, match="^period: "):
        StateSensor(SIGMA, period=-0.1)
    with pytest.raises(ConfigError, match="^seed: "):
        StateSensor(SIGMA, period=DT, seed=-1)
    sensor = StateSensor(SIGMA, period=DT)
    ctx = sensor.CreateDefaultContext()
    sensor.get_input_port_state().FixValue(ctx, np.full(12, np.nan))
    with pytest.raises(ValueError, match="StateSensor: input port 'state'"):
        sensor.get_output_port_measured_state().Eval(ctx)

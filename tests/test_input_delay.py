"""InputDelay: ports, the split of T_d into periods, and the output equal to the input T_d
earlier (held controller output, on and off the tick grid), scalar conversion, bad delays."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_quad import ConfigError, QuadrotorParams
from drake_quad.model.input_delay import MAX_DELAY_PERIODS, InputDelay, input_delay_steps

P = QuadrotorParams()
DT = 0.1
INITIAL = np.array([-1.0, -2.0, -3.0, -4.0])
BEFORE_FIRST_TICK = np.array([9.0, 9.0, 9.0, 9.0])


def u_of_tick(k: int) -> np.ndarray:
    return np.array([k, k * k, np.sin(k), 1.0 + 0.5 * k])


class HeldInput(LeafSystem):
    """Like the controller: u_k held in discrete state, updated at k·DT from t = 0."""

    __slots__ = ()

    def __init__(self):
        super().__init__()
        self._idx = self.DeclareDiscreteState(BEFORE_FIRST_TICK.copy())
        self.DeclareStateOutputPort("u", self._idx)
        self.DeclarePeriodicDiscreteUpdateEvent(DT, 0.0, self._update)

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._idx).SetFromVector(u_of_tick(round(context.get_time() / DT)))


def delayed_outputs(delay, times):
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("controller", HeldInput())
    line = builder.AddNamedSystem("input_delay", InputDelay(delay, period=DT, initial_input=INITIAL))
    builder.Connect(source.get_output_port(), line.get_input_port_u())
    simulator = Simulator(builder.Build())
    context = simulator.get_context()
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        out.append(line.get_output_port_u_delayed().Eval(line.GetMyContextFromRoot(context)).copy())
    return np.array(out)


def expected(t, delay):
    """u(t − T_d): u_k on [k·DT, (k+1)·DT), INITIAL before 0 (and, for a delay on the tick
    grid, the held value from before the first tick over [−DT, 0))."""
    s = t - delay
    if s >= 0:
        return u_of_tick(int(np.floor(s / DT + 1e-9)))
    on_grid = abs(delay / DT - round(delay / DT)) < 1e-9
    return BEFORE_FIRST_TICK if on_grid and s >= -DT else INITIAL


# -- structure ---------------------------------------------------------------------

def test_ports_state_and_no_feedthrough():
    line = InputDelay(0.05, period=DT)
    assert line.num_input_ports() == 1 and line.num_output_ports() == 1
    assert line.get_input_port_u().get_name() == "u" and line.get_input_port_u().size() == 4
    assert line.get_output_port_u_delayed().get_name() == "u_delayed"
    assert line.get_output_port_u_delayed().size() == 4
    assert not line.HasDirectFeedthrough(0, 0)
    assert line.num_continuous_states() == 0


@pytest.mark.parametrize("delay, steps, offset, length", [
    (0.1, 1, 0.0, 1), (0.3, 3, 0.0, 3), (0.02, 0, 0.02, 1), (0.05, 0, 0.05, 1), (0.125, 1, 0.025, 2),
    (0.7, 7, 0.0, 7),
])
def test_the_delay_splits_into_whole_periods_and_a_fraction(delay, steps, offset, length):
    n, delta = input_delay_steps(delay, DT)
    assert n == steps and delta == pytest.approx(offset, abs=1e-15)
    line = InputDelay(delay, period=DT)
    assert line.buffer_length == length
    assert line.CreateDefaultContext().get_discrete_state(0).size() == 4 * length


def test_default_initial_input_is_hover():
    line = InputDelay(0.2, period=DT, params=P)
    np.testing.assert_array_equal(line.get_output_port_u_delayed().Eval(line.CreateDefaultContext()), P.hover_input)


# -- behaviour ---------------------------------------------------------------------

@pytest.mark.parametrize("delay", [0.1, 0.3, 0.02, 0.05, 0.125, 0.25])
def test_the_output_is_the_input_t_d_earlier(delay):
    # sample between every event (ticks at k·DT, the line's at k·DT + δ): 1/7 of a period apart
    times = np.arange(1, 2 * round(1.5 / DT) * 7) * DT / 7 + 1e-4
    got = delayed_outputs(delay, times)
    for t, value in zip(times, got, strict=True):
        np.testing.assert_array_equal(value, expected(t, delay), err_msg=f"t = {t}")


def test_the_autodiff_version_delays_the_derivatives_too():
    ad = InputDelay(0.2, period=DT).ToAutoDiffXd()
    assert ad.steps == 2 and ad.buffer_length == 2
    ctx = ad.CreateDefaultContext()
    u = np.array([AutoDiffXd(float(i), np.eye(4)[i]) for i in range(4)])
    ad.get_input_port_u().FixValue(ctx, u)
    for _ in range(2):
        update = ad.EvalUniquePeriodicDiscreteUpdate(ctx)
        ctx.get_mutable_discrete_state(0).SetFromVector(update.get_vector(0).CopyToVector())
    out = ad.get_output_port_u_delayed().Eval(ctx)
    np.testing.assert_array_equal([x.value() for x in out], [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(ExtractGradient(out), np.eye(4))
    assert InputDelay(0.2, period=DT).ToSymbolic().buffer_length == 2


# -- bad input ---------------------------------------------------------------------

@pytest.mark.parametrize("bad, what", [
    (0.0, "0 means no delay"),
    (-0.02, "> 0"),
    (np.nan, "finite"),
    (np.inf, "finite"),
    ("20 ms", "real number"),
    (1e-13, "too short"),
    (MAX_DELAY_PERIODS * DT * 1.01, f"at most {MAX_DELAY_PERIODS}"),
])
def test_bad_delays_raise_a_config_error_naming_the_field(bad, what):
    with pytest.raises(ConfigError, match=f"^input_delay: .*{what}"):
        InputDelay(bad, period=DT)


def test_a_plant_that_samples_its_input_needs_a_multiple_of_the_period():
    with pytest.raises(ConfigError, match=r"^input_delay: 0.05 s is not a multiple of the control period "
                                          r"dt = 0.1 s.*use 0.1 s"):
        input_delay_steps(0.05, DT, require_multiple=True)
    with pytest.raises(ConfigError, match=r"use 0.2 s or 0.3 s"):
        InputDelay(0.25, period=DT, require_multiple=True)
    assert input_delay_steps(0.3, DT, require_multiple=True) == (3, 0.0)  # 0.3/0.1 = 2.9999999999999996


def test_bad_period_and_initial_input_are_refused():
    with pytest.raises(ConfigError, match="^dt: "):
        InputDelay(0.1, period=0.0)
    with pytest.raises(ConfigError, match="^initial_input: "):
        InputDelay(0.1, period=DT, initial_input=[1.0, np.nan, 0.0, 0.0])


def test_a_non_finite_input_names_the_port():
    line = InputDelay(0.1, period=DT)
    ctx = line.CreateDefaultContext()
    line.get_input_port_u().FixValue(ctx, [0.0, np.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match="InputDelay: input port 'u'"):
        line.EvalUniquePeriodicDiscreteUpdate(ctx)

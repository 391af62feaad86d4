"""simulation/watchdog.py: the watchdog checks the state once per control tick (what it stops is
tested in test_work_limits.py)."""

import pytest

import drake_quad as dq
from drake_quad.simulation import closed_loop
from drake_quad.simulation.watchdog import CHECK_EVERY_STEPS, Watchdog


class CountingWatchdog(Watchdog):
    __slots__ = ()
    calls = checks = 0

    def __call__(self, root_context):
        CountingWatchdog.calls += 1
        return super().__call__(root_context)

    def _check(self, root_context):
        CountingWatchdog.checks += 1
        return super()._check(root_context)


@pytest.mark.parametrize("scheme,accuracy", [("runge_kutta3", 1e-6), ("runge_kutta5", 1e-8)])
def test_the_state_is_checked_once_per_tick_not_once_per_step(monkeypatch, scheme, accuracy):
    monkeypatch.setattr(closed_loop, "Watchdog", CountingWatchdog)
    CountingWatchdog.calls = CountingWatchdog.checks = 0
    config = dq.default_simulator_config()
    config.integration_scheme, config.accuracy = scheme, accuracy
    loop = closed_loop.build_closed_loop(dq.Scenario(duration=3.0, simulator_config=config), log_plan=False)
    simulator = closed_loop.make_simulator(loop)
    result = closed_loop.simulate_loop(loop, simulator=simulator)
    steps = simulator.get_integrator().get_num_steps_taken()
    assert "watchdog" not in result.metrics and result.num_ticks == 31
    assert CountingWatchdog.calls >= steps >= result.num_ticks - 1  # called after every step ...
    # ... but checks at the first step of each tick (and every CHECK_EVERY_STEPS steps inside a long one)
    assert CountingWatchdog.checks <= result.num_ticks + 1 + steps // CHECK_EVERY_STEPS
    if scheme == "runge_kutta3":  # error-controlled RK3 at 1e-6 takes several steps per tick here
        assert steps > 2 * result.num_ticks and CountingWatchdog.checks < steps / 2


def test_a_runaway_inside_one_tick_is_stopped_inside_that_tick():
    # The unconstrained LQR to a target 1 km away spins up within the first tick (at the
    # error-controlled integrator's small steps): caught between two ticks, not at t = 0.1 s.
    r = dq.simulate(dq.Scenario(target=(1000.0, 0.0, 0.0), controller=dq.ControllerSpec(kind="lqr")))
    stop = r.metrics["watchdog"]
    assert stop["code"] == "body_rate_runaway" and 0.0 < stop["time"] < 0.1


@pytest.mark.parametrize("entries,code", [
    ({3: float("nan")}, "non_finite_state"),
    ({5: float("inf")}, "non_finite_state"),
    ({6: 1.6}, "tumbled"),
    ({11: -150.0}, "body_rate_runaway"),
    ({0: 1e4}, "position_runaway"),
    ({3: 1e308, 4: 1e308}, None),  # finite, within every limit: only the plain-float sum overflows
])
def test_each_check_of_the_state_names_its_reason(entries, code):
    import numpy as np
    loop = closed_loop.build_closed_loop(dq.Scenario(duration=1.0), loggers=False)
    simulator = closed_loop.make_simulator(loop)
    dog = Watchdog(plant=loop.plant, diagram=loop.diagram, integrator=simulator.get_integrator(), dt=0.1,
                   start=np.zeros(3), task_points=np.ones((1, 3)))
    context = simulator.get_mutable_context()
    x = np.zeros(12)
    for i, value in entries.items():
        x[i] = value
    loop.plant.GetMyMutableContextFromRoot(context).SetContinuousState(x)
    dog(context)
    assert (dog.stop or {}).get("code") == code, dog.stop

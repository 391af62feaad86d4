"""The watchdog: stops a flight whose simulation has gone wrong instead of running for hours."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import EventStatus

from drake_quad.evaluation.verdict import TUMBLE_ANGLE
from drake_quad.io import work_limits as limits
from drake_quad.model.state import BODY_RATES, PITCH, POSITION, ROLL

__all__ = ["CHECK_EVERY_STEPS", "Watchdog"]

# Within a control tick that takes many integrator steps (an ordinary tick takes 1-7), the
# state is also checked every this many steps, so that a state running away inside one
# tick is caught before the tick ends.
CHECK_EVERY_STEPS = 16


class Watchdog:
    """Stops a flight whose simulation has gone wrong, as a Simulator monitor.

    Install it with ``Simulator.set_monitor(watchdog)`` (``simulate_loop`` does). It ends
    the simulation (``EventStatus.ReachedTermination``) when, per ``work_limits``:

    * integrator_stalled: more than MAX_STEPS_PER_TICK integrator steps within one
      control tick;
    * non_finite_state: a state entry is NaN or infinite;
    * tumbled: |φ| or |θ| reaches ``verdict.TUMBLE_ANGLE`` (90°);
    * body_rate_runaway: |p|, |q| or |r| beyond MAX_BODY_RATE;
    * position_runaway: farther from the start than RUNAWAY_FACTOR × the task's scale
      (the largest distance from the start to a reference point), and at least
      RUNAWAY_MIN_DISTANCE.

    The monitor is called after every integrator step, but checks only once per control
    tick (at the first step that reaches a new tick) and, inside a tick that takes many
    steps, every CHECK_EVERY_STEPS steps and at step MAX_STEPS_PER_TICK + 1; every other
    call compares a counter and the time and returns.

    Args:
        plant: the plant system (its ``state`` output port is checked).
        diagram: the root diagram (named in the termination).
        integrator: the simulator's integrator (its step count).
        dt: the control period, s.
        start (3,): the start position, m; task_points (M, 3): the reference's points, m.

    ``stop`` is then {"code", "text", "time"}; None while all is well. ``release()`` drops
    the references to the integrator and the diagram (the monitor is held in C++, where
    the garbage collector cannot see the cycle).
    """

    def __init__(self, *, plant, diagram, integrator, dt: float, start, task_points):
        self.plant, self.diagram, self.integrator = plant, diagram, integrator
        self.dt = float(dt)
        self.start = np.asarray(start, float)
        scale = float(np.max(np.linalg.norm(np.asarray(task_points, float).reshape(-1, 3) - self.start, axis=1)))
        self.runaway = max(limits.RUNAWAY_FACTOR.value() * scale, limits.RUNAWAY_MIN_DISTANCE.value())
        self.max_steps = limits.MAX_STEPS_PER_TICK.value()
        self.max_rate = limits.MAX_BODY_RATE.value()
        self.stop: dict | None = None
        self._port = plant.get_output_port_state()
        self._continuous = plant.num_continuous_states() > 0  # the nonlinear plant: read its state directly
        self._start_list = self.start.tolist()
        self._tumble, self._runaway_squared = float(TUMBLE_ANGLE), self.runaway ** 2
        self._succeeded = EventStatus.Succeeded()
        self._calls = 0
        self._tick, self._steps_at_tick = -1, 0
        self._next_time, self._next_call = -math.inf, 0

    def release(self) -> None:
        self.integrator = self.diagram = None

    def __call__(self, root_context):
        self._calls += 1
        if self._calls < self._next_call and root_context.get_time() < self._next_time:
            return self._succeeded
        return self._check(root_context)

    def _trip(self, code: str, text: str, t: float):
        self.stop = {"code": code, "text": f"{text} at t = {t:.3f} s; the simulation was stopped", "time": t}
        return EventStatus.ReachedTermination(self.diagram, self.stop["text"])

    def _check(self, root_context):
        t = root_context.get_time()
        steps = self.integrator.get_num_steps_taken()
        tick = int(math.floor(t / self.dt + 1e-9))
        if tick != self._tick:
            self._tick, self._steps_at_tick = tick, steps
            self._next_time = (tick + 1) * self.dt - 1e-9 * self.dt
        elif steps - self._steps_at_tick > self.max_steps:
            return self._trip("integrator_stalled", f"{steps - self._steps_at_tick} integrator steps within one "
                              f"control tick (limit {self.max_steps}; {limits.MAX_STEPS_PER_TICK.env} raises it)", t)
        # the next check: at the next tick, or after CHECK_EVERY_STEPS more calls, or just past the step limit
        self._next_call = self._calls + min(CHECK_EVERY_STEPS, self._steps_at_tick + self.max_steps + 1 - steps)
        context = self.plant.GetMyContextFromRoot(root_context)
        x = context.get_continuous_state_vector().CopyToVector() if self._continuous else self._port.Eval(context)
        v = x.tolist()
        total = sum(v)
        # One pass in plain floats (a NaN fails every comparison; an infinite entry makes the sum non-finite) ...
        if (total - total == 0.0 and abs(v[ROLL]) < self._tumble and abs(v[PITCH]) < self._tumble
                and max(map(abs, v[BODY_RATES])) <= self.max_rate
                and sum((a - b) ** 2 for a, b in zip(v[POSITION], self._start_list)) <= self._runaway_squared):
            return self._succeeded
        return self._diagnose(np.asarray(x, float), t)  # ... and the reason, when one fails

    def _diagnose(self, x: np.ndarray, t: float):
        if not np.all(np.isfinite(x)):
            return self._trip("non_finite_state", "the state is not finite", t)
        tilt = max(abs(x[ROLL]), abs(x[PITCH]))
        if tilt >= TUMBLE_ANGLE:
            return self._trip("tumbled", f"roll or pitch reached {np.degrees(tilt):.0f}° (control lost)", t)
        rate = float(np.max(np.abs(x[BODY_RATES])))
        if rate > self.max_rate:
            return self._trip("body_rate_runaway", f"a body rate reached {rate:.3g} rad/s (limit {self.max_rate:g}; "
                              f"{limits.MAX_BODY_RATE.env} raises it)", t)
        distance = float(np.linalg.norm(x[POSITION] - self.start))
        if distance > self.runaway:
            return self._trip("position_runaway", f"the vehicle is {distance:.3g} m from its start (limit "
                              f"{self.runaway:.3g} m)", t)
        return self._succeeded  # a sum that overflowed: every entry is finite and within the limits

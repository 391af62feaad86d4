"""Every limit on the work one flight may ask for, in one place.

A flight is refused *before any work starts* when it would exceed one of these,
with a message that names the field (or file), the value, and the limit. The
limits protect a user (and a shared machine) from input that would run for hours
or exhaust memory without a word; they are far above what any of the paper's
studies needs. Where a user may honestly need more, a limit can be raised with an
environment variable (read when the check runs), e.g.::

    DRAKE_QUAD_MAX_TICKS=5000000 drake-quad fly --duration 100000 --out out/long

Limits (name: default; environment variable):

- ``MAX_TICKS``, control ticks of one flight, round(duration/dt) + 1: 1,000,000;
  DRAKE_QUAD_MAX_TICKS.
- ``MAX_MEMORY_BYTES``, estimated memory of one flight (the MPC program and the logs):
  2 GiB; DRAKE_QUAD_MAX_MEMORY_BYTES.
- ``MAX_WAYPOINTS``, waypoints of a path: 100,000; DRAKE_QUAD_MAX_WAYPOINTS.
- ``MAX_MIN_SNAP_WAYPOINTS``, waypoints of a min_snap reference (its time allocation
  grows linearly with them: the limit runs in under a minute): 20,000;
  DRAKE_QUAD_MAX_MIN_SNAP_WAYPOINTS.
- ``MAX_COORDINATE``, largest |coordinate| of a waypoint, target or start, m: 1e6;
  DRAKE_QUAD_MAX_COORDINATE.
- ``MAX_PATH_FILE_BYTES``, size of a waypoint file (.csv, .npy; a .npy header's claimed
  shape is checked against it before anything is allocated): 64 MiB;
  DRAKE_QUAD_MAX_PATH_FILE_BYTES.
- ``MAX_YAML_BYTES``, size of a scenario file or string: 1 MiB; DRAKE_QUAD_MAX_YAML_BYTES.
- ``MAX_YAML_DEPTH``, nesting of mappings and lists in a scenario: 32;
  DRAKE_QUAD_MAX_YAML_DEPTH.
- ``MAX_YAML_NODES``, values in a scenario, aliases expanded: 100,000;
  DRAKE_QUAD_MAX_YAML_NODES.

A campaign stops a flight that runs too long (``campaign.isolation``: its process is killed,
the flight recorded as failed with the reason ``time_limit``):

- ``MAX_FLIGHT_SECONDS``, wall time of one campaign flight, s: 600;
  DRAKE_QUAD_MAX_FLIGHT_SECONDS (or ``drake-quad campaign --time-limit``).

The integrator watchdog of ``closed_loop.simulate_loop`` does not refuse a flight: it stops a
running one (its verdict is then "failed") and returns the result up to that point:

- ``MAX_STEPS_PER_TICK``, integrator steps within one control tick: 1,000;
  DRAKE_QUAD_MAX_STEPS_PER_TICK.
- ``MAX_BODY_RATE``, |p|, |q|, |r|, rad/s: 100; DRAKE_QUAD_MAX_BODY_RATE.
- ``RUNAWAY_FACTOR`` × the task's scale (the largest distance from the start to a
  reference point), but at least ``RUNAWAY_MIN_DISTANCE``: the distance from the start
  beyond which the vehicle has run away: 10×, 100 m; DRAKE_QUAD_RUNAWAY_FACTOR,
  DRAKE_QUAD_RUNAWAY_MIN_DISTANCE.
- always: a non-finite state, or |φ| or |θ| ≥ 90° (``verdict.TUMBLE_ANGLE``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from drake_quad.io.validation import ConfigError

__all__ = [
    "LIMITS",
    "Limit",
    "LimitError",
    "MAX_BODY_RATE",
    "MAX_COORDINATE",
    "MAX_FLIGHT_SECONDS",
    "MAX_MEMORY_BYTES",
    "MAX_MIN_SNAP_WAYPOINTS",
    "MAX_PATH_FILE_BYTES",
    "MAX_STEPS_PER_TICK",
    "MAX_TICKS",
    "MAX_WAYPOINTS",
    "MAX_YAML_BYTES",
    "MAX_YAML_DEPTH",
    "MAX_YAML_NODES",
    "RUNAWAY_FACTOR",
    "RUNAWAY_MIN_DISTANCE",
    "check",
    "check_coordinates",
    "check_flight",
    "check_mpc_memory",
    "format_bytes",
    "log_memory_estimate",
    "mpc_memory_estimate",
    "value",
]


class LimitError(ConfigError):
    """A request beyond a limit of this module (a ConfigError, so a ValueError); the
    message names the field, the value, the limit and how to raise it."""


@dataclass(frozen=True)
class Limit:
    """One limit: its default, unit, and the environment variable that overrides it."""

    name: str
    default: float
    unit: str
    env: str
    doc: str
    integer: bool = True

    def value(self) -> float:
        """The limit in force: the environment variable's value if set, else the default."""
        raw = os.environ.get(self.env)
        if raw is None or raw.strip() == "":
            return self.default
        try:
            number = float(raw)
        except ValueError:
            raise LimitError(f"{self.env}: must be a number, got {_cut(raw)!r}") from None
        if not math.isfinite(number) or number <= 0:
            raise LimitError(f"{self.env}: must be a finite number > 0, got {_cut(raw)!r}")
        return int(number) if self.integer else number


def _cut(text: str, n: int = 60) -> str:
    return text if len(text) <= n else text[:n] + "…"


MAX_TICKS = Limit("MAX_TICKS", 1_000_000, "ticks", "DRAKE_QUAD_MAX_TICKS",
                  "control ticks of one flight: at 1-2 ms of wall time per tick, about half an hour")
MAX_MEMORY_BYTES = Limit("MAX_MEMORY_BYTES", 2 * 1024**3, "bytes", "DRAKE_QUAD_MAX_MEMORY_BYTES",
                         "estimated memory of one flight: its MPC program and its logs")
MAX_WAYPOINTS = Limit("MAX_WAYPOINTS", 100_000, "waypoints", "DRAKE_QUAD_MAX_WAYPOINTS",
                      "waypoints of a path; the paper's largest has 1000")
MAX_MIN_SNAP_WAYPOINTS = Limit("MAX_MIN_SNAP_WAYPOINTS", 5_000, "waypoints", "DRAKE_QUAD_MAX_MIN_SNAP_WAYPOINTS",
                               "waypoints of a min_snap reference, whose allocation takes about a minute at the limit")
MAX_COORDINATE = Limit("MAX_COORDINATE", 1e6, "m", "DRAKE_QUAD_MAX_COORDINATE",
                       "largest |coordinate| of a waypoint, target or start position (1000 km)", integer=False)
MAX_PATH_FILE_BYTES = Limit("MAX_PATH_FILE_BYTES", 64 * 1024**2, "bytes", "DRAKE_QUAD_MAX_PATH_FILE_BYTES",
                            "size of a waypoint file")
MAX_YAML_BYTES = Limit("MAX_YAML_BYTES", 1024**2, "bytes", "DRAKE_QUAD_MAX_YAML_BYTES",
                       "size of a scenario file; a scenario is a few hundred bytes")
MAX_YAML_DEPTH = Limit("MAX_YAML_DEPTH", 32, "levels", "DRAKE_QUAD_MAX_YAML_DEPTH",
                       "nesting of mappings and lists in a scenario; the schema needs 5 (controller.mpc.Q as a matrix)")
MAX_YAML_NODES = Limit("MAX_YAML_NODES", 100_000, "values", "DRAKE_QUAD_MAX_YAML_NODES",
                       "values in a scenario, aliases expanded (a 'billion laughs' document is refused)")
MAX_FLIGHT_SECONDS = Limit("MAX_FLIGHT_SECONDS", 600.0, "s", "DRAKE_QUAD_MAX_FLIGHT_SECONDS",
                            "wall time of one campaign flight; a campaign's flights take seconds", integer=False)
MAX_STEPS_PER_TICK = Limit("MAX_STEPS_PER_TICK", 1000, "steps", "DRAKE_QUAD_MAX_STEPS_PER_TICK",
                           "integrator steps within one control tick (an ordinary tick takes 1-20)")
MAX_BODY_RATE = Limit("MAX_BODY_RATE", 100.0, "rad/s", "DRAKE_QUAD_MAX_BODY_RATE",
                      "largest body rate |p|, |q|, |r| (a racing quadrotor turns at up to ~35 rad/s)", integer=False)
RUNAWAY_FACTOR = Limit("RUNAWAY_FACTOR", 10.0, "×", "DRAKE_QUAD_RUNAWAY_FACTOR",
                       "runaway distance from the start, in multiples of the task's scale", integer=False)
RUNAWAY_MIN_DISTANCE = Limit("RUNAWAY_MIN_DISTANCE", 100.0, "m", "DRAKE_QUAD_RUNAWAY_MIN_DISTANCE",
                             "smallest runaway distance from the start", integer=False)

LIMITS = (MAX_TICKS, MAX_MEMORY_BYTES, MAX_WAYPOINTS, MAX_MIN_SNAP_WAYPOINTS, MAX_COORDINATE, MAX_PATH_FILE_BYTES,
          MAX_YAML_BYTES, MAX_YAML_DEPTH, MAX_YAML_NODES, MAX_FLIGHT_SECONDS, MAX_STEPS_PER_TICK, MAX_BODY_RATE,
          RUNAWAY_FACTOR, RUNAWAY_MIN_DISTANCE)


def value(limit: Limit) -> float:
    """The limit in force (see ``Limit.value``)."""
    return limit.value()


def format_bytes(n: float) -> str:
    """1536 → "1.5 KiB", 2**31 → "2 GiB" (binary units)."""
    for unit, scale in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


def _show(limit: Limit, x: float) -> str:
    if limit.unit == "bytes":
        return format_bytes(x)
    if limit.integer:
        return f"{int(x):,} {limit.unit}"
    return f"{x:g} {limit.unit}"


def check(limit: Limit, amount: float, field: str, *, what: str = "", hint: str = "") -> None:
    """Raise LimitError if ``amount`` exceeds ``limit``'s value in force.

    The message: "<field>: <what or the amount>, beyond the limit of <limit> (<doc>);
    <hint>; set <ENV> to raise it".
    """
    bound = limit.value()
    if amount > bound:
        described = what or _show(limit, amount)
        extra = f"; {hint}" if hint else ""
        raise LimitError(f"{field}: {described}, beyond the limit of {_show(limit, bound)} ({limit.doc}){extra}; "
                         f"set {limit.env} to raise it")


def check_coordinates(field: str, points) -> None:
    """LimitError if any |coordinate| of ``points`` (any shape, m) exceeds MAX_COORDINATE."""
    import numpy as np
    arr = np.abs(np.asarray(points, dtype=float))
    if arr.size == 0:
        return
    worst = float(np.max(arr))
    if worst > MAX_COORDINATE.value():
        where = ""
        if arr.ndim == 2:
            row = int(np.argmax(np.max(arr, axis=1)))
            where = f" (waypoint {row})"
        check(MAX_COORDINATE, worst, field, what=f"a coordinate of {worst:.3g} m{where}")


_FLOAT = 8  # bytes


def mpc_memory_estimate(horizon: int, solver: str, *, num_states: int = 12, num_inputs: int = 4) -> int:
    """Estimated peak memory (bytes) of building one MPC program of ``horizon`` steps.

    The program and the sparse back ends (OSQP's workspace, a Drake solver such as
    Clarabel on the MathematicalProgram) grow linearly in nz = N·(n + m): 2048 floats
    (16 KiB) per variable bound them in a flight (measured peaks over the imports: one
    solve with OSQP N = 200: 7.8 MiB, N = 1000: 36 MiB; Clarabel N = 200: 7.6 MiB,
    N = 1000: 38 MiB; a 2 s closed-loop flight with Clarabel at N = 1000, plan logged:
    231 MB over the baseline, against 250 MiB estimated). DAQP works on the
    condensed QP, whose matrices are dense in the N·m inputs: 4096·N² bytes (measured
    N = 100: 42 MiB, N = 200: 151 MiB). (Before the program was compiled sparsely, a
    Drake solver held the dense nz × nz Hessian twice: 4.2 GB at N = 1000.)
    """
    nz = horizon * (num_states + num_inputs)
    sparse = 2048 * _FLOAT * nz
    if solver == "daqp":
        return int(sparse + 8 * (num_inputs * horizon) ** 2 * 32)
    return int(sparse)


def log_memory_estimate(num_ticks: int, *, horizon: int, log_plan: bool, stages: int = 1) -> int:
    """Estimated peak memory (bytes) of a flight's logs: per tick the logged signals
    (state 12, y 3, d 3, y_ref 3, x_ref 12 and u_ref 4 per target stage, u 4, status,
    fallback, solve_time, cost, d_hat 3, wind 3, and with ``log_plan`` the plan (N+1)·12), each
    a float; Drake's logs grow by doubling and ``run`` copies them once: ×3."""
    per_tick = 12 + 3 + 3 + 3 + 16 * stages + 4 + 4 + 3 + 3
    if log_plan:
        per_tick += (horizon + 1) * 12
    return int(3 * _FLOAT * per_tick * num_ticks)


def check_mpc_memory(horizon: int, solver: str) -> None:
    """Refuse an MPC program whose estimated memory (``mpc_memory_estimate``) exceeds
    MAX_MEMORY_BYTES; the message names the horizon."""
    need = mpc_memory_estimate(horizon, solver)
    check(MAX_MEMORY_BYTES, need, "horizon",
          what=f"{horizon} steps with solver {solver!r} need an estimated {format_bytes(need)}",
          hint="DAQP's condensed QP is dense in the inputs: a smaller horizon, or solver 'osqp' (sparse)")


def check_flight(*, duration: float, dt: float, horizon: int, solver: str | None, log_plan: bool,
                 stages: int = 1, duration_field: str = "duration") -> None:
    """Refuse a flight beyond MAX_TICKS or MAX_MEMORY_BYTES (``solver``: the MPC's
    resolved solver, None for the LQR)."""
    ticks = int(round(duration / dt)) + 1
    check(MAX_TICKS, ticks, duration_field, what=f"{duration:g} s at dt = {dt:g} s is {ticks:,} control ticks",
          hint="give a shorter duration or a longer dt")
    mpc = mpc_memory_estimate(horizon, solver) if solver is not None else 0
    logs = log_memory_estimate(ticks, horizon=horizon, log_plan=log_plan, stages=stages)
    if mpc + logs > MAX_MEMORY_BYTES.value():
        field = "horizon" if mpc >= logs else duration_field
        parts = f"the MPC program ({solver}, N = {horizon}) {format_bytes(mpc)} + the logs of {ticks:,} ticks " \
                f"{format_bytes(logs)}"
        hint = ("DAQP's condensed QP is dense in the inputs: a smaller horizon, or solver 'osqp' (sparse)"
                if field == "horizon" else "a shorter duration or a longer dt")
        check(MAX_MEMORY_BYTES, mpc + logs, field, what=f"an estimated {format_bytes(mpc + logs)} ({parts})",
              hint=hint)

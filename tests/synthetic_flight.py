"""A made-up but smooth flight, as a SimulationResult, for the visualization and
plot tests: they need arrays of the right shapes, not the closed loop.

The reference is a climbing circle (radius 1 m about (0, 0, 1) m); the vehicle
starts 1.4 m away from it and converges with a time constant of 1 s, so the
flown path and the reference differ visibly. The "plan" at each tick bends
from the current position to the reference ahead, like an MPC's prediction.
"""

from __future__ import annotations

import numpy as np

from drake_quad.simulation.result import SimulationResult

GRAVITY = 9.80665


def reference(t: np.ndarray, duration: float) -> np.ndarray:
    """y_ref(t) (len(t)×3), m: one turn of a circle per 8 s, climbing 0.5 m in total."""
    w = 2 * np.pi / 8.0
    return np.stack([np.cos(w * t), np.sin(w * t), 1.0 + 0.5 * t / max(duration, 1e-9)], axis=1)


def synthetic_result(
    *,
    duration: float = 4.0,
    dt: float = 0.1,
    horizon: int | None = 5,
    disturbance_model: str = "output",
    seed: int = 0,
) -> SimulationResult:
    """T = round(duration/dt) + 1 ticks; ``horizon=None`` gives the LQR's empty plan."""
    rng = np.random.default_rng(seed)
    t = dt * np.arange(int(round(duration / dt)) + 1)
    num_ticks = len(t)
    y_ref = reference(t, duration)
    offset = np.array([-0.8, 0.6, -1.0])
    position = y_ref + np.exp(-t)[:, None] * offset
    velocity = np.gradient(position, dt, axis=0)
    accel = np.gradient(velocity, dt, axis=0)
    state = np.zeros((num_ticks, 12))
    state[:, 0:3] = position
    state[:, 3:6] = velocity
    # Small-angle hover relations: ẍ ≈ g·θ, ÿ ≈ −g·φ (psi = 0); yaw turns slowly.
    state[:, 6] = np.clip(-accel[:, 1] / GRAVITY, -0.3, 0.3)
    state[:, 7] = np.clip(accel[:, 0] / GRAVITY, -0.3, 0.3)
    state[:, 8] = 0.4 * t
    if horizon is None:
        plan = np.zeros((num_ticks, 0, 12))
    else:
        plan = np.zeros((num_ticks, horizon + 1, 12))
        steps = np.arange(horizon + 1)
        blend = 1.0 - 0.6**steps
        for k in range(num_ticks):
            ahead = reference(t[k] + dt * steps, duration)
            plan[k, :, 0:3] = (1 - blend)[:, None] * position[k] + blend[:, None] * ahead
    hover = np.array([0.65 * GRAVITY, 0.0, 0.0, 0.0])
    u = hover + 0.2 * rng.standard_normal((num_ticks, 4)) * np.array([5.0, 1.0, 1.0, 0.05])
    d = np.where(t[:, None] >= 1.0, np.array([0.0, 0.5, 0.0]), 0.0)
    d_hat = d * (1 - np.exp(-np.maximum(t - 1.0, 0.0) / 0.5))[:, None]
    noise = 0.01 * rng.standard_normal((num_ticks, 3))
    x_ref = np.zeros((num_ticks, 12))
    x_ref[:, 0:3] = y_ref
    status = np.zeros(num_ticks, dtype=int)
    status[num_ticks // 2] = 3  # one non-optimal solve, to be marked in the plot
    return SimulationResult(
        t=t,
        state=state,
        u=u,
        y=position + d + noise,
        y_ref=y_ref,
        d=d,
        d_hat=d_hat,
        x_ref=x_ref,
        u_ref=np.tile(hover, (num_ticks, 1)),
        status=status,
        fallback=np.zeros(num_ticks, dtype=int),
        solve_time=np.abs(1e-3 * (1 + 0.3 * rng.standard_normal(num_ticks))),
        cost=np.linspace(5.0, 0.1, num_ticks) if horizon is not None else np.full(num_ticks, np.nan),
        plan=plan,
        scenario={"disturbance": {"model": disturbance_model}},
    )

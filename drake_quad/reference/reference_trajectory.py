"""ReferenceTrajectory: a time-parametrised position reference y_ref(t), its velocity and yaw.

What every time law of drake_quad.reference (``trajectories``: bang-bang, smooth;
``min_snap``) returns. Time outside [start_time, end_time] is *held*: the position is
the first (before) or the final (after) waypoint and the velocity is zero.
``PiecewisePolynomial`` already clamps its *value* to the end of its time range (Drake
evaluates it "at the closest point of the valid range"), but its derivatives do not
vanish there; ``ReferenceTrajectory.velocity`` and ``reference.ReferenceSource`` (via
``TrajectorySource(zero_derivatives_beyond_limits=True)``) zero them. Every profile ends
at rest, so the held state is consistent.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.io import validation as v
from drake_quad.reference.piecewise_eval import DerivativeTable

__all__ = [
    "FLAT_ORDER",
    "ReferenceTrajectory",
    "YAW_ORDER",
    "profile_args",
    "snap_to_breaks",
]

FLAT_ORDER = 4  # derivatives of the position the flat reference needs (snap)
YAW_ORDER = 2  # derivatives of the yaw it needs


def profile_args(v_max, a_max, start_time, hold_start) -> tuple[float, float, float, float]:
    """The limits and start of a time-parametrisation (bang-bang, smooth, min-snap), checked:
    v_max, a_max > 0 and finite, start_time real, hold_start ≥ 0; ValueError naming the field."""
    return (v.positive_finite("v_max", v_max), v.positive_finite("a_max", a_max),
            v.real_scalar("start_time", start_time), v.nonnegative_finite("hold_start", hold_start))


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ReferenceTrajectory:
    """A time-parametrised position reference y_ref(t) and its velocity.

    Fields:
        position_trajectory: ``PiecewisePolynomial`` 3×1, m, on [start_time, end_time].
        velocity_trajectory: its exact time derivative, 3×1, m/s.
        waypoints: M×3, m: the path it was built from (read-only).
        waypoint_times: (M,), s: when each waypoint is passed. For the bang-bang
            profile the reference is at rest there; a repeated waypoint shares the
            time of the one before it; waypoint 0's time is when the motion starts
            (start_time + hold_start).
        start_time, end_time: s.
        profile: "bang_bang", "smooth", "min_snap" or "constant".
        yaw_trajectory: the yaw ψ(t), ``PiecewisePolynomial`` 1×1, rad; None means ψ ≡ 0.
            Use ``with_yaw`` for a constant yaw.

    Outside [start_time, end_time] the reference is held: ``position`` gives the
    first/final point, ``velocity`` and every higher derivative zero, and the yaw its
    value at the nearest end with zero rates.
    """

    position_trajectory: PiecewisePolynomial
    velocity_trajectory: PiecewisePolynomial
    waypoints: np.ndarray
    waypoint_times: np.ndarray
    start_time: float
    end_time: float
    profile: str
    yaw_trajectory: PiecewisePolynomial | None = None

    def __post_init__(self):
        object.__setattr__(self, "waypoints", _readonly(self.waypoints))
        object.__setattr__(self, "waypoint_times", _readonly(self.waypoint_times))
        yaw = self.yaw_trajectory
        if yaw is not None and (not isinstance(yaw, PiecewisePolynomial) or yaw.rows() != 1 or yaw.cols() != 1):
            raise ValueError("yaw_trajectory: must be a 1×1 PiecewisePolynomial (rad) or None")

    def with_yaw(self, yaw: float) -> ReferenceTrajectory:
        """A copy whose yaw is the constant ``yaw`` (rad, finite) over the whole time."""
        yaw = v.real_scalar("yaw", yaw)
        traj = PiecewisePolynomial.ZeroOrderHold([self.start_time, self.end_time], [[yaw, yaw]])
        return dataclasses.replace(self, yaw_trajectory=traj)

    @cached_property
    def _position_table(self) -> DerivativeTable:
        return DerivativeTable(self.position_trajectory, max_order=FLAT_ORDER)

    @cached_property
    def _yaw_table(self) -> DerivativeTable | None:
        return None if self.yaw_trajectory is None else DerivativeTable(self.yaw_trajectory, max_order=YAW_ORDER)

    def yaw(self, t) -> np.ndarray:
        """ψ at time(s) t (s): a float array of t's shape, rad."""
        return self.flat_outputs(t)[1][0]

    def flat_outputs(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The flat outputs and their derivatives at time(s) t (s), held outside the time range.

        Returns (position_derivatives, yaw_derivatives): (5, ..., 3) = p, ṗ, p̈, p⃛, p⁗
        (m, m/s, …, m/s⁴) and (3, ...) = ψ, ψ̇, ψ̈ (rad, rad/s, rad/s²), ``...`` the shape
        of t. These are the arguments of ``flatness.flat_state_input``. The derivatives
        are those of the pieces (one-sided at a break where the profile is not smooth
        enough: the bang-bang profile's acceleration jumps, the smooth one's jerk).
        """
        t_arr = np.asarray(t, dtype=float)
        flat = t_arr.ravel()
        pos = self._position_table.evaluate(flat).reshape((FLAT_ORDER + 1,) + t_arr.shape + (3,))
        if self._yaw_table is None:
            yaw = np.zeros((YAW_ORDER + 1,) + t_arr.shape)
        else:
            yaw = self._yaw_table.evaluate(flat)[:, :, 0].reshape((YAW_ORDER + 1,) + t_arr.shape)
        return pos, yaw

    @property
    def duration(self) -> float:
        """end_time − start_time, s."""
        return self.end_time - self.start_time

    @property
    def final_point(self) -> np.ndarray:
        """The held end position (3,), m."""
        return self.position(self.end_time)

    def _eval(self, traj: PiecewisePolynomial, t) -> tuple[np.ndarray, np.ndarray, tuple]:
        t_arr = np.asarray(t, dtype=float)
        flat = t_arr.ravel()
        clipped = np.clip(flat, self.start_time, self.end_time)
        values = traj.vector_values(clipped).T  # (T, 3)
        return values, flat, t_arr.shape

    def position(self, t) -> np.ndarray:
        """y_ref at time(s) t (s): (3,) for a scalar t, else t.shape + (3,), m."""
        values, _, shape = self._eval(self.position_trajectory, t)
        return values.reshape(shape + (3,))

    def velocity(self, t) -> np.ndarray:
        """dy_ref/dt at time(s) t: (3,) for a scalar t, else t.shape + (3,), m/s.
        Zero outside [start_time, end_time]."""
        values, flat, shape = self._eval(self.velocity_trajectory, t)
        outside = (flat < self.start_time) | (flat > self.end_time)
        values[outside] = 0.0
        return values.reshape(shape + (3,))

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, position, velocity) on the grid t_k = start_time + k·dt, k = 0…K,
        where t_K is the first grid time ≥ end_time (so the held final point is the
        last sample). Shapes (K+1,), (K+1)×3, (K+1)×3."""
        dt = v.positive_finite("dt", dt)
        k_last = max(0, math.ceil(self.duration / dt - 1e-9))
        t = self.start_time + dt * np.arange(k_last + 1)
        return t, self.position(t), self.velocity(t)


def snap_to_breaks(times: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Replace each time by the nearest break (they differ only by rounding)."""
    idx = np.clip(np.searchsorted(breaks, times), 1, len(breaks) - 1)
    lo, hi = breaks[idx - 1], breaks[idx]
    return np.where(np.abs(times - lo) <= np.abs(hi - times), lo, hi)

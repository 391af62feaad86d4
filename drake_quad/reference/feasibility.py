"""Is a flat reference flyable? Tilt, inputs and rotor speeds checked before the flight.

``check_reference`` samples the trajectory's flat state and input (``flatness``) densely
and raises ``ReferenceInfeasibleError`` at the first sample (in time) that needs

* a roll or pitch |φ|, |θ| above ``max_tilt`` (the MPC's state bound),
* an input outside [u_lower, u_upper] (the MPC's box; thrust u1, u2, u3 in N, u4 in N·m),
* a rotor speed outside 0 ≤ Ω ≤ Ω_max (Ω² = M⁻¹u from the mixer's inverse; Ω² < 0 is a
  rotor that would have to spin backwards), or
* a thrust that does not point above the horizon (free fall or faster downwards),

with the time, the quantity and the limit in the message. The check assumes no
external force (the controller does not know the wind before the flight). Samples:
every piece of the position trajectory at its two ends (both one-sided limits at every
break) and at most ``SAMPLE_SPACING`` apart inside, so a profile whose acceleration
jumps (bang_bang) is checked on both sides of every jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_quad.io import validation as v
from drake_quad.model.dynamics import PITCH, ROLL
from drake_quad.model.params import QuadrotorParams
from drake_quad.reference.flatness import flat_state_input
from drake_quad.reference.trajectories import FLAT_ORDER, ReferenceTrajectory

__all__ = [
    "ReferenceExtremes",
    "ReferenceInfeasibleError",
    "SAMPLE_SPACING",
    "check_reference",
    "reference_extremes",
]

SAMPLE_SPACING = 0.01  # s, the largest gap between checked samples inside a piece
_INPUT_NAMES = ("thrust u1", "roll input u2", "pitch input u3", "yaw torque u4")
_INPUT_UNITS = ("N", "N", "N", "N·m")


class ReferenceInfeasibleError(ValueError):
    """The reference needs more than the quadrotor or the controller's limits allow."""


@dataclass(frozen=True)
class ReferenceExtremes:
    """The largest demands of a reference (over the checked samples).

    max_tilt: max(|φ|, |θ|), rad, and when (s). u_min, u_max (4,): extreme inputs.
    rotor_speed_squared_min, _max: extreme Ω² over the four rotors, rad²/s².
    """

    max_tilt: float
    max_tilt_time: float
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    rotor_speed_squared_min: float
    rotor_speed_squared_max: float


def _samples(trajectory: ReferenceTrajectory):
    """Times (T,) and flat outputs ((5, T, 3), (3, T)) on every piece, ends included."""
    table = trajectory._position_table
    times, derivs = [], []
    for i in range(len(table.breaks) - 1):
        h = table.breaks[i + 1] - table.breaks[i]
        n = max(2, math.ceil(h / SAMPLE_SPACING) + 1)
        tau = np.linspace(0.0, h, n)
        times.append(table.breaks[i] + tau)
        derivs.append(table.evaluate_on_segment(i, tau)[: FLAT_ORDER + 1])
    t = np.concatenate(times)
    pos = np.concatenate(derivs, axis=1)
    _, yaw = trajectory.flat_outputs(np.clip(t, trajectory.start_time, trajectory.end_time))
    return t, pos, yaw


def _evaluate(trajectory, params):
    """(times, flat reference, (time, p̈_z) of the first sample whose thrust cannot point
    upwards, or None): the flat map is evaluated on the samples where it is defined."""
    if not isinstance(trajectory, ReferenceTrajectory):
        raise ValueError(f"trajectory: must be a ReferenceTrajectory, got {type(trajectory).__name__}")
    t, pos, yaw = _samples(trajectory)
    upward = pos[2][:, 2] + params.gravity > 0.0
    fall = None
    if not upward.all():
        k = int(np.argmin(upward))
        fall = (float(t[k]), float(pos[2][k, 2]))
        t, pos, yaw = t[upward], pos[:, upward], yaw[:, upward]
    ref = flat_state_input(pos, yaw, params) if len(t) else None
    return t, ref, fall


def reference_extremes(trajectory: ReferenceTrajectory, params: QuadrotorParams | None = None) -> ReferenceExtremes:
    """The reference's largest tilt, inputs and rotor speeds (no limits applied)."""
    params = QuadrotorParams() if params is None else params
    t, ref, fall = _evaluate(trajectory, params)
    if fall is not None:
        raise ReferenceInfeasibleError(_fall_message(fall, params))
    return _extremes(t, ref)


def _fall_message(fall, params) -> str:
    time, accel = fall
    return (f"the reference needs a downward acceleration p̈_z = {accel:.3g} m/s² at t = {time:.2f} s, at or "
            f"beyond free fall (−g = {-params.gravity:.4g} m/s²): the thrust cannot point upwards")


def _extremes(t, ref) -> ReferenceExtremes:
    tilt = np.abs(ref.state[:, [ROLL, PITCH]]).max(axis=1)
    k = int(np.argmax(tilt))
    return ReferenceExtremes(
        max_tilt=float(tilt[k]), max_tilt_time=float(t[k]),
        u_min=tuple(float(x) for x in ref.input.min(axis=0)), u_max=tuple(float(x) for x in ref.input.max(axis=0)),
        rotor_speed_squared_min=float(ref.rotor_speeds_squared.min()),
        rotor_speed_squared_max=float(ref.rotor_speeds_squared.max()))


def check_reference(trajectory: ReferenceTrajectory, params: QuadrotorParams | None = None, *, max_tilt: float,
                    u_lower, u_upper, max_tilt_field: str = "controller.max_tilt") -> ReferenceExtremes:
    """Raise ``ReferenceInfeasibleError`` if the flat reference of ``trajectory`` breaks a limit.

    Args:
        trajectory: the reference (position and yaw).
        params: the nominal quadrotor (its Ω_max and mixer; default: the paper's).
        max_tilt: the bound on |φ| and |θ|, rad.
        u_lower, u_upper (4,): the input box, absolute (N, N, N, N·m).
        max_tilt_field: how the message names the tilt limit.

    Returns the extremes when every check passes. The message names the quantity, its
    value, the time and the limit, e.g. "the reference needs pitch θ = 0.52 rad at
    t = 3.40 s, above controller.max_tilt = 0.349 rad".
    """
    params = QuadrotorParams() if params is None else params
    max_tilt = v.positive_finite("max_tilt", max_tilt)
    lower = np.array(v.finite_vector("u_lower", u_lower, 4))
    upper = np.array(v.finite_vector("u_upper", u_upper, 4))
    t, ref, fall = _evaluate(trajectory, params)
    w2_max = params.max_rotor_speed**2
    violations = []  # (time, message)
    if fall is not None:
        violations.append((fall[0], _fall_message(fall, params)))
    if ref is None:
        raise ReferenceInfeasibleError(f"the reference needs {violations[0][1]}")
    for col, name in ((ROLL, "roll φ"), (PITCH, "pitch θ")):
        bad = np.flatnonzero(np.abs(ref.state[:, col]) > max_tilt)
        if bad.size:
            k = bad[0]
            violations.append((t[k], f"{name} = {ref.state[k, col]:.3g} rad at t = {t[k]:.2f} s, beyond "
                                  f"{max_tilt_field} = {max_tilt:.3g} rad"))
    for j in range(4):
        for bad, bound, word in ((np.flatnonzero(ref.input[:, j] > upper[j]), upper[j], "above the upper"),
                                 (np.flatnonzero(ref.input[:, j] < lower[j]), lower[j], "below the lower")):
            if bad.size:
                k = bad[0]
                violations.append((t[k], f"{_INPUT_NAMES[j]} = {ref.input[k, j]:.4g} {_INPUT_UNITS[j]} at t = "
                                      f"{t[k]:.2f} s, {word} input bound {bound:.4g} {_INPUT_UNITS[j]}"))
    w2 = ref.rotor_speeds_squared
    for j in range(4):
        low, high = np.flatnonzero(w2[:, j] < 0.0), np.flatnonzero(w2[:, j] > w2_max)
        if low.size:
            k = low[0]
            violations.append((t[k], f"rotor {j + 1} speed² Ω² = {w2[k, j]:.4g} rad²/s² at t = {t[k]:.2f} s, below 0 "
                                  "(the rotor would have to spin backwards)"))
        if high.size:
            k = high[0]
            violations.append((t[k], f"rotor {j + 1} speed Ω = {math.sqrt(w2[k, j]):.4g} rad/s at t = {t[k]:.2f} s, "
                                  f"above max_rotor_speed = {params.max_rotor_speed:.4g} rad/s"))
    if violations:
        _, message = min(violations, key=lambda item: item[0])  # the earliest (stable: tilt, inputs, rotors)
        raise ReferenceInfeasibleError(f"the reference needs {message}")
    return _extremes(t, ref)

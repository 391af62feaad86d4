"""Is a flat reference flyable? Tilt, inputs and rotor speeds checked before the flight.

``check_reference`` samples the trajectory's flat state and input (``flatness``) densely
and raises ``ReferenceInfeasibleError`` at the first sample (in time) that needs

* a roll or pitch |φ|, |θ| above ``max_tilt`` (the MPC's state bound),
* an input outside [u_lower, u_upper] (the MPC's box; thrust u1, u2, u3 in N, u4 in N·m),
* a rotor speed outside 0 ≤ Ω ≤ Ω_max (Ω² = M⁻¹u from the mixer's inverse; Ω² < 0 is a
  rotor that would have to spin backwards), or
* a thrust that does not point above the horizon (free fall or faster downwards),

with the time, the quantity and the limit in the message, followed by what to change
and by how much (``remedies``; the searches are in ``remedies.py``): path.a_max alone
and path.v_max alone that pass when the caller can rebuild the trajectory with other
limits, else the time scale at which the same path passes; and the controller.max_tilt
that passes when the tilt is all that is wrong. The check assumes no
external force (the controller does not know the wind before the flight). Samples:
every piece of the position trajectory at its two ends (both one-sided limits at every
break) and at most ``SAMPLE_SPACING`` apart inside, so a profile whose acceleration
jumps (bang_bang) is checked on both sides of every jump.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drake_quad.io import validation as v
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import PITCH, ROLL
from drake_quad.reference.flatness import flat_state_input
from drake_quad.reference.remedies import (
    HEADROOM,
    Remedy,
    change_text,
    grid_ceil,
    grid_floor,
    largest_passing_value,
    largest_time_scale,
    remedy_text,
    tilt_time_scale,
)
from drake_quad.reference.trajectories import FLAT_ORDER, ReferenceTrajectory

__all__ = [
    "ReferenceExtremes",
    "ReferenceInfeasibleError",
    "SAMPLE_SPACING",
    "check_reference",
    "flyable_time_scale",
    "reference_extremes",
    "remedies",
]

SAMPLE_SPACING = 0.01  # s, the largest gap between checked samples inside a piece
_INPUT_NAMES = ("thrust u1", "roll input u2", "pitch input u3", "yaw torque u4")
_INPUT_UNITS = ("N", "N", "N", "N·m")


class ReferenceInfeasibleError(ValueError):
    """The reference needs more than the quadrotor or the controller's limits allow.

    ``remedies``: the changes that make it pass (``Remedy``, possibly none);
    ``time_scale``: the largest flyable time scale s (None if not even hover passes)."""

    def __init__(self, message: str, *, remedies: tuple[Remedy, ...] = (), time_scale: float | None = None):
        super().__init__(message)
        self.remedies = tuple(remedies)
        self.time_scale = time_scale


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


@dataclass(frozen=True, eq=False)
class _Samples:
    """The checked samples of a trajectory: times (T,) and flat outputs ((5, T, 3), (3, T))."""

    t: np.ndarray
    position: np.ndarray
    yaw: np.ndarray

    def flown(self, scale: float):
        """(times, position derivatives, yaw derivatives) of the same path flown ``scale``×
        as fast (the k-th derivatives ×scale^k, the times ÷scale; scale 0 is hover)."""
        times = self.t / scale if scale > 0.0 else self.t
        if scale == 1.0:
            return times, self.position, self.yaw
        return (times, self.position * (scale ** np.arange(FLAT_ORDER + 1))[:, None, None],
                self.yaw * (scale ** np.arange(3))[:, None])


@dataclass(frozen=True)
class _Limits:
    params: QuadrotorParams
    max_tilt: float
    lower: np.ndarray
    upper: np.ndarray
    max_tilt_field: str


def _samples(trajectory: ReferenceTrajectory) -> _Samples:
    """Every piece at its two ends and at most SAMPLE_SPACING apart inside."""
    if not isinstance(trajectory, ReferenceTrajectory):
        raise ValueError(f"trajectory: must be a ReferenceTrajectory, got {type(trajectory).__name__}")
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
    return _Samples(t, pos, yaw)


def _evaluate(samples: _Samples, params, scale: float = 1.0):
    """(times, flat reference, (time, p̈_z) of the first sample whose thrust cannot point
    upwards, or None, the time of the first sample whose body rates have no input (the
    gyroscopic fixed point does not converge), or None): the flat map is evaluated on the
    samples where it is defined."""
    t, pos, yaw = samples.flown(scale)
    upward = pos[2][:, 2] + params.gravity > 0.0
    fall = None
    if not upward.all():
        k = int(np.argmin(upward))
        fall = (float(t[k]), float(pos[2][k, 2]))
        t, pos, yaw = t[upward], pos[:, upward], yaw[:, upward]
    spin = None
    try:
        ref = flat_state_input(pos, yaw, params) if len(t) else None
    except ValueError:  # the fixed point is per sample: keep the samples where it converges
        converges = _converging(pos, yaw, params)
        spin = float(t[int(np.argmin(converges))])
        t, pos, yaw = t[converges], pos[:, converges], yaw[:, converges]
        ref = flat_state_input(pos, yaw, params) if len(t) else None
    return t, ref, fall, spin


def _converging(pos, yaw, params) -> np.ndarray:
    """(T,) bool: the samples whose flat input exists, found by halving the failing ranges
    (only on a refusal; each sample's iteration does not depend on the others)."""
    ok = np.ones(pos.shape[1], dtype=bool)
    ranges = [(0, pos.shape[1])]
    while ranges:
        a, b = ranges.pop()
        try:
            flat_state_input(pos[:, a:b], yaw[:, a:b], params)
        except ValueError:
            if b - a == 1:
                ok[a] = False
            else:
                ranges += [(a, (a + b) // 2), ((a + b) // 2, b)]
    return ok


_SPIN_MESSAGE = ("body rates at t = {:.2f} s beyond any real flight (no rotor input gives them: the gyroscopic fixed "
                 "point u ↔ ω_r does not converge)")


def reference_extremes(trajectory: ReferenceTrajectory, params: QuadrotorParams | None = None) -> ReferenceExtremes:
    """The reference's largest tilt, inputs and rotor speeds (no limits applied), over the
    samples where the flat map has an input (``check_reference`` names the first where it has
    none); a thrust that cannot point upwards is a ReferenceInfeasibleError."""
    params = QuadrotorParams() if params is None else params
    t, ref, fall, _ = _evaluate(_samples(trajectory), params)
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


def _limits(params, max_tilt, u_lower, u_upper, max_tilt_field) -> _Limits:
    params = QuadrotorParams() if params is None else params
    return _Limits(params, v.positive_finite("max_tilt", max_tilt), np.array(v.finite_vector("u_lower", u_lower, 4)),
                   np.array(v.finite_vector("u_upper", u_upper, 4)), max_tilt_field)


def _violations(samples: _Samples, limits: _Limits, scale: float = 1.0):
    """([(time, message)] of every limit the reference flown ``scale``× as fast breaks, the
    first sample of each kind; times, flat reference)."""
    params, max_tilt, lower, upper = limits.params, limits.max_tilt, limits.lower, limits.upper
    t, ref, fall, spin = _evaluate(samples, params, scale)
    w2_max = params.max_rotor_speed**2
    violations = []  # (time, message)
    if fall is not None:
        violations.append((fall[0], _fall_message(fall, params)))
    if spin is not None:
        violations.append((spin, _SPIN_MESSAGE.format(spin)))
    if ref is None:
        return violations, t, ref
    for col, name in ((ROLL, "roll φ"), (PITCH, "pitch θ")):
        bad = np.flatnonzero(np.abs(ref.state[:, col]) > max_tilt)
        if bad.size:
            k = bad[0]
            violations.append((t[k], f"{name} = {ref.state[k, col]:.3g} rad at t = {t[k]:.2f} s, beyond "
                                  f"{limits.max_tilt_field} = {max_tilt:.3g} rad"))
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
    return violations, t, ref


def _passes(samples: _Samples, limits: _Limits, scale: float = 1.0) -> bool:
    try:
        return not _violations(samples, limits, scale)[0]
    except ValueError:  # the flat map has no input there (body rates far beyond any real flight)
        return False


def _time_scale(samples: _Samples, limits: _Limits, upper: float = 1.0) -> float | None:
    tilt = tilt_time_scale(samples.position[2], samples.yaw[0], limits.max_tilt, limits.params.gravity)
    return largest_time_scale(lambda s: _passes(samples, limits, s), tilt_scale=tilt, upper=upper)


def _remedies(samples: _Samples, limits: _Limits, *, scale: float | None, v_max, a_max, rebuild) -> list[Remedy]:
    """The remedies of a refused reference (see ``remedies``)."""
    found = []
    if scale is not None and scale < 1.0:
        if rebuild is not None and v_max is not None and a_max is not None:
            for field, name, now, exponent in (("path.a_max", "a_max", a_max, 2), ("path.v_max", "v_max", v_max, 1)):
                def headroom(x, name=name):
                    built = rebuild(**{"v_max": v_max, "a_max": a_max, name: x})
                    return _time_scale(_samples(built), limits, HEADROOM)
                value = largest_passing_value(headroom, now, now * scale**exponent, exponent=exponent)
                if value is not None:
                    found.append(Remedy(((field, value),), (now,), change_text(field, value, now)))
        if not found:
            s = grid_floor(scale)
            found.append(Remedy((), (), f"the same path flown {s:g}× as fast (every speed ×{s:g}, every "
                                f"acceleration ×{s * s:.3g}: lower path.v_max or path.a_max)", time_scale=s))
    tilt_remedy = _tilt_remedy(samples, limits)
    if tilt_remedy is not None:
        found.append(tilt_remedy)
    return found


def _tilt_remedy(samples: _Samples, limits: _Limits) -> Remedy | None:
    """controller.max_tilt that passes, when the tilt is all that is wrong (below π/2)."""
    violations, _, ref = _violations(samples, limits)
    if ref is None or not violations or len(ref.state) != len(samples.t):
        return None
    tilt = float(np.abs(ref.state[:, [ROLL, PITCH]]).max())
    if tilt <= limits.max_tilt:
        return None
    needed = grid_ceil(tilt)
    if needed >= math.pi / 2:
        return None
    raised = _Limits(limits.params, needed, limits.lower, limits.upper, limits.max_tilt_field)
    if not _passes(samples, raised):
        return None
    return Remedy(((limits.max_tilt_field, needed),), (limits.max_tilt,),
                  change_text(limits.max_tilt_field, needed, limits.max_tilt, at_least=True))


def flyable_time_scale(trajectory: ReferenceTrajectory, params: QuadrotorParams | None = None, *, max_tilt: float,
                       u_lower, u_upper) -> float | None:
    """The largest s ∈ (0, 1] such that the same path flown s× as fast passes
    ``check_reference`` (1.0 if it passes as it is; None if not even hover does):
    closed form where the tilt binds, else a bisection (see ``remedies``)."""
    limits = _limits(params, max_tilt, u_lower, u_upper, "controller.max_tilt")
    return _time_scale(_samples(trajectory), limits)


def remedies(trajectory: ReferenceTrajectory, params: QuadrotorParams | None = None, *, max_tilt: float, u_lower,
             u_upper, max_tilt_field: str = "controller.max_tilt", v_max: float | None = None,
             a_max: float | None = None,
             rebuild: Callable[..., ReferenceTrajectory] | None = None) -> tuple[Remedy, ...]:
    """What makes a refused reference pass (empty if it passes already). Arguments as
    ``check_reference``'s. In order:

    * with ``rebuild`` and both limits: path.a_max alone (v_max as it is), then path.v_max
      alone where lowering it helps, each the largest value of the grid (3 significant
      digits) whose rebuilt trajectory passes (``remedies.largest_passing_value``);
    * else the largest flyable time scale s ("the same path flown s× as fast": a bang-bang
      profile built with (s·v_max, s²·a_max) is exactly that; min-snap's time allocation
      is not exactly homogeneous, so the limits themselves need ``rebuild``);
    * controller.max_tilt (named ``max_tilt_field``) rounded up to the reference's largest
      tilt, when that alone makes it pass (and it is below π/2).
    """
    limits = _limits(params, max_tilt, u_lower, u_upper, max_tilt_field)
    samples = _samples(trajectory)
    if _passes(samples, limits):
        return ()
    return tuple(_remedies(samples, limits, scale=_time_scale(samples, limits), v_max=v_max, a_max=a_max,
                           rebuild=rebuild))


def check_reference(trajectory: ReferenceTrajectory, params: QuadrotorParams | None = None, *, max_tilt: float,
                    u_lower, u_upper, max_tilt_field: str = "controller.max_tilt", v_max: float | None = None,
                    a_max: float | None = None,
                    rebuild: Callable[..., ReferenceTrajectory] | None = None) -> ReferenceExtremes:
    """Raise ``ReferenceInfeasibleError`` if the flat reference of ``trajectory`` breaks a limit.

    Args:
        trajectory: the reference (position and yaw).
        params: the nominal quadrotor (its Ω_max and mixer; default: the paper's).
        max_tilt: the bound on |φ| and |θ|, rad.
        u_lower, u_upper (4,): the input box, absolute (N, N, N, N·m).
        max_tilt_field: how the message names the tilt limit.
        v_max, a_max: the path's limits the trajectory was built with (m/s, m/s²), for the
            message's remedies (None: unknown).
        rebuild: ``rebuild(v_max=..., a_max=...)`` → the same path re-timed with other
            limits (the scenario layer's builder); with it and both limits the message
            names path.a_max alone and path.v_max alone that pass (at most
            ``remedies.MAX_REBUILDS`` rebuilds each, on a refusal only).

    Returns the extremes when every check passes. The message names the quantity, its
    value, the time and the limit, then the remedies (``remedies``), e.g. "the reference
    needs pitch θ = 0.52 rad at t = 3.40 s, beyond controller.max_tilt = 0.349 rad; it
    passes with path.a_max ≤ 2.27 m/s² (--a-max; now 3), or with controller.max_tilt ≥
    0.521 rad (--max-tilt; now 0.349)". The error carries them as ``remedies`` and the
    largest flyable time scale as ``time_scale``.
    """
    limits = _limits(params, max_tilt, u_lower, u_upper, max_tilt_field)
    if v_max is not None:
        v_max = v.positive_finite("v_max", v_max)
    if a_max is not None:
        a_max = v.positive_finite("a_max", a_max)
    samples = _samples(trajectory)
    violations, t, ref = _violations(samples, limits)
    if violations:
        _, message = min(violations, key=lambda item: item[0])  # the earliest (stable: tilt, inputs, rotors)
        scale = _time_scale(samples, limits)
        found = _remedies(samples, limits, scale=scale, v_max=v_max, a_max=a_max, rebuild=rebuild)
        raise ReferenceInfeasibleError(f"the reference needs {message}{remedy_text(found)}", remedies=tuple(found),
                                       time_scale=scale)
    return _extremes(t, ref)

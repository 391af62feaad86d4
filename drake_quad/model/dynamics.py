"""f(x, u, f_ext) of the quadrotor, written once for every Drake scalar type.

The same function serves ``float``, ``AutoDiffXd`` and ``symbolic.Expression``
scalars (and object arrays of them), so that Drake can linearize the plant
itself. Conventions (see docs/choices.md, which follows ERRATA.md):

* state x = [x, y, z, ẋ, ẏ, ż, φ, θ, ψ, p, q, r] (m, m/s, rad, rad/s); position and
  velocity in the world frame, body rates p, q, r in the body frame;
* R = Rz(ψ)·Ry(θ)·Rx(φ) (right-handed ZYX Euler angles), thrust along R·e3;
* Euler rates from body rates by the ZYX kinematics (eq. (2), corrected);
* Newton–Euler J·ω̇ = τ − ω × (J·ω) − ω × [0, 0, I_r·ω_r] with τ = (l·u2, l·u3, u4)
  (eq. (4) with its sign slips in q̇ and ṙ corrected);
* an external force f_ext (N) in the world frame, for wind.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import cos, sin, sqrt, tan
from pydrake.symbolic import Expression
from pydrake.symbolic import max as sym_max
from pydrake.symbolic import min as sym_min

from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import (  # re-exported: the names used to live here
    ATTITUDE,
    BODY_RATES,
    INPUT_NAMES,
    NUM_INPUTS,
    NUM_STATES,
    PITCH,
    POSITION,
    ROLL,
    STATE_LABELS,
    STATE_NAMES,
    VELOCITY,
    YAW,
)

__all__ = [
    "ATTITUDE",
    "BODY_RATES",
    "INPUT_NAMES",
    "NUM_INPUTS",
    "NUM_STATES",
    "PITCH",
    "POSITION",
    "ROLL",
    "STATE_LABELS",
    "STATE_NAMES",
    "VELOCITY",
    "YAW",
    "applied_input",
    "euler_rates",
    "quadrotor_dynamics",
    "rotation_matrix",
    "rotor_speed",
]



def rotation_matrix(phi, theta, psi) -> np.ndarray:
    """R = Rz(ψ)·Ry(θ)·Rx(φ): body-to-world rotation, 3×3 (object array for
    non-float scalars)."""
    cf, sf = cos(phi), sin(phi)
    ct, st = cos(theta), sin(theta)
    cp, sp = cos(psi), sin(psi)
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def euler_rates(phi, theta, p, q, r) -> list:
    """[φ̇, θ̇, ψ̇] from body rates for ZYX Euler angles (singular at θ = ±π/2)."""
    cf, sf = cos(phi), sin(phi)
    ct, tt = cos(theta), tan(theta)
    return [
        p + sf * tt * q + cf * tt * r,
        cf * q - sf * r,
        (sf * q + cf * r) / ct,
    ]


def _clamp(w, lo: float, hi: float):
    """min(max(w, lo), hi) for float, AutoDiffXd and Expression."""
    if isinstance(w, Expression):
        return sym_min(sym_max(w, lo), hi)
    value = w.value() if isinstance(w, AutoDiffXd) else w
    if value < lo:
        return _constant_like(w, lo)
    if value > hi:
        return _constant_like(w, hi)
    return w


def _constant_like(w, c: float):
    if isinstance(w, AutoDiffXd):
        return AutoDiffXd(c, np.zeros_like(w.derivatives()))
    return type(w)(c) if isinstance(w, Expression) else float(c)


def rotor_speed(w_squared):
    """Ω = sqrt(max(Ω², 0)) with a finite derivative everywhere.

    At Ω² ≤ 0 the value is 0 and the derivative is 0 (sqrt's derivative is
    infinite there; AutoDiff would give inf or NaN).
    """
    if isinstance(w_squared, Expression):
        return sqrt(sym_max(w_squared, 0.0))
    value = w_squared.value() if isinstance(w_squared, AutoDiffXd) else w_squared
    if value <= 0.0:
        return _constant_like(w_squared, 0.0)
    return sqrt(w_squared)


def applied_input(u, params: QuadrotorParams, *, saturate_rotors: bool = False):
    """Return (u_applied, Ω²): the input that the rotors produce and their squared
    speeds. With ``saturate_rotors``, Ω² is clipped to [0, Ω_max²] and u recomputed
    through the mixer; otherwise the ideal plant applies u as it is."""
    minv = params.mixer_inverse
    w2 = [sum(minv[i, j] * u[j] for j in range(4)) for i in range(4)]
    if not saturate_rotors:
        return list(u), w2
    w2_max = params.max_rotor_speed**2
    w2 = [_clamp(w, 0.0, w2_max) for w in w2]
    mix = params.mixer
    return [sum(mix[i, j] * w2[j] for j in range(4)) for i in range(4)], w2


def quadrotor_dynamics(
    x,
    u,
    params: QuadrotorParams,
    f_ext=None,
    *,
    saturate_rotors: bool = False,
) -> np.ndarray:
    """ẋ = f(x, u, f_ext) for the 12-state quadrotor.

    Args:
        x: state (12,), in the order of ``STATE_NAMES``.
        u: absolute input (4,): u1 total thrust (N), u2, u3 thrust differences (N),
            u4 yaw torque (N·m), as in eq. (1).
        params: the quadrotor.
        f_ext: external force on the body in the world frame (3,), N; zero if None.
        saturate_rotors: clip each rotor's Ω² to [0, Ω_max²] before applying u.

    Returns:
        ẋ (12,), float array for float inputs, object array otherwise.
    """
    x, u = np.asarray(x).reshape(-1), np.asarray(u).reshape(-1)  # accept column vectors
    _, _, _, vx, vy, vz, phi, theta, psi, p, q, r = x
    (u1, u2, u3, u4), w2 = applied_input(u, params, saturate_rotors=saturate_rotors)
    f_ext = (0.0, 0.0, 0.0) if f_ext is None else np.asarray(f_ext).reshape(-1)
    m, g = params.mass, params.gravity
    ix, iy, iz, ir, arm = params.ix, params.iy, params.iz, params.rotor_inertia, params.arm_length

    rot = rotation_matrix(phi, theta, psi)
    accel = [rot[i, 2] * u1 / m + f_ext[i] / m for i in range(3)]
    accel[2] = accel[2] - g

    omega_r = -rotor_speed(w2[0]) + rotor_speed(w2[1]) - rotor_speed(w2[2]) + rotor_speed(w2[3])
    # J·ω̇ = τ − ω × (J·ω) − ω × [0, 0, I_r·ω_r], J diagonal.
    p_dot = (arm * u2 + (iy - iz) * q * r - ir * q * omega_r) / ix
    q_dot = (arm * u3 + (iz - ix) * p * r + ir * p * omega_r) / iy
    r_dot = (u4 + (ix - iy) * p * q) / iz

    return np.array([vx, vy, vz, *accel, *euler_rates(phi, theta, p, q, r), p_dot, q_dot, r_dot])

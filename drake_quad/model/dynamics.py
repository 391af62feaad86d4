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

The equations are written once, on scalars (``quadrotor_rhs``), against an ``ops``
namespace of sine, cosine, … (``scalar_ops``): Python floats and ``math`` for the
simulation's fast path, ``pydrake.math`` for AutoDiffXd and symbolic Expression, and
``batch_dual`` for derivatives over a whole batch of points.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from drake_quad.model.params import QuadrotorParams
from drake_quad.model.scalar_ops import DRAKE_OPS, FLOAT_OPS, ops_for

__all__ = [
    "PlantConstants",
    "plant_constants",
    "quadrotor_dynamics",
    "quadrotor_rhs",
    "rotation_matrix",
    "rotor_speed",
]


class PlantConstants(NamedTuple):
    """The parameters the equations read, as Python floats (what the float path needs: a
    numpy scalar in an expression costs several times a float). minv, mix: M⁻¹ and M of
    eq. (1) as tuples of rows; w2_max = Ω_max²."""

    m: float
    g: float
    ix: float
    iy: float
    iz: float
    ir: float
    arm: float
    minv: tuple
    mix: tuple
    w2_max: float


@functools.lru_cache(maxsize=64)
def plant_constants(params: QuadrotorParams) -> PlantConstants:
    """The equations' constants of ``params`` (cached: QuadrotorParams is frozen)."""
    rows = lambda M: tuple(tuple(float(e) for e in row) for row in np.asarray(M))  # noqa: E731
    return PlantConstants(
        m=float(params.mass), g=float(params.gravity), ix=float(params.ix), iy=float(params.iy),
        iz=float(params.iz), ir=float(params.rotor_inertia), arm=float(params.arm_length),
        minv=rows(params.mixer_inverse), mix=rows(params.mixer), w2_max=float(params.max_rotor_speed) ** 2)


def _rotation(ops, phi, theta, psi):
    cf, sf = ops.cos(phi), ops.sin(phi)
    ct, st = ops.cos(theta), ops.sin(theta)
    cp, sp = ops.cos(psi), ops.sin(psi)
    return cf, sf, ct, st, cp, sp


def rotation_matrix(phi, theta, psi) -> np.ndarray:
    """R = Rz(ψ)·Ry(θ)·Rx(φ): body-to-world rotation, 3×3 (object array for
    non-float scalars)."""
    cf, sf, ct, st, cp, sp = _rotation(ops_for((phi, theta, psi)), phi, theta, psi)
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def _euler_rates(ops, phi, theta, p, q, r) -> list:
    cf, sf = ops.cos(phi), ops.sin(phi)
    ct, tt = ops.cos(theta), ops.tan(theta)
    return [
        p + sf * tt * q + cf * tt * r,
        cf * q - sf * r,
        (sf * q + cf * r) / ct,
    ]


def rotor_speed(w_squared):
    """Ω = sqrt(max(Ω², 0)) with a finite derivative everywhere.

    At Ω² ≤ 0 the value is 0 and the derivative is 0 (sqrt's derivative is
    infinite there; AutoDiff would give inf or NaN).
    """
    return ops_for((w_squared,)).rotor_speed(w_squared)


def _applied_input(ops, u, k: PlantConstants, saturate_rotors: bool):
    minv = k.minv
    u1, u2, u3, u4 = u
    # Written out (not sum(...)): the same left-to-right additions, without a generator per row.
    w2 = [row[0] * u1 + row[1] * u2 + row[2] * u3 + row[3] * u4 for row in minv]
    if not saturate_rotors:
        return [u1, u2, u3, u4], w2
    w2_max = k.w2_max
    w2 = [ops.clamp(w, 0.0, w2_max) for w in w2]
    return [row[0] * w2[0] + row[1] * w2[1] + row[2] * w2[2] + row[3] * w2[3] for row in k.mix], w2


def quadrotor_rhs(ops, x, u, f_ext, k: PlantConstants, saturate_rotors: bool = False) -> list:
    """ẋ = f(x, u, f_ext) on scalars: the plant's equations, written once.

    Args:
        ops: ``scalar_ops.FLOAT_OPS``, ``scalar_ops.DRAKE_OPS`` or ``batch_dual.DUAL_OPS``,
            matching the numbers in x and u.
        x: 12 scalars (a list: indexing a numpy array of floats gives numpy scalars, which
            are slow), in the order of ``STATE_NAMES``; u: 4 scalars (absolute input).
        f_ext: 3 scalars (world-frame force, N), or None for zero.
        k: ``plant_constants(params)``.
        saturate_rotors: clip each rotor's Ω² to [0, Ω_max²] before applying u.

    Returns:
        ẋ as a list of 12 scalars of the kind of x and u.
    """
    _, _, _, vx, vy, vz, phi, theta, psi, p, q, r = x
    (u1, u2, u3, u4), w2 = _applied_input(ops, u, k, saturate_rotors)
    m, g = k.m, k.g
    ix, iy, iz, ir, arm = k.ix, k.iy, k.iz, k.ir, k.arm

    cf, sf, ct, st, cp, sp = _rotation(ops, phi, theta, psi)
    # R·e3 (the thrust direction), the last column of rotation_matrix's R.
    if f_ext is None:
        f_ext = (0.0, 0.0, 0.0)
    accel = [
        (cf * st * cp + sf * sp) * u1 / m + f_ext[0] / m,
        (cf * st * sp - sf * cp) * u1 / m + f_ext[1] / m,
        (cf * ct) * u1 / m + f_ext[2] / m - g,
    ]

    speed = ops.rotor_speed
    omega_r = -speed(w2[0]) + speed(w2[1]) - speed(w2[2]) + speed(w2[3])
    # J·ω̇ = τ − ω × (J·ω) − ω × [0, 0, I_r·ω_r], J diagonal.
    p_dot = (arm * u2 + (iy - iz) * q * r - ir * q * omega_r) / ix
    q_dot = (arm * u3 + (iz - ix) * p * r + ir * p * omega_r) / iy
    r_dot = (u4 + (ix - iy) * p * q) / iz

    return [vx, vy, vz, *accel, *_euler_rates(ops, phi, theta, p, q, r), p_dot, q_dot, r_dot]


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
    f = None if f_ext is None else np.asarray(f_ext).reshape(-1)
    values = [*x.tolist(), *u.tolist(), *(() if f is None else f.tolist())]
    ops = ops_for(values)
    if ops is FLOAT_OPS:
        x, u, f = values[:12], values[12:16], (None if f is None else values[16:])
        try:
            return np.array(quadrotor_rhs(FLOAT_OPS, x, u, f, plant_constants(params), saturate_rotors))
        except (ValueError, ZeroDivisionError):  # math.sin(inf) raises: numpy's NaN/inf instead
            ops = DRAKE_OPS
    return np.array(quadrotor_rhs(ops, list(x), list(u), None if f is None else list(f),
                                  plant_constants(params), saturate_rotors))

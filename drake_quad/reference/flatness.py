"""Differential flatness of this project's quadrotor: (position, yaw) → full state and inputs.

The flat outputs are the position p(t) (m) and the yaw ψ(t) (rad). From p and its first
four derivatives, ψ and its first two, and an optional constant world-frame external
force w (N), ``flat_state_input`` returns the 12 states and the 4 inputs that make the
plant of ``dynamics.quadrotor_dynamics`` follow p(t), ψ(t) exactly, in the same
conventions (ZYX Euler angles, R = Rz(ψ)·Ry(θ)·Rx(φ), thrust along R·e3, body rates in
the body frame, τ = (l·u2, l·u3, u4), the rotor gyroscopic term). The law, sample by sample:

1. thrust vector t = m(p̈ + g·e3) − w (from m p̈ = R e3 u1 − m g e3 + w), so u1 = ‖t‖ and
   the body z axis is z_b = R e3 = t/‖t‖;
2. attitude: with v = Rz(ψ)ᵀ z_b = Ry(θ) Rx(φ) e3 = [cφ sθ, −sφ, cφ cθ],
   φ = atan2(−v_y, ‖(v_x, v_z)‖) and θ = atan2(v_x, v_z) (defined while t_z > 0: the
   thrust points above the horizon, |θ| < π/2);
3. body rates: ż_b = R (ω × e3) = q·x_b − p·y_b, so q = x_b·ż_b, p = −y_b·ż_b, with
   ż_b = (ṫ − z_b (z_b·ṫ))/‖t‖ and ṫ = m p⃛; r from the yaw row of the Euler kinematics,
   ψ̇ = (sφ q + cφ r)/cθ;
4. angular acceleration: z̈_b = R (ω × (ω × e3) + ω̇ × e3), so with h = Rᵀ z̈_b − ω × (ω × e3),
   q̇ = h_x and ṗ = −h_y (z̈_b from ẗ = m p⁗); ṙ from the derivative of the yaw row;
5. torques τ = J ω̇ + ω × (J ω) + ω × [0, 0, I_r ω_r] (Newton–Euler solved for τ), with
   ω_r = −Ω1 + Ω2 − Ω3 + Ω4 from the rotor speeds Ω = sqrt(max(M⁻¹u, 0)) of the very input
   u = [u1, τx/l, τy/l, τz]: an implicit equation in u, solved by fixed-point iteration
   (it contracts by about I_r·|ω|·∂Ω/∂u/l ≈ 0.007 per rad/s of body rate; iterated until
   every input changes by less than ``FIXED_POINT_TOLERANCE``·(1 + |u|)).

Everything is vectorised over samples: arrays of shape (..., 3) for the position
derivatives and (...) for the yaw derivatives give states (..., 12) and inputs (..., 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import NUM_INPUTS, NUM_STATES

__all__ = [
    "FIXED_POINT_TOLERANCE",
    "FlatReference",
    "FlatnessError",
    "flat_state_input",
    "hover_reference",
]

FIXED_POINT_TOLERANCE = 1e-13  # relative change of u (per entry) at which the gyroscopic fixed point stops
_MAX_FIXED_POINT_ITERATIONS = 100
_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])  # ω_r = −Ω1 + Ω2 − Ω3 + Ω4


class FlatnessError(ValueError):
    """The flat outputs have no state and input in this model's conventions (the thrust
    would point at or below the horizon, so θ would leave (−π/2, π/2)); the message names
    the first offending sample."""


@dataclass(frozen=True, eq=False)
class FlatReference:
    """The state and input that realise given flat outputs.

    Attributes (``...`` is the sample shape of the call):
        state (..., 12): [p (m), ṗ (m/s), φ, θ, ψ (rad), p_b, q_b, r_b (rad/s, body frame)].
        input (..., 4): [u1 (N), u2 (N), u3 (N), u4 (N·m)], absolute, as on the plant's ``u`` port.
        angular_acceleration (..., 3): ω̇ in the body frame, rad/s².
        thrust_vector (..., 3): t = m(p̈ + g e3) − w in the world frame, N (u1 = ‖t‖).
        rotor_speeds_squared (..., 4): Ω² = M⁻¹ u, rad²/s² (negative where no rotor can give u).
    """

    state: np.ndarray
    input: np.ndarray
    angular_acceleration: np.ndarray
    thrust_vector: np.ndarray
    rotor_speeds_squared: np.ndarray


def _rotation_columns(phi, theta, psi):
    """Columns x_b, y_b of R = Rz(ψ)Ry(θ)Rx(φ), each (T, 3) (vectorised; the scalar-generic
    ``dynamics.rotation_matrix`` uses pydrake.math, which does not take arrays)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    x_b = np.stack([ct * cp, ct * sp, -st], axis=-1)
    y_b = np.stack([sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct], axis=-1)
    return x_b, y_b


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _as_samples(position_derivatives, yaw_derivatives, force):
    P = np.asarray(position_derivatives, dtype=float)
    if P.ndim < 2 or P.shape[0] < 5 or P.shape[-1] != 3:
        raise ValueError(
            "position_derivatives: must have shape (5, ..., 3): p, ṗ, p̈, p⃛, p⁗ (m, m/s, …, m/s⁴), "
            f"got {P.shape}")
    sample_shape = P.shape[1:-1]
    P = P[:5].reshape(5, -1, 3)
    T = P.shape[1]
    if yaw_derivatives is None:
        Y = np.zeros((3, T))
    else:
        Y = np.asarray(yaw_derivatives, dtype=float)
        if Y.shape[0] < 3:
            raise ValueError(f"yaw_derivatives: must have shape (3, ...): ψ, ψ̇, ψ̈ (rad, rad/s, rad/s²), got {Y.shape}")
        try:
            Y = np.broadcast_to(Y[:3].reshape(3, -1) if Y.ndim > 1 else Y[:3, None], (3, T))
        except ValueError:
            raise ValueError(f"yaw_derivatives: shape {Y.shape} does not match the {T} position samples") from None
    w = np.zeros(3) if force is None else np.asarray(force, dtype=float)
    try:
        w = np.broadcast_to(w.reshape(-1, 3) if w.ndim > 1 else w, (T, 3))
    except ValueError:
        raise ValueError(f"force: must be (3,) or one (3,) per sample, N; got shape {np.shape(force)}") from None
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Y)) and np.all(np.isfinite(w))):
        raise ValueError("position_derivatives, yaw_derivatives, force: every entry must be finite")
    return P, Y, w, sample_shape


def flat_state_input(position_derivatives, yaw_derivatives=None, params: QuadrotorParams | None = None, *,
                     force=None) -> FlatReference:
    """The state and input of the plant that follow the flat outputs exactly.

    Args:
        position_derivatives: (5, ..., 3): p (m), ṗ (m/s), p̈ (m/s²), p⃛ (m/s³), p⁗ (m/s⁴)
            in the world frame, at each sample.
        yaw_derivatives: (3, ...) or (3,): ψ (rad), ψ̇ (rad/s), ψ̈ (rad/s²); None means ψ ≡ 0.
        params: the quadrotor (default: the paper's).
        force: a constant external force on the body in the world frame (3,) or one per
            sample (..., 3), N (the plant's ``external_force``); None means zero. It is
            assumed constant in time (ẇ = 0) when the rates are derived.

    Returns:
        FlatReference with state (..., 12), input (..., 4) and the by-products.

    Raises:
        FlatnessError: where the thrust vector's vertical component t_z ≤ 0 (free fall or
            worse: θ would leave (−π/2, π/2)), naming the first such sample.
        ValueError: bad shapes or non-finite values, naming the argument; a gyroscopic
            fixed point that does not converge (rates far beyond any real flight).
    """
    params = QuadrotorParams() if params is None else params
    P, Y, w, sample_shape = _as_samples(position_derivatives, yaw_derivatives, force)
    m, g = params.mass, params.gravity
    _, vel, acc, jerk, snap = P
    psi, dpsi, ddpsi = Y

    t = m * acc - w
    t[:, 2] += m * g
    bad = np.flatnonzero(t[:, 2] <= 0.0)
    if bad.size:
        k = int(bad[0])
        raise FlatnessError(
            f"the thrust vector m(p̈ + g·e3) − w = {np.array2string(t[k], precision=4)} N of sample {k} "
            "does not point above the horizon (free fall or faster downwards); no attitude with |θ| < π/2 gives it")
    tdot, tddot = m * jerk, m * snap
    n = np.linalg.norm(t, axis=1)
    z = t / n[:, None]

    # Attitude from z_b expressed in the yaw frame.
    cp, sp = np.cos(psi), np.sin(psi)
    vx = cp * z[:, 0] + sp * z[:, 1]
    vy = -sp * z[:, 0] + cp * z[:, 1]
    vz = z[:, 2]
    phi = np.arctan2(-vy, np.hypot(vx, vz))
    theta = np.arctan2(vx, vz)
    x_b, y_b = _rotation_columns(phi, theta, psi)
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)

    # Body rates.
    ndot = _dot(z, tdot)
    zdot = (tdot - z * ndot[:, None]) / n[:, None]
    q = _dot(x_b, zdot)
    p = -_dot(y_b, zdot)
    r = (dpsi * ct - sf * q) / cf

    # Angular acceleration: h = Rᵀ z̈_b − ω × (ω × e3) = (q̇, −ṗ, 0).
    nddot = _dot(zdot, tdot) + _dot(z, tddot)
    zddot = (tddot - 2.0 * ndot[:, None] * zdot - nddot[:, None] * z) / n[:, None]
    qdot = _dot(x_b, zddot) - r * p
    pdot = -(_dot(y_b, zddot) - r * q)
    # Euler rates φ̇, θ̇ (ZYX kinematics), then ṙ from d/dt(ψ̇ cθ) = d/dt(sφ q + cφ r).
    phidot = p + sf * np.tan(theta) * q + cf * np.tan(theta) * r
    thetadot = cf * q - sf * r
    rdot = (ddpsi * ct - dpsi * st * thetadot - cf * phidot * q - sf * qdot + sf * phidot * r) / cf

    u = _torques_to_input(params, n, p, q, r, pdot, qdot, rdot)

    state = np.empty((P.shape[1], NUM_STATES))
    state[:, 0:3] = P[0]
    state[:, 3:6] = vel
    state[:, 6], state[:, 7], state[:, 8] = phi, theta, psi
    state[:, 9], state[:, 10], state[:, 11] = p, q, r
    omega_dot = np.stack([pdot, qdot, rdot], axis=-1)
    w2 = u @ params.mixer_inverse.T
    out = lambda a, k: a.reshape(sample_shape + (k,))  # noqa: E731
    return FlatReference(state=out(state, NUM_STATES), input=out(u, NUM_INPUTS),
                         angular_acceleration=out(omega_dot, 3), thrust_vector=out(t, 3),
                         rotor_speeds_squared=out(w2, 4))


def _torques_to_input(params: QuadrotorParams, u1, p, q, r, pdot, qdot, rdot) -> np.ndarray:
    """u (T, 4) from the thrust and the body-frame rotation, solving the gyroscopic term's
    dependence on u (through ω_r) by fixed-point iteration."""
    ix, iy, iz, ir, arm = params.ix, params.iy, params.iz, params.rotor_inertia, params.arm_length
    tau_x0 = ix * pdot - (iy - iz) * q * r
    tau_y0 = iy * qdot - (iz - ix) * p * r
    tau_z = iz * rdot - (ix - iy) * p * q
    u = np.stack([u1, tau_x0 / arm, tau_y0 / arm, tau_z], axis=-1)
    minv_t = params.mixer_inverse.T
    for _ in range(_MAX_FIXED_POINT_ITERATIONS):
        omega_r = np.sqrt(np.maximum(u @ minv_t, 0.0)) @ _SIGNS
        u2 = (tau_x0 + ir * q * omega_r) / arm
        u3 = (tau_y0 - ir * p * omega_r) / arm
        change = np.maximum(np.abs(u2 - u[:, 1]), np.abs(u3 - u[:, 2]))
        u[:, 1], u[:, 2] = u2, u3
        if np.all(change <= FIXED_POINT_TOLERANCE * (1.0 + np.abs(u[:, 1:3]).max(axis=1))):
            return u
    raise ValueError("the gyroscopic fixed point u ↔ ω_r did not converge (body rates far beyond any real flight)")


def hover_reference(position, yaw: float = 0.0, params: QuadrotorParams | None = None, *,
                    force=None) -> FlatReference:
    """The flat reference of hovering at ``position`` (3,) m with constant yaw (rad),
    against an optional constant force (3,) N."""
    derivs = np.zeros((5, 3))
    derivs[0] = np.asarray(position, dtype=float).reshape(3)
    return flat_state_input(derivs, np.array([yaw, 0.0, 0.0]), params, force=force)

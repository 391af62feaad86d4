"""The quadrotor's physical parameters, the mixer of eq. (1) and its inverse.

Numbers are the paper's quadrotor (Islam et al. 2017, taken from the published
code; see ERRATA in docs/choices.md). All units SI.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from drake_quad.io import validation as v

__all__ = ["QuadrotorParams", "params_or_default"]


_MAY_BE_ZERO = ("rotor_inertia",)


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body and rotor parameters of the quadrotor.

    Fields (SI units):
        mass: kg.
        ix, iy, iz: principal moments of inertia about the body x, y, z axes, kg·m².
        arm_length: distance from the centre to a rotor, m (l in eq. (4)).
        rotor_inertia: inertia of one rotor about its spin axis, kg·m² (I_r); 0 drops
            the gyroscopic term, as in Drake's own QuadrotorPlant.
        thrust_coefficient: K_f, N·s² (thrust of one rotor = K_f·Ω²).
        moment_coefficient: K_M, N·m·s² (drag moment of one rotor = K_M·Ω²).
        gravity: m/s², acting along −z of the world frame.
        max_rotor_speed: Ω_max, rad/s. 600 rad/s is the value behind the
            published input bounds: K_f·Ω_max² = 11.268 N and 4·K_f·Ω_max² = 45.072 N.

    Every field must be finite and > 0, except ``rotor_inertia`` (≥ 0: massless rotors
    are a common model); a bad value raises ``ValueError`` naming the field. Zero is
    refused elsewhere because the model breaks, not by convention: a zero mass, inertia,
    arm length or thrust/moment coefficient makes the dynamics or the mixer singular,
    Ω_max = 0 leaves no thrust, and g = 0 leaves no hover point (u1 = m·g) to linearize
    about.
    """

    mass: float = 0.65
    ix: float = 7.5e-3
    iy: float = 7.5e-3
    iz: float = 1.3e-2
    arm_length: float = 0.23
    rotor_inertia: float = 6e-5
    thrust_coefficient: float = 3.13e-5
    moment_coefficient: float = 7.5e-7
    gravity: float = 9.80665
    max_rotor_speed: float = 600.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check = v.nonnegative_finite if f.name in _MAY_BE_ZERO else v.positive_finite
            object.__setattr__(self, f.name, check(f.name, getattr(self, f.name)))

    # Derived quantities -----------------------------------------------------

    @property
    def inertia(self) -> np.ndarray:
        """Diagonal inertia matrix J, 3×3, kg·m²."""
        return np.diag([self.ix, self.iy, self.iz])

    @property
    def hover_input(self) -> np.ndarray:
        """u_op = [m·g, 0, 0, 0]: the input that holds the quadrotor in hover (N, N, N, N·m)."""
        return np.array([self.mass * self.gravity, 0.0, 0.0, 0.0])

    @cached_property
    def mixer(self) -> np.ndarray:
        """M of eq. (1): u = M·[Ω1², Ω2², Ω3², Ω4²].

        u1 is the total thrust (N), u2 = K_f(Ω4² − Ω2²) and u3 = K_f(Ω1² − Ω3²) are
        thrust differences (N) that the arm turns into roll and pitch torques
        (l·u2, l·u3), u4 is the yaw torque (N·m).
        """
        kf, km = self.thrust_coefficient, self.moment_coefficient
        return np.array(
            [
                [kf, kf, kf, kf],
                [0.0, -kf, 0.0, kf],
                [kf, 0.0, -kf, 0.0],
                [km, -km, km, -km],
            ]
        )

    @cached_property
    def mixer_inverse(self) -> np.ndarray:
        """M⁻¹: squared rotor speeds (rad²/s²) from an input u."""
        return np.linalg.inv(self.mixer)

    def rotor_speeds_squared(self, u) -> np.ndarray:
        """Ω² = M⁻¹·u for an absolute input u (4,), rad²/s². Entries can be negative
        for inputs that no real rotor can produce."""
        return self.mixer_inverse @ np.asarray(u, dtype=float)

    def rotor_speeds(self, u) -> np.ndarray:
        """Ω = sqrt(max(Ω², 0)) for an absolute input u, rad/s."""
        return np.sqrt(np.maximum(self.rotor_speeds_squared(u), 0.0))

    def rotor_relative_speed(self, u) -> float:
        """ω_r = −Ω1 + Ω2 − Ω3 + Ω4 (rad/s), the net rotor speed of the gyroscopic term."""
        return float(np.array([-1.0, 1.0, -1.0, 1.0]) @ self.rotor_speeds(u))

    @property
    def max_input(self) -> np.ndarray:
        """The largest u1..u4 the rotors can give one at a time (N, N, N, N·m):
        [4·K_f·Ω_max², K_f·Ω_max², K_f·Ω_max², 2·K_M·Ω_max²]."""
        w2 = self.max_rotor_speed**2
        kf, km = self.thrust_coefficient, self.moment_coefficient
        return np.array([4 * kf * w2, kf * w2, kf * w2, 2 * km * w2])


def params_or_default(params) -> QuadrotorParams:
    """``params``, or the paper's quadrotor for None; anything else is a ConfigError naming
    the argument (the check every plant-side system makes of its ``params``)."""
    if params is None:
        return QuadrotorParams()
    if not isinstance(params, QuadrotorParams):
        raise v.ConfigError(f"params: must be a QuadrotorParams, got {type(params).__name__}")
    return params

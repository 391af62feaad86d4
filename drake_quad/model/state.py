"""Names of the quadrotor's state and input vectors, as Drake ``namedview``\\ s and indices.

    x = [x, y, z, ẋ, ẏ, ż, φ, θ, ψ, p, q, r]   (m, m/s, rad, rad/s)
    u = [u1, u2, u3, u4]                        (N, N, N, N·m)

Write ``QuadrotorState(x).phi`` or ``x[ROLL]`` instead of ``x[6]``.
"""

from __future__ import annotations

from pydrake.common.containers import namedview

__all__ = [
    "ATTITUDE",
    "BODY_RATES",
    "INPUT_NAMES",
    "NUM_INPUTS",
    "NUM_STATES",
    "PITCH",
    "POSITION",
    "QuadrotorInput",
    "QuadrotorState",
    "ROLL",
    "STATE_LABELS",
    "STATE_NAMES",
    "VELOCITY",
    "YAW",
]

STATE_NAMES = ("x", "y", "z", "xdot", "ydot", "zdot", "phi", "theta", "psi", "p", "q", "r")
INPUT_NAMES = ("u1", "u2", "u3", "u4")
# For messages and plot labels, in the order of STATE_NAMES.
STATE_LABELS = ("x", "y", "z", "velocity ẋ", "velocity ẏ", "velocity ż", "roll φ", "pitch θ", "yaw ψ",
                "roll rate p", "pitch rate q", "yaw rate r")
NUM_STATES = len(STATE_NAMES)
NUM_INPUTS = len(INPUT_NAMES)
POSITION = slice(0, 3)
VELOCITY = slice(3, 6)
ATTITUDE = slice(6, 9)
BODY_RATES = slice(9, 12)
ROLL, PITCH, YAW = 6, 7, 8

QuadrotorState = namedview("QuadrotorState", STATE_NAMES)
QuadrotorInput = namedview("QuadrotorInput", INPUT_NAMES)

"""How rotor drag of known coefficients changes the stage models along a reference.

The drag force f = −m·R·diag(c)·Rᵀ·v = Σ_i c_i·F_i(R)·v, F_i = −m·r_i r_iᵀ (r_i = R·e_i), is linear
in the velocity and in the coefficients c (1/s). Linearized at the reference's attitude of
sample j it adds, through the force's input matrix B_f (position dt²/2m and velocity dt/m for
the zero-order hold; velocity dt/m for Euler's step),

    A_j += Σ_i c_i·B_f·F_i,j·S_v          (S_v: the state's velocity rows)

to each stage model, exactly, for the velocity (the attitude's share is left out: second order
in the tilt change over a step). The force observer's estimate ŵ already holds the drag at
the current state, about f at stage 0, so every stage's affine term loses B_f·f_0: the model
then predicts ŵ − f_0 + f(x_k), the drag along the horizon, not the drag of now held.
"""

from __future__ import annotations

import numpy as np

from drake_quad.model.dynamics import rotation_matrix
from drake_quad.model.state import ATTITUDE, NUM_STATES, POSITION, VELOCITY

__all__ = ["DragSensitivity", "drag_sensitivity", "force_input_matrix"]


def force_input_matrix(dt: float, mass: float, discretization: str) -> np.ndarray:
    """B_f (12×3): a constant world force's effect on one discrete step of dt (N → state)."""
    Bf = np.zeros((NUM_STATES, 3))
    Bf[VELOCITY, :] = dt / mass * np.eye(3)
    if discretization == "zoh":
        Bf[POSITION, :] = dt**2 / (2.0 * mass) * np.eye(3)
    return Bf


class DragSensitivity:
    """Per body axis i and sample j: the change of the stage model's velocity columns per unit
    c_i (``velocity_columns[i, j]``, 12×3: B_f·F_i,j) and the drag force per unit c_i at the
    reference (``force[i, j]``, 3, N·s); ``Bf`` (12×3). 36 + 3 numbers per axis and sample,
    against the 204 of a packed stage model."""

    def __init__(self, velocity_columns: np.ndarray, force: np.ndarray, Bf: np.ndarray):
        self.velocity_columns, self.force, self.Bf = velocity_columns, force, Bf

    def rows(self, base: np.ndarray, indices: np.ndarray, coefficients) -> np.ndarray:
        """``base[indices]`` (the nominal packed rows of the stages) with the drag of
        ``coefficients`` (3, 1/s) added, as a new array."""
        c = np.asarray(coefficients, float)
        n = NUM_STATES
        rows = base[indices]  # fancy indexing: a copy
        A = rows[:, :n * n].reshape(len(indices), n, n)  # a view into rows
        A[:, :, VELOCITY] += np.tensordot(c, self.velocity_columns[:, indices], axes=1)
        shift = self.Bf @ (c @ self.force[:, indices[0]])
        rows[:, -n:] -= shift  # every stage's affine term (the last 12 of a packed row)
        return rows


def drag_sensitivity(states, *, dt: float, mass: float, discretization: str) -> DragSensitivity:
    """The tables of ``DragSensitivity`` for the reference ``states`` (J×12)."""
    states = np.asarray(states, float)
    J = len(states)
    Bf = force_input_matrix(dt, mass, discretization)
    velocity_columns = np.zeros((3, J, NUM_STATES, 3))
    force = np.zeros((3, J, 3))
    for j, x in enumerate(states):
        R = rotation_matrix(*x[ATTITUDE])
        for i in range(3):
            F = -mass * np.outer(R[:, i], R[:, i])
            velocity_columns[i, j] = Bf @ F
            force[i, j] = F @ x[VELOCITY]
    return DragSensitivity(velocity_columns, force, Bf)

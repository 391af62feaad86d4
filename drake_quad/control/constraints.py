"""The constraint sets 𝕏 and 𝕌 as rows of linear inequalities.

Every consumer (MPC, target selection, terminal set, fallbacks) takes its rows
from here, so they cannot disagree about what "admissible" means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_quad.model.linear_model import LinearModel

__all__ = ["INPUT_CONSTRAINTS", "Polytope", "input_polytope", "project_input", "state_polytope"]

INPUT_CONSTRAINTS = ("box", "rotor")


@dataclass(frozen=True, eq=False)
class Polytope:
    """{z : G z ≤ h}; G (rows × n), h (rows,)."""

    G: np.ndarray
    h: np.ndarray

    def violation(self, z) -> float:
        """Largest violation max(G z − h, 0) over the rows (0 inside)."""
        return float(max(0.0, np.max(self.G @ np.asarray(z, float) - self.h))) if len(self.h) else 0.0

    def violation_many(self, zs) -> np.ndarray:
        """Row-wise largest violation for points stacked as rows of ``zs``."""
        if not len(self.h):
            return np.zeros(len(zs))
        return np.maximum(0.0, np.max(np.asarray(zs, float) @ self.G.T - self.h, axis=1))


def state_polytope(model: LinearModel) -> Polytope:
    """𝕏 in absolute state: rows ±e_i for every finitely bounded state."""
    rows, rhs = [], []
    for i in model.bounded_states:
        if np.isfinite(model.x_upper[i]):
            rows.append(np.eye(model.num_states)[i])
            rhs.append(model.x_upper[i])
        if np.isfinite(model.x_lower[i]):
            rows.append(-np.eye(model.num_states)[i])
            rhs.append(-model.x_lower[i])
    return Polytope(np.array(rows).reshape(-1, model.num_states), np.array(rhs))


def input_polytope(model: LinearModel, kind: str = "box") -> Polytope:
    """𝕌 in absolute input u.

    ``box``: the paper's bounds u_lower ≤ u ≤ u_upper.
    ``rotor``: what four real rotors can do, 0 ≤ Ω_i² ≤ Ω_max² with Ω² = M⁻¹u,
    a polytope in u (it is smaller than the box: the box admits inputs that need
    a negative Ω² on some rotor).
    """
    if kind == "box":
        eye = np.eye(model.num_inputs)
        return Polytope(np.vstack([eye, -eye]), np.concatenate([model.u_upper, -model.u_lower]))
    if kind == "rotor":
        minv = model.params.mixer_inverse
        w2_max = model.params.max_rotor_speed**2
        return Polytope(np.vstack([minv, -minv]), np.concatenate([np.full(4, w2_max), np.zeros(4)]))
    raise ValueError(f"input_constraints: must be one of {INPUT_CONSTRAINTS}; got {kind!r}")


def project_input(model: LinearModel, u, kind: str = "box") -> np.ndarray:
    """The nearest admissible input: clip to the box, or clip Ω² to [0, Ω_max²]
    and mix back for the rotor polytope (exact projection in rotor space)."""
    u = np.asarray(u, dtype=float)
    if kind == "box":
        return np.minimum(np.maximum(u, model.u_lower), model.u_upper)  # cheaper than np.clip
    w2 = np.clip(model.params.mixer_inverse @ u, 0.0, model.params.max_rotor_speed**2)
    return model.params.mixer @ w2

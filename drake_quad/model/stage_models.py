"""Per-stage prediction models x_{k+1} = A_k x_k + B_k u_k + c_k, packed for a port.

The MPC's ``stage_model`` input port (``prediction_model: along_reference``) carries
N stages, each as [A_k (row-major, 12×12), B_k (row-major, 12×4), c_k (12)], in
absolute values (c_k is the affine term: the plant's one-step map at the
linearization point minus A_k x̄_k + B_k ū_k).
"""

from __future__ import annotations

import numpy as np

__all__ = ["pack_stage_models", "stage_model_size", "unpack_stage_models"]


def stage_model_size(horizon: int, num_states: int = 12, num_inputs: int = 4) -> int:
    """Length of the packed vector for ``horizon`` stages."""
    n, m = num_states, num_inputs
    return horizon * (n * n + n * m + n)


def pack_stage_models(A, B, c) -> np.ndarray:
    """A (N×n×n), B (N×n×m), c (N×n) → the flat vector of the ``stage_model`` port."""
    A, B, c = (np.asarray(a, float) for a in (A, B, c))
    N = A.shape[0]
    return np.concatenate([A.reshape(N, -1), B.reshape(N, -1), c.reshape(N, -1)], axis=1).ravel()


def unpack_stage_models(packed, horizon: int, num_states: int = 12, num_inputs: int = 4):
    """The inverse of ``pack_stage_models``: (A, B, c) views into ``packed``."""
    n, m, N = num_states, num_inputs, horizon
    packed = np.asarray(packed, float)
    if packed.size != stage_model_size(N, n, m):
        raise ValueError(f"stage_model: expected {stage_model_size(N, n, m)} numbers for N = {N} stages, "
                         f"got {packed.size}")
    rows = packed.reshape(N, -1)
    A = rows[:, : n * n].reshape(N, n, n)
    B = rows[:, n * n: n * n + n * m].reshape(N, n, m)
    c = rows[:, n * n + n * m:]
    return A, B, c

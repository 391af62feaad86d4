"""A MathematicalProgram read into one sparse QP: ``compile_sparse_qp`` and ``SparseQp``.

``compile_sparse_qp(prog)`` reads any program made of quadratic/linear costs, linear
(equality) constraints and bounding boxes from its bindings (``Q()``, ``b()``,
``get_sparse_A()``, the bounds) into ``min ½zᵀPz + qᵀz + constant  s.t.  lower ≤ A z ≤ upper``
over all its variables, in the program's order. Lorentz cones are kept aside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["SparseQp", "compile_sparse_qp"]

ROW_KINDS = ("linear_equality", "linear", "bounding_box")


@dataclass(frozen=True, eq=False)
class SparseQp:
    """min ½zᵀPz + qᵀz + constant  s.t.  lower ≤ A z ≤ upper, z = the program's variables in order.

    P (nz×nz, symmetric, csc), q (nz,), A (rows×nz, csc), lower/upper (rows,).
    rows: for each kind ("linear_equality", "linear", "bounding_box"), one slice of A's
        rows per binding, in the program's order (a bounding box gets a row per finitely
        bounded variable, in the binding's variable order).
    cones: the Lorentz cones, not part of the QP: (A (dense), b, variable indices) each,
        meaning ‖(A z_idx + b)[1:]‖ ≤ (A z_idx + b)[0].
    """

    P: sp.csc_matrix
    q: np.ndarray
    constant: float
    A: sp.csc_matrix
    lower: np.ndarray
    upper: np.ndarray
    rows: dict
    cones: tuple

    @property
    def num_vars(self) -> int:
        return self.P.shape[0]

    def cost(self, z) -> float:
        """The objective at z."""
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self.constant)


def compile_sparse_qp(prog, *, dense_bindings=()) -> SparseQp:
    """Read a program's costs and constraints into a SparseQp.

    Args:
        prog: a MathematicalProgram with quadratic and linear costs, linear equality,
            linear and bounding-box constraints (and Lorentz cones, kept aside).
        dense_bindings: indices into ``prog.linear_equality_constraints()`` whose every
            matrix entry is kept as a structural nonzero (zeros included), so that their
            values can later change in place.

    Raises:
        ValueError: for a cost or constraint of another kind (it would be silently lost).
    """
    _refuse_unsupported(prog)
    P, q, constant = _costs(prog)
    rows = _RowBlocks(prog.num_vars())
    _add_equality_rows(prog, rows, set(dense_bindings))
    _add_inequality_rows(prog, rows)
    _add_box_rows(prog, rows)
    A, lower, upper = rows.assemble()
    return SparseQp(P=P, q=q, constant=constant, A=A, lower=lower, upper=upper, rows=rows.slices,
                    cones=_lorentz_cones(prog))


def _variable_indices(prog, binding) -> np.ndarray:
    return np.asarray(prog.FindDecisionVariableIndices(binding.variables()))


def _refuse_unsupported(prog) -> None:
    unsupported = [name for name, items in (
        ("generic costs", prog.generic_costs()), ("generic constraints", prog.generic_constraints()),
        ("quadratic constraints", prog.quadratic_constraints()),
        ("rotated Lorentz cones", prog.rotated_lorentz_cone_constraints()),
        ("positive semidefinite constraints", prog.positive_semidefinite_constraints()),
        ("exponential cones", prog.exponential_cone_constraints())) if items]
    if unsupported:
        raise ValueError(f"compile_sparse_qp: the program has {', '.join(unsupported)}, which a QP cannot hold")


def _costs(prog) -> tuple[sp.csc_matrix, np.ndarray, float]:
    """P, q and the constant of the sum of the program's quadratic and linear costs."""
    nz = prog.num_vars()
    rows, cols, vals = [np.zeros(0, int)], [np.zeros(0, int)], [np.zeros(0)]
    q, constant = np.zeros(nz), 0.0
    for binding in prog.quadratic_costs():
        idx, ev = _variable_indices(prog, binding), binding.evaluator()
        r, c = np.meshgrid(idx, idx, indexing="ij")
        rows.append(r.ravel()), cols.append(c.ravel()), vals.append(ev.Q().ravel())
        np.add.at(q, idx, ev.b())
        constant += ev.c()
    for binding in prog.linear_costs():
        np.add.at(q, _variable_indices(prog, binding), binding.evaluator().a())
        constant += binding.evaluator().b()
    P = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nz, nz))
    return P, q, float(constant)


class _RowBlocks:
    """The constraint rows collected binding by binding, assembled into one csc matrix at the end."""

    def __init__(self, num_vars: int):
        self.num_vars, self.count = num_vars, 0
        self.triplets, self.lower, self.upper = [], [], []
        self.slices = {kind: [] for kind in ROW_KINDS}

    def add(self, kind: str, A_local, idx, lb, ub, *, dense: bool = False) -> None:
        """Rows lb ≤ A_local z[idx] ≤ ub; ``dense`` keeps every entry of A_local as a structural nonzero."""
        if dense:
            full = np.asarray(A_local)
            rr, cc = np.meshgrid(np.arange(full.shape[0]), np.arange(full.shape[1]), indexing="ij")
            A_local = sp.coo_matrix((full.ravel(), (rr.ravel(), cc.ravel())), shape=full.shape)
        else:
            A_local = sp.coo_matrix(A_local)
        self.triplets.append((A_local.row + self.count, idx[A_local.col], A_local.data))
        self.slices[kind].append(slice(self.count, self.count + A_local.shape[0]))
        self.lower.append(np.asarray(lb, float)), self.upper.append(np.asarray(ub, float))
        self.count += A_local.shape[0]

    def assemble(self) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        # One COO → CSC conversion: it keeps explicit zeros (the dense bindings' pattern), where
        # sparse sums would drop them.
        parts = [(np.zeros(0, int), np.zeros(0, int), np.zeros(0)), *self.triplets]
        r, c, v = (np.concatenate(p) for p in zip(*parts, strict=True))
        A = sp.coo_matrix((v, (r, c)), shape=(self.count, self.num_vars)).tocsc()
        A.sort_indices()
        return A, np.concatenate([np.zeros(0), *self.lower]), np.concatenate([np.zeros(0), *self.upper])


def _add_equality_rows(prog, rows: _RowBlocks, dense: set) -> None:
    for i, binding in enumerate(prog.linear_equality_constraints()):
        ev = binding.evaluator()
        A_local = ev.GetDenseA() if i in dense else ev.get_sparse_A()
        rows.add("linear_equality", A_local, _variable_indices(prog, binding), ev.lower_bound(), ev.upper_bound(),
                 dense=i in dense)


def _add_inequality_rows(prog, rows: _RowBlocks) -> None:
    for binding in prog.linear_constraints():
        ev = binding.evaluator()
        rows.add("linear", ev.get_sparse_A(), _variable_indices(prog, binding), ev.lower_bound(), ev.upper_bound())


def _add_box_rows(prog, rows: _RowBlocks) -> None:
    """A row per finitely bounded variable of each bounding box."""
    for binding in prog.bounding_box_constraints():
        ev, idx = binding.evaluator(), _variable_indices(prog, binding)
        lb, ub = ev.lower_bound(), ev.upper_bound()
        finite = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        rows.add("bounding_box", sp.eye(len(idx), format="csr")[finite], idx, lb[finite], ub[finite])


def _lorentz_cones(prog) -> tuple:
    return tuple((np.asarray(b.evaluator().A().todense()), np.asarray(b.evaluator().b()), _variable_indices(prog, b))
                 for b in prog.lorentz_cone_constraints())

"""Disturbance observers: the paper's output model and a force (input) model.

Both publish their estimate as a direct-feedthrough output computed from this
tick's measurements and store it at the tick's update, so the target selection
and the MPC of a tick use the estimate that includes that tick's measurement
(one tick of the diagram is one pass of Algorithm 1; docs/architecture.md).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.model.linear_model import LinearModel
from drake_quad.model.stage_models import pack_stage_models, unpack_stage_models

__all__ = [
    "DisturbanceObserver",
    "InputDisturbanceObserver",
    "observer_gain",
]


def _three_vector():
    return AbstractValue.Make(BasicVector(3))


def observer_gain(L, size: int = 3, field: str = "L") -> np.ndarray:
    """L as a size×size matrix (a scalar means L·I), checked: every eigenvalue of
    I − L strictly inside the unit disk, so the estimation error converges."""
    if isinstance(L, (bool, str, bytes)) or L is None:
        raise ValueError(f"{field}: must be a number or a {size}x{size} matrix, got {L!r}")
    try:
        arr = np.asarray(L, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: must be a number or a {size}x{size} matrix, got {L!r}") from None
    if arr.ndim == 0:
        if not np.isfinite(arr):
            raise ValueError(f"{field}: must be finite, got {L!r}")
        arr = float(arr) * np.eye(size)
    arr = v.finite_matrix(field, arr, (size, size))
    radius = float(np.max(np.abs(np.linalg.eigvals(np.eye(size) - arr))))
    if radius >= 1.0:
        raise ValueError(
            f"{field}: the eigenvalues of I − L must lie strictly inside the unit disk "
            f"(spectral radius {radius:.4g}); for L = l·I that is 0 < l < 2")
    return arr


class DisturbanceObserver(LeafSystem):
    """The paper's Luenberger observer of an output disturbance, d̂⁺ = d̂ + L(y − C·x − d̂).

    .. pydrake_system::

        name: DisturbanceObserver
        input_ports:
        - y
        - state
        output_ports:
        - d_hat

    Input ports:
        y (3): measured output, m.
        state (12): plant state (the paper's MPC is state feedback).

    Output ports:
        d_hat (3): the estimate after this tick's measurement, m (direct feedthrough).

    Discrete state: the estimate of the previous tick (initially ``initial_estimate``).

    Args:
        model: gives C.
        L: gain (3×3 or a scalar l for l·I), eigenvalues of I − L inside the unit disk.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, L=0.1, *, initial_estimate=(0.0, 0.0, 0.0)):
        super().__init__()
        self.L = observer_gain(L)
        self._C = np.asarray(model.C, float)
        self._innovation, self._correction = np.empty(3), np.empty(3)  # scratch, made once
        self._y = self.DeclareVectorInputPort("y", 3)
        self._x = self.DeclareVectorInputPort("state", model.num_states)
        self._s = self.DeclareDiscreteState(np.array(v.finite_vector("initial_estimate", initial_estimate, 3)))
        self._d_hat = self.DeclareVectorOutputPort("d_hat", 3, weak_calc(self._calc_d_hat))
        self.DeclarePeriodicDiscreteUpdateEvent(model.dt, 0.0, self._update)

    def _calc_d_hat(self, context, output):
        output.SetFromVector(self._estimate(context))

    def get_input_port_y(self):
        return self.GetInputPort("y")

    def get_input_port_state(self):
        return self.GetInputPort("state")

    def get_output_port_d_hat(self):
        return self.GetOutputPort("d_hat")

    def _estimate(self, context):
        """d + L(y − C·x − d), in the scratch buffers (valid until the next call)."""
        y = v.finite_port_value("DisturbanceObserver", "y", self._y.Eval(context))
        x = v.finite_port_value("DisturbanceObserver", "state", self._x.Eval(context))
        d = context.get_discrete_state(self._s).get_value()
        e, out = self._innovation, self._correction
        np.matmul(self._C, x, out=e)
        np.subtract(y, e, out=e)
        e -= d
        np.matmul(self.L, e, out=out)
        out += d
        return out

    def _update(self, context, discrete_state):
        # The tick's estimate is the d_hat output's cached value (computed from the same
        # context, before the update): no second evaluation.
        discrete_state.get_mutable_vector(self._s).SetFromVector(self._d_hat.Eval(context))


class InputDisturbanceObserver(LeafSystem):
    """Beyond the paper: estimates a constant world-frame force w in
    x⁺ = A x + B u + c + B_force w from the one-step prediction error of the state,

        ŵ⁺ = ŵ + L·B_force⁺ (x_t − A x_{t−1} − B u_{t−1} − c − B_force ŵ),

    B_force⁺ the pseudo-inverse, (A, B, c) the hover model (c = x_op − A x_op − B u_op), or,
    with ``along_reference``, the stage model the controller predicted the last step with
    (read from the ``stage_model`` port each tick and kept for the next one), so that the
    estimate and the MPC's prediction use one model. For the linear model the error obeys
    e⁺ = (I − L) e. It absorbs whatever makes the measured motion differ from the
    model's (wind, a wrong mass or inertia), and the MPC and target selection
    then compensate it: offset-free for force disturbances, which the output model
    cannot see.

    With ``thrust_offset`` the disturbance is instead a horizontal world-frame force
    (w_x, w_y) and a thrust offset δT (N) in the plant's x⁺ = A x + B(u + [δT, 0, 0, 0]) + c
    + B_force [w_x, w_y, 0], with E = [B_force e_x, B_force e_y, B e_u1] in place of B_force.
    A mass error is such an offset (the thrust the plant needs differs from the model's by
    the mass ratio): on an accelerating reference its effect turns with the thrust, which a
    constant world-frame force cannot follow. A vertical world force (rarer than a mass
    error) is then seen as a thrust offset, which is the same thing in hover. (Estimating
    both a vertical force and δT is ill-posed: in hover their columns are parallel, and a
    pseudo-inverse divides by the small angle between them.) E is well conditioned at any
    attitude: the thrust is never horizontal.

    .. pydrake_system::

        name: InputDisturbanceObserver
        input_ports:
        - state
        - u
        - stage_model (along_reference only)
        output_ports:
        - d_hat
        - input_disturbance (thrust_offset only)

    The force is detectable from full-state measurements when
    rank [I − A, −B_force; I, 0] = 15 (checked on the hover model; ValueError otherwise).

    Input ports:
        state (12): plant state.
        u (4): the input applied over the last period (the controller's held output).
        stage_model (12·12 + 12·4 + 12): with ``along_reference``, the model of the step that
            starts now, [A (row-major), B (row-major), c] (ReferenceLinearization's
            ``first_stage_model``).

    Output ports:
        d_hat (3): the force estimate ŵ, N (direct feedthrough; zero until two
            states have been seen).
        input_disturbance (4): with ``thrust_offset``, [δT̂, 0, 0, 0] (N), for the MPC's and
            the tracking reference's ``input_disturbance`` ports (d_hat is then [ŵ_x, ŵ_y, 0]).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, model: LinearModel, L=0.1, *, along_reference: bool = False, thrust_offset: bool = False):
        super().__init__()
        n, m = model.num_states, model.num_inputs
        A, B, Bf = (np.asarray(a) for a in (model.A, model.B, model.B_force))
        detect = np.block([[np.eye(n) - A, -Bf], [np.eye(n), np.zeros((n, 3))]])
        if np.linalg.matrix_rank(detect) < n + 3:
            raise ValueError("model: the force disturbance is not detectable (rank [I − A, −B_force; I, 0] < 15)")
        self._thrust = bool(thrust_offset)
        self._nd = 3  # [w_x, w_y, w_z], or [w_x, w_y, δT] with thrust_offset
        self.L = observer_gain(L)
        self._n, self._m, self._Bf = n, m, np.ascontiguousarray(Bf, float)
        self._along = bool(along_reference)
        c_hover = model.x_op - A @ model.x_op - B @ model.u_op
        self._hover_model = tuple(np.ascontiguousarray(a, float) for a in (A, B, c_hover))
        # The gain on the prediction error and the disturbance's input matrix: constant with the
        # hover model (made once here), per tick along the reference (from the stored stage model).
        self._E_hover = self._disturbance_matrix(B)
        self._gain_hover = self.L @ np.linalg.pinv(self._E_hover)
        self._pred, self._tmp, self._out = np.empty(n), np.empty(n), np.empty(self._nd)  # scratch, made once
        self._du, self._force = np.zeros(m), np.zeros(3)  # [δT̂, 0, 0, 0] and [ŵ_x, ŵ_y, 0]
        hover = pack_stage_models(A[None], B[None], c_hover[None])
        self._x = self.DeclareVectorInputPort("state", n)
        self._u = self.DeclareVectorInputPort("u", m)
        self._stage = self.DeclareVectorInputPort("stage_model", hover.size) if along_reference else None
        # [x_{t−1} (12), d̂ (3), have_previous (1), the model of the step from t−1 (A, B, c)]
        self._s = self.DeclareDiscreteState(np.concatenate([np.zeros(n + self._nd + 1), hover]))
        # d̂ after this tick's measurement is computed once per tick: the update reads the d_hat
        # output's cached value, or, with thrust_offset (two outputs need it), a cache entry's.
        # (Its index, not the CacheEntry: a system holding that object is never freed.)
        self._estimate_index = None
        if self._thrust:
            self._estimate_index = self.DeclareCacheEntry(
                "estimate", ValueProducer(allocate=_three_vector, calc=weak_calc(self._calc_estimate_entry)),
                {self.all_sources_ticket()}).cache_index()
        self._d_hat = self.DeclareVectorOutputPort("d_hat", 3, weak_calc(self._calc_force))
        if self._thrust:
            self.DeclareVectorOutputPort("input_disturbance", m, weak_calc(self._calc_input_disturbance))
        self.DeclarePeriodicDiscreteUpdateEvent(model.dt, 0.0, self._update)

    def _disturbance_matrix(self, B) -> np.ndarray:
        """E (12×3): B_force, or [B_force e_x, B_force e_y, B e_u1] with thrust_offset."""
        if not self._thrust:
            return self._Bf
        return np.column_stack([self._Bf[:, :2], B[:, 0]])

    def get_input_port_state(self):
        return self.GetInputPort("state")

    def get_input_port_u(self):
        return self.GetInputPort("u")

    def get_input_port_stage_model(self):
        if self._stage is None:
            raise RuntimeError("InputDisturbanceObserver: the stage_model port exists only with along_reference")
        return self._stage

    def get_output_port_d_hat(self):
        return self.GetOutputPort("d_hat")

    def get_output_port_input_disturbance(self):
        if not self._thrust:
            raise RuntimeError("InputDisturbanceObserver: the input_disturbance port exists only with thrust_offset")
        return self.GetOutputPort("input_disturbance")

    def _calc_force(self, context, output):
        if self._thrust:
            d, force = self._estimate(context), self._force
            force[0], force[1] = d[0], d[1]
            output.SetFromVector(force)
        else:
            output.SetFromVector(self._compute_estimate(context))

    def _calc_input_disturbance(self, context, output):
        du = self._du
        du[0] = self._estimate(context)[2]
        output.SetFromVector(du)

    def _estimate(self, context) -> np.ndarray:
        """d̂ after this tick's measurement: ŵ, or [ŵ_x, ŵ_y, δT̂] with thrust_offset (cached:
        one evaluation per tick)."""
        if self._thrust:
            return self.get_cache_entry(self._estimate_index).Eval(context).get_value()
        return self._d_hat.Eval(context)

    def _calc_estimate_entry(self, context, value):
        value.get_mutable_value().SetFromVector(self._compute_estimate(context))

    def _compute_estimate(self, context) -> np.ndarray:
        """d + G (x_t − (A x_{t−1} + B u_{t−1} + c + E d)), G = L·E⁺, in the scratch buffers
        (valid until the next call)."""
        s = context.get_discrete_state(self._s).get_value()
        n, nd = self._n, self._nd
        x_prev, d, have_previous = s[:n], s[n:n + nd], s[n + nd]
        if not have_previous:
            return d
        x = v.finite_port_value("InputDisturbanceObserver", "state", self._x.Eval(context))
        u = v.finite_port_value("InputDisturbanceObserver", "u", self._u.Eval(context))
        if self._along:
            (A,), (B,), (c,) = unpack_stage_models(s[n + nd + 1:], 1, n, self._m)
            E = self._disturbance_matrix(B)
            gain = self._gain_hover if E is self._Bf else self.L @ np.linalg.pinv(E)
        else:
            A, B, c = self._hover_model
            E, gain = self._E_hover, self._gain_hover
        pred, tmp, out = self._pred, self._tmp, self._out
        np.matmul(A, x_prev, out=pred)
        pred += np.matmul(B, u, out=tmp)
        pred += c
        pred += np.matmul(E, d, out=tmp)
        np.subtract(x, pred, out=pred)
        np.matmul(gain, pred, out=out)
        out += d
        return out

    def _update(self, context, discrete_state):
        x = v.finite_port_value("InputDisturbanceObserver", "state", self._x.Eval(context))
        v.finite_port_value("InputDisturbanceObserver", "u", self._u.Eval(context))  # also on the first tick
        n, nd = self._n, self._nd
        state = discrete_state.get_mutable_vector(self._s).get_mutable_value()
        # Written in place: [x_t, d̂_t, 1, the model of the step from t] (kept with the hover model).
        estimate = self._estimate(context)
        state[:n] = x
        state[n:n + nd] = estimate
        state[n + nd] = 1.0
        if self._stage is not None:
            state[n + nd + 1:] = v.finite_port_value("InputDisturbanceObserver", "stage_model",
                                                     self._stage.Eval(context))

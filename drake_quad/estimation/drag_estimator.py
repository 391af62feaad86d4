"""RotorDragEstimator: the rotor-drag coefficients, identified from the force estimate.

Linear rotor drag (Faessler, Franchi, Scaramuzza 2018) is the force f = −m·R·diag(c)·Rᵀ·v,
linear in the coefficients c (1/s) with a regressor the state gives:

    f = G(x)·[c_h, c_z],   G = −m·[(r₁r₁ᵀ + r₂r₂ᵀ)·v,  r₃r₃ᵀ·v]   (3×2; r_i = R·e_i, a symmetric
                                                                   rotor: c_x = c_y = c_h).

The force observer (``InputDisturbanceObserver``) estimates the whole external force ŵ, drag
included. Its estimate at tick t is the force of the step from t − 1 to t, so it is regressed,
component by component, on G at the step's midpoint, together with a slowly varying remainder
w (the wind, a mass error's share):

    ŵ_t ≈ w + G((x_{t−1} + x_t)/2)·c,

by exponentially weighted least squares (memory τ: weight e^(−dt/τ) per step) with a ridge
on c (prior c = 0 with std ``prior_std``): what velocity does not excite stays at zero, so a
hover or a straight line at constant speed leaves ĉ = 0, and a curve identifies it within a
lap. ĉ is clipped to [0, MAX_COEFFICIENT]. With the thrust offset the observer's vertical
component is the thrust deficit's (not a force): only x and y are used then.

The controller uses ĉ through ``ReferenceLinearization``'s ``drag_coefficient`` port: the
drag's change along the horizon enters every stage model (docs/choices.md).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_quad.io import validation as v
from drake_quad.model.dynamics import rotation_matrix
from drake_quad.model.params import QuadrotorParams, params_or_default
from drake_quad.model.state import ATTITUDE, NUM_STATES, VELOCITY

__all__ = ["MAX_COEFFICIENT", "RotorDragEstimator", "drag_regressor"]

MAX_COEFFICIENT = 5.0  # 1/s: beyond any rotor drag measured on a quadrotor (0.2–0.6 typical)
# The force estimate's noise the ridge is scaled by (N): the observer's steady misfit on
# nominal flights is 1e-4–8e-3 N (docs/choices.md, the observer's model error).
_FORCE_NOISE = 0.01


def drag_regressor(x, mass: float) -> np.ndarray:
    """G (3×2) with f = G·[c_h, c_z] for the state x (12): the drag force per unit coefficient, N·s."""
    R = rotation_matrix(*x[ATTITUDE])
    v_ = np.asarray(x[VELOCITY], float)
    along = R.T @ v_  # body-frame velocity
    horizontal = R[:, 0] * along[0] + R[:, 1] * along[1]
    vertical = R[:, 2] * along[2]
    return -mass * np.column_stack([horizontal, vertical])


class RotorDragEstimator(LeafSystem):
    """The rotor-drag coefficients ĉ (see the module docstring), updated every dt.

    .. pydrake_system::

        name: RotorDragEstimator
        input_ports:
        - state
        - d_hat
        output_ports:
        - drag_coefficient

    Input ports:
        state (12): the state the observer reads (position m, velocity m/s, φ θ ψ rad, body rates rad/s).
        d_hat (3): the force observer's estimate ŵ, N (world frame).

    Output ports:
        drag_coefficient (3): [ĉ_h, ĉ_h, ĉ_z], 1/s, held between updates (zero at first).

    Args:
        dt: the control period, s (the observer's).
        params: the controller's quadrotor (its mass).
        memory: τ, s: the least squares' memory (finite, > dt).
        prior_std: the coefficients' prior std, 1/s (finite, > 0): smaller keeps ĉ nearer 0.
        horizontal_only: use only ŵ's x and y (the observer's z is the thrust offset's).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, *, dt: float, params: QuadrotorParams | None = None, memory: float = 5.0,
                 prior_std: float = 0.1, horizontal_only: bool = True):
        super().__init__()
        with v.as_config_error():
            self.dt = v.positive_finite("dt", dt)
            self.memory = v.positive_finite("memory", memory)
            self.prior_std = v.positive_finite("prior_std", prior_std)
        self.params = params_or_default(params)
        if self.memory <= self.dt:
            raise v.ConfigError(f"memory: must be longer than one control period dt = {self.dt:g} s, "
                                f"got {self.memory:g}")
        nw = 2 if horizontal_only else 3  # the components of ŵ used
        p = nw + 2  # θ = [w (nw), c_h, c_z]
        self._nw, self._p = nw, p
        self._forget = math.exp(-self.dt / self.memory)
        # The ridge on c only (w is free; 1e-12 keeps the matrix regular), made once.
        ridge = np.full(p, 1e-12)
        ridge[nw:] = (_FORCE_NOISE / self.prior_std) ** 2
        self._ridge = np.diag(ridge)
        self._H = np.zeros((nw, p))  # the regressor [I, G], its G part written per tick
        self._H[:, :nw] = np.eye(nw)
        self._x = self.DeclareVectorInputPort("state", NUM_STATES)
        self._d = self.DeclareVectorInputPort("d_hat", 3)
        # [S (p×p), b (p), x_{t−1} (12), have_previous]; ĉ is its own state (the output port's)
        self._s = self.DeclareDiscreteState(np.zeros(p * p + p + NUM_STATES + 1))
        self._c = self.DeclareDiscreteState(np.zeros(3))
        self.DeclareStateOutputPort("drag_coefficient", self._c)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, self._update)

    def get_input_port_state(self):
        return self._x

    def get_input_port_d_hat(self):
        return self._d

    def get_output_port_drag_coefficient(self):
        return self.GetOutputPort("drag_coefficient")

    def _update(self, context, discrete_state):
        p, nw = self._p, self._nw
        s = discrete_state.get_mutable_vector(self._s).get_mutable_value()
        x = v.finite_port_value("RotorDragEstimator", "state", self._x.Eval(context))
        d = v.finite_port_value("RotorDragEstimator", "d_hat", self._d.Eval(context))
        S = s[:p * p].reshape(p, p)
        b = s[p * p:p * p + p]
        x_prev = s[p * p + p:p * p + p + NUM_STATES]
        have_previous = s[p * p + p + NUM_STATES]
        if have_previous:
            H = self._H
            H[:, nw:] = drag_regressor(0.5 * (x_prev + x), self.params.mass)[:nw]
            S *= self._forget
            S += H.T @ H
            b *= self._forget
            b += H.T @ d[:nw]
            theta = np.linalg.solve(S + self._ridge, b)
            c_h, c_z = (min(max(float(c), 0.0), MAX_COEFFICIENT) for c in theta[nw:])
            discrete_state.get_mutable_vector(self._c).SetFromVector([c_h, c_h, c_z])
        x_prev[:] = x
        s[p * p + p + NUM_STATES] = 1.0

"""The plant linearized along a known reference: one discrete affine model per sample time.

    x_{j+1} ≈ A_j x_j + B_j u_j + c_j     near (x̄_j, ū_j), the reference at t_j = t_0 + j·dt,

from Drake itself, as the hover model is (``linear_model.hover_linear_model``): the plant
is discretized by ``DiscreteTimeApproximation`` (one explicit-Euler step of dt, eq. (5), or
the exact zero-order hold of its continuous linearization) and linearized there by
``FirstOrderTaylorApproximation``'s computation (AutoDiffXd), giving the affine term c_j =
F(x̄_j, ū_j) − A_j x̄_j − B_j ū_j: the reference's one-step defect is inside it, since
F(x̄_j, ū_j) − x̄_{j+1} need not vanish for a discrete step of a continuous reference.

``ReferenceLinearization`` serves the precomputed table to ``MpcController``'s
``stage_model`` port (``prediction_model: along_reference``): at tick time t, stage k gets
the model of sample round((t − t_0)/dt) + k (the last sample beyond the table's end).
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.systems.analysis import DiscreteTimeApproximation, SimulatorConfig
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.primitives import AffineSystem
from scipy.linalg import expm

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.io.blas_threads import single_blas_thread
from drake_quad.model.batch_dual import DUAL_OPS, jacobian_batch
from drake_quad.model.dynamics import plant_constants, quadrotor_rhs
from drake_quad.model.linear_model import DISCRETIZATIONS
from drake_quad.model.params import QuadrotorParams, params_or_default
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.model.stage_models import pack_stage_models, stage_model_size
from drake_quad.model.state import NUM_INPUTS, NUM_STATES
from drake_quad.reference.drag_stage_models import drag_sensitivity

__all__ = ["ReferenceLinearization", "linearize_along", "linearize_along_drake"]


def _checked(states, inputs, dt, discretization):
    states = np.asarray(states, float)
    inputs = np.asarray(inputs, float)
    if states.ndim != 2 or states.shape[1] != NUM_STATES or inputs.shape != (len(states), NUM_INPUTS):
        raise ValueError(f"states, inputs: must be J×{NUM_STATES} and J×{NUM_INPUTS}, "
                         f"got {states.shape} and {inputs.shape}")
    if not (np.isfinite(states).all() and np.isfinite(inputs).all()):
        raise ValueError("states, inputs: every entry must be finite")
    dt = v.positive_finite("dt", dt)
    v.one_of("discretization", discretization, DISCRETIZATIONS)
    return states, inputs, dt


@single_blas_thread()  # a batch of small exponentials: threads only wait for each other
def linearize_along(states, inputs, *, dt: float, params: QuadrotorParams | None = None,
                    discretization: str = "euler") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete affine models of the plant at each (state, input) pair of a reference.

    What ``FirstOrderTaylorApproximation`` computes (``linearize_along_drake`` does exactly
    that, one sample at a time; the tests hold the two together to 1e-12), for all J samples
    at once: the plant's own equations (``dynamics.quadrotor_rhs``, the code the plant runs)
    are evaluated on forward-mode duals seeded with [x̄_j, ū_j] over the whole batch
    (``batch_dual``), which gives f(x̄_j, ū_j) and its Jacobians A_c, B_c as AutoDiffXd does.
    Euler: A_j = I + dt·A_c, B_j = dt·B_c (one explicit-Euler step of dt, eq. (5)); ZOH: the
    exact discretization of the continuous affine model, exp(dt·[A_c B_c f0; 0 0 0]) (what
    Drake's ``DiscreteTimeApproximation`` of an ``AffineSystem`` computes), for the whole batch in
    one call. Then c_j = F(x̄_j, ū_j) − A_j x̄_j − B_j ū_j in either case.

    Args:
        states (J×12), inputs (J×4): the reference's absolute states and inputs.
        dt: the sampling period, s (> 0).
        params: the quadrotor the controller believes in (default: the paper's).
        discretization: "euler" (eq. (5)) or "zoh", as for the hover model.

    Returns:
        A (J×12×12), B (J×12×4), c (J×12): x⁺ ≈ A_j x + B_j u + c_j near sample j.
    """
    states, inputs, dt = _checked(states, inputs, dt, discretization)
    k = plant_constants(QuadrotorParams() if params is None else params)
    n, m = NUM_STATES, NUM_INPUTS

    def rhs(z):
        return quadrotor_rhs(DUAL_OPS, z[:n], z[n:], None, k)

    f, jac = jacobian_batch(rhs, np.hstack([states, inputs]))
    J = len(states)
    if discretization == "euler":
        A = np.eye(n) + dt * jac[:, :, :n]
        B = dt * jac[:, :, n:]
        F = states + dt * f
    else:
        A_c, B_c = jac[:, :, :n], jac[:, :, n:]
        f0 = f - _apply(A_c, states) - _apply(B_c, inputs)
        M = np.zeros((J, n + m + 1, n + m + 1))
        M[:, :n, :n], M[:, :n, n:n + m], M[:, :n, n + m] = A_c, B_c, f0
        E = expm(dt * M)
        A, B, c = E[:, :n, :n], E[:, :n, n:n + m], E[:, :n, n + m]
        return np.ascontiguousarray(A), np.ascontiguousarray(B), np.ascontiguousarray(c)
    c = F - _apply(A, states) - _apply(B, inputs)
    return A, B, c


def _apply(M, x):
    """M_j @ x_j for every j: (J×p×q), (J×q) → (J×p)."""
    return np.matmul(M, x[:, :, None])[:, :, 0]


def linearize_along_drake(states, inputs, *, dt: float, params: QuadrotorParams | None = None,
                          discretization: str = "euler") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``linearize_along`` computed by Drake itself, one sample at a time (the oracle it is tested
    against; 0.4–0.7 ms per sample, about 100× slower).

    The plant is discretized by ``DiscreteTimeApproximation`` (explicit Euler over dt) or left
    continuous (ZOH), converted to AutoDiffXd once, and evaluated per sample on values seeded
    with [x̄_j, ū_j]: the gradient is (A, B) and the value gives the affine term; the ZOH model is
    Drake's ``DiscreteTimeApproximation`` of that continuous affine system.
    """
    states, inputs, dt = _checked(states, inputs, dt, discretization)
    plant = QuadrotorPlant(QuadrotorParams() if params is None else params)
    euler = discretization == "euler"
    if euler:
        config = SimulatorConfig(integration_scheme="explicit_euler", max_step_size=dt, use_error_control=False)
        system = DiscreteTimeApproximation(plant, dt, config).ToAutoDiffXd()
    else:
        system = plant.ToAutoDiffXd()
    context = system.CreateDefaultContext()
    # By index: the converted DiscreteTimeApproximation renames its ports (wrapped_u, …).
    u_port, force_port = system.get_input_port(0), system.get_input_port(1)
    force_port.FixValue(context, np.array([AutoDiffXd(0.0)] * 3))
    J = len(states)
    A = np.empty((J, NUM_STATES, NUM_STATES))
    B = np.empty((J, NUM_STATES, NUM_INPUTS))
    c = np.empty((J, NUM_STATES))
    for j in range(J):
        seeded = InitializeAutoDiff(np.concatenate([states[j], inputs[j]])).ravel()
        u_port.FixValue(context, seeded[NUM_STATES:])
        if euler:
            context.SetDiscreteState(seeded[:NUM_STATES])
            out = system.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
        else:
            context.SetContinuousState(seeded[:NUM_STATES])
            out = system.EvalTimeDerivatives(context).CopyToVector()
        gradient, value = ExtractGradient(out), ExtractValue(out).ravel()
        Aj, Bj = gradient[:, :NUM_STATES], gradient[:, NUM_STATES:]
        cj = value - Aj @ states[j] - Bj @ inputs[j]
        if not euler:
            zoh = DiscreteTimeApproximation(AffineSystem(Aj, Bj, cj, np.eye(NUM_STATES), np.zeros((NUM_STATES, 4)),
                                                         np.zeros(NUM_STATES)), dt)
            Aj, Bj, cj = zoh.A(), zoh.B(), zoh.f0()
        A[j], B[j], c[j] = Aj, Bj, cj
    return A, B, c


class ReferenceLinearization(LeafSystem):
    """Per-stage prediction models along a reference, for MpcController's ``stage_model`` port.

    .. pydrake_system::

        name: ReferenceLinearization
        input_ports:
        - drag_coefficient
        output_ports:
        - stage_model
        - first_stage_model

    Input ports:
        drag_coefficient (3): estimated rotor-drag coefficients per body axis, 1/s
            (``RotorDragEstimator``); optional: no drag when not connected. Each stage model
            then carries the drag's change along the horizon (``drag_stage_models``).

    Output ports:
        stage_model (N·(12·12 + 12·4 + 12)): at time t, stage k = 0…N−1 is the model of
            sample j = round((t − t_0)/dt) + k (clipped to the table), packed by
            ``stage_models.pack_stage_models``. It depends on time (and the drag coefficients).
        first_stage_model (12·12 + 12·4 + 12): stage 0 alone (the step that starts now), for
            an observer that predicts with the controller's model (without the drag, which the
            observer's force estimate holds).

    Args:
        times (J,): the sample times t_0 + j·dt, s (uniform, step dt).
        states (J×12), inputs (J×4): the reference there (absolute).
        dt: the control period, s. horizon: N.
        params, discretization: as for ``linearize_along`` (the controller's quadrotor).

    The table is computed once, here (``linearize_along``); a tick only slices it.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, times, states, inputs, *, dt: float, horizon: int, params: QuadrotorParams | None = None,
                 discretization: str = "euler"):
        super().__init__()
        times = np.asarray(times, float)
        self.dt = v.positive_finite("dt", dt)
        self.horizon = v.positive_int("horizon", horizon)
        if times.ndim != 1 or len(times) < 1 or not np.isfinite(times).all():
            raise ValueError("times: must be a non-empty list of finite sample times, s")
        if len(times) > 1 and not np.allclose(np.diff(times), self.dt, rtol=1e-9, atol=1e-9):
            raise ValueError(f"times: must be uniform with step dt = {self.dt} s")
        self.t0 = float(times[0])
        self.A, self.B, self.c = linearize_along(states, inputs, dt=self.dt, params=params,
                                                 discretization=discretization)
        # One packed row per sample: a tick takes N consecutive rows.
        self._rows = pack_stage_models(self.A, self.B, self.c).reshape(len(times), -1)
        self._drag = drag_sensitivity(states, dt=self.dt, mass=params_or_default(params).mass,
                                      discretization=discretization)
        self._drag_port = self.DeclareVectorInputPort("drag_coefficient", 3)
        self.DeclareVectorOutputPort("stage_model", BasicVector(stage_model_size(self.horizon)), weak_calc(self._calc),
                                     prerequisites_of_calc={self.time_ticket(),
                                                            self.input_port_ticket(self._drag_port.get_index())})
        self.DeclareVectorOutputPort("first_stage_model", BasicVector(stage_model_size(1)),
                                     weak_calc(self._calc_first), prerequisites_of_calc={self.time_ticket()})

    def _calc_first(self, context, output):
        output.SetFromVector(self._rows[self.stage_indices(context.get_time())[0]])

    def stage_indices(self, t: float) -> np.ndarray:
        """The samples of stages 0…N−1 at time t."""
        first = int(round((t - self.t0) / self.dt))
        return np.clip(first + np.arange(self.horizon), 0, len(self._rows) - 1)

    def stage_model(self, t: float, drag_coefficient=None) -> np.ndarray:
        """The packed stage models at time t (as on the port), with rotor drag of the
        coefficients ``drag_coefficient`` (3, 1/s; None or zero: none)."""
        indices = self.stage_indices(t)
        if drag_coefficient is None or not np.any(drag_coefficient):
            return self._rows[indices].ravel()
        return self._drag.rows(self._rows, indices, drag_coefficient).ravel()

    def _calc(self, context, output):
        drag = self._drag_port.Eval(context) if self._drag_port.HasValue(context) else None
        if drag is not None:
            drag = v.finite_port_value("ReferenceLinearization", "drag_coefficient", drag)
        output.SetFromVector(self.stage_model(context.get_time(), drag))

    def get_input_port_drag_coefficient(self):
        return self._drag_port

    def get_output_port_stage_model(self):
        return self.GetOutputPort("stage_model")

    def get_output_port_first_stage_model(self):
        return self.GetOutputPort("first_stage_model")

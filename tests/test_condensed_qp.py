"""CondensedQp: the stage-wise recursions (forward for Γ and V, backward for H and F) against the same
condensing written plainly in numpy (experiments/bench_mpc.numpy_condense, the benchmark's reference),
and its prediction against a rollout of the stage models."""

import numpy as np
import pytest

from drake_quad.control.mpc import MpcConfig, MpcController
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.model.stage_models import pack_stage_models
from drake_quad_experiments.bench_mpc import numpy_condense

MODEL = hover_linear_model()


def random_stage_models(N, rng, scale=0.05):
    A, B = np.asarray(MODEL.A), np.asarray(MODEL.B)
    A_k = A + scale * rng.standard_normal((N, 12, 12)) * (A != 0)
    B_k = B + scale * rng.standard_normal((N, 12, 4)) * (B != 0)
    c_k = 0.01 * rng.standard_normal((N, 12))
    return A_k, B_k, c_k


def along_reference_controller(N, terminal="cost"):
    config = MpcConfig(horizon=N, terminal=terminal, solver="daqp", preview=True, prediction_model="along_reference")
    return MpcController(MODEL, config)


@pytest.mark.parametrize("N", [1, 2, 7, 20])
def test_the_recursions_equal_the_plain_condensing(N):
    rng = np.random.default_rng(N)
    controller = along_reference_controller(N)
    condensed = controller.problem.backend.condensed
    for _ in range(2):
        A, B, c = random_stage_models(N, rng)
        controller.problem.set_stage_models(A, B, c)
        ref = numpy_condense(A, B, c, np.asarray(MODEL.B_force), condensed.P_blocks, condensed.R_blocks)
        V = np.hstack([condensed.Phi, condensed.s_dist, condensed.s_offset[:, None]])
        for name, got, want in (("Gamma", condensed.Gamma, ref["Gamma"]), ("V", V, ref["V"]),
                                ("H", condensed.H, ref["H"]), ("F", condensed.F, ref["F"])):
            np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11 * np.abs(want).max(), err_msg=name)
        G = ref["G"]
        G[:12, :12] += condensed.P00
        np.testing.assert_allclose(condensed.G, G, rtol=1e-11, atol=1e-11 * np.abs(G).max())
        np.testing.assert_array_equal(condensed.H, condensed.H.T)


def test_the_prediction_is_the_rollout_of_the_stage_models():
    N, rng = 6, np.random.default_rng(5)
    controller = along_reference_controller(N)
    A, B, c = random_stage_models(N, rng)
    controller.problem.set_stage_models(A, B, c)
    x0, w, du = rng.normal(size=12), rng.normal(size=3), rng.normal(size=4)
    U = rng.normal(size=(N, 4))
    states = controller.problem.backend.condensed.prediction.states(np.concatenate([x0, w, du, [1.0]]), U)
    x = x0
    for k in range(N):
        x = A[k] @ x + B[k] @ (U[k] + du) + c[k] + MODEL.B_force @ w
        np.testing.assert_allclose(states[k + 1], x, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(states[0], x0)


def test_a_step_along_the_reference_is_the_qp_of_its_own_stage_models():
    """Re-condensed every tick: the step's plan obeys that tick's stage models, not the previous ones."""
    N, rng = 5, np.random.default_rng(9)
    controller = along_reference_controller(N)
    xs = np.tile(np.r_[1.0, 1.0, 1.0, np.zeros(9)], (N + 1, 1))
    us = np.tile(MODEL.u_op, (N + 1, 1))
    for _ in range(3):
        A, B, c = random_stage_models(N, rng, scale=0.02)
        c = c + (np.asarray(MODEL.x_op) - np.einsum("kij,j->ki", A, MODEL.x_op) - np.einsum("kij,j->ki", B, MODEL.u_op))
        sol = controller.solve(0.1 * rng.normal(size=12), xs, us, stage_model=pack_stage_models(A, B, c))
        for k in range(N):
            np.testing.assert_allclose(sol.plan[k + 1], A[k] @ sol.plan[k] + B[k] @ sol.input_plan[k] + c[k],
                                       rtol=1e-10, atol=1e-10)


def test_a_model_change_that_moves_a_bounded_state_sets_daqp_up_again():
    """Under Euler no input moves φ_1, θ_1 (checked by the step itself); a stage model whose B_0 does moves
    them into DAQP's rows: the rows change shape, the workspace is set up again, the step is still the QP's."""
    import daqp

    N = 4
    controller = along_reference_controller(N)
    condensed = controller.problem.backend.condensed
    xs = np.tile(np.r_[1.0, 1.0, 1.0, np.zeros(9)], (N + 1, 1))
    us = np.tile(MODEL.u_op, (N + 1, 1))
    A, B = np.repeat(np.asarray(MODEL.A)[None], N, 0), np.repeat(np.asarray(MODEL.B)[None], N, 0)
    c = np.repeat((MODEL.x_op - MODEL.A @ MODEL.x_op - MODEL.B @ MODEL.u_op)[None], N, 0)
    controller.solve(np.zeros(12), xs, us, stage_model=pack_stage_models(A, B, c))
    rows_before, free_before = condensed.A_rows.shape[0], len(condensed.free_index)
    B = B.copy()
    B[0, 6, 1] = 1e-3  # u2 now tilts φ within the first step
    sol = controller.solve(np.zeros(12), xs, us, stage_model=pack_stage_models(A, B, c))
    assert len(condensed.free_index) == free_before - 1 and condensed.A_rows.shape[0] == rows_before + 1
    step = controller.problem.qp_data().condensed
    U, _, flag, _ = daqp.solve(step.H, step.f, step.A, step.upper, step.lower)
    assert flag == 1
    np.testing.assert_allclose(sol.input_plan.ravel(), U, atol=1e-9)

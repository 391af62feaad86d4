"""Values that make the DARE, the MPC or its QP set-up fail are bad input: a ConfigError (a ValueError)
whose message starts with the field, raised when the controller is built, never a Drake assertion
(SystemExit) or an internal error."""

import numpy as np
import pytest

from drake_quad.control.lqr import LqrController
from drake_quad.control.mpc import MpcConfig, MpcController
from drake_quad.control.terminal import lqr, terminal_set
from drake_quad.control.well_posed import check_dare, uncontrolled_modes, unobserved_modes
from drake_quad.io.validation import ConfigError
from drake_quad.model.linear_model import hover_linear_model

MODEL = hover_linear_model()
A, B = np.asarray(MODEL.A), np.asarray(MODEL.B)
NO_POSITION = [0.0] * 3 + [0.1] * 9
NO_YAW = [0.1] * 8 + [0.0] + [0.1] * 3


@pytest.mark.parametrize("Q, states", [(0.0, "x, y, z, velocity ẋ"), (NO_POSITION, "(x, y, z)"),
                                       (NO_YAW, "(yaw ψ)")])
def test_a_state_weight_that_leaves_integrators_unseen_is_refused_everywhere(Q, states):
    builders = (lambda: lqr(MODEL, Q=Q), lambda: LqrController(MODEL, Q=Q),
                lambda: terminal_set(MODEL, MODEL.x_op, MODEL.u_op, Q=Q),
                lambda: MpcController(MODEL, MpcConfig(horizon=5, Q=Q, terminal="cost")),
                lambda: MpcController(MODEL, MpcConfig(horizon=5, Q=Q, terminal="cost+set")))
    for build in builders:
        with pytest.raises(ConfigError, match=r"^Q: .*not detectable") as info:
            build()
        assert states in str(info.value)


def test_weights_that_the_dare_cannot_take_are_config_errors_not_drake_assertions():
    # Drake's DARE asserts (SystemExit) on Q = 1e-300·I although it is positive definite.
    with pytest.raises(ConfigError, match=r"^Q: Drake's DARE could not be solved"):
        MpcController(MODEL, MpcConfig(horizon=5, Q=1e-300, terminal="cost"))
    with pytest.raises(ConfigError, match=r"^Q: the numbers of the DARE's solution"):
        LqrController(MODEL, Q=1e300)
    with pytest.raises(ConfigError, match=r"^R: the numbers of the DARE's solution"):
        MpcController(MODEL, MpcConfig(horizon=5, R=1e300, terminal="cost"))


def test_scales_the_qp_cannot_take_name_their_field():
    with pytest.raises(ConfigError, match=r"^beta: the numbers of the MPC's QP"):
        MpcController(MODEL, MpcConfig(horizon=5, beta=1e300, terminal="cost"))
    for solver in ("daqp", "auto"):
        with pytest.raises(ConfigError, match=r"^dt: DAQP cannot set up the condensed QP .*dt 1e\+06"):
            MpcController(hover_linear_model(dt=1e6), MpcConfig(horizon=10, terminal="cost", solver=solver))
    with pytest.raises(ConfigError, match=r"^Q: DAQP cannot set up the condensed QP"):
        MpcController(MODEL, MpcConfig(horizon=10, Q=1e40, terminal="cost"))


def test_config_errors_are_value_errors_and_usual_settings_still_build():
    assert issubclass(ConfigError, ValueError)
    for Q in (None, 1e-6, 1e20, [0.1] * 3 + [0.0] * 3 + [0.1] * 6):  # unweighted velocities: seen through x
        MpcController(MODEL, MpcConfig(horizon=5, Q=Q, terminal="cost"))
    MpcController(MODEL, MpcConfig(horizon=5, R=1e-300, terminal="cost"))
    MpcController(hover_linear_model(dt=1.0), MpcConfig(horizon=5, terminal="cost"))


def test_detectability_and_stabilizability_on_a_closed_form_system():
    # x1 integrates, x2 decays, x3 is a pure integrator driven by nothing.
    A3 = np.array([[1.0, 0.1, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]])
    B3 = np.array([[0.0], [1.0], [0.0]])
    W, eig = uncontrolled_modes(A3, B3)
    assert W.shape == (3, 1) and abs(abs(W[2, 0]) - 1) < 1e-12 and eig == pytest.approx([1.0])
    Z, eig = unobserved_modes(A3, np.diag([0.0, 1.0, 1.0]))  # x1 is not weighted and drives nothing
    assert Z.shape == (3, 1) and abs(abs(Z[0, 0]) - 1) < 1e-12 and eig == pytest.approx([1.0])
    Z, eig = unobserved_modes(A3, np.diag([1.0, 0.0, 1.0]))  # x2 is seen through x1
    assert Z.shape == (3, 0)
    Z, eig = unobserved_modes(A3, np.diag([1.0, 1.0, 1.0]))
    assert Z.shape == (3, 0)
    with pytest.raises(ConfigError, match=r"^model: .*not stabilizable"):
        check_dare(A3, B3, np.eye(3), np.eye(1))
    # The hover model itself: every state is steered by the inputs and seen by the default weight.
    assert uncontrolled_modes(A, B)[0].shape[1] == 0 and unobserved_modes(A, 0.1 * np.eye(12))[0].shape[1] == 0


def test_a_nan_among_the_numbers_is_caught_and_names_the_field():
    """Q = 1e300 on the ZOH model made the DARE's P NaN, which passed the magnitude check (max(0, nan)
    is 0) and ended in an internal assertion of the condensed QP."""
    from drake_quad.control.well_posed import check_numbers
    with pytest.raises(ConfigError, match=r"^Q: the numbers of P overflow"):
        check_numbers("P", (np.array([1.0, np.nan]),), Q=1e300 * np.eye(12), R=0.01 * np.eye(4), dt=0.1)
    zoh = hover_linear_model(discretization="zoh")
    with pytest.raises(ConfigError, match=r"^Q: the numbers of the DARE's solution .* overflow"):
        MpcController(zoh, MpcConfig(horizon=5, Q=1e300, terminal="cost"))

"""The metric functions (drake_quad/evaluation/metrics.py, lyapunov.py) against hand-computed cases."""

import math

import numpy as np
import pytest

from drake_quad.evaluation import lyapunov, metrics
from drake_quad.model.linear_model import hover_linear_model

MODEL = hover_linear_model()


def test_settling_time_and_rmse():
    t = np.arange(5) * 0.1
    assert metrics.settling_time(t, [1.0, 0.5, 0.005, 0.002, 0.001], 0.01) == pytest.approx(0.2)
    assert metrics.settling_time(t, [1.0, 0.005, 0.5, 0.002, 0.001], 0.01) == pytest.approx(0.3)
    assert metrics.settling_time(t, [0.0] * 4 + [1.0], 0.01) == math.inf
    assert metrics.settling_time(t, [0.0] * 5, 0.01) == 0.0
    assert metrics.rmse([3.0, 4.0]) == pytest.approx(math.sqrt(12.5))


def test_constraint_violations():
    x = np.zeros((3, 12))
    x[1, 6] = np.pi / 9 + 0.05
    x[2, 7] = -np.pi / 9 - 0.1
    assert metrics.angle_violation(x, MODEL) == pytest.approx(0.1)
    u = np.tile(MODEL.u_op, (2, 1))
    u[1, 3] = MODEL.u_upper[3] + 0.2
    assert metrics.input_violation(u, MODEL) == pytest.approx(0.2)
    assert metrics.input_violation(u[:1], MODEL) == 0.0


def test_lyapunov_decrease_counts_only_finite_pairs():
    V = np.array([10.0, 8.0, np.nan, 5.0, 4.5])
    ell = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    out = lyapunov.lyapunov_decrease(V, ell)
    # pairs (10→8: −1 ok), (5→4.5: +0.5 excess): two checked, one violation
    assert out == {"checked": 2, "violations": 1, "max_excess": pytest.approx(0.5)}


def test_stage_costs_closed_form():
    x, u = np.ones((1, 12)), np.full((1, 4), 2.0)
    ell = lyapunov.stage_costs(x, u, np.zeros((1, 12)), np.zeros((1, 4)), 0.1 * np.eye(12), 0.01 * np.eye(4))
    assert ell[0] == pytest.approx(0.1 * 12 + 0.01 * 16)

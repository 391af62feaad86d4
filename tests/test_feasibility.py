"""The reference's feasibility check (drake_quad/reference/feasibility.py): tilt, input box, rotor
speeds and free fall, each named with its time and limit, the earliest first."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.trajectories import PiecewisePolynomial

from drake_quad.model.linear_model import hover_linear_model
from drake_quad.reference.feasibility import ReferenceInfeasibleError, check_reference, reference_extremes
from drake_quad.reference.min_snap import min_snap_profile
from drake_quad.reference.paths import circle_path
from drake_quad.reference.trajectories import ReferenceTrajectory, bang_bang_profile, constant_reference

MODEL = hover_linear_model()
LIMITS = {"max_tilt": math.pi / 9, "u_lower": MODEL.u_lower, "u_upper": MODEL.u_upper}


def _vertical(a_max, height=20.0):
    return bang_bang_profile([[0, 0, 0], [0, 0, height]], v_max=100.0, a_max=a_max)


def test_a_feasible_reference_returns_its_extremes():
    ref = min_snap_profile(circle_path(), v_max=2.0, a_max=1.5)
    extremes = check_reference(ref, MODEL.params, **LIMITS)
    assert 0.1 < extremes.max_tilt < math.atan(1.5 / 9.80665) + 1e-9
    assert extremes.u_min[0] > 0 and extremes.u_max[0] < MODEL.u_upper[0]
    assert 0 < extremes.rotor_speed_squared_min <= extremes.rotor_speed_squared_max < 600.0**2
    assert reference_extremes(ref, MODEL.params) == extremes
    hover = check_reference(constant_reference([1, 2, 3], 5.0, yaw=2.0), MODEL.params, **LIMITS)
    assert hover.max_tilt == 0.0 and hover.u_max[0] == pytest.approx(MODEL.params.hover_input[0])


def test_too_much_tilt_names_the_angle_time_and_limit():
    ref = min_snap_profile(circle_path(), v_max=5.0, a_max=9.0)
    with pytest.raises(ReferenceInfeasibleError,
                       match=r"^the reference needs (roll φ|pitch θ) = -?0\.\d+ rad at t = \d+\.\d\d s, beyond "
                             r"controller\.max_tilt = 0\.349 rad; it passes with the same path flown 0\.\d+× as "
                             r"fast \(every speed ×0\.\d+, every acceleration ×0\.\d+: lower path\.v_max or "
                             r"path\.a_max\), or with controller\.max_tilt ≥ 0\.\d+ rad \(--max-tilt; now 0\.349\)$"):
        check_reference(ref, MODEL.params, **LIMITS)
    extremes = check_reference(ref, MODEL.params, **{**LIMITS, "max_tilt": 0.8})
    assert 0.349 < extremes.max_tilt < 0.8


def test_rotor_speed_thrust_and_free_fall():
    # Thrust above 4·K_f·Ω_max² = 45.07 N but inside the box (51.45 N): a rotor limit.
    with pytest.raises(ReferenceInfeasibleError, match=r"rotor 1 speed Ω = 60\d\.?\d* rad/s at t = 0\.00 s, "
                                                       r"above max_rotor_speed = 600 rad/s"):
        check_reference(_vertical(60.0), MODEL.params, **{**LIMITS, "max_tilt": 1.5})
    with pytest.raises(ReferenceInfeasibleError, match=r"thrust u1 = 5\d\.\d+ N at t = 0\.00 s, above the upper "
                                                       r"input bound 51\.45 N"):
        check_reference(_vertical(75.0), MODEL.params, **{**LIMITS, "max_tilt": 1.5})
    # Going down faster than free fall: the earliest violation (the start) is named.
    with pytest.raises(ReferenceInfeasibleError, match=r"downward acceleration p̈_z = -12 m/s² at t = 0\.00 s"):
        check_reference(_vertical(12.0, height=-20.0), MODEL.params, **LIMITS)


def test_a_fast_yaw_needs_too_much_yaw_torque():
    ref = constant_reference([0, 0, 1], 4.0)
    yaw = PiecewisePolynomial.CubicShapePreserving([0.0, 1.0, 2.0, 3.0, 4.0], [[0.0, 0.0, 30.0, 30.0, 30.0]],
                                                   zero_end_point_derivatives=True)
    spinning = ReferenceTrajectory(**{**ref.__dict__, "yaw_trajectory": yaw})
    with pytest.raises(ReferenceInfeasibleError, match=r"yaw torque u4 = \d\.\d+ N·m at t = 1\.\d\d s, above the "
                                                       r"upper input bound 0\.54 N·m"):
        check_reference(spinning, MODEL.params, **LIMITS)


def test_bad_arguments():
    ref = constant_reference([0, 0, 1], 1.0)
    with pytest.raises(ValueError, match="^trajectory"):
        check_reference(np.zeros((3, 3)), MODEL.params, **LIMITS)
    with pytest.raises(ValueError, match="^max_tilt"):
        check_reference(ref, MODEL.params, **{**LIMITS, "max_tilt": -1.0})
    with pytest.raises(ValueError, match="^u_upper"):
        check_reference(ref, MODEL.params, **{**LIMITS, "u_upper": [1.0, 2.0]})


def test_a_reference_whose_body_rates_have_no_input_is_refused_with_its_first_violation():
    """The helix at 5 m/s, a_max 8: some samples' body rates have no rotor input (the flat map's
    gyroscopic fixed point diverges there); that was a bare ValueError from the flat map, which
    ended `drake-quad reproduce` in the tracking study. It is a refusal like any other now."""
    from drake_quad.model.params import QuadrotorParams
    from drake_quad.reference.feasibility import _converging, _samples
    from drake_quad.reference.flatness import flat_state_input
    from drake_quad.simulation.flight_setup import build_trajectory, check_scenario
    from drake_quad.simulation.scenario import ControllerSpec, PathSpec, Scenario
    s = Scenario(path=PathSpec(shape="helix", profile="min_snap", v_max=5.0, a_max=8.0),
                 controller=ControllerSpec(tracking="feedforward", max_tilt=0.8))
    with pytest.raises(ValueError, match=r"^path: the reference needs .*it passes with path\.a_max ≤"):
        check_scenario(s)
    # The samples kept are exactly those whose fixed point converges: all of them fail together.
    samples, params = _samples(build_trajectory(s.resolved())), QuadrotorParams()
    with pytest.raises(ValueError, match="gyroscopic fixed point"):
        flat_state_input(samples.position, samples.yaw, params)
    ok = _converging(samples.position, samples.yaw, params)
    assert 0 < np.count_nonzero(~ok) < ok.size
    flat_state_input(samples.position[:, ok], samples.yaw[:, ok], params)
    for k in np.flatnonzero(~ok)[:3]:
        with pytest.raises(ValueError, match="gyroscopic fixed point"):
            flat_state_input(samples.position[:, k:k + 1], samples.yaw[:, k:k + 1], params)
    # The extremes (no limits) are those of the samples that have an input.
    assert 0.7 < reference_extremes(build_trajectory(s.resolved()), params).max_tilt < math.pi / 2

"""QuadrotorParams: the paper's numbers, validation, mixer and rotor speeds."""

import dataclasses
import math

import numpy as np
import pytest

from drake_quad import QuadrotorParams
from drake_quad.io.validation import ConfigError
from drake_quad.model.input_delay import InputDelay
from drake_quad.model.motor_lag import MotorLag
from drake_quad.model.params import params_or_default
from drake_quad.model.plant import QuadrotorPlant
from drake_quad.model.rotor_drag import RotorDrag

FIELDS = [f.name for f in dataclasses.fields(QuadrotorParams)]


def test_defaults_are_the_papers_quadrotor():
    p = QuadrotorParams()
    assert (p.mass, p.ix, p.iy, p.iz) == (0.65, 7.5e-3, 7.5e-3, 1.3e-2)
    assert (p.arm_length, p.rotor_inertia) == (0.23, 6e-5)
    assert (p.thrust_coefficient, p.moment_coefficient, p.gravity) == (3.13e-5, 7.5e-7, 9.80665)


def test_max_input_reproduces_the_published_bounds():
    # The published bounds 45.072, 11.268, 0.54 follow from Ω_max = 600 rad/s.
    np.testing.assert_allclose(QuadrotorParams().max_input, [45.072, 11.268, 11.268, 0.54], rtol=1e-12)


def test_hover_input_and_mixer_round_trip():
    p = QuadrotorParams()
    np.testing.assert_allclose(p.hover_input, [0.65 * 9.80665, 0, 0, 0])
    np.testing.assert_allclose(p.mixer @ p.mixer_inverse, np.eye(4), atol=1e-12)
    w2 = p.rotor_speeds_squared(p.hover_input)
    # Hover: four equal rotors carrying a quarter of the weight each.
    np.testing.assert_allclose(w2, np.full(4, p.mass * p.gravity / (4 * p.thrust_coefficient)), rtol=1e-12)
    assert p.rotor_relative_speed(p.hover_input) == pytest.approx(0.0, abs=1e-9)


def test_rotor_speeds_of_a_yaw_input():
    p = QuadrotorParams()
    u = p.hover_input + np.array([0, 0, 0, 0.01])
    w = p.rotor_speeds(u)
    # Positive u4 speeds up rotors 1 and 3 (eq. (1)), so ω_r = −Ω1 + Ω2 − Ω3 + Ω4 < 0.
    assert w[0] > w[1] and w[2] > w[3]
    assert p.rotor_relative_speed(u) == pytest.approx(-w[0] + w[1] - w[2] + w[3])
    assert p.rotor_relative_speed(u) < 0


def test_negative_squared_speed_is_clamped_to_zero():
    p = QuadrotorParams()
    u = np.array([0.0, 5.0, 0.0, 0.0])  # needs Ω2² < 0
    assert p.rotor_speeds_squared(u)[1] < 0
    assert p.rotor_speeds(u)[1] == 0.0


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "1.0", None, True])
def test_every_invalid_field_raises_naming_it(name, bad):
    if name == "rotor_inertia" and bad == 0.0:
        return  # physically fine: see test_a_zero_rotor_inertia_drops_the_gyroscopic_term
    with pytest.raises(ValueError, match=rf"^{name}:"):
        QuadrotorParams(**{name: bad})


def test_a_zero_rotor_inertia_drops_the_gyroscopic_term():
    """Massless rotors (Drake's own QuadrotorPlant has no gyroscopic term): accepted, and
    then the body rates' derivative no longer depends on the rotors' net speed."""
    from drake_quad.model.dynamics import quadrotor_dynamics
    x = np.zeros(12)
    x[9:12] = [0.7, -0.4, 0.2]  # p, q, r
    u = np.array([7.0, 1.0, -0.5, 0.05])  # rotors turning unevenly: ω_r ≠ 0
    with_rotors = quadrotor_dynamics(x, u, QuadrotorParams())
    massless = quadrotor_dynamics(x, u, QuadrotorParams(rotor_inertia=0))
    p = QuadrotorParams()
    omega_r = p.rotor_relative_speed(u)
    assert omega_r != 0.0
    # The gyroscopic torque −ω × [0, 0, I_r ω_r] is (−q, p, 0)·I_r ω_r, divided by Ix, Iy.
    gyro = np.array([-x[10] * p.rotor_inertia * omega_r / p.ix, x[9] * p.rotor_inertia * omega_r / p.iy, 0.0])
    np.testing.assert_allclose(with_rotors[9:12] - massless[9:12], gyro, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(with_rotors[:9], massless[:9])


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        QuadrotorParams().mass = 1.0


def test_a_zero_rotor_inertia_is_accepted_and_other_zeros_are_not():
    assert QuadrotorParams(rotor_inertia=0).rotor_inertia == 0.0
    for name in ("mass", "ix", "arm_length", "thrust_coefficient", "moment_coefficient", "gravity"):
        with pytest.raises(ValueError, match=rf"^{name}: must be > 0"):
            QuadrotorParams(**{name: 0.0})


@pytest.mark.parametrize("make", [
    lambda params: QuadrotorPlant(params),
    lambda params: MotorLag(0.03, params=params),
    lambda params: RotorDrag([0.4, 0.4, 0.1], params=params),
    lambda params: InputDelay(0.02, period=0.1, params=params),
], ids=["QuadrotorPlant", "MotorLag", "RotorDrag", "InputDelay"])
def test_every_plant_side_system_refuses_params_of_another_type_naming_the_argument(make):
    with pytest.raises(ConfigError, match=r"^params: must be a QuadrotorParams, got dict$"):
        make({"mass": 1.0})
    assert make(None).params == QuadrotorParams()  # None: the paper's quadrotor


def test_params_or_default_returns_what_it_is_given():
    params = QuadrotorParams(mass=1.2)
    assert params_or_default(params) is params and params_or_default(None) == QuadrotorParams()

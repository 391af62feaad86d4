"""Messages that say what to change (issue 19, item 6): a reference refused by the feasibility check
names the path.a_max, path.v_max or controller.max_tilt that passes, computed (closed form for the
tilt, bisection on the time scale, searches on rebuilt trajectories), and each suggested value passes
while the next value of its grid fails."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drake_quad.model.linear_model import hover_linear_model
from drake_quad.reference import remedies as rm
from drake_quad.reference.feasibility import (
    ReferenceInfeasibleError,
    check_reference,
    flyable_time_scale,
    remedies,
)
from drake_quad.reference.flatness import flat_state_input
from drake_quad.reference.min_snap import min_snap_profile
from drake_quad.reference.paths import circle_path
from drake_quad.reference.trajectories import bang_bang_profile

MODEL = hover_linear_model()
PARAMS = MODEL.params
G = PARAMS.gravity
TILT = math.pi / 9
LIMITS = {"max_tilt": TILT, "u_lower": MODEL.u_lower, "u_upper": MODEL.u_upper}
LINE = [[0.0, 0.0, 1.0], [10.0, 0.0, 1.0]]


def passes(trajectory, **limits) -> bool:
    try:
        check_reference(trajectory, PARAMS, **{**LIMITS, **limits})
        return True
    except ReferenceInfeasibleError:
        return False


def line(v_max, a_max):
    return bang_bang_profile(LINE, v_max=v_max, a_max=a_max)


def refusal(trajectory, **kwargs) -> ReferenceInfeasibleError:
    with pytest.raises(ReferenceInfeasibleError) as info:
        check_reference(trajectory, PARAMS, **{**LIMITS, **kwargs})
    return info.value


def test_the_grid_of_suggested_values():
    assert rm.grid_floor(3.5693) == 3.56 and rm.grid_ceil(3.5693) == 3.57 and rm.grid_ceil(0.47160) == 0.472
    assert rm.grid_floor(2.27) == 2.27 == rm.grid_ceil(2.27)
    assert rm.grid_next(9.99) == 10.0 and rm.grid_next(10.0, -1) == 9.99 and rm.grid_next(0.1, -1) == 0.0999


def test_a_bang_bang_line_names_the_closed_form_a_max_and_max_tilt():
    """Along x at yaw 0 the bang-bang profile's pitch is atan(a_max/g) whatever v_max: the a_max
    that passes is g·tan(max_tilt) = 3.569 m/s² (3.56 on the grid), the max_tilt that passes is
    atan(5/g) = 0.4716 rad (0.472), and no v_max does."""
    error = refusal(line(3.0, 5.0), v_max=3.0, a_max=5.0, rebuild=line)
    assert str(error) == ("the reference needs pitch θ = 0.472 rad at t = 0.00 s, beyond controller.max_tilt = "
                          "0.349 rad; it passes with path.a_max ≤ 3.56 m/s² (--a-max; now 5), or with "
                          "controller.max_tilt ≥ 0.472 rad (--max-tilt; now 0.349)")
    assert rm.grid_floor(G * math.tan(TILT)) == 3.56 and rm.grid_ceil(math.atan(5.0 / G)) == 0.472
    a_max, max_tilt = (dict(r.changes) for r in error.remedies)
    assert passes(line(3.0, a_max["path.a_max"])) and not passes(line(3.0, rm.grid_next(a_max["path.a_max"])))
    assert passes(line(3.0, 5.0), max_tilt=max_tilt["controller.max_tilt"])
    assert not passes(line(3.0, 5.0), max_tilt=rm.grid_next(max_tilt["controller.max_tilt"], -1))
    assert error.remedies[0].current == (5.0,) and error.remedies[1].current == (TILT,)
    assert error.time_scale == pytest.approx(math.sqrt(G * math.tan(TILT) / 5.0), rel=1e-8)


@pytest.mark.parametrize("direction, yaw", [((1.0, 0.0, 0.0), 0.0), ((0.0, 1.0, 0.0), 0.0), ((1.0, 0.0, 0.0), 0.7),
                                            ((0.6, 0.3, -0.5), 0.3), ((0.2, -0.4, 0.9), -1.2)])
def test_the_closed_form_tilt_time_scale_is_the_first_crossing(direction, yaw):
    """tilt_time_scale against a scan of the flat map's roll and pitch over the time scale."""
    a = 6.0 * np.asarray(direction) / np.linalg.norm(direction)
    s_star = rm.tilt_time_scale(a[None, :], [yaw], TILT, G)
    scales = np.linspace(0.0, 3.0, 30001)
    derivs = np.zeros((5, len(scales), 3))
    derivs[2] = scales[:, None] ** 2 * a
    upward = derivs[2][:, 2] + G > 0
    ref = flat_state_input(derivs[:, upward], np.array([yaw, 0.0, 0.0])[:, None] * np.ones(upward.sum()), PARAMS)
    over = np.abs(ref.state[:, [6, 7]]).max(axis=1) > TILT
    first = scales[upward][np.argmax(over)] if over.any() else math.inf
    assert s_star == pytest.approx(first, abs=2e-4)


def test_a_climb_limited_by_rotors_and_free_fall_gets_its_time_scale_by_bisection():
    """A vertical bang-bang climb at ±60 m/s² (no tilt): its thrust m(g + a) reaches 4·K_f·Ω_max²
    at a = 4·K_f·Ω_max²/m − g = 59.5 m/s², and its braking at −a passes free fall at a = g: the
    time scale is the smaller of sqrt(59.5/60) and sqrt(g/60)."""
    climb = bang_bang_profile([[0, 0, 0], [0, 0, 20]], v_max=100.0, a_max=60.0)
    limits = {**LIMITS, "max_tilt": 1.5}
    rotors = 4.0 * PARAMS.thrust_coefficient * PARAMS.max_rotor_speed**2 / PARAMS.mass - G
    s = flyable_time_scale(climb, PARAMS, **limits)
    assert s == pytest.approx(min(math.sqrt(rotors / 60.0), math.sqrt(G / 60.0)), rel=1e-5)
    assert flyable_time_scale(climb, PARAMS, **{**limits, "u_lower": [-1e3] * 4}) == pytest.approx(s, rel=1e-5)
    scaled = bang_bang_profile([[0, 0, 0], [0, 0, 20]], v_max=100.0 * s, a_max=60.0 * s * s)  # exactly s× as fast
    faster = bang_bang_profile([[0, 0, 0], [0, 0, 20]], v_max=100.0 * s, a_max=60.0 * (s * (1 + 1e-4)) ** 2)
    assert passes(scaled, max_tilt=1.5) and not passes(faster, max_tilt=1.5)
    error = refusal(climb, max_tilt=1.5)
    assert error.time_scale == s and error.remedies[0].time_scale == rm.grid_floor(s)
    assert f"it passes with the same path flown {rm.grid_floor(s):g}× as fast" in str(error)
    assert passes(bang_bang_profile([[0, 0, 0], [0, 0, 20]], v_max=100.0 * error.remedies[0].time_scale,
                                    a_max=60.0 * error.remedies[0].time_scale ** 2), max_tilt=1.5)


def test_a_min_snap_circle_names_the_a_max_and_v_max_that_pass():
    """A fast min-snap circle (32 waypoints) tilts beyond π/9: rebuilt with the suggested a_max
    (or v_max) alone it passes, with the next grid value it does not."""
    waypoints = circle_path(turns=1.0, points_per_turn=32)

    def rebuild(v_max, a_max):
        return min_snap_profile(waypoints, v_max=v_max, a_max=a_max)

    error = refusal(rebuild(5.0, 9.0), v_max=5.0, a_max=9.0, rebuild=rebuild)
    found = {field: value for r in error.remedies for field, value in r.changes}
    assert set(found) == {"path.a_max", "path.v_max", "controller.max_tilt"}
    assert f"path.a_max ≤ {found['path.a_max']:g} m/s² (--a-max; now 9)" in str(error)
    assert f"path.v_max ≤ {found['path.v_max']:g} m/s (--v-max; now 5)" in str(error)
    assert passes(rebuild(5.0, found["path.a_max"])) and not passes(rebuild(5.0, rm.grid_next(found["path.a_max"])))
    assert passes(rebuild(found["path.v_max"], 9.0)) and not passes(rebuild(rm.grid_next(found["path.v_max"]), 9.0))
    assert passes(rebuild(5.0, 9.0), max_tilt=found["controller.max_tilt"])
    # Without a builder only the time scale can be said (min-snap's allocation is not exactly
    # homogeneous in its limits); it is what flying the same trajectory slower gives.
    bare = refusal(rebuild(5.0, 9.0), v_max=5.0, a_max=9.0)
    assert [r.changes for r in bare.remedies][0] == () and bare.time_scale == error.time_scale < 1.0


def test_no_remedy_where_none_exists():
    """A thrust box that excludes hover: no time scale helps, and the message offers nothing."""
    upper = np.array(MODEL.u_upper, float)
    upper[0] = 0.5 * PARAMS.mass * G
    error = refusal(line(1.0, 1.0), u_upper=upper)
    assert error.time_scale is None and error.remedies == () and "it passes" not in str(error)
    assert remedies(line(1.0, 0.5), PARAMS, **LIMITS) == ()  # a reference that passes needs none


def test_bad_limits_name_the_field():
    with pytest.raises(ValueError, match="^v_max"):
        check_reference(line(1.0, 1.0), PARAMS, **LIMITS, v_max=-1.0)
    with pytest.raises(ValueError, match="^a_max"):
        check_reference(line(1.0, 1.0), PARAMS, **LIMITS, a_max=math.nan)

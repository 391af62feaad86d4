"""Paths (ERRATA.md shapes), path files, and the time-parametrisations."""

from __future__ import annotations

import inspect
import math
import pickle

import numpy as np
import pytest

from drake_quad.evaluation.path_metrics import contour_error
from drake_quad.reference import paths as pa
from drake_quad.reference import trajectories as tr

TOL = 1e-9


# ----------------------------------------------------------------------------
# Paths
# ----------------------------------------------------------------------------


def test_lissajous_matches_errata():
    defaults = {k: p.default for k, p in inspect.signature(pa.lissajous_path).parameters.items()}
    assert defaults["num_samples"] == 375 and defaults["tau_end"] == 3.74
    p = pa.lissajous_path()
    assert p.shape == (375, 3)
    for tau, point in ((0.0, p[0]), (3.74, p[-1]), (3.74 * 100 / 374, p[100])):
        expected = [-2 * math.sin(3 * tau + 0.644), 2 * math.sin(5 * tau + 0.288), 10 * math.sin(tau + 1.0)]
        np.testing.assert_allclose(point, expected, atol=1e-12)
    assert np.all(np.abs(p) <= np.array([2.0, 2.0, 10.0]) + 1e-12)
    # τ + 1 sweeps [1, 4.74] ⊃ [π/2, 3π/2]: z covers nearly all of [−10, 10].
    assert p[:, 2].max() > 9.99 and p[:, 2].min() < -9.99


def test_helix_matches_errata():
    p = pa.helix_path()
    assert p.shape == (1000, 3)
    np.testing.assert_allclose(p[0], [0.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p[-1], [0.0, 2.0, 4 * math.pi], atol=1e-12)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), 2.0, atol=1e-12)
    dz = np.diff(p[:, 2])
    np.testing.assert_allclose(dz, 4 * math.pi / 999, atol=1e-12)  # rising evenly
    # Clockwise seen from above: the polar angle decreases, by two full turns.
    angle = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    assert np.all(np.diff(angle) < 0)
    np.testing.assert_allclose(angle[0] - angle[-1], 4 * math.pi, atol=1e-9)
    ccw = pa.helix_path(clockwise=False)
    assert np.all(np.diff(np.unwrap(np.arctan2(ccw[:, 1], ccw[:, 0]))) > 0)


def test_zigzag_matches_errata():
    p = pa.zigzag_path()
    assert p.shape == (60, 3)
    grid = {(x, y, z) for x in (1.0, 2.0, 3.0, 4.0) for y in (1.0, 2.0, 3.0, 4.0, 5.0) for z in (0.0, 2.5, 5.0)}
    assert {tuple(row) for row in p} == grid  # every grid point exactly once
    np.testing.assert_array_equal(p[0], [1.0, 1.0, 0.0])
    assert np.all(np.diff(p[:, 2]) >= 0)  # layer by layer, climbing
    steps = np.diff(p, axis=0)
    for step in steps:  # one grid step along one axis at a time
        nonzero = np.flatnonzero(step)
        assert len(nonzero) == 1
        assert abs(step[nonzero[0]]) == (2.5 if nonzero[0] == 2 else 1.0)
    # The climbs are vertical: each layer starts above where the previous one ended.
    for k in (20, 40):
        np.testing.assert_array_equal(p[k, :2], p[k - 1, :2])
    # Boustrophedon within a layer: rows of constant y, alternating x direction.
    layer0 = p[:20]
    for row in range(5):
        xs = layer0[4 * row : 4 * row + 4, 0]
        assert np.all(layer0[4 * row : 4 * row + 4, 1] == row + 1)
        np.testing.assert_array_equal(xs, [1, 2, 3, 4] if row % 2 == 0 else [4, 3, 2, 1])


def test_subsample_keeps_last_point():
    p = pa.lissajous_path()  # 375 points: 374 is not a multiple of 4
    s = pa.subsample(p, every=4)
    np.testing.assert_array_equal(s[:-1], p[::4])
    np.testing.assert_array_equal(s[-1], p[-1])
    assert len(s) == len(p[::4]) + 1
    q = p[:9]  # 8 is a multiple of 4: the last point is already kept, not duplicated
    np.testing.assert_array_equal(pa.subsample(q, 4), q[[0, 4, 8]])
    np.testing.assert_array_equal(pa.subsample(p, 1), p)
    with pytest.raises(ValueError, match="^every"):
        pa.subsample(p, 0)
    with pytest.raises(ValueError, match="^path"):
        pa.subsample(np.zeros((4, 2)))


def test_path_from_spec():
    np.testing.assert_array_equal(pa.path_from_spec("helix"), pa.helix_path())
    np.testing.assert_array_equal(pa.path_from_spec("zigzag"), pa.zigzag_path())
    np.testing.assert_array_equal(pa.path_from_spec("lissajous", every=4), pa.subsample(pa.lissajous_path(), 4))
    np.testing.assert_array_equal(pa.path_from_spec("circle"), pa.circle_path())
    np.testing.assert_array_equal(pa.path_from_spec("figure_eight"), pa.figure_eight_path())
    with pytest.raises(ValueError, match="^shape"):
        pa.path_from_spec("square")
    with pytest.raises(ValueError, match="^file"):
        pa.path_from_spec("file")
    with pytest.raises(ValueError, match="^file"):
        pa.path_from_spec("file", file="")
    np.testing.assert_array_equal(pa.path_from_spec("helix", file=""), pa.helix_path())  # "" = no file
    with pytest.raises(ValueError, match="^file"):
        pa.path_from_spec("helix", file="x.npy")


# ----------------------------------------------------------------------------
# Path files
# ----------------------------------------------------------------------------


def _fmt(row):
    return [repr(float(x)) for x in row]  # round-trips exactly


def test_load_path_good_files(tmp_path):
    p = pa.zigzag_path()[:7]
    np.save(tmp_path / "rows.npy", p)
    np.save(tmp_path / "cols.npy", p.T)
    np.save(tmp_path / "ints.npy", np.arange(12).reshape(4, 3))
    np.testing.assert_array_equal(pa.load_path(tmp_path / "rows.npy"), p)
    np.testing.assert_array_equal(pa.load_path(str(tmp_path / "cols.npy")), p)
    assert pa.load_path(tmp_path / "ints.npy").dtype == float
    (tmp_path / "header.csv").write_text("x,y,z\n" + "\n".join(",".join(_fmt(r)) for r in p) + "\n")
    np.testing.assert_array_equal(pa.load_path(tmp_path / "header.csv"), p)
    (tmp_path / "spaces.CSV").write_text("# my path\n\n" + "\n".join("  ".join(_fmt(r)) for r in p))
    np.testing.assert_array_equal(pa.load_path(tmp_path / "spaces.CSV"), p)
    (tmp_path / "cols.csv").write_text("\n".join(", ".join(_fmt(r)) for r in p.T))
    np.testing.assert_array_equal(pa.load_path(tmp_path / "cols.csv"), p)
    # A 3×3 file is read as rows = points.
    square = np.arange(9.0).reshape(3, 3)
    np.save(tmp_path / "square.npy", square)
    np.testing.assert_array_equal(pa.load_path(tmp_path / "square.npy"), square)
    np.testing.assert_array_equal(pa.path_from_spec("file", file=tmp_path / "rows.npy"), p)


class _Thing:
    pass


def _bad_files(tmp_path):
    """(file, words expected in the message) for every kind of bad path file."""
    cases = []
    f = tmp_path / "objects.npy"
    np.save(f, np.array([_Thing(), 1.0, "a"], dtype=object), allow_pickle=True)
    cases.append((f, "pickled"))
    f = tmp_path / "pickle_renamed.npy"
    f.write_bytes(pickle.dumps([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]))
    cases.append((f, "not a .npy file"))
    f = tmp_path / "shape.npy"
    np.save(f, np.zeros((4, 2)))
    cases.append((f, "shape"))
    f = tmp_path / "flat.npy"
    np.save(f, np.zeros(6))
    cases.append((f, "shape"))
    f = tmp_path / "cube.npy"
    np.save(f, np.zeros((3, 3, 3)))
    cases.append((f, "shape"))
    f = tmp_path / "nan.npy"
    np.save(f, np.array([[0.0, 0.0, 0.0], [1.0, np.nan, 1.0]]))
    cases.append((f, "non-finite"))
    f = tmp_path / "inf.csv"
    f.write_text("0,0,0\n1,inf,1\n")
    cases.append((f, "non-finite"))
    f = tmp_path / "one.npy"
    np.save(f, np.array([[1.0, 2.0, 3.0]]))
    cases.append((f, "two waypoints"))
    f = tmp_path / "one.csv"
    f.write_text("x,y,z\n1,2,3\n")
    cases.append((f, "two waypoints"))
    f = tmp_path / "strings.npy"
    np.save(f, np.array([["a", "b", "c"], ["d", "e", "f"]]))
    cases.append((f, "real numbers"))
    cases.append((tmp_path / "missing.npy", "does not exist"))
    cases.append((tmp_path / "missing.csv", "does not exist"))
    d = tmp_path / "folder.csv"
    d.mkdir()
    cases.append((d, "folder"))
    f = tmp_path / "path.txt"
    f.write_text("0 0 0\n1 1 1\n")
    cases.append((f, "extension"))
    f = tmp_path / "noext"
    f.write_text("0 0 0\n1 1 1\n")
    cases.append((f, "extension"))
    cases.append((tmp_path / "missing.txt", "does not exist"))  # the first problem to fix
    f = tmp_path / "garbage.csv"
    f.write_text("x,y,z\n0,0,0\nhello world, this is not a path\n")
    cases.append((f, "line 3"))
    f = tmp_path / "garbage.npy"
    f.write_text("certainly not an npy file\n")
    cases.append((f, "not a .npy file"))
    f = tmp_path / "binary.csv"
    f.write_bytes(bytes(range(128, 256)))
    cases.append((f, "text"))
    f = tmp_path / "ragged.csv"
    f.write_text("0,0,0\n1,1\n")
    cases.append((f, "columns"))
    f = tmp_path / "empty.csv"
    f.write_text("# nothing\n\n")
    cases.append((f, "no numbers"))
    f = tmp_path / "truncated.npy"
    np.save(f, np.zeros((10, 3)))
    f.write_bytes(f.read_bytes()[:100])
    cases.append((f, "npy"))
    return cases


def test_load_path_bad_files_name_the_file_and_the_problem(tmp_path):
    for file, words in _bad_files(tmp_path):
        with pytest.raises(ValueError) as info:
            pa.load_path(file)
        message = str(info.value)
        assert str(file) in message, message
        assert words in message, (file.name, message)


# ----------------------------------------------------------------------------
# Bang-bang profile
# ----------------------------------------------------------------------------


def _segment_time(length, v_max, a_max):
    """The closed form, written out independently of the library."""
    if length * a_max >= v_max**2:
        return length / v_max + v_max / a_max
    return 2.0 * math.sqrt(length / a_max)


def _fine_grid(ref, n=20001):
    return np.linspace(ref.start_time, ref.end_time, n)


def _acceleration(ref, t):
    return ref.position_trajectory.derivative(2).vector_values(np.asarray(t)).T


CASES = [
    # (waypoints, v_max, a_max): trapezoids, triangles and a mix
    (pa.zigzag_path()[:12], 1.0, 1.0),
    (pa.zigzag_path()[:12], 0.5, 2.0),
    (pa.subsample(pa.lissajous_path(), 8), 2.0, 0.7),
    (np.random.default_rng(3).normal(scale=2.0, size=(15, 3)), 1.3, 0.9),
]


@pytest.mark.parametrize("waypoints, v_max, a_max", CASES)
def test_bang_bang_limits_rest_waypoints_and_total_time(waypoints, v_max, a_max):
    ref = tr.bang_bang_profile(waypoints, v_max=v_max, a_max=a_max, start_time=2.0)
    t = _fine_grid(ref)
    assert np.linalg.norm(ref.velocity(t), axis=1).max() <= v_max + TOL
    assert np.linalg.norm(_acceleration(ref, t), axis=1).max() <= a_max + TOL
    # At rest, exactly at each waypoint, at its waypoint time.
    np.testing.assert_allclose(ref.position(ref.waypoint_times), waypoints, atol=TOL, rtol=0)
    np.testing.assert_allclose(ref.velocity(ref.waypoint_times), 0.0, atol=TOL)
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    expected = [_segment_time(L, v_max, a_max) for L in lengths]
    np.testing.assert_allclose(np.diff(ref.waypoint_times), expected, rtol=1e-12, atol=1e-12)
    assert ref.start_time == 2.0 and ref.waypoint_times[0] == 2.0
    assert ref.end_time == pytest.approx(2.0 + sum(expected), abs=1e-9)
    assert ref.waypoint_times[-1] == ref.end_time
    assert ref.profile == "bang_bang"


def test_bang_bang_is_piecewise_quadratic_at_plus_minus_a_max_or_cruising():
    waypoints, v_max, a_max = CASES[0]
    ref = tr.bang_bang_profile(waypoints, v_max=v_max, a_max=a_max)
    traj = ref.position_trajectory
    breaks = np.asarray(traj.get_segment_times())
    assert all(traj.getSegmentPolynomialDegree(i) <= 2 for i in range(traj.get_number_of_segments()))
    mids = 0.5 * (breaks[:-1] + breaks[1:])
    acc = np.linalg.norm(_acceleration(ref, mids), axis=1)
    assert np.all((np.abs(acc) < 1e-12) | (np.abs(acc - a_max) < 1e-12))
    # The stored velocity is the exact derivative: compare with central differences.
    t = np.random.default_rng(0).uniform(ref.start_time + 1e-3, ref.end_time - 1e-3, 50)
    h = 1e-6
    fd = (ref.position(t + h) - ref.position(t - h)) / (2 * h)
    np.testing.assert_allclose(ref.velocity(t), fd, atol=1e-6)


@pytest.mark.parametrize("waypoints, v_max, a_max", CASES)
def test_bang_bang_moves_along_the_straight_segments(waypoints, v_max, a_max):
    ref = tr.bang_bang_profile(waypoints, v_max=v_max, a_max=a_max)
    for i in range(len(waypoints) - 1):
        t = np.linspace(ref.waypoint_times[i], ref.waypoint_times[i + 1], 101)
        assert contour_error(ref.position(t), waypoints[i : i + 2]).max() < 1e-9


def test_bang_bang_trapezoid_and_triangle_peak_speeds():
    v_max, a_max = 1.0, 0.5  # full speed needs L ≥ v²/a = 2 m
    for length, peak in ((5.0, v_max), (2.0, v_max), (0.5, math.sqrt(0.5 * a_max))):
        ref = tr.bang_bang_profile([[0, 0, 0], [0, length, 0]], v_max=v_max, a_max=a_max)
        speed = np.linalg.norm(ref.velocity(_fine_grid(ref, 40001)), axis=1)
        assert speed.max() == pytest.approx(peak, abs=1e-4)
        assert ref.duration == pytest.approx(_segment_time(length, v_max, a_max), abs=1e-12)


def test_bang_bang_with_a_barely_reached_cruise_respects_both_limits():
    v_max, a_max = 1.0, 4.0
    length = v_max**2 / a_max + 1e-10 * v_max  # a cruise of 0.1 ns
    ref = tr.bang_bang_profile([[0, 0, 0], [length, 0, 0]], v_max=v_max, a_max=a_max)
    t = _fine_grid(ref)
    assert np.linalg.norm(ref.velocity(t), axis=1).max() <= v_max + TOL
    assert np.linalg.norm(_acceleration(ref, t), axis=1).max() <= a_max + TOL
    np.testing.assert_allclose(ref.position(ref.end_time), [length, 0, 0], atol=TOL)
    assert ref.duration == pytest.approx(_segment_time(length, v_max, a_max), abs=1e-9)


def test_bang_bang_repeated_waypoints_and_hold_start():
    w = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 0]], dtype=float)
    ref = tr.bang_bang_profile(w, v_max=1.0, a_max=1.0, start_time=1.0, hold_start=0.5)
    assert ref.waypoint_times[0] == ref.waypoint_times[1] == 1.5
    assert ref.waypoint_times[2] == ref.waypoint_times[3]
    np.testing.assert_allclose(ref.position(ref.waypoint_times), w, atol=TOL)
    np.testing.assert_allclose(ref.end_time, 1.5 + 2 * _segment_time(1.0, 1.0, 1.0), atol=1e-12)
    # Held at the start before start_time and during hold_start, at the end after end_time.
    for t in (0.0, 1.0, 1.25, 1.5):
        np.testing.assert_array_equal(ref.position(t), w[0])
        np.testing.assert_array_equal(ref.velocity(t), 0.0)
    for t in (ref.end_time, ref.end_time + 0.1, ref.end_time + 100.0):
        np.testing.assert_allclose(ref.position(t), w[-1], atol=TOL)
        np.testing.assert_allclose(ref.velocity(t), 0.0, atol=TOL)


def test_bang_bang_validation():
    w = pa.zigzag_path()[:3]
    for bad in (0.0, -1.0, math.nan, math.inf, "1", True):
        with pytest.raises(ValueError, match="^v_max"):
            tr.bang_bang_profile(w, v_max=bad, a_max=1.0)
        with pytest.raises(ValueError, match="^a_max"):
            tr.bang_bang_profile(w, v_max=1.0, a_max=bad)
    with pytest.raises(ValueError, match="^hold_start"):
        tr.bang_bang_profile(w, v_max=1.0, a_max=1.0, hold_start=-1.0)
    with pytest.raises(ValueError, match="^start_time"):
        tr.bang_bang_profile(w, v_max=1.0, a_max=1.0, start_time=math.nan)
    with pytest.raises(ValueError, match="^waypoints"):
        tr.bang_bang_profile(np.ones((3, 3)), v_max=1.0, a_max=1.0)
    with pytest.raises(ValueError, match="^waypoints"):
        tr.bang_bang_profile(w[:1], v_max=1.0, a_max=1.0)
    with pytest.raises(ValueError, match="^waypoints"):
        tr.bang_bang_profile([[0, 0, 0], [1, math.nan, 0]], v_max=1.0, a_max=1.0)
    with pytest.raises(ValueError, match="^waypoints"):
        tr.bang_bang_profile(np.zeros((3, 2)), v_max=1.0, a_max=1.0)
    with pytest.raises(TypeError):  # v_max and a_max are keyword-only
        tr.bang_bang_profile(w, 1.0, 1.0)


# ----------------------------------------------------------------------------
# Smooth profile
# ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "waypoints, v_max, a_max",
    [
        (pa.helix_path(), 1.0, 1.0),
        (pa.subsample(pa.lissajous_path(), 4), 2.0, 1.5),
        (pa.zigzag_path(), 1.0, 0.5),
        (np.array([[0.0, 0, 0], [3, 0, 0]]), 1.0, 1.0),
    ],
)
def test_smooth_profile_respects_limits_and_passes_waypoints(waypoints, v_max, a_max):
    ref = tr.smooth_profile(waypoints, v_max=v_max, a_max=a_max, start_time=1.0)
    t = _fine_grid(ref, 100001)
    speed = np.linalg.norm(ref.velocity(t), axis=1)
    assert speed.max() <= v_max + TOL
    assert np.linalg.norm(_acceleration(ref, t), axis=1).max() <= a_max + TOL
    np.testing.assert_allclose(ref.position(ref.waypoint_times), waypoints, atol=TOL)
    np.testing.assert_allclose(ref.velocity([ref.start_time, ref.end_time]), 0.0, atol=TOL)
    assert ref.start_time == 1.0 and ref.profile == "smooth"
    assert np.all(np.diff(ref.waypoint_times) > 0)
    # It does not stop at the interior waypoints, and is not absurdly slow.
    assert np.all(np.linalg.norm(ref.velocity(ref.waypoint_times[1:-1]), axis=1) > 1e-3)
    assert speed.max() > 0.5 * v_max
    # C²: the acceleration is continuous across the breaks.
    breaks = np.asarray(ref.position_trajectory.get_segment_times())[1:-1]
    acc = ref.position_trajectory.derivative(2)
    np.testing.assert_allclose(acc.vector_values(breaks - 1e-9), acc.vector_values(breaks + 1e-9), atol=1e-6)


def test_smooth_profile_is_faster_than_stopping_everywhere():
    w = pa.subsample(pa.lissajous_path(), 4)
    smooth = tr.smooth_profile(w, v_max=1.0, a_max=1.0)
    bang = tr.bang_bang_profile(w, v_max=1.0, a_max=1.0)
    assert smooth.duration < bang.duration


def test_smooth_profile_repeated_waypoints_and_hold():
    w = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0]], dtype=float)
    ref = tr.smooth_profile(w, v_max=1.0, a_max=1.0, hold_start=2.0)
    assert ref.waypoint_times[1] == ref.waypoint_times[2]
    assert ref.waypoint_times[0] == 2.0
    np.testing.assert_allclose(ref.position(ref.waypoint_times), w, atol=TOL)
    np.testing.assert_array_equal(ref.position(1.0), w[0])
    np.testing.assert_allclose(ref.position(ref.end_time + 5.0), w[-1], atol=TOL)
    np.testing.assert_array_equal(ref.velocity(ref.end_time + 5.0), 0.0)
    with pytest.raises(ValueError, match="^waypoints"):
        tr.smooth_profile(np.ones((4, 3)), v_max=1.0, a_max=1.0)
    with pytest.raises(ValueError, match="^v_max"):
        tr.smooth_profile(w, v_max=-1.0, a_max=1.0)


# ----------------------------------------------------------------------------
# ReferenceTrajectory helpers
# ----------------------------------------------------------------------------


def test_reference_trajectory_evaluation_shapes_and_sampling():
    ref = tr.bang_bang_profile(pa.zigzag_path()[:4], v_max=1.0, a_max=1.0)
    assert ref.position(0.3).shape == (3,)
    assert ref.position([0.1, 0.2]).shape == (2, 3)
    grid = np.linspace(0, 1, 10).reshape(2, 5)
    assert ref.velocity(grid).shape == (2, 5, 3)
    np.testing.assert_array_equal(ref.velocity(grid)[1, 2], ref.velocity(grid[1, 2]))
    t, p, vel = ref.sample(0.1)
    assert t[0] == ref.start_time and ref.end_time <= t[-1] < ref.end_time + 0.1
    np.testing.assert_allclose(np.diff(t), 0.1)
    np.testing.assert_array_equal(p, ref.position(t))
    np.testing.assert_array_equal(vel, ref.velocity(t))
    np.testing.assert_allclose(p[-1], ref.waypoints[-1], atol=TOL)
    np.testing.assert_allclose(ref.final_point, ref.waypoints[-1], atol=TOL)
    with pytest.raises(ValueError):
        ref.waypoints[0, 0] = 5.0  # read-only
    with pytest.raises(ValueError, match="^dt"):
        ref.sample(0.0)


def test_constant_reference():
    ref = tr.constant_reference([1.0, 1.0, 1.0], 10.0)
    assert (ref.start_time, ref.end_time, ref.profile) == (0.0, 10.0, "constant")
    t = np.array([-1.0, 0.0, 3.3, 10.0, 20.0])
    np.testing.assert_array_equal(ref.position(t), np.ones((5, 3)))
    np.testing.assert_array_equal(ref.velocity(t), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="^duration"):
        tr.constant_reference([1.0, 1.0, 1.0], 0.0)
    with pytest.raises(ValueError, match="^point"):
        tr.constant_reference([1.0, 1.0], 1.0)


def test_time_parametrize_by_name():
    w = pa.zigzag_path()[:5]
    assert tr.time_parametrize(w, profile="smooth", v_max=1.0, a_max=1.0).profile == "smooth"
    bang = tr.time_parametrize(w, v_max=1.0, a_max=1.0)
    assert bang.profile == "bang_bang"
    assert bang.end_time == tr.bang_bang_profile(w, v_max=1.0, a_max=1.0).end_time
    with pytest.raises(ValueError, match="^profile"):
        tr.time_parametrize(w, profile="jerk", v_max=1.0, a_max=1.0)


# ----------------------------------------------------------------------------
# Property test: random paths and limits
# ----------------------------------------------------------------------------

from hypothesis import assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402


@settings(max_examples=30, deadline=None)
@given(
    waypoints=arrays(float, st.tuples(st.integers(2, 8), st.just(3)), elements=st.floats(-5, 5, width=32)),
    v_max=st.floats(0.1, 5.0),
    a_max=st.floats(0.1, 5.0),
    profile=st.sampled_from(["bang_bang", "smooth"]),
)
def test_random_paths_respect_limits_and_pass_waypoints(waypoints, v_max, a_max, profile):
    # Repeated (or nearly repeated) waypoints have their own tests above.
    assume(np.all(np.linalg.norm(np.diff(waypoints, axis=0), axis=1) > 1e-6))
    ref = tr.time_parametrize(waypoints, profile=profile, v_max=v_max, a_max=a_max)
    t = _fine_grid(ref, 4001)
    assert np.linalg.norm(ref.velocity(t), axis=1).max() <= v_max * (1 + 1e-9)
    assert np.linalg.norm(_acceleration(ref, t), axis=1).max() <= a_max * (1 + 1e-9)
    np.testing.assert_allclose(ref.position(ref.waypoint_times), waypoints, atol=1e-8)
    np.testing.assert_allclose(ref.velocity([ref.start_time, ref.end_time]), 0.0, atol=1e-8)
    if profile == "bang_bang":
        lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
        total = sum(_segment_time(L, v_max, a_max) for L in lengths)
        assert ref.duration == pytest.approx(total, rel=1e-12, abs=1e-9)

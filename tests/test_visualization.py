"""Meshcat scene, HTML replays and the live QuadrotorVisualizer.

The flights are synthetic (tests/synthetic_flight.py): arrays of the right
shapes, so these tests do not wait for the closed loop.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import time
from pathlib import Path

import browser_check as bc
import numpy as np
import pytest
from net_check import listening_addresses
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from synthetic_flight import synthetic_result

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.model.dynamics import rotation_matrix
from drake_quad.model.params import QuadrotorParams
from drake_quad.viz import replay as replay_module
from drake_quad.viz.meshcat_scene import framing_camera_pose, make_meshcat, quadrotor_pose, rotor_positions
from drake_quad.viz.meshcat_visualizer import QuadrotorVisualizer
from drake_quad.viz.replay import save_replay
from drake_quad.viz.replay_page import write_static_html

MB = 1_000_000


def embedded_commands(html: str) -> list[bytes]:
    """The msgpack commands that Drake's StaticHtml embeds as base64 data: URLs."""
    return [base64.b64decode(m) for m in re.findall(r'fetch\("data:application/octet-[a-z]+;base64,([^"]*)"\)', html)]


# Geometry and pose -------------------------------------------------------------


def test_rotor_layout_follows_the_mixer():
    params = QuadrotorParams()
    r = rotor_positions(params)
    arm = params.arm_length
    # Plus layout: each rotor on one body axis at the arm's length.
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), arm)
    # Roll torque l·u2 = l·K_f(Ω4² − Ω2²): rotor 4 at +y, rotor 2 at −y.
    assert r[3, 1] == pytest.approx(arm) and r[1, 1] == pytest.approx(-arm)
    # Pitch torque l·u3 = l·K_f(Ω1² − Ω3²) = −Σ r_x f: rotor 1 at −x, rotor 3 at +x (front).
    assert r[0, 0] == pytest.approx(-arm) and r[2, 0] == pytest.approx(arm)


def test_quadrotor_pose_uses_the_state_convention():
    x = np.zeros(12)
    x[0:3] = [1.0, -2.0, 3.0]
    x[6:9] = [0.1, -0.2, 0.7]
    X = quadrotor_pose(x)
    np.testing.assert_allclose(X.translation(), x[0:3])
    np.testing.assert_allclose(X.rotation().matrix(), rotation_matrix(*x[6:9]), atol=1e-15)


# Meshcat servers ---------------------------------------------------------------


def test_two_meshcats_get_two_ports_on_localhost_only():
    a = make_meshcat()
    b = make_meshcat()
    assert a.port() != b.port()
    assert "localhost" in a.web_url()
    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp to check the listening address")
    for port in (a.port(), b.port()):
        addresses = listening_addresses(port)
        assert addresses, f"nothing listens on port {port}"
        # 127.0.0.1 is 0100007F, ::1 is 0…01; never 0.0.0.0 or ::.
        assert addresses <= {"0100007F", "00000000000000000000000001000000"}, addresses


# Replays -----------------------------------------------------------------------


REPLAY_FLIGHT = dict(duration=6.0, horizon=5)


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    """A 6 s replay with a 6-point horizon, and its ReplayInfo."""
    folder = tmp_path_factory.mktemp("replay")
    info = save_replay(synthetic_result(**REPLAY_FLIGHT), folder / "flight.html")
    return info


def test_replay_is_self_contained_and_animated(replay):
    html = replay.path.read_text(encoding="utf-8")
    # No external resources: no script/link/img/iframe fetched from http(s).
    assert not re.search(r"<(script|link|img|iframe)\b[^>]*\b(src|href)\s*=\s*[\"']?\s*(https?:)?//", html, re.I)
    assert 2 * MB < replay.size_bytes < 5 * MB
    assert replay.num_frames == 61 and replay.stride == 1
    assert replay.num_horizon_points == 6
    assert replay.num_path_chunks == 6
    commands = embedded_commands(html)
    animation = [c for c in commands if b"set_animation" in c]
    assert len(animation) == 1, "expected one animation command"
    clip = animation[0]
    for path in [b"/drake_quad/quadrotor", b"/drake_quad/target", b"/drake_quad/horizon/point_5",
                 b"/drake_quad/flown_path/chunk_5"]:
        assert path in clip, path
    # Every tick of the vehicle's pose is a keyframe (position and quaternion tracks).
    assert clip.count(b".quaternion") >= 1
    objects = b"".join(c for c in commands if b"set_object" in c)
    for name in [b"quadrotor/body", b"quadrotor/rotor_1", b"quadrotor/heading", b"reference_path", b"target"]:
        assert name in objects, name
    assert 'id="drake-quad-seek"' in html


def test_replay_of_60_s_at_10_hz_is_small(tmp_path):
    result = synthetic_result(duration=60.0, dt=0.1, horizon=20)
    start = time.perf_counter()
    info = save_replay(result, tmp_path / "long.html")
    elapsed = time.perf_counter() - start
    print(f"60 s, N=20: {info.size_bytes / MB:.2f} MB in {elapsed:.2f} s, {info.num_frames} frames")
    assert info.num_frames == 601 and info.num_horizon_points == 21
    assert info.size_bytes < 5 * MB
    # Subsampling trades frames for size.
    small = save_replay(result, tmp_path / "sub.html", max_frames=150, max_horizon_points=6)
    assert small.stride == 5 and small.num_frames == 121 and small.num_horizon_points == 6
    assert small.size_bytes < info.size_bytes


def test_replay_without_plan_has_no_horizon(tmp_path):
    info = save_replay(synthetic_result(duration=2.0, horizon=None), tmp_path / "lqr.html")
    assert info.num_horizon_points == 0
    assert b"horizon" not in b"".join(embedded_commands(info.path.read_text()))


def test_fixed_target_is_placed_once_not_animated(tmp_path):
    result = synthetic_result(duration=2.0)
    result.y_ref[:] = [1.0, 2.0, 3.0]
    commands = embedded_commands(save_replay(result, tmp_path / "fixed.html").path.read_text())
    (animation,) = [c for c in commands if b"set_animation" in c]
    assert b"/drake_quad/target" not in animation
    assert any(b"set_transform" in c and b"/drake_quad/target" in c for c in commands)


def test_replay_into_a_given_meshcat_replaces_its_scene(tmp_path):
    meshcat = make_meshcat()
    save_replay(synthetic_result(duration=1.0), tmp_path / "a.html", meshcat=meshcat,
                reference_path=np.array([[0, 0, 0], [1, 1, 1], [2, 0, 1.0]]))
    assert meshcat.HasPath("/drake_quad/quadrotor/body")
    assert meshcat.HasPath("/drake_quad/horizon/point_0")
    save_replay(synthetic_result(duration=1.0, horizon=None), tmp_path / "b.html", meshcat=meshcat)
    assert not meshcat.HasPath("/drake_quad/horizon/point_0")


def test_replay_rejects_bad_arrays(tmp_path):
    result = synthetic_result(duration=1.0)
    with pytest.raises(ValueError, match="reference_path"):
        save_replay(result, tmp_path / "x.html", reference_path=np.zeros((5, 2)))
    with pytest.raises(ValueError, match="max_frames"):
        save_replay(result, tmp_path / "x.html", max_frames=1)
    assert not (tmp_path / "x.html").exists()


def _no_meshcat(*args, **kwargs):
    raise AssertionError("save_replay drew before checking the folder")


def test_missing_folder_raises_oserror_naming_it_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setattr(replay_module, "make_meshcat", _no_meshcat)
    folder = tmp_path / "no_such_folder"
    with pytest.raises(OSError, match=re.escape(str(folder))):
        save_replay(synthetic_result(duration=1.0), folder / "r.html")
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("x")
    with pytest.raises(OSError, match=re.escape(str(not_a_folder))):
        save_replay(synthetic_result(duration=1.0), not_a_folder / "r.html")


def test_unwritable_folder_raises_oserror_naming_it(unwritable_folder, monkeypatch):
    monkeypatch.setattr(replay_module, "make_meshcat", _no_meshcat)
    folder = unwritable_folder
    with pytest.raises(OSError, match=re.escape(str(folder))) as error:
        save_replay(synthetic_result(duration=1.0), folder / "r.html")
    assert "not writable" in str(error.value)
    assert not (folder / "r.html").exists()


def test_failed_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "r.html"
    target.write_text("the previous replay")

    def failing_replace(src, dst):
        raise OSError(28, "No space left on device (simulated)")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="simulated"):
        save_replay(synthetic_result(duration=1.0), target)
    monkeypatch.undo()
    assert target.read_text() == "the previous replay"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html"], "a temporary file was left behind"


# The live visualizer --------------------------------------------------------------


def test_visualizer_draws_in_a_diagram_and_records(tmp_path):
    horizon = 3
    meshcat = make_meshcat()
    builder = DiagramBuilder()
    x = np.zeros(12)
    x[0:3] = [0.5, 0.2, 1.0]
    x[8] = 0.3
    plan = np.zeros((horizon + 1, 12))
    plan[:, 0] = np.linspace(0.5, 1.0, horizon + 1)
    state = builder.AddSystem(ConstantVectorSource(x))
    plan_source = builder.AddSystem(ConstantVectorSource(plan.ravel()))
    visualizer = builder.AddSystem(QuadrotorVisualizer(
        meshcat, publish_period=0.05, horizon=horizon,
        reference_path=np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1.0]]), target=[1.0, 1.0, 1.0],
    ))
    assert visualizer.get_input_port(0).get_name() == "state"
    assert visualizer.GetInputPort("plan").size() == (horizon + 1) * 12
    builder.Connect(state.get_output_port(), visualizer.GetInputPort("state"))
    builder.Connect(plan_source.get_output_port(), visualizer.GetInputPort("plan"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    meshcat.StartRecording(set_visualizations_while_recording=False)
    simulator.AdvanceTo(0.5)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    for path in ["quadrotor/body", "flown_path", "reference_path", "horizon/point_3", "horizon/line", "target"]:
        assert meshcat.HasPath(f"/drake_quad/{path}"), path
    html = write_static_html(meshcat, tmp_path / "live.html").read_text()
    animation = [c for c in embedded_commands(html) if b"set_animation" in c]
    assert animation and b"/drake_quad/quadrotor" in animation[0]
    assert 'id="drake-quad-seek"' in html


def test_visualizer_without_plan_port():
    visualizer = QuadrotorVisualizer(make_meshcat())
    assert visualizer.num_input_ports() == 1
    context = visualizer.CreateDefaultContext()
    visualizer.GetInputPort("state").FixValue(context, np.zeros(12))
    visualizer.ForcedPublish(context)
    with pytest.raises(ValueError, match="publish_period"):
        QuadrotorVisualizer(make_meshcat(), publish_period=0.0)


# In a browser ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chromium():
    path = bc.find_chromium()
    if path is None and os.environ.get("DRAKE_QUAD_REQUIRE_BROWSER"):
        pytest.fail("Chromium is not installed but $DRAKE_QUAD_REQUIRE_BROWSER is set")
    if path is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install -y chromium); "
                    "the browser test of the replay needs it")
    return path


def test_replay_renders_offline_in_headless_chromium(replay, chromium, tmp_path_factory):
    """Open the replay offline (file://) in headless Chromium at two replay times.

    How the time is set: save_replay appends a small script to Drake's page that
    reads a ``#t=<seconds>`` URL fragment, waits until the viewer has loaded the
    animation (the page feeds its commands through promises), then calls the
    meshcat viewer's own ``viewer.animator.pause()`` and ``viewer.animator.seek(t)``
    — the same calls as its "time" slider. ``--virtual-time-budget`` lets the
    page's promises and timers run (in virtual time) before the screenshot. The
    script also sets ``document.title``, which ``--dump-dom`` shows, to prove the
    seek ran.

    Two empty Meshcat pages (StaticHtml of a Meshcat with nothing added) are the
    references, at the same window size: one with the default camera, one with
    the replay's camera pose, so that only the drawn scene differs from the
    replay. The replay must differ from both by a measured fraction of pixels,
    must show the red front rotor, and the two replay times must differ from
    each other (the vehicle moved, the flown path grew). Set
    ``$DRAKE_QUAD_SCREENSHOT_DIR`` to keep the PNGs.
    """
    out = tmp_path_factory.mktemp("screenshots")
    empty_html = out / "empty.html"
    empty_html.write_text(make_meshcat().StaticHtml(), encoding="utf-8")
    flight = synthetic_result(**REPLAY_FLIGHT)
    framed = make_meshcat()
    framed.SetCameraPose(*framing_camera_pose(
        np.vstack([flight.position, flight.y_ref]), min_radius=4 * QuadrotorParams().arm_length))
    framed_html = out / "empty_framed.html"
    framed_html.write_text(framed.StaticHtml(), encoding="utf-8")

    def shot(url, name):
        return bc.read_rgb(bc.screenshot(url, out / name, chromium=chromium))

    empty = shot(bc.file_url(empty_html), "empty.png")
    empty_framed = shot(bc.file_url(framed_html), "empty_framed.png")
    early = shot(bc.file_url(replay.path, 1.0), "t1.png")
    late = shot(bc.file_url(replay.path, 5.0), "t5.png")
    keep = os.environ.get("DRAKE_QUAD_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        for name in ("empty.png", "empty_framed.png", "t1.png", "t5.png"):
            shutil.copy(out / name, Path(keep) / name)

    diff_early = bc.pixel_difference(early, empty)
    diff_late = bc.pixel_difference(late, empty)
    scene_early = bc.pixel_difference(early, empty_framed)
    scene_late = bc.pixel_difference(late, empty_framed)
    diff_times = bc.pixel_difference(early, late)
    red = [int(bc.color_mask(img, **bc.RED_PARTS).sum()) for img in (empty, early, late)]
    orange = [int(bc.color_mask(img, **bc.FLOWN_PATH).sum()) for img in (empty, early, late)]
    print(f"pixel differences: vs empty page t=1 {diff_early:.4f}, t=5 {diff_late:.4f}; "
          f"vs empty page with the same camera t=1 {scene_early:.4f}, t=5 {scene_late:.4f}; "
          f"t=1 vs t=5 {diff_times:.4f}; red pixels {red}; flown-path pixels {orange}")
    assert diff_early > 0.01 and diff_late > 0.01, "the replay looks like an empty Meshcat page"
    assert scene_early > 0.002 and scene_late > 0.002, "nothing drawn beyond the empty, framed page"
    assert diff_times > 0.002, "the two replay times look the same"
    assert red[0] < 10 and red[1] > 50 and red[2] > 50, f"front rotor not drawn: red pixels {red}"
    # The vehicle moved: the red parts' centroid shifted by several pixels.
    centroids = [np.argwhere(bc.color_mask(img, **bc.RED_PARTS)).mean(axis=0) for img in (early, late)]
    assert np.linalg.norm(centroids[0] - centroids[1]) > 10
    # The flown path grows: more of it is drawn at t = 5 s than at t = 1 s.
    assert orange[0] == 0 and orange[2] > orange[1]

    dom = bc.dump_dom(bc.file_url(replay.path, 2.5), chromium=chromium)
    assert "<title>drake_quad replay t=2.5</title>" in dom


def test_replay_of_a_real_60_s_flight_is_under_5_mb(tmp_path):
    from drake_quad.simulation.closed_loop import simulate
    from drake_quad.simulation.scenario import ControllerSpec, PathSpec, Scenario
    result = simulate(Scenario(path=PathSpec(shape="helix", v_max=2.0, a_max=2.0), duration=60.0,
                               controller=ControllerSpec(mpc=MpcConfig(horizon=20, terminal="cost", beta=4.0))))
    assert result.num_ticks == 601 and result.plan.shape == (601, 21, 12)
    info = save_replay(result, tmp_path / "helix.html")
    assert info.num_frames == 601 and info.size_bytes < 5 * MB

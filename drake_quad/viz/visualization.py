"""Meshcat drawing of the quadrotor, its paths and the MPC's predicted horizon.

Everything is built from primitive shapes (boxes, cylinders, spheres): nothing
is downloaded at run time (``pydrake.examples.QuadrotorGeometry`` fetches a
model and fails offline).

Three entry points share one piece of drawing code, :class:`QuadrotorScene`:

* :func:`make_meshcat` — a ``Meshcat`` that listens on localhost only, on a
  port Drake picks (7000, 7001, … for the instances of one process);
* :func:`save_replay` — animates a logged :class:`~drake_quad.io.result_files.FlightLog`
  tick by tick into a Meshcat recording and writes the self-contained
  ``StaticHtml()`` to a file, whole or not at all;
* :class:`QuadrotorVisualizer` — a ``LeafSystem`` (inputs ``state`` and,
  optionally, ``plan``) that draws the same scene periodically while a diagram
  simulates. If the Meshcat is recording, the visualizer's transforms go into
  the recording at the context time, like Drake's own ``MeshcatVisualizer``.

Scene tree (under ``prefix``, default ``/drake_quad``)::

    quadrotor/{body, arm_x, arm_y, rotor_1…rotor_4, heading}   the vehicle, posed from the state
    quadrotor/marker                                           sphere around it, in large scenes
    reference_path                                             line, the output reference
    flown_path[/chunk_k]                                       line, the true position
    horizon/point_k                                            spheres, x_0…x_N of the MPC plan
    target                                                     sphere at y_ref

A replay shows the flight's time on screen (bottom left), and, in a scene much larger
than the vehicle, a translucent sphere around the vehicle (2 % of the scene's size) so
that it stays visible when the camera frames the whole path.

The replay opens at any time of the flight, paused, with a URL fragment:
``replay.html#t=12.5`` (seconds). :func:`save_replay` adds a few lines of
script for that to Drake's page; they call the Meshcat viewer's own
``viewer.animator.pause()`` and ``viewer.animator.seek(t)``. Without a
fragment the animation plays once from the start, as Drake's replays do.
"""

from __future__ import annotations

import logging
import math
import os
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_quad.io.result_files import FlightLog, atomic_write_bytes, writable_folder
from drake_quad.model.dynamics import NUM_STATES, rotation_matrix
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import PITCH, POSITION, ROLL, YAW

__all__ = [
    "ARM_COLOR",
    "BODY_COLOR",
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_MAX_HORIZON_POINTS",
    "DEFAULT_PATH_CHUNK",
    "DEFAULT_PREFIX",
    "FLOWN_COLOR",
    "FRONT_ROTOR_COLOR",
    "HEADING_COLOR",
    "HORIZON_COLOR",
    "MARKER_COLOR",
    "MAX_PATH_CHUNKS",
    "QuadrotorScene",
    "QuadrotorVisualizer",
    "REAR_ROTOR_COLOR",
    "REFERENCE_COLOR",
    "ReplayInfo",
    "SIDE_ROTOR_COLOR",
    "TARGET_COLOR",
    "VEHICLE_MARKER_SHARE",
    "framing_camera_pose",
    "horizon_indices",
    "make_meshcat",
    "quadrotor_pose",
    "rotor_positions",
    "save_replay",
    "write_static_html",
]

DEFAULT_PREFIX = "/drake_quad"

# Colours. The front rotor (on the body +x axis, the heading) is red and the
# rear one black, so that front and back read at a glance; the side rotors are grey.
BODY_COLOR = Rgba(0.25, 0.35, 0.55, 1.0)
ARM_COLOR = Rgba(0.15, 0.15, 0.15, 1.0)
FRONT_ROTOR_COLOR = Rgba(0.85, 0.1, 0.1, 0.9)
REAR_ROTOR_COLOR = Rgba(0.05, 0.05, 0.05, 0.9)
SIDE_ROTOR_COLOR = Rgba(0.6, 0.6, 0.6, 0.9)
HEADING_COLOR = Rgba(0.9, 0.15, 0.1, 1.0)
REFERENCE_COLOR = Rgba(0.1, 0.45, 0.9, 1.0)
FLOWN_COLOR = Rgba(0.95, 0.5, 0.05, 1.0)
HORIZON_COLOR = Rgba(0.1, 0.7, 0.25, 1.0)
TARGET_COLOR = Rgba(0.9, 0.1, 0.6, 0.6)
MARKER_COLOR = Rgba(0.95, 0.5, 0.05, 0.25)

# A scene whose diagonal is more than this many vehicle sizes gets a marker around the
# vehicle (see QuadrotorScene.add_scale_marker): 2 % of the diagonal.
VEHICLE_MARKER_SHARE = 0.02

# Default budget of a replay (see save_replay): at most this many animated ticks
# and this many drawn points of each predicted horizon.
DEFAULT_MAX_FRAMES = 1200
DEFAULT_MAX_HORIZON_POINTS = 21
DEFAULT_PATH_CHUNK = 1.0  # s of flown path revealed at once in a replay
MAX_PATH_CHUNKS = 200  # each piece is a scene object (≈ 0.5 kB); long flights get longer pieces


def make_meshcat(port: int | None = None, *, show_stats_plot: bool = False, quiet: bool = False) -> Meshcat:
    """A Meshcat server listening on localhost only.

    Args:
        port: TCP port; None lets Drake take the first free one of 7000…7099, so
            two instances at once get two different ports.
        show_stats_plot: show the viewer's frame-rate plot.
        quiet: do not log Drake's "Meshcat listening for connections at ..." line
            (a replay's private server is never visited; ``fly --live`` prints its own).

    Drake's default ``MeshcatParams().host`` is "*" (every interface), and
    ``StartMeshcat()`` is meant for notebooks; here the host is pinned to
    "localhost" so that the viewer is not reachable from other machines.
    """
    params = MeshcatParams(host="localhost", port=port, show_stats_plot=show_stats_plot)
    if not quiet:
        return Meshcat(params)
    # pydrake keeps its C++ log level in step with the Python "drake" logger's.
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(max(logging.WARNING, level))
    try:
        return Meshcat(params)
    finally:
        logger.setLevel(level)


def quadrotor_pose(state) -> RigidTransform:
    """X_WB, the body pose in the world, from a state (12,): p = x[0:3] (m) and
    R = Rz(ψ)·Ry(θ)·Rx(φ) from x[6:9] (rad)."""
    x = np.asarray(state, dtype=float)
    R = rotation_matrix(x[ROLL], x[PITCH], x[YAW])
    return RigidTransform(RotationMatrix(np.asarray(R, dtype=float)), x[POSITION])


def rotor_positions(params: QuadrotorParams) -> np.ndarray:
    """Body-frame positions (4×3, m) of rotors 1…4, read off the mixer of eq. (1).

    Rotor j's thrust f_j makes the torques l·u2 (about body x) and l·u3 (about
    body y); with τ = r × f e3, τ_x = r_y·f and τ_y = −r_x·f, so r_y = l·M[1, j]/K_f
    and r_x = −l·M[2, j]/K_f. The layout is therefore the one the dynamics use.
    """
    mix, kf, arm = params.mixer, params.thrust_coefficient, params.arm_length
    return np.array([[-arm * mix[2, j] / kf, arm * mix[1, j] / kf, 0.0] for j in range(4)])


def horizon_indices(num_points: int, max_points: int) -> np.ndarray:
    """Indices of the plan's points to draw: all of 0…num_points−1 when they fit in
    ``max_points``, else ``max_points`` of them evenly spread, first and last kept."""
    if num_points <= max_points:
        return np.arange(num_points)
    return np.unique(np.round(np.linspace(0, num_points - 1, max_points)).astype(int))


class QuadrotorScene:
    """The drawing code shared by :func:`save_replay` and :class:`QuadrotorVisualizer`.

    Creates the objects once (``SetObject``); afterwards only transforms and
    visibility change, each optionally recorded at ``time`` (s) when the Meshcat
    is recording.

    Args:
        meshcat: where to draw.
        params: the quadrotor (arm length, rotor layout); the paper's by default.
        prefix: root of the scene tree; it is deleted and redrawn.
        num_horizon_points: spheres to create for the predicted horizon (0: none).
        horizon_radius: radius of those spheres, m.
        target_radius: radius of the target sphere, m.
    """

    def __init__(
        self,
        meshcat: Meshcat,
        *,
        params: QuadrotorParams | None = None,
        prefix: str = DEFAULT_PREFIX,
        num_horizon_points: int = 0,
        horizon_radius: float = 0.03,
        target_radius: float = 0.06,
    ):
        self.meshcat = meshcat
        self.params = QuadrotorParams() if params is None else params
        self.prefix = prefix.rstrip("/")
        self.num_horizon_points = int(num_horizon_points)
        meshcat.Delete(self.prefix)
        self._add_quadrotor()
        meshcat.SetObject(self.path("target"), Sphere(target_radius), TARGET_COLOR)
        for k in range(self.num_horizon_points):
            meshcat.SetObject(self.path(f"horizon/point_{k}"), Sphere(horizon_radius), HORIZON_COLOR)
        self._horizon_visible: list[bool | None] = [None] * self.num_horizon_points

    def path(self, name: str) -> str:
        return f"{self.prefix}/{name}"

    # The vehicle -------------------------------------------------------------

    def _add_quadrotor(self) -> None:
        mc, arm = self.meshcat, self.params.arm_length
        q = self.path("quadrotor")
        mc.SetObject(f"{q}/body", Box(0.4 * arm, 0.4 * arm, 0.2 * arm), BODY_COLOR)
        mc.SetObject(f"{q}/arm_x", Box(2 * arm, 0.04 * arm, 0.04 * arm), ARM_COLOR)
        mc.SetObject(f"{q}/arm_y", Box(0.04 * arm, 2 * arm, 0.04 * arm), ARM_COLOR)
        rotor_radius = 0.45 * arm
        for j, r in enumerate(rotor_positions(self.params)):
            if r[0] > 0.5 * arm:
                color = FRONT_ROTOR_COLOR
            elif r[0] < -0.5 * arm:
                color = REAR_ROTOR_COLOR
            else:
                color = SIDE_ROTOR_COLOR
            path = f"{q}/rotor_{j + 1}"
            # Drake's Cylinder is along its z axis: a flat disc above the arm tip.
            mc.SetObject(path, Cylinder(rotor_radius, 0.02 * arm), color)
            mc.SetTransform(path, RigidTransform(r + [0.0, 0.0, 0.06 * arm]))
        # Heading marker: a red bar along body +x, on top of the body.
        mc.SetObject(f"{q}/heading", Box(0.6 * arm, 0.08 * arm, 0.08 * arm), HEADING_COLOR)
        mc.SetTransform(f"{q}/heading", RigidTransform([0.35 * arm, 0.0, 0.14 * arm]))

    def set_quadrotor(self, state, time: float | None = None) -> None:
        """Pose the vehicle from a state (12,), recorded at ``time`` (s) if given."""
        self.meshcat.SetTransform(self.path("quadrotor"), quadrotor_pose(state), time_in_recording=time)

    def set_target(self, position, time: float | None = None) -> None:
        """Place the target sphere at ``position`` (3,), m."""
        self.meshcat.SetTransform(
            self.path("target"), RigidTransform(np.asarray(position, float)), time_in_recording=time
        )

    # Paths -------------------------------------------------------------------

    def set_reference_path(self, points, *, line_width: float = 2.0) -> None:
        """Draw the reference path, ``points`` (M×3), m."""
        self._set_line("reference_path", points, REFERENCE_COLOR, line_width)

    def set_flown_path(self, points, *, line_width: float = 3.0) -> None:
        """Draw the flown path whole, ``points`` (M×3), m."""
        self._set_line("flown_path", points, FLOWN_COLOR, line_width)

    def set_progressive_flown_path(self, points, times, *, chunk: float = DEFAULT_PATH_CHUNK,
                                   line_width: float = 3.0) -> int:
        """Draw the flown path in pieces of ``chunk`` seconds that appear as the
        recording reaches their end, so that the path grows behind the vehicle.

        A Meshcat animation can change transforms and properties but not a line's
        vertices, so each piece is its own line whose ``visible`` property is
        recorded: hidden at the first time, shown from its last point's time on.
        The drawn path lags the vehicle by less than ``chunk``.

        Args:
            points: positions (T×3), m. times: their times (T,), s, increasing.
        Returns:
            the number of pieces.
        """
        points = np.asarray(points, float)
        times = np.asarray(times, float)
        mc = self.meshcat
        mc.Delete(self.path("flown_path"))
        if len(points) < 2:
            return 0
        # Piece boundaries: the last tick of each chunk; consecutive pieces share
        # a point so that the line has no gaps.
        edges = [0]
        for k in range(1, len(times)):
            if times[k] - times[edges[-1]] >= chunk - 1e-9 or k == len(times) - 1:
                edges.append(k)
        t0 = times[0]
        for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            path = self.path(f"flown_path/chunk_{i}")
            self._set_line(f"flown_path/chunk_{i}", points[a:b + 1], FLOWN_COLOR, line_width)
            mc.SetProperty(path, "visible", False, time_in_recording=t0)
            mc.SetProperty(path, "visible", True, time_in_recording=times[b])
        return len(edges) - 1

    def _set_line(self, name: str, points, rgba: Rgba, line_width: float) -> None:
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"{name}: expected M×3 points, got shape {points.shape}")
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) < 2:
            self.meshcat.Delete(self.path(name))
            return
        self.meshcat.SetLine(self.path(name), np.asfortranarray(points.T), line_width, rgba)

    # The predicted horizon -----------------------------------------------------

    def set_horizon(self, positions, time: float | None = None) -> None:
        """Move the horizon spheres to ``positions`` (K×3, m, K ≤ num_horizon_points).

        Spheres without a finite position (a failed solve, a shorter plan) are
        hidden. Only the position is recorded (a ``position`` property, not a full
        transform), which halves the size of a replay; visibility is recorded only
        when it changes.
        """
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        for k in range(self.num_horizon_points):
            path = self.path(f"horizon/point_{k}")
            p = positions[k] if k < len(positions) else None
            visible = p is not None and bool(np.all(np.isfinite(p)))
            if visible != self._horizon_visible[k]:
                self.meshcat.SetProperty(path, "visible", visible, time_in_recording=time)
                self._horizon_visible[k] = visible
            if visible:
                self.meshcat.SetProperty(path, "position", [float(c) for c in p], time_in_recording=time)

    def set_horizon_line(self, positions) -> None:
        """Draw the horizon also as a line (live use only: a recorded animation
        cannot change a line's vertices)."""
        self._set_line("horizon/line", np.asarray(positions, float).reshape(-1, 3), HORIZON_COLOR, 2.0)

    def add_scale_marker(self, points, *, share: float = VEHICLE_MARKER_SHARE) -> float:
        """In a scene much larger than the vehicle, a translucent sphere around it of
        radius ``share`` × the scene's diagonal (the points' bounding box, m), so that
        the vehicle stays visible at the scene's scale (its own drawing keeps its true
        size). Added only when that radius exceeds the vehicle's (1.45 arm lengths:
        arm plus rotor); a child of the vehicle, so it moves with it at no cost in the
        recording. Returns the radius (0 when no marker was needed), m.
        """
        points = np.asarray(points, float).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        diagonal = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 0.0
        radius = share * diagonal
        if radius <= 1.45 * self.params.arm_length:
            return 0.0
        self.meshcat.SetObject(self.path("quadrotor/marker"), Sphere(radius), MARKER_COLOR)
        return radius

    # Camera --------------------------------------------------------------------

    def frame_camera(self, points, *, direction=(1.0, -1.6, 1.1), margin: float = 1.3) -> None:
        """Point the camera at ``points`` (M×3, m); see :func:`framing_camera_pose`."""
        camera, target = framing_camera_pose(
            points, direction=direction, margin=margin, min_radius=4 * self.params.arm_length
        )
        self.meshcat.SetCameraPose(camera, target)


def framing_camera_pose(points, *, direction=(1.0, -1.6, 1.1), margin: float = 1.3,
                        min_radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(p_WC, p_WT), m: a camera position and target that frame ``points`` (M×3, m).

    The target is the centre of the points' bounding box; the camera looks at it
    from ``direction`` (world frame; default: behind-left and above, so that
    the x axis runs left to right), at the distance at which a sphere of
    ``margin`` × the box's half-diagonal (at least ``min_radius``) fits in
    Meshcat's default 75° vertical field of view.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) == 0:
        points = np.zeros((1, 3))
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), float(min_radius))
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    distance = margin * radius / math.tan(math.radians(75.0) / 2)
    return center + distance * d, center


def _check_writable_folder(path: Path) -> None:
    """Raise OSError naming the folder unless a file can be created beside ``path``."""
    writable_folder(path.parent if str(path.parent) else Path("."), what="replay")


# Appended to Drake's StaticHtml page. The replay's commands arrive through
# promises (fetch of data: URLs); poll until the animation is loaded, then pause
# and seek with the viewer's own animator (meshcat's Animator.pause / .seek).
_SEEK_SCRIPT = """
<script id="drake-quad-seek">
(function () {
  var m = /(?:^#|[#&])t=([0-9.eE+-]+)/.exec(window.location.hash);
  if (!m) { return; }
  var t = parseFloat(m[1]);
  function trySeek() {
    var a = (typeof viewer !== "undefined") ? viewer.animator : null;
    if (!a || a.actions.length === 0) { setTimeout(trySeek, 20); return; }
    a.pause();
    a.seek(t);
    a.display_progress(t);
    document.title = "drake_quad replay t=" + t;
  }
  trySeek();
})();
</script>
"""


# The flight's time on screen: a small label, redrawn every animation frame from the
# viewer's animator (its ``time`` follows playback and the time slider). The viewer shows
# frame floor(time·fps), and tick k is recorded inside frame k (see ``rec_time`` in
# save_replay), so the tick on screen is at floor(time·fps)/fps after the start.
_CLOCK_SCRIPT = """
<div id="drake-quad-clock" style="position:fixed;left:12px;bottom:12px;z-index:1000;padding:2px 8px;
 font:600 16px/1.4 monospace;color:#1a1a1a;background:rgba(255,255,255,0.75);border-radius:4px;
 pointer-events:none">t = %(start).1f s</div>
<script id="drake-quad-clock-script">
(function () {
  var label = document.getElementById("drake-quad-clock");
  var fps = %(fps).9g, start = %(start).9g, digits = fps > 10 ? 2 : 1, last = null;
  function tick() {
    var a = (typeof viewer !== "undefined") ? viewer.animator : null;
    var t = start + (a ? Math.floor(Math.max(0, a.time || 0) * fps + 1e-6) / fps : 0);
    var text = "t = " + t.toFixed(digits) + " s";
    if (text !== last) { label.textContent = text; last = text; }
    window.requestAnimationFrame(tick);
  }
  tick();
})();
</script>
"""


def _inject_before_body_end(html: str, snippet: str) -> str:
    i = html.rfind("</body>")
    if i < 0:
        return html + snippet
    return html[:i] + snippet + html[i:]


def _inject_seek_script(html: str) -> str:
    return _inject_before_body_end(html, _SEEK_SCRIPT)


def write_static_html(meshcat: Meshcat, path: str | os.PathLike, *, clock: tuple[float, float] | None = None) -> Path:
    """Write ``meshcat.StaticHtml()`` (plus the ``#t=`` seek script) to ``path``,
    whole or not at all. Publish a recording first (``PublishRecording``) to
    include its animation.

    Args:
        clock: (fps, start): show the flight's time on screen for a recording of
            ``fps`` frames per second whose first frame is at ``start`` s (None: no clock).

    Raises:
        OSError: naming the folder if it does not exist or is not writable.
    """
    path = Path(path)
    _check_writable_folder(path)
    html = _inject_seek_script(meshcat.StaticHtml())
    if clock is not None:
        html = _inject_before_body_end(html, _CLOCK_SCRIPT % {"fps": clock[0], "start": clock[1]})
    return atomic_write_bytes(path, html.encode("utf-8"))


@dataclass(frozen=True)
class ReplayInfo:
    """What :func:`save_replay` wrote.

    Attributes:
        path: the HTML file. size_bytes: its size.
        num_frames: animated ticks (after subsampling). stride: ticks per frame.
        num_horizon_points: spheres drawn per horizon (0 when the plan is empty).
        num_path_chunks: pieces of the progressive flown path.
        duration: s of flight in the animation. write_seconds: wall time taken.
        marker_radius: m, of the sphere drawn around the vehicle so that it stays
            visible in a large scene (0: none; see ``QuadrotorScene.add_scale_marker``).
    """

    path: Path
    size_bytes: int
    num_frames: int
    stride: int
    num_horizon_points: int
    num_path_chunks: int
    duration: float
    write_seconds: float
    marker_radius: float = 0.0


def save_replay(
    result: FlightLog,
    path: str | os.PathLike,
    *,
    reference_path=None,
    meshcat: Meshcat | None = None,
    params: QuadrotorParams | None = None,
    prefix: str = DEFAULT_PREFIX,
    max_frames: int = DEFAULT_MAX_FRAMES,
    max_horizon_points: int = DEFAULT_MAX_HORIZON_POINTS,
    path_chunk: float = DEFAULT_PATH_CHUNK,
) -> ReplayInfo:
    """Animate a logged flight and write it as one self-contained HTML file.

    The recording holds, per animated tick k at time t_k: the vehicle's pose
    from ``result.state[k]``, the target at ``result.y_ref[k]`` (recorded only if
    y_ref moves), and the predicted positions of ``result.plan[k]`` (skipped when
    the plan's second axis is empty, as for the LQR). The reference path and the
    flown path are lines; the flown path appears piece by piece (``path_chunk``
    seconds each) as the vehicle flies it.

    Size (measured): Drake's viewer is ≈ 2.23 MB of the file. A 60 s flight at
    10 Hz gives 2.49 MB without a plan (LQR), 2.70 MB with a 6-point horizon
    (N = 5) and 3.24 MB with 21 points (N = 20), written in 0.1–0.2 s; a 600 s
    flight with N = 20 gives ≈ 4.2 MB. To stay small, only what changes is
    animated (a fixed target is placed once; the horizon spheres record their
    position only), at most ``max_frames`` ticks are animated (every
    ``stride``-th tick, stride = ceil(T / max_frames); the viewer interpolates
    between them), at most ``max_horizon_points`` points of each horizon are
    drawn (evenly spread, first and last kept), and the flown path has at most
    200 pieces (longer than ``path_chunk`` on long flights).

    Open ``path#t=12.5`` to start paused at 12.5 s.

    Args:
        result: the flight; arrays per tick as documented in SimulationResult.
        path: the HTML file to write (its folder must exist).
        reference_path: M×3 points (m) of the reference to draw as a line;
            default ``result.y_ref``.
        meshcat: draw into this Meshcat (its scene under ``prefix`` and its
            recording are replaced); default: a private one on localhost.
        params: the quadrotor, for its size and rotor layout.
        prefix: root of the scene tree.
        max_frames: most ticks to animate, ≥ 2.
        max_horizon_points: most points drawn per horizon, ≥ 2.
        path_chunk: s of flown path revealed at once, > 0.

    Returns:
        ReplayInfo with the size and what was animated.

    Raises:
        OSError: naming the folder, before any drawing, if ``path``'s folder does
            not exist or a file cannot be created in it; the file is written to a
            temporary name and renamed, so a failure leaves no partial file.
        ValueError: naming the field, for arrays of the wrong shape or bad options.
    """
    start = _time.perf_counter()
    path = Path(path)
    _check_writable_folder(path)
    if max_frames < 2:
        raise ValueError(f"max_frames: must be ≥ 2, got {max_frames}")
    if max_horizon_points < 2:
        raise ValueError(f"max_horizon_points: must be ≥ 2, got {max_horizon_points}")
    if not (path_chunk > 0 and math.isfinite(path_chunk)):
        raise ValueError(f"path_chunk: must be finite and > 0 s, got {path_chunk}")

    t = np.asarray(result.t, dtype=float)
    state = np.asarray(result.state, dtype=float)
    y_ref = np.asarray(result.y_ref, dtype=float)
    plan = np.asarray(result.plan, dtype=float)
    num_ticks = len(t)
    if num_ticks == 0:
        raise ValueError("result.t: the result has no ticks to replay")
    if state.shape != (num_ticks, NUM_STATES):
        raise ValueError(f"result.state: expected shape ({num_ticks}, {NUM_STATES}), got {state.shape}")
    if y_ref.shape != (num_ticks, 3):
        raise ValueError(f"result.y_ref: expected shape ({num_ticks}, 3), got {y_ref.shape}")
    if plan.ndim != 3 or plan.shape[0] != num_ticks or (plan.shape[1] > 0 and plan.shape[2] != NUM_STATES):
        raise ValueError(f"result.plan: expected shape ({num_ticks}, N+1, {NUM_STATES}), got {plan.shape}")
    if reference_path is None:
        reference_path = y_ref
    reference_path = np.asarray(reference_path, dtype=float)
    if reference_path.ndim != 2 or reference_path.shape[1] != 3:
        raise ValueError(f"reference_path: expected M×3 points, got shape {reference_path.shape}")

    stride = max(1, math.ceil(num_ticks / max_frames))
    ticks = np.arange(0, num_ticks, stride)
    if ticks[-1] != num_ticks - 1:
        ticks = np.append(ticks, num_ticks - 1)  # always end on the last tick
    times = t - t[0]
    # Frames of the animation: one per control period when the rate is a whole
    # number of Hz (the usual 10 Hz), else Drake's default 64 fps.
    dt = float(np.median(np.diff(t))) if num_ticks > 1 else 1.0
    rate = 1.0 / dt if dt > 0 else 64.0
    fps = float(round(rate)) if abs(rate - round(rate)) < 1e-6 and round(rate) >= 1 else 64.0
    # Drake stores a frame index floor(time·fps); ask for the middle of the
    # intended frame so that round-off (0.3·10 = 2.9999…) cannot merge two ticks.
    frame_of = np.round(times * fps).astype(int)

    def rec_time(k: int) -> float:
        return (frame_of[k] + 0.5) / fps

    horizon = horizon_indices(plan.shape[1], max_horizon_points) if plan.shape[1] > 0 else np.arange(0)

    mc = make_meshcat(quiet=True) if meshcat is None else meshcat
    mc.DeleteRecording()
    scene = QuadrotorScene(mc, params=params, prefix=prefix, num_horizon_points=len(horizon))
    scene.set_reference_path(reference_path)
    everything = np.vstack([state[:, :3], reference_path])
    scene.frame_camera(everything)
    marker_radius = scene.add_scale_marker(everything)

    mc.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    chunk = max(path_chunk, float(times[-1]) / MAX_PATH_CHUNKS)
    num_chunks = scene.set_progressive_flown_path(
        state[:, :3], [rec_time(k) for k in range(num_ticks)], chunk=chunk
    )
    target_moves = bool(np.any(np.ptp(y_ref, axis=0) > 1e-9))
    # Objects that do not move are placed once, outside the animation, so that
    # the file carries nothing for them per tick.
    scene.set_target(y_ref[0])
    for k in ticks:
        tk = rec_time(k)
        scene.set_quadrotor(state[k], tk)
        if target_moves:
            scene.set_target(y_ref[k], tk)
        if len(horizon):
            scene.set_horizon(plan[k, horizon, 0:3], tk)
    mc.StopRecording()
    # Show the first tick's scene in the page before the animation loads (and
    # in a live viewer of ``meshcat``).
    scene.set_quadrotor(state[0])
    if len(horizon):
        scene.set_horizon(plan[0, horizon, 0:3])
    mc.PublishRecording()
    write_static_html(mc, path, clock=(fps, float(t[0])))
    return ReplayInfo(
        path=path,
        size_bytes=path.stat().st_size,
        num_frames=len(ticks),
        stride=stride,
        num_horizon_points=len(horizon),
        num_path_chunks=num_chunks,
        duration=float(times[-1]),
        write_seconds=_time.perf_counter() - start,
        marker_radius=marker_radius,
    )


class QuadrotorVisualizer(LeafSystem):
    """Draws the quadrotor (and the MPC's plan) in Meshcat while a diagram runs.

    .. pydrake_system::

        name: QuadrotorVisualizer
        input_ports:
        - state
        - plan (with horizon only)

    Input ports:
        state (12): the plant state, absolute.
        plan ((N+1)·12, only when ``horizon`` is given): the predicted states
            x_0…x_N, flattened row by row (x_0 first).

    On every periodic publish (and on ``ForcedPublish``) it poses the vehicle,
    moves the horizon spheres and redraws the horizon line, and extends the flown
    path (one line of the positions published so far, restarted when time goes
    back). Transforms carry the context time as ``time_in_recording``, so a
    recording started with ``meshcat.StartRecording()`` captures the flight.

    Args:
        meshcat: where to draw (e.g. from :func:`make_meshcat`).
        params: the quadrotor, for its size and rotor layout.
        publish_period: s between drawings.
        horizon: N, to declare the ``plan`` port; None for no plan port.
        reference_path: M×3 points (m) drawn once as the reference line.
        target: (3,) m, where to draw a fixed target sphere; None hides it.
        prefix: root of the scene tree.
        max_trail_points: the flown-path line keeps at most this many points.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(
        self,
        meshcat: Meshcat,
        *,
        params: QuadrotorParams | None = None,
        publish_period: float = 1.0 / 30.0,
        horizon: int | None = None,
        reference_path=None,
        target=None,
        prefix: str = DEFAULT_PREFIX,
        max_trail_points: int = 5000,
    ):
        super().__init__()
        if not (publish_period > 0 and math.isfinite(publish_period)):
            raise ValueError(f"publish_period: must be finite and > 0 s, got {publish_period}")
        if horizon is not None and (int(horizon) != horizon or horizon < 0):
            raise ValueError(f"horizon: must be a whole number ≥ 0, got {horizon}")
        self._meshcat = meshcat
        self._horizon = None if horizon is None else int(horizon)
        self._state_port = self.DeclareVectorInputPort("state", BasicVector(NUM_STATES))
        self._plan_port = None
        if self._horizon is not None:
            self._plan_port = self.DeclareVectorInputPort("plan", BasicVector((self._horizon + 1) * NUM_STATES))
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        self._scene = QuadrotorScene(
            meshcat, params=params, prefix=prefix,
            num_horizon_points=0 if self._horizon is None else self._horizon + 1,
        )
        self._reference = None if reference_path is None else np.asarray(reference_path, float)
        if self._reference is not None:
            self._scene.set_reference_path(self._reference)
        if target is not None:
            self._scene.set_target(target)
        else:
            meshcat.SetProperty(self._scene.path("target"), "visible", False)
        self._max_trail = int(max_trail_points)
        self._trail: list[np.ndarray] = []
        self._last_time = -math.inf
        self._camera_set = False

    @property
    def scene(self) -> QuadrotorScene:
        return self._scene

    def get_input_port_state(self):
        return self._state_port

    def get_input_port_plan(self):
        """The plan port (declared only when ``horizon`` is given)."""
        if self._plan_port is None:
            raise RuntimeError("QuadrotorVisualizer: the plan port exists only when horizon is given")
        return self._plan_port

    def _publish(self, context):
        time = context.get_time()
        x = self._state_port.Eval(context)
        if time < self._last_time:
            self._trail.clear()  # a new simulation from an earlier time
        self._last_time = time
        self._scene.set_quadrotor(x, time)
        self._trail.append(np.array(x[0:3], dtype=float))
        if len(self._trail) > self._max_trail:
            # Keep the line bounded: drop every other old point.
            self._trail = self._trail[: -self._max_trail // 2 : 2] + self._trail[-self._max_trail // 2:]
        self._scene.set_flown_path(np.array(self._trail))
        if not self._camera_set:
            pts = [x[0:3]] if self._reference is None else [x[0:3], *self._reference]
            self._scene.frame_camera(np.array(pts))
            self._camera_set = True
        if self._plan_port is not None and self._plan_port.HasValue(context):
            plan = np.asarray(self._plan_port.Eval(context)).reshape(self._horizon + 1, NUM_STATES)
            self._scene.set_horizon(plan[:, 0:3], time)
            self._scene.set_horizon_line(plan[:, 0:3])

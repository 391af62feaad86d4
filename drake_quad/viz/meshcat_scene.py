"""The quadrotor's Meshcat scene: the vehicle, its paths, the MPC's predicted horizon.

:func:`make_meshcat` opens a Meshcat server on localhost; :class:`QuadrotorScene`
draws into it from primitive shapes (boxes, cylinders, spheres), and both the
replay writer (:mod:`drake_quad.viz.replay`) and the live visualizer system
(:mod:`drake_quad.viz.meshcat_visualizer`) draw through it.

Scene tree (under ``prefix``, default ``/drake_quad``)::

    quadrotor/{body, arm_x, arm_y, rotor_1…rotor_4, heading}   the vehicle, posed from the state
    quadrotor/marker                                           sphere around it, in large scenes
    reference_path                                             line, the output reference
    flown_path[/chunk_k]                                       line, the true position
    horizon/point_k, horizon/line                              spheres (and a line, live), x_0…x_N of the plan
    target                                                     sphere at y_ref

The front rotor (body +x, the heading) is red, the rear one black, the side ones grey.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from drake_quad.model.dynamics import rotation_matrix
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import PITCH, POSITION, ROLL, YAW

__all__ = [
    "ARM_COLOR",
    "BODY_COLOR",
    "DEFAULT_PREFIX",
    "FLOWN_COLOR",
    "FRONT_ROTOR_COLOR",
    "HEADING_COLOR",
    "HORIZON_COLOR",
    "MARKER_COLOR",
    "QuadrotorScene",
    "REAR_ROTOR_COLOR",
    "REFERENCE_COLOR",
    "SIDE_ROTOR_COLOR",
    "TARGET_COLOR",
    "VEHICLE_MARKER_SHARE",
    "framing_camera_pose",
    "make_meshcat",
    "quadrotor_pose",
    "rotor_positions",
]

DEFAULT_PREFIX = "/drake_quad"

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

# Radius of the marker around the vehicle in a large scene, as a share of the scene's
# diagonal (see QuadrotorScene.add_scale_marker).
VEHICLE_MARKER_SHARE = 0.02

# The vehicle's drawn extent, in arm lengths: the arm plus a rotor's radius.
_VEHICLE_RADIUS_IN_ARMS = 1.45
_ROTOR_RADIUS_IN_ARMS = 0.45

# Meshcat's default vertical field of view, rad.
_FIELD_OF_VIEW = math.radians(75.0)


def make_meshcat(port: int | None = None, *, show_stats_plot: bool = False, quiet: bool = False) -> Meshcat:
    """A Meshcat server listening on localhost only.

    Args:
        port: TCP port; None lets Drake take the first free one of 7000…7099, so
            two instances at once get two different ports.
        show_stats_plot: show the viewer's frame-rate plot.
        quiet: do not log Drake's "Meshcat listening for connections at ..." line
            (a replay's private server is never visited; ``fly --live`` prints its own).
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


class QuadrotorScene:
    """The quadrotor's scene in one Meshcat, drawn under ``prefix``.

    The constructor creates the objects (``SetObject``); the ``set_*`` methods then
    change only transforms, properties and lines, each recorded at ``time`` (s) when
    one is given and the Meshcat is recording.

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
        rotor_radius = _ROTOR_RADIUS_IN_ARMS * arm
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

    def set_progressive_flown_path(self, points, times, *, chunk: float, line_width: float = 3.0) -> int:
        """Draw the flown path in pieces of ``chunk`` seconds that appear as the
        recording reaches their end, so that the path grows behind the vehicle
        (lagging it by less than ``chunk``).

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
        # An animation cannot change a line's vertices, only properties: each piece is
        # its own line, hidden at the first time and shown from its last point's time.
        # Piece boundaries: the last tick of each chunk; consecutive pieces share a
        # point so that the line has no gaps.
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
        hidden. What is recorded: each sphere's ``position`` property (not a full
        transform), and its visibility when it changes.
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
        arm plus rotor), as a child of the vehicle, so that it moves with it.
        Returns the radius (0 when no marker was needed), m.
        """
        points = np.asarray(points, float).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        diagonal = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 0.0
        radius = share * diagonal
        if radius <= _VEHICLE_RADIUS_IN_ARMS * self.params.arm_length:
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
    distance = margin * radius / math.tan(_FIELD_OF_VIEW / 2)
    return center + distance * d, center



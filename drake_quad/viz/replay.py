"""Replays: a logged flight animated into one self-contained HTML file.

:func:`save_replay` draws a :class:`~drake_quad.io.result_files.FlightLog` with
:class:`~drake_quad.viz.meshcat_scene.QuadrotorScene`, records it tick by tick in a
Meshcat recording and writes the page (:mod:`drake_quad.viz.replay_page`). The page
shows the flight's time on screen and opens paused at ``replay.html#t=12.5``.
"""

from __future__ import annotations

import math
import os
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat

from drake_quad.io.result_files import FlightLog
from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import NUM_STATES
from drake_quad.viz.meshcat_scene import DEFAULT_PREFIX, QuadrotorScene, make_meshcat
from drake_quad.viz.replay_page import check_writable_folder, write_static_html

__all__ = [
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_MAX_HORIZON_POINTS",
    "DEFAULT_PATH_CHUNK",
    "MAX_PATH_CHUNKS",
    "ReplayInfo",
    "horizon_indices",
    "save_replay",
]

# Default budget of a replay: at most this many animated ticks and this many drawn
# points of each predicted horizon.
DEFAULT_MAX_FRAMES = 1200
DEFAULT_MAX_HORIZON_POINTS = 21
DEFAULT_PATH_CHUNK = 1.0  # s of flown path revealed at once
MAX_PATH_CHUNKS = 200  # each piece is a scene object: long flights get longer pieces

# The frame rate when the control rate is not a whole number of Hz: Drake's default.
_FALLBACK_FPS = 64.0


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


@dataclass(frozen=True)
class _Flight:
    """The arrays of a replay, checked: t (T,), state (T×12), y_ref (T×3),
    plan (T×(N+1)×12, or T×0×… without a plan), reference_path (M×3)."""

    t: np.ndarray
    state: np.ndarray
    y_ref: np.ndarray
    plan: np.ndarray
    reference_path: np.ndarray


@dataclass(frozen=True)
class _ReplayClock:
    """When each tick is recorded: at ``fps`` frames per second, tick k inside frame
    ``frame[k]`` (one frame per control period when the rate is a whole number of Hz)."""

    fps: float
    frame: np.ndarray

    @classmethod
    def for_times(cls, t) -> _ReplayClock:
        """The clock of ticks at times ``t`` (T,), s."""
        t = np.asarray(t, float)
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        rate = 1.0 / dt if dt > 0 else _FALLBACK_FPS
        whole = abs(rate - round(rate)) < 1e-6 and round(rate) >= 1
        fps = float(round(rate)) if whole else _FALLBACK_FPS
        return cls(fps=fps, frame=np.round((t - t[0]) * fps).astype(int))

    def time(self, k: int) -> float:
        """Recording time of tick k, s: the middle of its frame. Drake stores the frame
        floor(time·fps), so round-off (0.3·10 = 2.9999…) cannot merge two ticks."""
        return (self.frame[k] + 0.5) / self.fps


def horizon_indices(num_points: int, max_points: int) -> np.ndarray:
    """Indices of the plan's points to draw: all of 0…num_points−1 when they fit in
    ``max_points``, else ``max_points`` of them evenly spread, first and last kept."""
    if num_points <= max_points:
        return np.arange(num_points)
    return np.unique(np.round(np.linspace(0, num_points - 1, max_points)).astype(int))


def _animated_ticks(num_ticks: int, max_frames: int) -> np.ndarray:
    """Every ``ceil(num_ticks / max_frames)``-th tick, and always the last one."""
    stride = max(1, math.ceil(num_ticks / max_frames))
    ticks = np.arange(0, num_ticks, stride)
    if ticks[-1] != num_ticks - 1:
        ticks = np.append(ticks, num_ticks - 1)
    return ticks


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
    seconds each, longer on flights of over ``MAX_PATH_CHUNKS`` pieces) as the
    vehicle flies it. At most ``max_frames`` ticks are animated (every
    ``stride``-th, stride = ceil(T / max_frames), and the last; the viewer
    interpolates between them) and at most ``max_horizon_points`` points of each horizon are drawn (see
    :func:`horizon_indices`). Open ``path#t=12.5`` to start paused at 12.5 s.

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
    check_writable_folder(path)
    _check_budget(max_frames, max_horizon_points, path_chunk)
    flight = _checked_flight(result, reference_path)
    clock = _ReplayClock.for_times(flight.t)
    ticks = _animated_ticks(len(flight.t), max_frames)
    horizon = horizon_indices(flight.plan.shape[1], max_horizon_points) if flight.plan.shape[1] else np.arange(0)

    mc = make_meshcat(quiet=True) if meshcat is None else meshcat
    mc.DeleteRecording()
    scene = QuadrotorScene(mc, params=params, prefix=prefix, num_horizon_points=len(horizon))
    marker_radius = _draw_still_scene(scene, flight)
    duration = float(flight.t[-1] - flight.t[0])
    mc.StartRecording(frames_per_second=clock.fps, set_visualizations_while_recording=False)
    num_chunks = scene.set_progressive_flown_path(
        flight.state[:, :3], [clock.time(k) for k in range(len(flight.t))],
        chunk=max(path_chunk, duration / MAX_PATH_CHUNKS),
    )
    _record_ticks(scene, flight, ticks, horizon, clock)
    mc.StopRecording()
    _show_tick(scene, flight, horizon, 0)  # the page's scene before the animation loads
    mc.PublishRecording()
    write_static_html(mc, path, clock=(clock.fps, float(flight.t[0])))
    return ReplayInfo(
        path=path,
        size_bytes=path.stat().st_size,
        num_frames=len(ticks),
        stride=int(ticks[1] - ticks[0]) if len(ticks) > 1 else 1,
        num_horizon_points=len(horizon),
        num_path_chunks=num_chunks,
        duration=duration,
        write_seconds=_time.perf_counter() - start,
        marker_radius=marker_radius,
    )


def _check_budget(max_frames: int, max_horizon_points: int, path_chunk: float) -> None:
    if max_frames < 2:
        raise ValueError(f"max_frames: must be ≥ 2, got {max_frames}")
    if max_horizon_points < 2:
        raise ValueError(f"max_horizon_points: must be ≥ 2, got {max_horizon_points}")
    if not (path_chunk > 0 and math.isfinite(path_chunk)):
        raise ValueError(f"path_chunk: must be finite and > 0 s, got {path_chunk}")


def _checked_flight(result: FlightLog, reference_path) -> _Flight:
    """The result's arrays as floats, each of the shape its tick count asks for."""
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
    reference = np.asarray(y_ref if reference_path is None else reference_path, dtype=float)
    if reference.ndim != 2 or reference.shape[1] != 3:
        raise ValueError(f"reference_path: expected M×3 points, got shape {reference.shape}")
    return _Flight(t=t, state=state, y_ref=y_ref, plan=plan, reference_path=reference)


def _draw_still_scene(scene: QuadrotorScene, flight: _Flight) -> float:
    """What does not move, drawn once outside the animation: the reference path, the
    camera framing the whole flight, the scale marker (its radius is returned, m) and,
    if y_ref is fixed, the target."""
    scene.set_reference_path(flight.reference_path)
    everything = np.vstack([flight.state[:, :3], flight.reference_path])
    scene.frame_camera(everything)
    scene.set_target(flight.y_ref[0])
    return scene.add_scale_marker(everything)


def _record_ticks(scene: QuadrotorScene, flight: _Flight, ticks, horizon, clock: _ReplayClock) -> None:
    """Record the vehicle, the moving target and the plan at each animated tick."""
    target_moves = bool(np.any(np.ptp(flight.y_ref, axis=0) > 1e-9))
    for k in ticks:
        tk = clock.time(k)
        scene.set_quadrotor(flight.state[k], tk)
        if target_moves:
            scene.set_target(flight.y_ref[k], tk)
        if len(horizon):
            scene.set_horizon(flight.plan[k, horizon, 0:3], tk)


def _show_tick(scene: QuadrotorScene, flight: _Flight, horizon, k: int) -> None:
    """Pose the scene at tick k outside the recording (what a live viewer shows)."""
    scene.set_quadrotor(flight.state[k])
    if len(horizon):
        scene.set_horizon(flight.plan[k, horizon, 0:3])

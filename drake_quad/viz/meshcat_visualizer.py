"""QuadrotorVisualizer: a LeafSystem that draws the flight in Meshcat while a diagram runs."""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_quad.model.params import QuadrotorParams
from drake_quad.model.state import NUM_STATES
from drake_quad.viz.meshcat_scene import DEFAULT_PREFIX, QuadrotorScene

__all__ = ["QuadrotorVisualizer"]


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
        self._scene.set_quadrotor(x, time)
        self._extend_trail(x[0:3], time)
        if not self._camera_set:
            self._frame_camera(x[0:3])
        if self._plan_port is not None and self._plan_port.HasValue(context):
            plan = np.asarray(self._plan_port.Eval(context)).reshape(self._horizon + 1, NUM_STATES)
            self._scene.set_horizon(plan[:, 0:3], time)
            self._scene.set_horizon_line(plan[:, 0:3])

    def _extend_trail(self, position, time: float) -> None:
        """Add ``position`` to the flown-path line, restarted when time goes back (a
        new simulation) and thinned (every other old point dropped) when it is full."""
        if time < self._last_time:
            self._trail.clear()
        self._last_time = time
        self._trail.append(np.array(position, dtype=float))
        if len(self._trail) > self._max_trail:
            recent = -self._max_trail // 2
            self._trail = self._trail[:recent:2] + self._trail[recent:]
        self._scene.set_flown_path(np.array(self._trail))

    def _frame_camera(self, position) -> None:
        points = [position] if self._reference is None else [position, *self._reference]
        self._scene.frame_camera(np.array(points))
        self._camera_set = True

"""Reference sources for the closed loop: y_ref(t), v_ref(t) and a preview of y_ref.

Both systems read a ``trajectories.ReferenceTrajectory`` and depend on time only
(no state, no inputs). Outside [start_time, end_time] the reference is held: the
position is the first/final point of the trajectory and the velocity is zero.
For t > end_time that hold comes from Drake itself: ``PiecewisePolynomial``
clamps the evaluation time to its range, and ``TrajectorySource`` with
``zero_derivatives_beyond_limits=True`` (the default) outputs zero derivatives
there; no constant piece needs to be appended. Every profile of
``trajectories`` ends at rest, so the held state is the state at end_time.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, TrajectorySource

from drake_quad._systems import weak_calc
from drake_quad.io import validation as v
from drake_quad.reference.trajectories import ReferenceTrajectory

__all__ = ["ReferencePreview", "ReferenceSource"]


def _check_trajectory(trajectory) -> ReferenceTrajectory:
    if not isinstance(trajectory, ReferenceTrajectory):
        raise ValueError(
            f"trajectory: must be a ReferenceTrajectory (see drake_quad.reference.trajectories), "
            f"got {type(trajectory).__name__}"
        )
    return trajectory


class ReferenceSource(Diagram):
    """The position reference and its velocity as Drake output ports.

    .. pydrake_system::

        name: ReferenceSource
        output_ports:
        - y_ref
        - v_ref

    A Diagram of Drake's ``TrajectorySource`` (output_derivative_order = 1, so it
    gives [y; ẏ], 6) and a ``Demultiplexer`` splitting it into two exported ports.

    Output ports:
        y_ref (3): reference position at the context's time, m.
        v_ref (3): reference velocity, m/s; zero before start_time and after end_time.

    Args:
        trajectory: a ``ReferenceTrajectory`` (``bang_bang_profile``,
            ``smooth_profile``, ``constant_reference``, ...).
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, trajectory: ReferenceTrajectory):
        Diagram.__init__(self)
        self.trajectory = _check_trajectory(trajectory)
        builder = DiagramBuilder()
        source = builder.AddNamedSystem(
            "trajectory",
            TrajectorySource(
                trajectory.position_trajectory,
                output_derivative_order=1,
                zero_derivatives_beyond_limits=True,
            ),
        )
        split = builder.AddNamedSystem("split", Demultiplexer([3, 3]))
        builder.Connect(source.get_output_port(), split.get_input_port())
        builder.ExportOutput(split.get_output_port(0), "y_ref")
        builder.ExportOutput(split.get_output_port(1), "v_ref")
        builder.BuildInto(self)

    def get_output_port_y_ref(self):
        return self.GetOutputPort("y_ref")

    def get_output_port_v_ref(self):
        return self.GetOutputPort("v_ref")


class ReferencePreview(LeafSystem):
    """The reference at the next ``horizon`` sample times, for an MPC with preview.

    .. pydrake_system::

        name: ReferencePreview
        output_ports:
        - y_ref_preview

    Output ports:
        y_ref_preview (3·(horizon+1)): [y(t), y(t+dt), …, y(t+horizon·dt)],
            stage-major (entries 3k…3k+2 are y(t + k·dt)), m. Samples after the
            trajectory's end_time are its final point (the end-hold rule), samples
            before start_time its first point.

    Args:
        trajectory: a ``ReferenceTrajectory``.
        dt: spacing of the preview samples, s (> 0); normally the control period.
        horizon: number of steps N ahead (integer ≥ 1).

    The output depends on time only (its cache entry is invalidated by the time
    ticket alone), so it is evaluated once per tick.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, trajectory: ReferenceTrajectory, *, dt: float, horizon: int):
        LeafSystem.__init__(self)
        self.trajectory = _check_trajectory(trajectory)
        self.dt = v.positive_finite("dt", dt)
        self.horizon = v.positive_int("horizon", horizon)
        self._offsets = self.dt * np.arange(self.horizon + 1)
        self.DeclareVectorOutputPort(
            "y_ref_preview",
            BasicVector(3 * (self.horizon + 1)),
            weak_calc(self._calc_preview),
            prerequisites_of_calc={self.time_ticket()},
        )

    def preview(self, t: float) -> np.ndarray:
        """The preview at time t as a (horizon+1)×3 array, m."""
        return self.trajectory.position(t + self._offsets)

    def _calc_preview(self, context, output):
        output.SetFromVector(self.preview(context.get_time()).ravel())

    def get_output_port_y_ref_preview(self):
        return self.GetOutputPort("y_ref_preview")

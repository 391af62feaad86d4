"""ReferenceSource and ReferencePreview: ports, values from a Context, the end hold."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_quad.reference import paths as pa
from drake_quad.reference import trajectories as tr
from drake_quad.reference.sources import ReferencePreview, ReferenceSource

TOL = 1e-9


@pytest.fixture(scope="module", params=["bang_bang", "smooth"])
def ref(request):
    w = pa.zigzag_path()[:6]
    return tr.time_parametrize(w, profile=request.param, v_max=1.0, a_max=0.8, start_time=0.5)


def _times(ref):
    inside = np.linspace(ref.start_time, ref.end_time, 37)
    return np.concatenate([[0.0, 0.25], inside, ref.waypoint_times, ref.end_time + np.array([1e-6, 0.3, 50.0])])


def test_reference_source_ports():
    ref = tr.constant_reference([1.0, 2.0, 3.0], 5.0)
    source = ReferenceSource(ref)
    assert source.num_input_ports() == 0
    assert [source.get_output_port(i).get_name() for i in range(source.num_output_ports())] == ["y_ref", "v_ref"]
    assert source.get_output_port_y_ref().size() == 3
    assert source.get_output_port_v_ref().size() == 3
    context = source.CreateDefaultContext()
    context.SetTime(7.0)
    np.testing.assert_array_equal(source.get_output_port_y_ref().Eval(context), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(source.get_output_port_v_ref().Eval(context), 0.0)


def test_reference_source_values_match_the_trajectory_including_the_end_hold(ref):
    source = ReferenceSource(ref)
    context = source.CreateDefaultContext()
    y_port, v_port = source.GetOutputPort("y_ref"), source.GetOutputPort("v_ref")
    for t in _times(ref):
        context.SetTime(t)
        np.testing.assert_allclose(y_port.Eval(context), ref.position(t), atol=TOL, rtol=0)
        np.testing.assert_allclose(v_port.Eval(context), ref.velocity(t), atol=TOL, rtol=0)
    # After the end: the final waypoint, at rest; before the start: the first, at rest.
    for t in (ref.end_time + 0.3, ref.end_time + 50.0):
        context.SetTime(t)
        np.testing.assert_allclose(y_port.Eval(context), ref.waypoints[-1], atol=TOL)
        np.testing.assert_array_equal(v_port.Eval(context), 0.0)
    context.SetTime(0.0)
    np.testing.assert_array_equal(y_port.Eval(context), ref.waypoints[0])
    np.testing.assert_array_equal(v_port.Eval(context), 0.0)


def test_reference_source_in_a_simulated_diagram():
    ref = tr.bang_bang_profile(pa.zigzag_path()[:4], v_max=1.0, a_max=1.0)
    builder = DiagramBuilder()
    source = builder.AddSystem(ReferenceSource(ref))
    log = LogVectorOutput(source.GetOutputPort("y_ref"), builder, 0.1)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(ref.end_time + 2.0)
    data = log.FindLog(simulator.get_context())
    t = data.sample_times()
    np.testing.assert_allclose(data.data().T, ref.position(t), atol=TOL)
    np.testing.assert_allclose(data.data()[:, -1], ref.waypoints[-1], atol=TOL)


@pytest.mark.parametrize("horizon, dt", [(1, 0.1), (5, 0.1), (20, 0.25)])
def test_reference_preview_ports_and_values(ref, horizon, dt):
    preview = ReferencePreview(ref, dt=dt, horizon=horizon)
    assert preview.num_input_ports() == 0 and preview.num_output_ports() == 1
    port = preview.get_output_port_y_ref_preview()
    assert port.get_name() == "y_ref_preview"
    assert port.size() == 3 * (horizon + 1)
    context = preview.CreateDefaultContext()
    for t in _times(ref):
        context.SetTime(t)
        value = port.Eval(context).reshape(horizon + 1, 3)  # stage-major
        for k in range(horizon + 1):
            np.testing.assert_allclose(value[k], ref.position(t + k * dt), atol=TOL, rtol=0)
    # Entirely past the end: every stage is the final waypoint.
    context.SetTime(ref.end_time + 1.0)
    final = np.tile(ref.waypoints[-1], (horizon + 1, 1))
    np.testing.assert_allclose(port.Eval(context).reshape(-1, 3), final, atol=TOL)


def test_reference_preview_straddling_the_end():
    ref = tr.bang_bang_profile([[0.0, 0, 0], [2.0, 0, 0]], v_max=1.0, a_max=1.0)
    preview = ReferencePreview(ref, dt=0.1, horizon=10)
    context = preview.CreateDefaultContext()
    context.SetTime(ref.end_time - 0.35)
    stages = preview.get_output_port().Eval(context).reshape(11, 3)
    assert np.all(stages[:4, 0] < 2.0)  # still moving for the first four stages
    np.testing.assert_allclose(stages[4:], np.tile([2.0, 0.0, 0.0], (7, 1)), atol=TOL)
    assert np.all(np.diff(stages[:, 0]) >= 0)


def test_reference_systems_validate_their_arguments():
    ref = tr.constant_reference([0.0, 0.0, 1.0], 1.0)
    with pytest.raises(ValueError, match="^trajectory"):
        ReferenceSource(np.zeros(3))
    with pytest.raises(ValueError, match="^trajectory"):
        ReferencePreview(ref.position_trajectory, dt=0.1, horizon=5)
    with pytest.raises(ValueError, match="^dt"):
        ReferencePreview(ref, dt=0.0, horizon=5)
    with pytest.raises(ValueError, match="^horizon"):
        ReferencePreview(ref, dt=0.1, horizon=0)
    with pytest.raises(ValueError, match="^horizon"):
        ReferencePreview(ref, dt=0.1, horizon=2.0)
    with pytest.raises(TypeError):  # dt and horizon are keyword-only
        ReferencePreview(ref, 0.1, 5)

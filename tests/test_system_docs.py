"""Every system of the library documents its ports in a ``.. pydrake_system::`` block (as
Drake's own Python systems do), the block matches the real ports, and every port has a
named accessor (``get_input_port_<name>()`` / ``get_output_port_<name>()``)."""

import importlib
import inspect
import pkgutil
import re

import numpy as np
import pytest
from pydrake.systems.framework import Diagram, LeafSystem

import drake_quad
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.reference.trajectories import constant_reference

MODEL = hover_linear_model()
TRAJECTORY = constant_reference([1.0, 1.0, 1.0], 5.0)


def _mpc(**kw):
    from drake_quad.control.mpc import MpcController
    from drake_quad.control.mpc_config import MpcConfig
    return MpcController(MODEL, MpcConfig(horizon=3, terminal="cost", **kw))


def _target_yaw():
    from drake_quad.reference.target_yaw import TargetYaw
    return TargetYaw(TRAJECTORY, dt=0.1, stages=3)


def _visualizer(**kw):
    from drake_quad.viz.meshcat_scene import make_meshcat
    from drake_quad.viz.meshcat_visualizer import QuadrotorVisualizer
    return QuadrotorVisualizer(make_meshcat(), **kw)


# Each system class: (the smallest configuration, the one with every optional port).
FACTORIES = {
    "QuadrotorPlant_": (lambda: drake_quad.QuadrotorPlant(),) * 2,
    "LinearQuadrotorPlant": (lambda: drake_quad.LinearQuadrotorPlant(MODEL),) * 2,
    "MpcController": (lambda: _mpc(), lambda: _mpc(preview=True, prediction_model="along_reference")),
    "LqrController": (lambda: drake_quad.LqrController(MODEL),) * 2,
    "OptimalTargetSelection": (lambda: drake_quad.OptimalTargetSelection(MODEL),) * 2,
    "OutputSensor": (lambda: drake_quad.OutputSensor(MODEL),) * 2,
    "GaussianNoise": (lambda: drake_quad.GaussianNoise(3, period=0.1),) * 2,
    "DisturbanceObserver": (lambda: drake_quad.DisturbanceObserver(MODEL),) * 2,
    "InputDisturbanceObserver": (lambda: drake_quad.InputDisturbanceObserver(MODEL),
                                 lambda: drake_quad.InputDisturbanceObserver(MODEL, along_reference=True,
                                                                             thrust_offset=True)),
    "RotorDrag_": (lambda: drake_quad.RotorDrag((0.4, 0.4, 0.1)),) * 2,
    "MotorLag_": (lambda: drake_quad.MotorLag(0.03),) * 2,
    "InputDelay_": (lambda: drake_quad.InputDelay(0.02, period=0.1),) * 2,
    "StateSensor": (lambda: drake_quad.StateSensor((0.01, 0.02, 0.005, 0.01), period=0.1),) * 2,
    "ReferenceSource": (lambda: drake_quad.ReferenceSource(TRAJECTORY),) * 2,
    "ReferencePreview": (lambda: drake_quad.ReferencePreview(TRAJECTORY, dt=0.1, horizon=3),) * 2,
    "QuadrotorVisualizer": (lambda: _visualizer(), lambda: _visualizer(horizon=3)),
    "TrackingReference": (lambda: drake_quad.TrackingReference(TRAJECTORY, MODEL, horizon=3),) * 2,
    "TargetYaw": (lambda: _target_yaw(),) * 2,
    "ReferenceLinearization": (lambda: drake_quad.ReferenceLinearization(
        [0.0], np.zeros((1, 12)), [MODEL.u_op], dt=0.1, horizon=3),) * 2,
    "RotorDragEstimator": (lambda: drake_quad.RotorDragEstimator(dt=0.1),) * 2,
}
def _target_yaw(stages=1):
    from drake_quad.reference.target_yaw import TargetYaw
    return TargetYaw(TRAJECTORY, dt=0.1, stages=stages)


ABSTRACT = {"HeldController"}  # the shared shell; its subclasses are checked


def _system_classes():
    found = {}
    for info in pkgutil.walk_packages(drake_quad.__path__, "drake_quad."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if name.startswith("_"):
                continue
            if type(obj).__name__ == "TemplateSystem":  # checked through its default instantiation
                if obj[None].__module__ == module.__name__:
                    found[name] = obj[None]
                continue
            if getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isclass(obj) and issubclass(obj, (LeafSystem, Diagram)) and obj.__name__ == name:
                if not any(type(t).__name__ == "TemplateSystem" and obj in t._instantiation_map.values()
                           for t in vars(module).values()):
                    found[name] = obj
    return found


SYSTEMS = _system_classes()


def parse_block(doc: str) -> dict:
    """name, input_ports, output_ports of the docstring's pydrake_system block; an optional
    port is written as "name (when …)"."""
    match = re.search(r"\.\. pydrake_system::\n(.*?)(?:\n\s*\n(?!\s*-)|\Z)", doc, re.S)
    assert match, "no pydrake_system block"
    out, key = {"input_ports": [], "output_ports": []}, None
    for line in match.group(1).splitlines():
        line = line.strip()
        if line.startswith("name:"):
            out["name"] = line.split(":", 1)[1].strip()
        elif line in ("input_ports:", "output_ports:"):
            key = line[:-1]
        elif line.startswith("- ") and key:
            text = line[2:].strip()
            out[key].append((text.split(" (")[0], "(" in text))
    return out


def test_every_system_of_the_library_is_checked_here():
    assert set(SYSTEMS) - ABSTRACT == set(FACTORIES), "add the new system to FACTORIES"


def _port_names(system, kind):
    count = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return [get(i).get_name() for i in range(count)]


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_the_block_lists_the_real_ports_in_order(name):
    block = parse_block(inspect.getdoc(SYSTEMS[name]))
    assert block["name"] == name.rstrip("_")
    minimal, full = (factory() for factory in FACTORIES[name])
    for kind in ("input", "output"):
        listed = block[f"{kind}_ports"]
        assert [p for p, _ in listed] == _port_names(full, kind), kind
        assert [p for p, optional in listed if not optional] == _port_names(minimal, kind), kind


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_every_port_has_a_named_accessor(name):
    for system in (factory() for factory in FACTORIES[name]):
        for kind in ("input", "output"):
            get = system.get_input_port if kind == "input" else system.get_output_port
            count = system.num_input_ports() if kind == "input" else system.num_output_ports()
            for i in range(count):
                port = get(i)
                accessor = getattr(system, f"get_{kind}_port_{port.get_name()}", None)
                assert accessor is not None, f"{name}.get_{kind}_port_{port.get_name()}"
                assert accessor().get_index() == port.get_index()


def test_an_absent_optional_port_says_when_it_exists():
    with pytest.raises(RuntimeError, match="along_reference"):
        _mpc().get_input_port_stage_model()
    assert np.isfinite(MODEL.dt)

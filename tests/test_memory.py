"""Memory per flight stays flat: closed loops are freed (see drake_quad/_systems.py)."""

import gc
import json
import subprocess
import sys
import textwrap
import weakref

import drake_quad as dq
from drake_quad.simulation.closed_loop import build_closed_loop, simulate_loop


def test_a_flown_loop_and_every_system_in_it_are_freed():
    """Each system class of the package, the diagram and the loop die once nothing refers to
    them (before: pydrake's reference cycles through them could never be collected)."""
    def fly(scenario):
        loop = build_closed_loop(scenario)
        simulate_loop(loop)
        systems = [loop.diagram, loop.plant, loop.controller, loop.ots, loop.sensor, loop.observer, loop.reference]
        return [weakref.ref(s) for s in systems if s is not None]

    scenarios = [
        dq.Scenario(duration=0.3, controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3))),
        dq.Scenario(duration=0.3, controller=dq.ControllerSpec(kind="lqr"), plant="linear",
                    disturbance=dq.DisturbanceSpec(model="input")),
        dq.Scenario(duration=0.3, path=dq.PathSpec(shape="zigzag"),
                    controller=dq.ControllerSpec(tracking="preview", mpc=dq.MpcConfig(horizon=3))),
        dq.Scenario(duration=0.3, path=dq.PathSpec(shape="circle", profile="min_snap"),
                    controller=dq.ControllerSpec(tracking="feedforward", mpc=dq.MpcConfig(horizon=3))),
        dq.Scenario(duration=0.3, path=dq.PathSpec(shape="circle", profile="min_snap"),
                    disturbance=dq.DisturbanceSpec(model="input"),
                    controller=dq.ControllerSpec(tracking="feedforward", model="along_reference",
                                                 mpc=dq.MpcConfig(horizon=3, terminal="cost"))),
    ]
    for scenario in scenarios:
        refs = fly(scenario)
        gc.collect()
        alive = [type(r()).__name__ for r in refs if r() is not None]
        assert alive == [], f"still alive after the flight: {alive}"


def test_every_system_class_declares_empty_slots():
    """A Python subclass of a pydrake system without ``__slots__ = ()`` gets a second __dict__
    slot, and a diagram holding it is never freed (drake_quad/_systems.py)."""
    import importlib
    import pkgutil

    from pydrake.systems.framework import Diagram, LeafSystem, LeafSystem_

    bases = (LeafSystem, Diagram, LeafSystem_[float])
    classes = set()
    for info in pkgutil.walk_packages(dq.__path__, "drake_quad."):
        module = importlib.import_module(info.name)
        for value in vars(module).values():
            if isinstance(value, type) and issubclass(value, bases) and value.__module__.startswith("drake_quad"):
                classes.add(value)
    classes.add(dq.QuadrotorPlant_[float])
    assert len(classes) >= 12
    for cls in classes:
        for klass in cls.__mro__:
            if klass.__module__.startswith("drake_quad"):
                assert klass.__dict__.get("__slots__") == (), f"{klass.__qualname__}: no __slots__ = ()"


def test_a_visualizer_is_freed_with_its_diagram():
    from pydrake.systems.framework import DiagramBuilder

    from drake_quad.viz.meshcat_visualizer import QuadrotorVisualizer

    class FakeMeshcat:  # the visualizer only draws into it
        def __getattr__(self, name):
            return lambda *a, **k: None

    builder = DiagramBuilder()
    viz = builder.AddSystem(QuadrotorVisualizer(FakeMeshcat()))
    ref = weakref.ref(builder.Build())
    ref_viz = weakref.ref(viz)
    del viz, builder
    gc.collect()
    assert ref() is None and ref_viz() is None


RSS_SCRIPT = textwrap.dedent("""
    import gc, json
    import drake_quad as dq

    def rss_mb():
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024

    scenario = dq.Scenario(duration=1.0, controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=5)))
    rss = []
    for _ in range(16):
        dq.simulate(scenario)
        gc.collect()
        rss.append(rss_mb())
    print(json.dumps(rss))
""")

# Before the fix each such flight kept ≈ 4.7 MB (12 flights: ≈ 56 MB); measured after it: 0.0 MB.
MAX_GROWTH_MB = 6.0


def test_rss_stays_flat_over_many_flights_in_one_process():
    """RSS (VmRSS) after flights 4 … 16 of one fresh process, each followed by a collection:
    a memory check, not a timed one."""
    out = subprocess.run([sys.executable, "-c", RSS_SCRIPT], capture_output=True, text=True, timeout=300,
                         check=True).stdout
    rss = json.loads(out.strip().splitlines()[-1])
    growth = rss[-1] - rss[3]
    assert growth < MAX_GROWTH_MB, f"RSS grew by {growth:.1f} MB over 12 flights: {[round(x) for x in rss]}"

"""Record the applied inputs of every flight of ``drake-quad reproduce``, and compare two recordings.

A change to the controller's solvers (or to the integrator) must leave the flights what they
were: run ``record`` in a checkout before the change and in one after it (each with its own
installed drake_quad), or in one checkout with ``--simulator-config`` giving the default
integrator of one run, then ``compare``. Flights are matched by their scenario (the
integrator's settings left out) and order; the deviation is per input component, relative to
the input range u_upper − u_lower, and is also given per study.

    python -m drake_quad_experiments.compare_inputs record OUT.npz [--smoke] [--results DIR]
                                     [--simulator-config "{integration_scheme: runge_kutta3, accuracy: 1e-6}"]
    python -m drake_quad_experiments.compare_inputs compare OLD.npz NEW.npz [--tolerance 1e-6]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile

import numpy as np


def _key(scenario_dict: dict) -> str:
    """The flight's identity: its scenario without the integrator's settings."""
    return json.dumps({k: v for k, v in scenario_dict.items() if k != "simulator_config"}, sort_keys=True)


def record(out: str, *, smoke: bool = False, results: str | None = None, simulator_config: str | None = None) -> int:
    """Fly ``drake-quad reproduce`` in this process and save every flight's inputs (and its
    study) to ``out``; ``results``: keep the studies' outputs (REPORT.md) there;
    ``simulator_config``: YAML fields that replace the default integrator's for this run."""
    import drake_quad.simulation.closed_loop as closed_loop
    import drake_quad.simulation.scenario as scenario_module
    import drake_quad_experiments.reproduce as reproduce_module
    from drake_quad.io.typed_yaml import parse_yaml

    records, study = [], ["?"]
    original, module_of = closed_loop.simulate_loop, reproduce_module._module

    def simulate_loop(loop, **kw):
        result = original(loop, **kw)
        records.append((_key(loop.scenario.to_dict()), study[0], np.asarray(result.u, float).copy()))
        return result

    def tagged_module(name):  # each study's flights are tagged with its name
        module = module_of(name)

        class Tagged:
            def __getattr__(self, attr):
                return getattr(module, attr)

            def run(self, *args, **kw):
                study[0] = name
                return module.run(*args, **kw)
        return Tagged()

    default = dict(scenario_module.DEFAULT_SIMULATOR_CONFIG)
    closed_loop.simulate_loop = simulate_loop  # simulate() calls it through the module: every flight passes here
    reproduce_module._module = tagged_module
    if simulator_config:
        scenario_module.DEFAULT_SIMULATOR_CONFIG.update(parse_yaml(simulator_config, "--simulator-config"))
    try:
        with contextlib.ExitStack() as stack:
            folder = results or stack.enter_context(tempfile.TemporaryDirectory())
            reproduce_module.reproduce(f"{folder}/results" if not results else folder, smoke=smoke, workers=1,
                                       replays=f"{folder}/replays" if not results else f"{folder}.replays")
    finally:
        closed_loop.simulate_loop, reproduce_module._module = original, module_of
        scenario_module.DEFAULT_SIMULATOR_CONFIG.clear()
        scenario_module.DEFAULT_SIMULATOR_CONFIG.update(default)
    np.savez_compressed(out, keys=np.array([k for k, _, _ in records]), studies=np.array([s for _, s, _ in records]),
                        **{f"u{i}": u for i, (_, _, u) in enumerate(records)})
    print(f"recorded {len(records)} flights in {out}")
    return 0


def compare(old: str, new: str, *, tolerance: float) -> int:
    from drake_quad.model.linear_model import hover_linear_model

    model = hover_linear_model()
    u_range = model.u_upper - model.u_lower
    a, b = np.load(old), np.load(new)
    keys_a, keys_b = list(a["keys"]), list(b["keys"])
    if keys_a != keys_b:
        print(f"the recordings fly different scenarios ({len(keys_a)} vs {len(keys_b)} flights)")
        return 1
    rows, studies = [], list(a["studies"]) if "studies" in a else ["?"] * len(keys_a)
    for i, key in enumerate(keys_a):
        ua, ub = a[f"u{i}"], b[f"u{i}"]
        worst = np.inf if ua.shape != ub.shape else float(np.max(np.abs(ua - ub) / u_range))
        c = json.loads(key)["controller"]
        rows.append((worst, i, studies[i], c["kind"], c["mpc"]["terminal"], c["mpc"]["horizon"]))
    for name in dict.fromkeys(studies):
        mine = [r for r in rows if r[2] == name]
        print(f"{name}: {len(mine)} flights, max |Δu|/range = {max(r[0] for r in mine):.2e}")
    rows.sort(reverse=True)
    for worst, i, name, kind, terminal, horizon in rows[:5]:
        print(f"flight {i:3d} ({name}: {kind}, terminal {terminal}, N = {horizon}): max |Δu|/range = {worst:.2e}")
    bad = sum(r[0] > tolerance for r in rows)
    print(f"{len(rows)} flights, largest deviation {rows[0][0]:.2e} of the input range; "
          f"{bad} above {tolerance:g}")
    return 1 if bad else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record")
    r.add_argument("out")
    r.add_argument("--smoke", action="store_true")
    r.add_argument("--results", help="keep the studies' outputs (REPORT.md) in this folder")
    r.add_argument("--simulator-config", help="YAML fields of the default SimulatorConfig for this run")
    c = sub.add_parser("compare")
    c.add_argument("old")
    c.add_argument("new")
    c.add_argument("--tolerance", type=float, default=1e-6)
    args = p.parse_args(argv)
    if args.command == "record":
        return record(args.out, smoke=args.smoke, results=args.results, simulator_config=args.simulator_config)
    return compare(args.old, args.new, tolerance=args.tolerance)


if __name__ == "__main__":
    sys.exit(main())

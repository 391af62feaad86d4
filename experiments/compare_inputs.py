"""Record the applied inputs of every flight of ``drake-quad reproduce``, and compare two recordings.

A change to the controller's solvers must leave the flights what they were: run ``record`` in
a checkout before the change and in one after it (each with its own installed drake_quad), then
``compare``. Flights are matched by their scenario and order; the deviation is per input
component, relative to the input range u_upper − u_lower.

    python -m drake_quad_experiments.compare_inputs record OUT.npz [--smoke]
    python -m drake_quad_experiments.compare_inputs compare OLD.npz NEW.npz [--tolerance 1e-6]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile

import numpy as np


def record(out: str, *, smoke: bool = False) -> int:
    import drake_quad.simulation.closed_loop as closed_loop
    from drake_quad_experiments.reproduce import reproduce

    records = []
    original = closed_loop.run

    def run(loop, **kw):
        result = original(loop, **kw)
        records.append((json.dumps(loop.scenario.to_dict(), sort_keys=True), np.asarray(result.u, float).copy()))
        return result

    closed_loop.run = run  # simulate() calls run() through the module: every flight passes here
    try:
        with tempfile.TemporaryDirectory() as folder:
            reproduce(f"{folder}/results", smoke=smoke, workers=1, replays=f"{folder}/replays")
    finally:
        closed_loop.run = original
    np.savez_compressed(out, keys=np.array([k for k, _ in records]),
                        **{f"u{i}": u for i, (_, u) in enumerate(records)})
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
    rows = []
    for i, key in enumerate(keys_a):
        ua, ub = a[f"u{i}"], b[f"u{i}"]
        worst = np.inf if ua.shape != ub.shape else float(np.max(np.abs(ua - ub) / u_range))
        c = json.loads(key)["controller"]
        rows.append((worst, i, c["kind"], c["terminal"], c["horizon"]))
    rows.sort(reverse=True)
    for worst, i, kind, terminal, horizon in rows[:5]:
        print(f"flight {i:3d} ({kind}, terminal {terminal}, N = {horizon}): max |Δu|/range = {worst:.2e}")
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
    c = sub.add_parser("compare")
    c.add_argument("old")
    c.add_argument("new")
    c.add_argument("--tolerance", type=float, default=1e-6)
    args = p.parse_args(argv)
    if args.command == "record":
        return record(args.out, smoke=args.smoke)
    return compare(args.old, args.new, tolerance=args.tolerance)


if __name__ == "__main__":
    sys.exit(main())

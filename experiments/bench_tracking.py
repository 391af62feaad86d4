"""Benchmark and measurements of trajectory tracking without lag (issue 12, items 1–3, 5, 6).

Three parts, printed as tables and written to one JSON file:

* ``per_tick``: the cost of the flat reference per control tick — ``TrackingReference.reference``
  and the same through the ``x_ref`` and ``u_ref`` ports (with Drake's cache and port
  overhead), for N = 10 and 20: on the control grid (a flight's ticks: rows of the table
  precomputed at construction, plus the force law's shift), off the grid (the flat map of
  the N + 1 stage times: derivatives 0…4 from ``DerivativeTable``, the flatness map with its
  gyroscopic fixed point), and the "flat" force law (the flat map every tick); medians and
  p95 over ``--ticks`` ticks spread over the trajectory, and the construction time.
* ``min_snap``: the time to build ``min_snap_profile`` (fit + time allocation + the exact
  limit check) for the paper's paths and the two tracking shapes, with the resulting
  duration (against the smooth profile's), peak speed / v_max and peak acceleration / a_max.
* ``flights``: the figure-eight (``paths.figure_eight_path``) at 1 and 2 m/s on the nonlinear
  plant, dt = 0.1 s, N = 10, hover model, terminal cost, DAQP: time-aligned RMSE and max error
  after the first 2 s (until the trajectory ends), contour RMSE, median and p95 solve time,
  for ``tracking`` target / preview / feedforward, the last in variants (discretization, force
  model, a position weight). Issue 12's targets: ≤ 1 cm at 1 m/s and ≤ 2 cm at 2 m/s.

Times are wall-clock on a shared machine: compare rows of one run, not runs.

    python experiments/bench_tracking.py [--out results/bench_tracking.json] [--smoke]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation.path_metrics import contour_rmse
from drake_quad.evaluation.timing import timing_stats
from drake_quad.model.linear_model import hover_linear_model
from drake_quad.reference.min_snap import min_snap_profile, peak_speed_and_acceleration
from drake_quad.reference.paths import path_from_spec
from drake_quad.reference.tracking_reference import TrackingReference
from drake_quad.reference.trajectories import smooth_profile
from drake_quad.simulation.closed_loop import build_closed_loop, simulate_loop
from drake_quad.simulation.scenario import ControllerSpec, DisturbanceSpec, PathSpec, Scenario
from drake_quad_experiments.common import benchmark_parser, run_benchmark_into

DEFAULT_OUT = "results/bench_tracking.json"
SHAPES = (("lissajous", 4, 1.0, 1.0), ("helix", 4, 1.0, 1.0), ("zigzag", 1, 1.0, 1.0),
          ("figure_eight", 1, 1.0, 1.0), ("figure_eight", 1, 2.0, 3.0), ("circle", 1, 5.0, 9.0))
SPEEDS = ((1.0, 1.0), (2.0, 3.0))  # (v_max m/s, a_max m/s²) of the figure-eight flights
POSITION_WEIGHT = (1.0, 1.0, 1.0) + (0.1,) * 9
# name → (tracking, discretization, disturbance model, q_weight)
FLIGHT_VARIANTS = {
    "target": ("target", "euler", "none", 0.1),
    "preview": ("preview", "euler", "none", 0.1),
    "feedforward": ("feedforward", "euler", "none", 0.1),
    "feedforward, zoh": ("feedforward", "zoh", "none", 0.1),
    "feedforward, zoh, force model": ("feedforward", "zoh", "input", 0.1),
    "feedforward, zoh, Q_pos = 1": ("feedforward", "zoh", "none", POSITION_WEIGHT),
    "preview, zoh": ("preview", "zoh", "none", 0.1),
    "target, zoh": ("target", "zoh", "none", 0.1),
}
TARGETS_CM = {1.0: 1.0, 2.0: 2.0}


# case → (times on the control grid?, disturbance model, force law, d̂)
PER_TICK_CASES = {
    "grid": (True, "none", "model", None),
    "grid, force model": (True, "input", "model", (0.3, -0.2, 0.1)),
    "off grid": (False, "none", "model", None),
    "flat force law": (True, "input", "flat", (0.3, -0.2, 0.1)),
}


def bench_per_tick(horizons=(10, 20), ticks: int = 500) -> list[dict]:
    """Per-tick cost of the reference: on the control grid (every tick of a flight: the
    precomputed table) and off it or with the "flat" force law (the flat map per tick)."""
    model = hover_linear_model(dt=0.1, discretization="zoh")
    trajectory = min_snap_profile(path_from_spec("figure_eight"), v_max=2.0, a_max=3.0)
    # Distinct tick times (a repeated time would be served from the port's cache).
    grid = model.dt * np.unique(np.round(np.linspace(0.0, trajectory.end_time, ticks) / model.dt))
    rows = []
    for N in horizons:
        for case, (on_grid, disturbance_model, law, d_hat) in PER_TICK_CASES.items():
            times = grid if on_grid else grid + 0.37 * model.dt
            d_hat = None if d_hat is None else np.array(d_hat)
            start = time.perf_counter()
            system = TrackingReference(trajectory, model, horizon=N, disturbance_model=disturbance_model,
                                       force_law=law)
            build = time.perf_counter() - start
            direct = []
            for t in times:
                start = time.perf_counter()
                system.reference(t, d_hat)
                direct.append(time.perf_counter() - start)
            context = system.CreateDefaultContext()
            if d_hat is not None:
                system.get_input_port_d_hat().FixValue(context, d_hat)
            through_port = []
            for t in times:
                context.SetTime(t)
                start = time.perf_counter()
                system.get_output_port_x_ref().Eval(context)
                system.get_output_port_u_ref().Eval(context)
                through_port.append(time.perf_counter() - start)
            rows.append({"horizon": N, "case": case, "build_s": build, "reference": timing_stats(direct, unit="us"),
                         "ports": timing_stats(through_port, unit="us")})
    return rows


def bench_min_snap(shapes=SHAPES) -> list[dict]:
    rows = []
    for shape, every, v_max, a_max in shapes:
        waypoints = path_from_spec(shape, every=every)
        start = time.perf_counter()
        ref = min_snap_profile(waypoints, v_max=v_max, a_max=a_max)
        elapsed = time.perf_counter() - start
        v_peak, a_peak = peak_speed_and_acceleration(ref.position_trajectory)
        rows.append({"shape": shape, "waypoints": len(waypoints), "v_max": v_max, "a_max": a_max,
                     "build_s": elapsed, "duration_s": ref.duration,
                     "smooth_duration_s": smooth_profile(waypoints, v_max=v_max, a_max=a_max).duration,
                     "peak_speed_ratio": v_peak / v_max, "peak_acceleration_ratio": a_peak / a_max})
    return rows


def fly(v_max: float, a_max: float, variant: str, *, duration: float | None = None) -> dict:
    tracking, discretization, model, q = FLIGHT_VARIANTS[variant]
    scenario = Scenario(path=PathSpec(shape="figure_eight", profile="min_snap", v_max=v_max, a_max=a_max),
                        discretization=discretization, duration=duration,
                        controller=ControllerSpec(tracking=tracking, mpc=MpcConfig(horizon=10, terminal="cost", Q=q)),
                        disturbance=DisturbanceSpec(model=model))
    loop = build_closed_loop(scenario, log_plan=False)
    result = simulate_loop(loop)
    moving = (result.t >= 2.0) & (result.t <= loop.trajectory.end_time)
    e = np.linalg.norm(result.position - result.y_ref, axis=1)[moving]
    return {"v_max": v_max, "a_max": a_max, "variant": variant, "tracking": tracking,
            "discretization": discretization, "disturbance_model": model,
            "q_weight": list(q) if isinstance(q, tuple) else q,
            "rmse_m": float(np.sqrt(np.mean(e**2))), "max_error_m": float(e.max()),
            "contour_rmse_m": float(contour_rmse(result.position[moving], loop.trajectory.waypoints)),
            "solve_median_ms": float(np.median(result.solve_time) * 1e3),
            "solve_p95_ms": float(np.percentile(result.solve_time, 95) * 1e3),
            "fallbacks": int(result.metrics["fallback_count"]),
            "target_cm": TARGETS_CM.get(v_max) if tracking == "feedforward" else None}


def bench_flights(speeds=SPEEDS, variants=tuple(FLIGHT_VARIANTS), duration=None) -> list[dict]:
    return [fly(v, a, variant, duration=duration) for v, a in speeds for variant in variants]


def format_tables(report: dict) -> str:
    lines = ["per-tick flat reference (figure-eight, 2 m/s)", f"{'N':>3} {'case':<18} {'reference µs':>22} "
             f"{'x_ref+u_ref ports µs':>22} {'build ms':>9}"]
    for r in report["per_tick"]:
        ref, ports = r["reference"], r["ports"]
        lines.append(f"{r['horizon']:>3} {r['case']:<18} {ref['median_us']:>10.1f} (p95 {ref['p95_us']:6.1f}) "
                     f"{ports['median_us']:>10.1f} (p95 {ports['p95_us']:6.1f}) {1e3 * r['build_s']:>9.2f}")
    lines += ["", "min_snap_profile", f"{'shape':<13}{'M':>4} {'v':>4} {'a':>4} {'build s':>8} {'T s':>7} "
              f"{'smooth T':>9} {'v/vmax':>13} {'a/amax':>13}"]
    for r in report["min_snap"]:
        lines.append(f"{r['shape']:<13}{r['waypoints']:>4} {r['v_max']:>4g} {r['a_max']:>4g} {r['build_s']:>8.2f} "
                     f"{r['duration_s']:>7.2f} {r['smooth_duration_s']:>9.2f} {r['peak_speed_ratio']:>13.10f} "
                     f"{r['peak_acceleration_ratio']:>13.10f}")
    lines += ["", "figure-eight flights (nonlinear plant, dt 0.1 s, N = 10, hover model, terminal cost)",
              f"{'v':>4} {'variant':<31} {'RMSE cm':>8} {'max cm':>7} {'contour cm':>10} {'solve ms':>9} "
              f"{'p95 ms':>7} {'target':>9}"]
    for r in report["flights"]:
        target = "" if r["target_cm"] is None else (
            f"{'met' if r['rmse_m'] * 100 <= r['target_cm'] else 'MISSED'} ≤{r['target_cm']:g}")
        lines.append(f"{r['v_max']:>4g} {r['variant']:<31} {100 * r['rmse_m']:>8.2f} {100 * r['max_error_m']:>7.2f} "
                     f"{100 * r['contour_rmse_m']:>10.2f} {r['solve_median_ms']:>9.3f} {r['solve_p95_ms']:>7.3f} "
                     f"{target:>9}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = benchmark_parser(__doc__, default_out=DEFAULT_OUT,
                          smoke="tiny run: N = 10, 20 ticks, one shape, two short flights")
    ap.add_argument("--ticks", type=int, default=500, help="ticks timed per per-tick case (default 500)")
    args = ap.parse_args(argv)

    def run() -> dict:
        if args.smoke:
            report = {"per_tick": bench_per_tick((10,), ticks=20), "min_snap": bench_min_snap(SHAPES[3:4]),
                      "flights": bench_flights(((1.0, 1.0),), ("target", "feedforward"), duration=4.0)}
        else:
            report = {"per_tick": bench_per_tick(ticks=args.ticks), "min_snap": bench_min_snap(),
                      "flights": bench_flights()}
        report["settings"] = {"smoke": bool(args.smoke), "ticks": args.ticks, "dt": 0.1, "horizon": 10}
        return report
    return run_benchmark_into(args.out, "bench_tracking", run, format_tables)


if __name__ == "__main__":
    sys.exit(main())

"""Long flights: one lap of a path flown back to back for many simulated minutes.

What it checks (issue 8): over a long flight nothing accumulates. Memory (the
process's resident set, sampled after every lap) must stay flat, the MPC's solve
time per lap must not creep up, and every lap must give the same tracking
numbers, since every lap is the same manoeuvre from the same state (up to
what the last lap left over).

How the laps are made identical:

* The lap is the path's waypoints (e.g. the paper's Lissajous, subsampled) plus a
  closing move back to the first waypoint, flown with the bang-bang profile
  (rest to rest at every waypoint), so every lap starts and ends at rest at the
  first waypoint.
* The closing move goes through one extra waypoint, placed off the straight
  chord so that the lap's duration is a whole number of control periods (found by
  bisection on the closed-form bang-bang segment times). Otherwise each lap would
  start at another phase of the control ticks and the laps would differ by
  sampling alone.
* The laps are one long ``ReferenceTrajectory`` (the lap's waypoints repeated,
  written to a ``.npy`` path file: the scenario is an ordinary ``shape: file``
  path), flown by one ``Simulator`` advanced lap by lap.

After every lap its rows are read from the loggers. With ``clear_logs`` (the
default) the logs are then cleared, so that what is measured is the loop
itself; without it they grow as in ``simulate`` (the expected growth, from the
logged port sizes, is reported beside the measured one).

Run ``python -m drake_quad_experiments.long_flight --minutes 30 --out long_flight.json``;
it prints a table with one row per lap.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from drake_quad.control.mpc_config import MpcConfig
from drake_quad.evaluation.path_metrics import contour_error
from drake_quad.io.result_files import atomic_write_bytes, jsonable
from drake_quad.reference.paths import path_from_spec
from drake_quad.reference.trajectories import bang_bang_segment_duration
from drake_quad.simulation.closed_loop import build_closed_loop, make_simulator
from drake_quad.simulation.scenario import ControllerSpec, PathSpec, Scenario

DEFAULT_MINUTES = 30.0
# Laps agree when every per-lap number is within ABS_TOL + REL_TOL·|value| of
# the median over the laps (tracking errors in m; solve times are not compared,
# they are wall-clock noise and are checked against a growth bound instead).
REL_TOL = 1e-3
ABS_TOL = 1e-5  # m
COMPARED = ("rmse", "max_error", "contour_rmse", "contour_max", "final_error", "fallbacks", "max_input_violation")


# ----------------------------------------------------------------------------
# The lap
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Lap:
    """One closed lap: waypoints (M×3, m; the first is repeated at the end) and
    its bang-bang duration, a whole number of control periods."""

    waypoints: np.ndarray
    duration: float
    ticks: int
    dt: float


def _bang_bang_time(points: np.ndarray, v_max: float, a_max: float) -> float:
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return float(sum(bang_bang_segment_duration(L, v_max=v_max, a_max=a_max) for L in lengths if L >= 1e-9))


def closed_lap(waypoints, *, dt: float, v_max: float = 1.0, a_max: float = 1.0) -> Lap:
    """Close ``waypoints`` (M×3) into a lap whose bang-bang duration is k·dt.

    The closing move from the last waypoint back to the first goes through an extra
    point P at distance h from the chord's midpoint (perpendicular to it; for a
    path that already ends where it starts, an out-and-back move of length h). The
    duration grows continuously with h, so h is found by bisection for the first
    k with k·dt at least the duration at h = 0.
    """
    w = np.array(waypoints, dtype=float)
    if w.ndim != 2 or w.shape[1] != 3 or len(w) < 2:
        raise ValueError(f"waypoints: must be M×3 with M ≥ 2, got shape {w.shape}")
    start, end = w[0], w[-1]
    chord = start - end
    length = float(np.linalg.norm(chord))
    mid = 0.5 * (start + end)
    if length > 1e-9:
        e = chord / length
        helper = np.eye(3)[int(np.argmin(np.abs(e)))]
        normal = np.cross(e, helper)
        normal /= np.linalg.norm(normal)
    else:
        normal = np.array([0.0, 0.0, 1.0])
    open_time = _bang_bang_time(w, v_max, a_max)

    def lap_points(h: float) -> np.ndarray:
        return np.vstack([w, mid + h * normal, start])

    def lap_time(h: float) -> float:
        return open_time + _bang_bang_time(lap_points(h)[-3:], v_max, a_max)

    # With h = 0 and a chord of length 0 the "extra point" coincides: give it a
    # minimum size so that the closing move is a real segment.
    h_lo = 0.0 if length > 1e-9 else 1e-3
    ticks = math.ceil(lap_time(h_lo) / dt - 1e-9)
    target = ticks * dt
    h_hi = max(1.0, h_lo)
    while lap_time(h_hi) < target:
        h_hi *= 2.0
    for _ in range(200):
        h = 0.5 * (h_lo + h_hi)
        if lap_time(h) < target:
            h_lo = h
        else:
            h_hi = h
        if h_hi - h_lo < 1e-15 * max(1.0, h_hi):
            break
    h = h_hi if abs(lap_time(h_hi) - target) <= abs(lap_time(h_lo) - target) else h_lo
    return Lap(waypoints=lap_points(h), duration=lap_time(h), ticks=ticks, dt=dt)


def repeated_waypoints(lap: Lap, num_laps: int) -> np.ndarray:
    """The lap's waypoints num_laps times, without repeating the shared start point."""
    body = lap.waypoints[1:]
    return np.vstack([lap.waypoints[:1]] + [body] * num_laps)


# ----------------------------------------------------------------------------
# Memory
# ----------------------------------------------------------------------------


def vm_rss_kib() -> int | None:
    """Current resident set size (VmRSS) of this process, KiB, or None without /proc."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def peak_rss_kib() -> int:
    """Peak resident set size of this process so far (getrusage ru_maxrss), KiB on Linux."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


# ----------------------------------------------------------------------------
# The flight
# ----------------------------------------------------------------------------


@dataclass
class LapRow:
    """The numbers of one lap (lengths in m, times in ms unless stated)."""

    lap: int
    rmse: float
    max_error: float
    contour_rmse: float
    contour_max: float
    final_error: float
    fallbacks: int
    max_input_violation: float
    solve_median_ms: float
    solve_p95_ms: float
    solve_max_ms: float
    wall_s: float
    vm_rss_mib: float | None
    peak_rss_mib: float


@dataclass
class LongFlight:
    """What ``fly_laps`` measured: the setup, one LapRow per lap, and a verdict."""

    settings: dict
    laps: list[LapRow] = field(default_factory=list)
    checks: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return jsonable({"settings": self.settings, "laps": [asdict(r) for r in self.laps], "checks": self.checks})


def _log_bytes_per_tick(loop) -> int:
    return int(sum(8 * (log.get_input_port().size() + 1) for log in loop.loggers.values()))


def fly_laps(
    *,
    shape: str = "lissajous",
    waypoints=None,
    subsample: int = 4,
    num_laps: int | None = None,
    minutes: float = DEFAULT_MINUTES,
    dt: float = 0.1,
    v_max: float = 1.0,
    a_max: float = 1.0,
    plant: str = "nonlinear",
    controller: ControllerSpec | None = None,
    clear_logs: bool = True,
    log_plan: bool = True,
    on_lap=None,
) -> LongFlight:
    """Fly a lap back to back and measure every lap.

    Args:
        shape: the paper's path ("lissajous", "helix", "zigzag"), subsampled by
            ``subsample``; or give ``waypoints`` (M×3, m) instead.
        num_laps: laps to fly; default: the fewest whole laps that last at least
            ``minutes`` simulated minutes (at least 2).
        dt: control period, s. v_max (m/s), a_max (m/s²): the bang-bang profile's limits.
        plant: "nonlinear" or "linear". controller: default MPC N = 10, cost+set.
        clear_logs: clear the loggers after reading each lap (constant memory);
            False lets them grow as ``simulate`` does.
        log_plan: also log the MPC's predicted plan ((N+1)·12 numbers per tick).
        on_lap: optional callable(LapRow) after every lap (e.g. to print it).
    """
    controller = ControllerSpec(mpc=MpcConfig(horizon=10, terminal="cost+set")) if controller is None else controller
    points = path_from_spec(shape, every=subsample) if waypoints is None else np.asarray(waypoints, float)
    lap = closed_lap(points, dt=dt, v_max=v_max, a_max=a_max)
    if num_laps is None:
        num_laps = max(2, math.ceil(minutes * 60.0 / (lap.ticks * dt) - 1e-9))
    with tempfile.TemporaryDirectory(prefix="long_flight.") as folder:
        path_file = Path(folder) / "laps.npy"
        np.save(path_file, repeated_waypoints(lap, num_laps))
        # the paper's loop (preset): the laps of the hover-target flight repeat exactly
        scenario = Scenario(preset="paper", plant=plant, dt=dt, duration=num_laps * lap.ticks * dt,
                            controller=controller,
                            path=PathSpec(shape="file", file=str(path_file), profile="bang_bang", v_max=v_max,
                                          a_max=a_max, subsample=1))
        loop = build_closed_loop(scenario, log_plan=log_plan)
    trajectory = loop.trajectory
    lap_period = lap.ticks * dt
    # Every lap of the long trajectory must take the same time (the bang-bang
    # segments are the same numbers; only the cumulative sums round).
    passing = trajectory.waypoint_times[:: len(lap.waypoints) - 1]
    drift = float(np.max(np.abs(passing - lap_period * np.arange(len(passing)))))

    settings = {
        "shape": shape if waypoints is None else "waypoints", "subsample": subsample,
        "num_waypoints_per_lap": len(lap.waypoints), "lap_duration_s": lap.duration, "lap_ticks": lap.ticks,
        "num_laps": num_laps, "simulated_minutes": num_laps * lap_period / 60.0, "dt": dt, "v_max": v_max,
        "a_max": a_max, "plant": plant, "controller": asdict(controller), "clear_logs": clear_logs,
        "log_plan": log_plan, "lap_start_drift_s": drift, "log_bytes_per_tick": _log_bytes_per_tick(loop),
        "rel_tol": REL_TOL, "abs_tol_m": ABS_TOL,
    }
    report = LongFlight(settings=settings)

    simulator = make_simulator(loop)
    simulator.Initialize()
    context = simulator.get_context()
    names = list(loop.loggers)
    carry = None  # the sample at the lap boundary: last "held" row of a lap, first "now" row of the next
    m = lap.ticks
    for i in range(num_laps):
        start = time.perf_counter()
        simulator.AdvanceTo((i + 1) * lap_period + 0.25 * dt)
        logs = {name: loop.loggers[name].FindLog(context) for name in names}
        if clear_logs:
            data = {name: logs[name].data().T.copy() for name in names}
            if carry is not None:
                data = {name: np.vstack([carry[name], data[name]]) for name in names}
            carry = {name: data[name][-1:].copy() for name in names}
            for name in names:
                loop.loggers[name].FindMutableLog(simulator.get_mutable_context()).Clear()
        else:
            data = {name: logs[name].data().T[i * m:(i + 1) * m + 1].copy() for name in names}
        if len(data["state"]) != m + 1:
            raise RuntimeError(f"lap {i}: expected {m + 1} log samples, got {len(data['state'])}")
        wall = time.perf_counter() - start
        report.laps.append(_lap_row(i, data, lap, loop, wall))
        if on_lap is not None:
            on_lap(report.laps[-1])
    report.checks = check_laps(report)
    return report


def _lap_row(i: int, data: dict, lap: Lap, loop, wall: float) -> LapRow:
    now, held = slice(0, lap.ticks), slice(1, lap.ticks + 1)
    position, y_ref = data["state"][now, :3], data["y_ref"][now]
    errors = np.linalg.norm(position - y_ref, axis=1)
    contour = contour_error(position, lap.waypoints)
    solve_ms = 1e3 * data["solve_time"][held, 0]
    fallback = data["fallback"][held, 0]
    from drake_quad.control.constraints import input_polytope  # noqa: PLC0415

    kind = loop.scenario.controller.mpc.input_constraints
    violation = float(input_polytope(loop.model, kind).violation_many(data["u"][held]).max())
    rss = vm_rss_kib()
    return LapRow(
        lap=i, rmse=float(np.sqrt(np.mean(errors**2))), max_error=float(errors.max()),
        contour_rmse=float(np.sqrt(np.mean(contour**2))), contour_max=float(contour.max()),
        final_error=float(np.linalg.norm(data["state"][-1, :3] - data["y_ref"][-1])),
        fallbacks=int(np.sum(fallback != 0)), max_input_violation=violation,
        solve_median_ms=float(np.median(solve_ms)), solve_p95_ms=float(np.percentile(solve_ms, 95)),
        solve_max_ms=float(solve_ms.max()), wall_s=wall,
        vm_rss_mib=None if rss is None else rss / 1024.0, peak_rss_mib=peak_rss_kib() / 1024.0,
    )


def check_laps(report: LongFlight, *, rss_growth_mib: float = 16.0, solve_growth: float = 1.5) -> dict:
    """Do the laps agree, and does nothing grow?

    * every number in COMPARED is within ABS_TOL + REL_TOL·|median| of its median over
      the laps from lap 1 on (lap 0 starts at rest, the others from the end of a lap);
    * memory (VmRSS) after the last lap exceeds that after the first by at most
      ``rss_growth_mib`` (with clear_logs; without, by the logs' expected growth too);
    * the median solve time of the last third of the laps is at most ``solve_growth``
      × that of the first third (wall-clock noise on a shared machine is large).
    """
    rows = report.laps
    out: dict = {"problems": []}
    # Lap 0 starts at rest on the first waypoint; every later lap starts where the
    # previous one left the vehicle (still catching up with the reference), so the
    # laps from 1 on are the repeated manoeuvre that must not change.
    steady = rows[1:] if len(rows) > 2 else rows
    out["compared_laps"] = [r.lap for r in steady]
    for name in COMPARED:
        values = np.array([getattr(r, name) for r in steady], dtype=float)
        median = float(np.median(values))
        spread = float(np.max(np.abs(values - median)))
        out[f"{name}_spread"] = spread
        if spread > ABS_TOL + REL_TOL * abs(median):
            out["problems"].append(f"{name}: laps differ by {spread:.3g} (median {median:.6g})")
    rss = [r.vm_rss_mib for r in rows if r.vm_rss_mib is not None]
    if len(rss) >= 2:
        allowed = rss_growth_mib
        if not report.settings["clear_logs"]:
            log_bytes = report.settings["log_bytes_per_tick"] * report.settings["lap_ticks"] * (len(rows) - 1)
            allowed += log_bytes * 2 / 2**20
        out["rss_growth_mib"] = rss[-1] - rss[0]
        out["rss_growth_allowed_mib"] = allowed
        if rss[-1] - rss[0] > allowed:
            out["problems"].append(f"VmRSS grew by {rss[-1] - rss[0]:.1f} MiB (allowed {allowed:.1f})")
    third = max(1, len(rows) // 3)
    first = float(np.median([r.solve_median_ms for r in rows[:third]]))
    last = float(np.median([r.solve_median_ms for r in rows[-third:]]))
    out["solve_median_first_third_ms"], out["solve_median_last_third_ms"] = first, last
    if last > solve_growth * first:
        out["problems"].append(f"median solve time grew from {first:.3f} ms to {last:.3f} ms")
    out["ok"] = not out["problems"]
    return out


# ----------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------

HEADER = ("lap", "rmse m", "max m", "contour rmse", "contour max", "final m", "fb", "solve med ms", "p95 ms",
          "max ms", "wall s", "VmRSS MiB", "peak MiB")


def format_row(r: LapRow) -> str:
    rss = "-" if r.vm_rss_mib is None else f"{r.vm_rss_mib:.1f}"
    return (f"{r.lap:>3d} {r.rmse:>10.6f} {r.max_error:>9.6f} {r.contour_rmse:>12.6f} {r.contour_max:>11.6f} "
            f"{r.final_error:>9.2e} {r.fallbacks:>3d} {r.solve_median_ms:>12.3f} {r.solve_p95_ms:>7.3f} "
            f"{r.solve_max_ms:>7.2f} {r.wall_s:>7.2f} {rss:>10} {r.peak_rss_mib:>9.1f}")


def format_header() -> str:
    widths = (3, 10, 9, 12, 11, 9, 3, 12, 7, 7, 7, 10, 9)
    return " ".join(f"{h:>{w}}" for h, w in zip(HEADER, widths))


def format_table(report: LongFlight) -> str:
    s = report.settings
    lines = [
        f"{s['shape']} ×{s['num_laps']} laps of {s['lap_duration_s']:.1f} s ({s['lap_ticks']} ticks), "
        f"{s['simulated_minutes']:.1f} simulated min, {s['plant']} plant, N = {s['controller']['mpc']['horizon']} "
        f"{s['controller']['mpc']['terminal']}, logs {'cleared per lap' if s['clear_logs'] else 'kept'}"
        f"{', plan logged' if s['log_plan'] else ''}",
        format_header(),
        *[format_row(r) for r in report.laps],
    ]
    c = report.checks
    lines.append(f"laps {c['compared_laps'][0]}…{c['compared_laps'][-1]} must agree within {ABS_TOL:g} m + "
                 f"{REL_TOL:g}·|value|; largest spreads: rmse "
                 f"{c['rmse_spread']:.2g} m, max {c['max_error_spread']:.2g} m, "
                 f"contour {c['contour_rmse_spread']:.2g} m")
    if "rss_growth_mib" in c:
        lines.append(f"VmRSS growth first→last lap: {c['rss_growth_mib']:+.1f} MiB "
                     f"(allowed {c['rss_growth_allowed_mib']:.1f})")
    lines.append(f"median solve time, first third {c['solve_median_first_third_ms']:.3f} ms → last third "
                 f"{c['solve_median_last_third_ms']:.3f} ms")
    lines.append("OK" if c["ok"] else "PROBLEMS: " + "; ".join(c["problems"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=DEFAULT_MINUTES, help="simulated minutes (default 30)")
    p.add_argument("--laps", type=int, default=None, help="number of laps (overrides --minutes)")
    p.add_argument("--shape", default="lissajous", choices=("lissajous", "helix", "zigzag"))
    p.add_argument("--subsample", type=int, default=4)
    p.add_argument("--plant", default="nonlinear", choices=("nonlinear", "linear"))
    p.add_argument("--horizon", type=int, default=10)
    p.add_argument("--terminal", default="cost+set", choices=("none", "cost", "set", "cost+set"))
    p.add_argument("--keep-logs", action="store_true", help="let the logs grow as simulate() does")
    p.add_argument("--no-plan", action="store_true", help="do not log the predicted plan")
    p.add_argument("--out", default=None, help="JSON file to write (atomically)")
    args = p.parse_args(argv)
    if not (args.minutes > 0 and math.isfinite(args.minutes)):
        p.error("--minutes: must be finite and > 0")
    if args.out is not None and not Path(args.out).resolve().parent.is_dir():
        p.error(f"--out: folder '{Path(args.out).resolve().parent}' does not exist")

    print(f"flying {args.shape} laps for {args.minutes:g} simulated minutes ...", flush=True)
    printed_header = []

    def on_lap(row: LapRow) -> None:
        if not printed_header:
            print(format_header(), flush=True)
            printed_header.append(True)
        print(format_row(row), flush=True)

    report = fly_laps(shape=args.shape, subsample=args.subsample, num_laps=args.laps, minutes=args.minutes,
                      plant=args.plant,
                      controller=ControllerSpec(mpc=MpcConfig(horizon=args.horizon, terminal=args.terminal)),
                      clear_logs=not args.keep_logs, log_plan=not args.no_plan, on_lap=on_lap)
    print()
    print(format_table(report))
    if args.out is not None:
        atomic_write_bytes(args.out, json.dumps(report.to_dict(), indent=2, sort_keys=True).encode())
        print(f"wrote {args.out}")
    return 0 if report.checks["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())

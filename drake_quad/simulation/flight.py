"""``fly``: one flight and its outputs (what ``drake-quad fly`` does), and its summary text.

    flight = dq.fly(dq.Scenario(path=dq.PathSpec(shape="helix")), "out/helix")
    print("\\n".join(flight.summary_lines()))
    print(flight.verdict_line())
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from drake_quad.evaluation.metrics import tracking_rmse_text
from drake_quad.evaluation.path_metrics import path_metrics
from drake_quad.io.output_folder import output_transaction
from drake_quad.io.result_files import atomic_write_bytes, jsonable
from drake_quad.simulation.closed_loop import ClosedLoop, build_closed_loop, simulate_loop
from drake_quad.simulation.preflight import check_setup
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import Scenario

__all__ = ["FlightRecord", "fly", "reasons_text", "summary_lines", "verdict_line"]


@dataclass(eq=False)
class FlightRecord:
    """A flown scenario and its outputs.

    Attributes:
        result: the SimulationResult (with the path metrics in ``result.metrics`` for a path).
        files: the written files, in the output folder.
        out: the output folder.
        loop: the ClosedLoop that flew.
    """

    result: SimulationResult
    files: list[Path]
    out: Path
    loop: ClosedLoop

    @property
    def verdict(self) -> str:
        """"ok", "degraded" or "failed" (``evaluation.verdict``)."""
        return self.result.metrics["verdict"]

    def summary_lines(self) -> list[str]:
        """The table ``drake-quad fly`` prints (see ``summary_lines``)."""
        return summary_lines(self.result)

    def verdict_line(self) -> str:
        return verdict_line(self.result.metrics)


def fly(scenario: Scenario, out, *, replay: bool = True, plots: bool = True, progress=None,
        flag: str | None = None, meshcat=None, realtime_rate: float | None = None) -> FlightRecord:
    """Fly ``scenario`` and write its outputs into the folder ``out`` as one transaction:
    result.npz/json (``SimulationResult.save``), metrics.json, the PNG plots (``plots``) and
    replay.html (``replay``).

    The scenario is checked first (``check_setup``: a ValueError naming the field, and
    nothing written). The folder's lock is taken before the flight (another writer: ``OutputFolderBusy``);
    everything is written into a staging folder beside it, which replaces ``out`` only
    when every file is complete: ``out`` then holds exactly this run's files (no stale
    replay after ``replay=False``). On any error or interrupt ``out`` is left as it was.
    ``flag`` names the folder in error messages (the CLI's "--out"). ``meshcat``: draw
    the flight live there; ``realtime_rate``: simulated seconds per wall second (None: as
    fast as possible). ``progress``: callable(fraction) about every simulated second.
    """
    check_setup(scenario)  # a bad path, reference, limit or controller: refused before the folder is touched
    with output_transaction(out, what="output", flag=flag) as staging:
        loop = build_closed_loop(scenario, meshcat=meshcat)
        result = simulate_loop(loop, progress=progress, realtime_rate=realtime_rate)
        reference_path = loop.trajectory.waypoints if loop.trajectory is not None else None
        if loop.trajectory is not None:
            extra = path_metrics(result.t, result.position, result.y_ref, reference_path)
            result.metrics.update({k: v for k, v in extra.items() if k not in result.metrics})
        files = list(result.save(staging / "result"))
        files.append(atomic_write_bytes(staging / "metrics.json", json.dumps(
            jsonable(result.metrics, nan_as_string=True), indent=2, sort_keys=True).encode()))
        if plots:
            from drake_quad.viz.plots import save_standard_plots
            files += save_standard_plots(result, loop.model, staging, reference_path=reference_path)
        if replay:
            from drake_quad.viz.replay import save_replay
            files.append(save_replay(result, staging / "replay.html", reference_path=reference_path).path)
    out = Path(out)
    return FlightRecord(result=result, files=[out / Path(f).relative_to(staging) for f in files], out=out, loop=loop)


# -- the summary text ---------------------------------------------------------------------------

def _fallback_text(m: dict) -> str:
    notes = [n["text"] for n in m.get("notes", []) if n.get("code") in ("terminal_set_out_of_reach", "fallback_ticks")]
    return "; ".join(notes) if notes else f"{m.get('fallback_count', 0)} ticks"


def _lyapunov_text(m: dict) -> str:
    lyap = m.get("lyapunov") or {}
    if "checked" not in lyap:
        return f"not checked: {lyap.get('skipped') or 'not meaningful for this flight'}"
    n, holds = lyap["checked"], lyap["checked"] - lyap["violations"]
    where = f"from t = {lyap['from_time']:.1f} s, fixed target, nominal"
    if holds == n:
        return f"V*(x⁺) − V*(x) ≤ −ℓ at all {n} ticks checked ({where})"
    ratio = lyap["min_decrease_ratio"]
    margin = (f"V* falls by at least {100 * ratio:.0f} % of ℓ everywhere" if ratio > 0
              else f"V* rises by up to {lyap['max_excess']:.3g} more than −ℓ allows")
    return f"V*(x⁺) − V*(x) ≤ −ℓ at {holds} of {n} ticks checked ({where}); {margin}"


def _length(x: float) -> str:
    """A distance as "0.123 cm" below 1 m, else "1.23 m"."""
    return f"{100.0 * x:.3g} cm" if abs(x) < 1.0 else f"{x:.3g} m"


def reasons_text(metrics: dict) -> str:
    """The verdict's reasons as "code: text; code: text"."""
    return "; ".join(f"{r['code']}: {r['text']}" for r in metrics.get("reasons", []))


def verdict_line(metrics: dict) -> str:
    """"verdict: ok" or "verdict: failed (diverged: ...; ...)" from a flight's metrics."""
    verdict = metrics.get("verdict", "unknown")
    return f"verdict: {verdict} ({reasons_text(metrics)})" if metrics.get("reasons") else f"verdict: {verdict}"


def summary_lines(result: SimulationResult) -> list[str]:
    """The flight's main numbers, one "  name  value" line each (``drake-quad fly`` prints them).
    A path flight adds its reference's peaks, the time-aligned tracking RMSE with its window
    (what the verdict judges) and the contour error over the same window."""
    m = result.metrics
    rows = [
        ("duration", f"{m['duration']:.1f} s"), ("ticks", f"{m['num_ticks']}"),
        ("final position error", f"{m['final_error']:.4f} m"),
        ("final output error", f"{m['final_output_error']:.4f} m"),
        ("settling time (1 cm)", f"{m['settling_time']:.1f} s"),
        ("RMSE to y_ref(t), whole flight", f"{m['rmse']:.4f} m"),
    ]
    if "reference_peak_speed" in m:
        rows.insert(2, ("reference peak speed / acceleration",
                        f"{m['reference_peak_speed']:.2f} m/s / {m['reference_peak_acceleration']:.2f} m/s²"))
    tracking = tracking_rmse_text(m)
    if tracking is not None:
        rows.append(("tracking RMSE (time-aligned)", tracking))
    if "contour_rmse" in m:
        to = "the reference curve" if m.get("contour_reference", "curve") == "curve" else "the waypoint polyline"
        rows.append(("contour RMSE / max", f"{_length(m['contour_rmse'])} / {_length(m['contour_max_error'])} "
                                           f"(distance to {to}, same window)"))
    rows += [
        ("max angle violation", f"{m['max_angle_violation']:.2e} rad"),
        ("max input violation", f"{m['max_input_violation']:.2e}"),
        ("fallbacks", _fallback_text(m)),
        ("Lyapunov decrease", _lyapunov_text(m)),
        ("solve time median / max", f"{1e3 * m['solve_time_median']:.2f} / {1e3 * m['solve_time_max']:.2f} ms"),
    ]
    width = max(len(k) for k, _ in rows)
    return [f"  {k:<{width}}  {v}" for k, v in rows]

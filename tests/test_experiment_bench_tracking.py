"""Smoke test of experiments/bench_tracking.py: a tiny run, checking the shape of its JSON
and that its numbers are finite (not its timings)."""

import json
import math

from drake_quad_experiments import bench_tracking


def test_smoke_run_writes_every_table(tmp_path):
    out = tmp_path / "sub" / "bench_tracking.json"
    assert bench_tracking.main(["--smoke", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert set(report) == {"per_tick", "min_snap", "flights", "settings"} and report["settings"]["smoke"]
    assert {r["case"] for r in report["per_tick"]} == set(bench_tracking.PER_TICK_CASES)
    for row in report["per_tick"]:
        assert row["reference"]["samples"] > 0 and math.isfinite(row["ports"]["median_us"])
    (shape,) = report["min_snap"]
    assert shape["peak_speed_ratio"] <= 1.0 and shape["peak_acceleration_ratio"] <= 1.0
    assert max(shape["peak_speed_ratio"], shape["peak_acceleration_ratio"]) > 0.999
    flights = {f["variant"]: f for f in report["flights"]}
    assert set(flights) == {"target", "feedforward"}
    assert flights["feedforward"]["rmse_m"] < flights["target"]["rmse_m"]  # short flights: the ordering only
    assert all(math.isfinite(f["solve_median_ms"]) for f in flights.values())

"""Smoke test of experiments/bench_flight.py: short flights, one repetition. It checks the shape of
the JSON and that the bare loop flies drake_quad's flight, not the timings."""

import json

import pytest

pytest.importorskip("daqp")

from drake_quad_experiments import bench_flight  # noqa: E402


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench_flight.json"
    assert bench_flight.main(["--smoke", "--blas", "--out", str(out)]) == 0
    with open(out) as f:
        return json.load(f)


def test_one_row_per_flight_with_times_and_ratio(report):
    assert report["settings"]["smoke"] is True and report["settings"]["repeats"] == 1
    assert [r["flight"] for r in report["results"]] == list(bench_flight.FLIGHTS)
    for r in report["results"]:
        assert r["ticks"] == round(bench_flight.SMOKE_DURATION[r["flight"]] / 0.1) + 1
        assert r["drake_quad_cpu_s"] > 0 and r["bare_cpu_s"] > 0
        assert r["ratio"] == pytest.approx(r["drake_quad_cpu_s"] / r["bare_cpu_s"])
        assert r["build_cpu_s"] > 0 and r["verdict"] in ("ok", "degraded")
        target = report["targets"][f"{r['flight']}_ratio"]
        assert target["target"] == 3.0 and target["met"] == (r["ratio"] <= 3.0)


def test_the_bare_loop_flies_the_same_flight(report):
    # drake_quad integrates with error control at 1e-6, the bare loop with RK4 at dt/4: their
    # trajectories agree to the integrators' errors, far below a millimetre.
    for r in report["results"]:
        assert r["max_position_difference_m"] < 1e-4, r["flight"]
        assert r["max_input_difference"] < 1e-2, r["flight"]


def test_the_breakdown_accounts_for_the_flight(report):
    for r in report["results"]:
        b = r["breakdown"]
        parts = b["parts"]
        assert {"plant derivatives", "MpcController", "Drake C++ (integrator, events, caches, logs)"} <= set(parts)
        # The parts add up to the flight (more only if the C++ rest, clipped at zero, came out negative).
        assert sum(p["fraction"] for p in parts.values()) >= 1.0 - 1e-9
        assert parts["plant derivatives"]["calls"] == b["derivative_evaluations"]
        assert b["integrator_steps"] > 0 and parts["MpcController"]["calls"] >= r["ticks"]
    fixed = report["results"][0]["breakdown"]["parts"]
    assert {"OptimalTargetSelection", "DisturbanceObserver", "GaussianNoise"} <= set(fixed)


def test_blas_section_and_table(report):
    bl = report["blas"]
    for setting in ("one_thread", "default"):
        assert bl[setting]["build_wall_s"] > 0 and bl[setting]["run_cpu_s"] > 0
    table = bench_flight.format_table(report)
    for name in bench_flight.FLIGHTS:
        assert name in table
    assert "where drake_quad's time goes" in table and "BLAS threads" in table


def test_unknown_flight_is_an_error():
    with pytest.raises(ValueError, match="^flights: unknown flight"):
        bench_flight.scenario("nowhere")

"""Smoke test of experiments/bench_mpc.py: a tiny run (N = 5, 20 steps), checking the
shape of its JSON, not its timings."""

import json
import math
import os

import pytest

pytest.importorskip("cvxpy")
pytest.importorskip("osqp")
pytest.importorskip("clarabel")

from drake_quad_experiments import bench_mpc

STAT_KEYS = {"median_ms", "p95_ms", "max_ms", "mean_ms", "min_ms", "samples", "repetition_medians_ms",
             "statuses", "max_rel_du", "max_abs_du", "steps_compared", "solvability_mismatches", "accurate",
             "robust_median_ms", "robust_p95_ms"}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "sub" / "bench_mpc.json"
    assert bench_mpc.main(["--smoke", "--out", str(out)]) == 0
    assert not [p for p in os.listdir(out.parent) if p.endswith(".tmp")]  # temp file renamed away
    with open(out) as f:
        return json.load(f)


def test_top_level_keys(report):
    assert {"benchmark", "created_utc", "machine", "settings", "results", "time_varying", "terminal_level",
            "targets"} <= set(report)
    m = report["machine"]
    for key in ("platform", "cpu", "python", "drake", "osqp", "daqp"):
        assert m[key], key
    s = report["settings"]
    assert s["smoke"] is True and s["steps"] == 20 and s["horizons"] == [5]
    assert s["accuracy_tol_rel_input_range"] == 1e-4


def test_one_row_per_horizon_and_variant(report):
    rows = {(r["N"], r["variant"]) for r in report["results"]}
    assert rows == {(5, "qp"), (5, "set")}
    for r in report["results"]:
        names = set(r["contenders"])
        if r["variant"] == "qp":
            assert r["solver"] == "daqp"
            assert names == {"drake_quad", "drake_quad_plan", "osqp_floor", "daqp_floor", "drake_quad_osqp",
                             "drake_osqp", "cvxpy", "cvxpy_rebuild"}
            assert r["ratio_to_osqp_floor"] > 0 and math.isfinite(r["overhead_over_daqp_floor_us"])
            assert math.isfinite(r["robust_overhead_over_daqp_floor_us"])
        else:
            assert names == {"drake_quad", "clarabel_floor", "cvxpy", "cvxpy_rebuild"}
        for name, e in r["contenders"].items():
            assert STAT_KEYS <= set(e), name
            reps = r["cvxpy_repeats"] if name.startswith("cvxpy") else r["repeats"]
            assert e["samples"] == r["steps"] * reps == 20
            assert 0 < e["min_ms"] <= e["median_ms"] <= e["p95_ms"] <= e["max_ms"]
            assert len(e["max_abs_du"]) == 4 and math.isfinite(e["max_rel_du"])
        assert r["ratio_to_floor"] > 0 and r["p95_over_median"] >= 1.0
        assert set(r["speedup_vs"]) == names - {"drake_quad"}
        assert {"final_position_error_m", "fallback_steps", "reference_infeasible_steps"} <= set(r["closed_loop"])


def test_every_contender_solves_the_same_problem(report):
    # Accuracy is not timing: every contender's u_0 must match the reference to 1e-4 of the input range.
    for r in report["results"]:
        for name, e in r["contenders"].items():
            assert e["accurate"], (r["N"], r["variant"], name, e["max_rel_du"])
    # DAQP (an active-set method) solves the QP exactly: the step and the bare call agree with the
    # 1e-10 reference to far better than OSQP's tolerance.
    qp = next(r for r in report["results"] if r["variant"] == "qp")
    assert qp["contenders"]["drake_quad"]["max_rel_du"] < 1e-8
    assert qp["contenders"]["daqp_floor"]["max_rel_du"] < 1e-8


def test_time_varying_rows(report):
    rows = {(r["N"], r["solver"]) for r in report["time_varying"]}
    assert rows == {(5, "daqp"), (5, "osqp")}
    for r in report["time_varying"]:
        assert 0 < r["model_update"]["median_ms"]
        if r["solver"] == "daqp":  # the library's re-condensing against numpy_condense, on the same models
            assert r["library_condense"]["samples"] == r["numpy_condense"]["samples"] == r["steps"]
            assert r["condense_over_numpy"] > 0
    assert report["settings"]["clock"].startswith("CPU time")


def test_terminal_levels_and_targets(report):
    lv = report["terminal_level"]
    assert set(lv) == {"exact", "vertices"}
    # The box around the ellipsoid contains it, so Algorithm 2's c never exceeds the exact one.
    assert 0 < lv["vertices"]["c"] <= lv["exact"]["c"]
    assert {"set_N5_median_ms", "exact_level_median_ms", "qp_N5_step_over_osqp_floor",
            "qp_N5_overhead_over_daqp_floor_us", "qp_N5_p95_over_median", "along_N5_condense_over_numpy"} \
        <= set(report["targets"])
    assert report["targets"]["qp_N5_overhead_over_daqp_floor_us"]["target"] == "<= 5.0"
    for t in report["targets"].values():
        assert {"value", "target", "met"} <= set(t)


def test_table_has_a_row_per_case(report):
    table = bench_mpc.format_table(report)
    assert "  5 qp " in table and "  5 set" in table and "terminal_level_set exact" in table
    assert "along_reference" in table and "re-condense" in table and "with the plan read" in table

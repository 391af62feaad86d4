"""Smoke test of experiments/fig14_17_paths.py (claim 6, Figs. 14–17): one short
path (every 15th zigzag waypoint), in-process, a few seconds. Checks the files,
the keys of numbers.json, the table and claims against the numbers, and the
invariants the numbers must satisfy whatever the flight."""

import math
import os

import numpy as np
import pytest
from study_checks import run_smoke_with_replays

from drake_quad_experiments import fig14_17_paths as study_module
from drake_quad_experiments.reproduce import STUDIES, render_report

FIGURES = ("fig14_15_horizon_paths.png", "fig16_17_beta_paths.png", "extras_preview_smooth_paths.png",
           "rmse_bars.png", "zigzag_contour_error.png")
RUN_KEYS = {"path", "setting", "plant", "label", "tracking_rmse", "tracking_max_error", "contour_rmse",
            "contour_max_error", "time_to_reach_end", "final_error", "reference_end_time", "late_by",
            "reaches_end", "lag", "lag_rmse", "lag_horizontal", "lag_vertical", "lag_at_bound",
            "polyline_contour_rmse", "polyline_contour_max", "reference_contour_max", "reference_peak_speed",
            "num_waypoints", "max_angle_violation", "max_input_violation", "violates", "fallback_count",
            "solver_failures", "num_ticks", "solve_time_median"}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    return run_smoke_with_replays(study_module, tmp_path_factory, "fig14_17_paths")


def test_registered_in_reproduce():
    assert STUDIES["fig14_17_paths"] == "fig14_17_paths"


def test_files_written_whole(smoke):
    out, output, study, _ = smoke
    folder = out / "fig14_17_paths"
    for name in FIGURES + ("numbers.json",):
        path = folder / name
        assert path.is_file() and path.stat().st_size > 0, name
    for name in FIGURES:
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    replay = out / "replays" / "fig17_zigzag_N5_beta4.html"
    assert replay.is_file() and replay.stat().st_size > 100_000
    assert "<html" in replay.read_text(errors="ignore")[:2000].lower()
    assert not [p for p in os.listdir(folder) if p.endswith(".tmp")]
    assert set(output.files) >= {folder / n for n in FIGURES} | {replay, folder / "numbers.json"}


def test_numbers_keys_and_runs(smoke):
    _, _, study, saved = smoke
    n = study.numbers
    assert study.name == "fig14_17_paths"
    assert {"paths", "settings", "v_max", "a_max", "headline", "no_terminal", "subsample", "thresholds",
            "runs", "flights", "simulated_seconds", "report_table", "wall_seconds"} <= set(n)
    assert n["paths"] == ["zigzag"] and n["subsample"] == {"zigzag": study_module.SMOKE_SUBSAMPLE}
    assert n["v_max"] == 1.0 and n["a_max"] == 1.0
    assert set(n["settings"]) == set(study_module.SMOKE_SETTINGS)
    expected = study_module.runs(smoke=True)
    assert [(r["path"], r["setting"], r["plant"]) for r in n["runs"]] == expected
    assert n["flights"] == len(expected)
    for r in n["runs"]:
        assert RUN_KEYS <= set(r), RUN_KEYS - set(r)
    # the saved JSON is the same numbers (inf stored as "inf")
    assert len(saved["runs"]) == len(n["runs"])
    for a, b in zip(saved["runs"], n["runs"]):
        for key in ("tracking_rmse", "contour_rmse", "contour_max_error", "lag"):
            assert a[key] == pytest.approx(b[key])
        assert (a["time_to_reach_end"] == "inf") == (not b["reaches_end"])


def test_numbers_are_consistent(smoke):
    _, _, study, _ = smoke
    for r in study.numbers["runs"]:
        label = (r["path"], r["setting"], r["plant"])
        assert 0.0 <= r["contour_rmse"] <= r["contour_max_error"], label
        assert 0.0 <= r["tracking_rmse"] <= r["tracking_max_error"], label
        # the shifted reference at τ = 0 is the reference itself
        assert r["lag_rmse"] <= r["tracking_rmse"] + 1e-12, label
        if r["setting"] != "smooth":
            # y_ref(t) lies on the waypoint polyline, so it is never closer than the polyline
            assert r["contour_rmse"] <= r["tracking_rmse"] + 1e-12, label
            assert r["contour_max_error"] <= r["tracking_max_error"] + 1e-12, label
            assert r["polyline_contour_rmse"] == pytest.approx(r["contour_rmse"])
            assert r["reference_contour_max"] < 1e-9, label  # the bang-bang reference runs on the polyline
        assert r["reaches_end"] == math.isfinite(r["time_to_reach_end"])
        if r["reaches_end"]:
            assert r["late_by"] == pytest.approx(r["time_to_reach_end"] - r["reference_end_time"])
            assert r["final_error"] <= study_module.END_TOLERANCE
        assert r["violates"] == (max(r["max_angle_violation"], r["max_input_violation"])
                                 > study_module.VIOLATION_TOL)
        assert 0.0 <= r["lag"] <= study_module.MAX_LAG
        assert 0.0 < r["reference_peak_speed"] <= study_module.V_MAX * (1 + 1e-9)


def test_table_matches_runs(smoke):
    _, _, study, _ = smoke
    n = study.numbers
    table = n["report_table"]
    assert {"title", "columns", "rows"} <= set(table)
    assert len(table["rows"]) == len(n["runs"])
    for row, r in zip(table["rows"], n["runs"]):
        assert len(row) == len(table["columns"])
        assert row[:3] == [r["path"], r["plant"], r["label"]]
        assert float(row[3]) == pytest.approx(r["tracking_rmse"], abs=5e-4)
        assert float(row[5]) == pytest.approx(r["contour_rmse"], abs=5e-4)
        assert float(row[6]) == pytest.approx(r["contour_max_error"], abs=5e-4)
    report = render_report([study], smoke=True, seconds=1.0, machine={})
    assert table["title"] in report and "## Claim 6" in report


def test_claims_follow_from_the_numbers(smoke):
    _, _, study, _ = smoke
    n = study.numbers
    assert [c.__dict__ for c in study.claims] == [c.__dict__ for c in study_module.claims(n, smoke=True)]
    six = [c for c in study.claims if c.number == 6]
    assert {c.plant for c in six} == {"nonlinear", "linear"}
    rows = {(r["path"], r["setting"], r["plant"]): r for r in n["runs"]}
    for c in six:
        head = rows[("zigzag", study_module.HEADLINE, c.plant)]
        none = rows[("zigzag", study_module.NO_TERMINAL, c.plant)]
        expected = (study_module._close(head) and none["contour_rmse"] >= study_module.POOR_CONTOUR_RMSE
                    and none["contour_rmse"] >= study_module.POOR_RATIO * head["contour_rmse"])
        assert c.holds == expected
        assert f"{head['contour_rmse']:.3f}" in c.measured and f"{none['contour_rmse']:.3f}" in c.measured
        assert "closely" in c.reason and c.reason.strip()
    preview = [c for c in study.claims if "Preview" in c.text]
    assert len(preview) == 1
    assert preview[0].holds is not None


def test_smoke_flights_still_show_the_effect(smoke):
    """Even on the short smoke path, N = 5 without terminal cost is far worse than with it."""
    _, _, study, _ = smoke
    rows = {(r["path"], r["setting"], r["plant"]): r for r in study.numbers["runs"]}
    for plant in ("nonlinear", "linear"):
        head = rows[("zigzag", study_module.HEADLINE, plant)]
        none = rows[("zigzag", study_module.NO_TERMINAL, plant)]
        assert none["contour_rmse"] > 3 * head["contour_rmse"]
        assert head["reaches_end"] and not head["violates"] and head["fallback_count"] == 0
    np.testing.assert_allclose(rows[("zigzag", study_module.HEADLINE, "nonlinear")]["contour_rmse"],
                               rows[("zigzag", study_module.HEADLINE, "linear")]["contour_rmse"], rtol=0.2)

"""Smoke test of experiments/fig03_terminal_set.py (Fig. 3): in-process in its tiny configuration; its files,
numbers consistent with the theory (admissible levels, Algorithm 2 conservative, the box around the ellipsoid)
and claims with a verdict."""

import math

import numpy as np
import pytest
from study_checks import check_claims_cover, check_png, run_smoke

from drake_quad_experiments import fig03_terminal_set


@pytest.fixture(scope="module")
def fig03(tmp_path_factory):
    return run_smoke(fig03_terminal_set, tmp_path_factory, "fig03_terminal_set")


def test_fig03_files_and_json(fig03):
    study, folder, saved = fig03
    check_png(folder / "fig03_terminal_set_vertices.png")
    assert set(saved["kinds"]) == set(fig03_terminal_set.SMOKE_INPUT_KINDS)
    assert all(not key.startswith("_") for r in saved["kinds"].values() for key in r)  # arrays for the plot stay out
    assert saved["report_table"]["rows"] and len(saved["report_table"]["rows"][0]) == len(
        saved["report_table"]["columns"])


def test_fig03_levels_are_admissible_and_algorithm2_conservative(fig03):
    r = fig03[0].numbers["kinds"]["box"]
    assert 0 < r["c_vertices"] <= r["c_exact"]
    # Algorithm 2 divides by 1.01 until the box fits: it stops within one step of the box's closed-form level.
    assert r["c_box_closed_form"] / 1.01 < r["c_vertices"] <= r["c_box_closed_form"] * (1 + 1e-9)
    assert r["vertices_iterations"] == round(math.log(1 / r["c_vertices"]) / math.log(1.01))
    assert r["num_vertices"] == 2**12
    for method in ("exact", "vertices"):
        ch = r["checks"][method]
        assert ch["ok"] and ch["state_violation"] <= 1e-9 and ch["input_violation"] <= 1e-9
        assert 0 < ch["invariance_ratio"] < 1  # A_K contracts V_f strictly
    # c* is the minimum of the per-row levels, attained at the named row.
    assert r["level_per_row"][r["binding_row_exact"]] == pytest.approx(r["c_exact"])
    assert min(r["level_per_row"].values()) == pytest.approx(r["c_exact"])
    # The target [1, 1, 1] is hover there: x_ref = [1, 1, 1, 0…], u_ref = [m·g, 0, 0, 0].
    assert np.allclose(r["x_ref"], [1, 1, 1] + [0] * 9, atol=1e-9)
    assert r["u_ref"][0] == pytest.approx(0.65 * 9.80665, rel=1e-6)


def test_fig03_box_contains_the_ellipsoid(fig03):
    cont = fig03[0].numbers["kinds"]["box"]["containment"]
    assert cont["min_box_to_ellipsoid_half_width"] >= 1.0
    assert cont["max_boundary_eigen_coordinate_ratio"] <= 1.0 + 1e-9
    assert cont["vertex_level_over_c_min"] == pytest.approx(12.0)
    assert cont["vertex_level_over_c_max"] == pytest.approx(12.0)
    assert cont["max_vertex_row_excess"] <= 1e-9
    assert cont["vertices_inadmissible_at_c_exact"] > 0  # why Algorithm 2 must stop below c*


def test_fig03_claims(fig03):
    study = fig03[0]
    check_claims_cover(study.claims, {0})
    assert all(c.holds is True for c in study.claims)


def test_box_vertices_are_the_corners_in_the_eigenbasis():
    P = np.diag([1.0, 4.0, 9.0])
    v = fig03_terminal_set.box_vertices(P, 1.0)
    assert v.shape == (8, 3)
    assert np.allclose(np.sort(np.abs(v), axis=0), np.tile([1.0, 0.5, 1 / 3], (8, 1)))

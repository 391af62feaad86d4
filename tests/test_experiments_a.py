"""Smoke tests of the studies of Figs. 3, 6–7 and 8–9: each runs in-process in its
tiny configuration and must write its files, numbers consistent with the physics,
and claims with a verdict."""

import json
import math
import os

import numpy as np
import pytest

from drake_quad_experiments import fig03_terminal_set, fig06_07_mpc_vs_lqr, fig08_09_beta
from drake_quad_experiments.common import Claim, StudyOutput, StudyResult


def _run(module, tmp_path_factory, name):
    out = tmp_path_factory.mktemp(name)
    study = module.run(StudyOutput(out, name), smoke=True)
    assert isinstance(study, StudyResult) and study.name == name
    folder = out / name
    with open(folder / "numbers.json") as f:
        saved = json.load(f)
    assert not [p for p in os.listdir(folder) if p.endswith(".tmp")]
    return study, folder, saved


def _check_claims(claims, numbers):
    assert claims and {c.number for c in claims} == set(numbers)
    for c in claims:
        assert isinstance(c, Claim)
        assert c.holds in (True, False, None)
        assert c.plant in ("nonlinear", "linear")
        assert c.measured and c.reason
        if c.number == 0:
            assert c.text.startswith("beyond the paper")


def _png(path):
    assert path.is_file() and path.stat().st_size > 10_000
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


# --- Fig. 3 -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fig03(tmp_path_factory):
    return _run(fig03_terminal_set, tmp_path_factory, "fig03_terminal_set")


def test_fig03_files_and_json(fig03):
    study, folder, saved = fig03
    _png(folder / "fig03_terminal_set_vertices.png")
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
    _check_claims(study.claims, {0})
    assert all(c.holds is True for c in study.claims)


def test_box_vertices_are_the_corners_in_the_eigenbasis():
    P = np.diag([1.0, 4.0, 9.0])
    v = fig03_terminal_set.box_vertices(P, 1.0)
    assert v.shape == (8, 3)
    assert np.allclose(np.sort(np.abs(v), axis=0), np.tile([1.0, 0.5, 1 / 3], (8, 1)))


# --- Figs. 6–7 ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def fig06(tmp_path_factory):
    return _run(fig06_07_mpc_vs_lqr, tmp_path_factory, "fig06_07_mpc_vs_lqr")


def test_fig06_files(fig06):
    study, folder, saved = fig06
    for plant in fig06_07_mpc_vs_lqr.SMOKE_FIGURE_PLANTS:
        _png(folder / f"fig06_positions_{plant}.png")
        _png(folder / f"fig07_inputs_{plant}.png")
    _png(folder / "mpc_lqr_difference.png")
    replay = folder / "fig06_lqr_baseline.html"
    assert replay.is_file() and replay.stat().st_size > 100_000
    assert saved["horizons"] == list(fig06_07_mpc_vs_lqr.SMOKE_HORIZONS)


def test_fig06_numbers(fig06):
    numbers = fig06[0].numbers
    m = fig06_07_mpc_vs_lqr
    expected = {(p, mode, N) for p in m.PLANTS for mode in m.COMPARED for N in m.SMOKE_HORIZONS}
    expected |= {(p, m.EQUALITY_MODE, N) for p in m.PLANTS for N in m.SMOKE_EQUALITY_HORIZONS}
    rows = {(r["plant"], r["terminal"], r["horizon"]): r for r in numbers["runs"]}
    assert set(rows) == expected
    for plant in m.PLANTS:
        lqr = numbers["lqr"][plant]["constraints"]
        assert lqr["inactive"] and lqr["max_abs_angle"] < lqr["angle_bound"] and lqr["min_input_margin"] > 0
        for N in m.SMOKE_EQUALITY_HORIZONS:  # terminal cost P, nothing active: the MPC is the LQR
            assert rows[(plant, "cost", N)]["max_du"] < m.EQUAL_TOL
            assert rows[(plant, "cost", N)]["max_dp"] < 1e-6
        # Without terminal cost, a longer horizon flies closer to the LQR.
        assert rows[(plant, "none", 10)]["iae_dp"] < rows[(plant, "none", 5)]["iae_dp"]
        assert rows[(plant, "none", 5)]["max_du"] > 10 * m.U_TOL
        for r in rows.values():
            assert r["time_coincide"] >= max(r["time_inputs_coincide"], r["time_positions_coincide"]) - 1e-12
            assert r["max_du"] >= r["final_du"] >= 0
    assert numbers["u_tol"] == pytest.approx(0.01 * 0.65 * 9.80665)


def test_fig06_claims(fig06):
    _check_claims(fig06[0].claims, {0, 2})
    by = [(c.number, c.plant) for c in fig06[0].claims]
    assert by.count((2, "nonlinear")) == 2 and by.count((2, "linear")) == 2  # "none" and "cost+set"
    assert all(c.holds is True for c in fig06[0].claims if c.number == 0)


# --- Figs. 8–9 ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def fig08(tmp_path_factory):
    return _run(fig08_09_beta, tmp_path_factory, "fig08_09_beta")


def test_fig08_files(fig08):
    study, folder, saved = fig08
    for name in ("fig08_tracking_error.png", "fig09_lyapunov_decrease.png", "fig09_terminal_law.png"):
        _png(folder / name)
    assert (folder / "fig08_beta_0.01_N3.html").stat().st_size > 100_000
    assert saved["betas"] == list(fig08_09_beta.SMOKE_BETAS) and saved["horizon"] == 3


def test_fig08_numbers_follow_the_physics(fig08):
    numbers = fig08[0].numbers
    rows = {(r["plant"], r["beta"]): r for r in numbers["runs"]}
    assert set(rows) == {(p, b) for p in fig08_09_beta.PLANTS for b in fig08_09_beta.SMOKE_BETAS}
    for plant in fig08_09_beta.PLANTS:
        low, one = rows[(plant, 0.01)], rows[(plant, 1.0)]
        assert not low["errors"] and not one["errors"] and low["diverged_at"] is None
        assert low["initial_error"] == pytest.approx(math.sqrt(3))
        assert one["final_error"] < 0.1 * one["initial_error"]  # β = 1 at N = 3 is the LQR: it converges
        assert low["final_error"] > 10 * one["final_error"]
        assert one["verdict"] in ("converges", "slow")
        # (a) β = 0.01 breaks the closed-loop decrease at every step.
        assert low["lyapunov"]["checked"] == low["lyapunov"]["violations"] > 0
        assert low["lyapunov"]["max_excess"] > 0.01
    assert rows[("linear", 1.0)]["lyapunov"]["violations"] == 0  # nominal: V_N* = eᵀPe, equality
    law = numbers["terminal_law"]
    assert law["dare_identity_residual"] < 1e-10 and law["num_states"] > 100
    for _key, v in law["per_beta"].items():  # (b) β·ΔV_f + ℓ = (1 − β)·ℓ at every state
        assert v["max_relative_excess"] == pytest.approx(1 - v["beta"], abs=1e-9)
        assert v["holds"] == (v["beta"] >= 1.0)


def test_fig08_fly_survives_a_failing_simulation(monkeypatch):
    calls = []

    def boom(scenario, **kw):
        calls.append(scenario.duration)
        raise RuntimeError("integrator gave up")

    monkeypatch.setattr(fig08_09_beta, "simulate", boom)
    result, errors = fig08_09_beta.fly(fig08_09_beta.scenarios(smoke=True)[0])
    assert result is None and len(errors) == len(calls) >= 2 and "integrator gave up" in errors[0]
    assert calls == sorted(calls, reverse=True) and calls[-1] >= fig08_09_beta.MIN_RETRY_DURATION


def test_fig08_claims(fig08):
    _check_claims(fig08[0].claims, {0, 3})
    assert [c.plant for c in fig08[0].claims if c.number == 3] == ["nonlinear", "linear"]
    assert next(c for c in fig08[0].claims if c.number == 0).holds is True

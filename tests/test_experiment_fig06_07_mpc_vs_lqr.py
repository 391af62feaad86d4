"""Smoke test of experiments/fig06_07_mpc_vs_lqr.py (Figs. 6–7): in-process in its tiny configuration; its
files, numbers consistent with the physics and claims with a verdict."""


import pytest
from study_checks import check_claims_cover, check_png, run_smoke

from drake_quad_experiments import fig06_07_mpc_vs_lqr


@pytest.fixture(scope="module")
def fig06(tmp_path_factory):
    return run_smoke(fig06_07_mpc_vs_lqr, tmp_path_factory, "fig06_07_mpc_vs_lqr")


def test_fig06_files(fig06):
    study, folder, saved = fig06
    for plant in fig06_07_mpc_vs_lqr.SMOKE_FIGURE_PLANTS:
        check_png(folder / f"fig06_positions_{plant}.png")
        check_png(folder / f"fig07_inputs_{plant}.png")
    check_png(folder / "mpc_lqr_difference.png")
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
    check_claims_cover(fig06[0].claims, {0, 2})
    by = [(c.number, c.plant) for c in fig06[0].claims]
    assert by.count((2, "nonlinear")) == 2 and by.count((2, "linear")) == 2  # "none" and "cost+set"
    assert all(c.holds is True for c in fig06[0].claims if c.number == 0)

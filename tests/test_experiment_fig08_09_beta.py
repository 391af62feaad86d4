"""Smoke test of experiments/fig08_09_beta.py (Figs. 8–9): in-process in its tiny configuration; its files,
numbers that follow the physics, a failing simulation survived, and claims with a verdict."""

import math

import pytest
from study_checks import check_claims_cover, check_png, run_smoke

from drake_quad_experiments import fig08_09_beta


@pytest.fixture(scope="module")
def fig08(tmp_path_factory):
    return run_smoke(fig08_09_beta, tmp_path_factory, "fig08_09_beta")


def test_fig08_files(fig08):
    study, folder, saved = fig08
    for name in ("fig08_tracking_error.png", "fig09_lyapunov_decrease.png", "fig09_terminal_law.png"):
        check_png(folder / name)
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
    check_claims_cover(fig08[0].claims, {0, 3})
    assert [c.plant for c in fig08[0].claims if c.number == 3] == ["nonlinear", "linear"]
    assert next(c for c in fig08[0].claims if c.number == 0).holds is True

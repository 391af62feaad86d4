"""Smoke test of experiments/tracking.py (issue 12, items 7 and 8): the figure-eight and
the Lissajous at 5 m/s (the Lissajous's reference is infeasible there), 2.5 s flights,
in-process. Checks the files, the cases, the metrics' invariants, the tables and claims
against the numbers; and the lag and contour measures against closed forms."""

import json
import math
import os

import numpy as np
import pytest
from study_checks import run_smoke_with_replays

from drake_quad.simulation.flight_setup import build_trajectory
from drake_quad.simulation.scenario import PathSpec, Scenario
from drake_quad_experiments import tracking as study_module
from drake_quad_experiments.reproduce import STUDIES, render_report

FIGURES = ("error_over_time_5ms.png", "rmse_bars.png", "paths_3d_hardest.png", "hard_case.png")
REPLAY = "tracking_figure_eight_5ms_along_reference_wind_mass.html"


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    return run_smoke_with_replays(study_module, tmp_path_factory, "tracking")


def test_registered_in_reproduce():
    assert STUDIES["tracking"] == "tracking"


def test_files_written_whole(smoke):
    out, output, _, _ = smoke
    folder = out / "tracking"
    for name in FIGURES:
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    replay = out / "replays" / REPLAY
    assert replay.is_file() and replay.stat().st_size > 100_000
    assert not [p for p in os.listdir(folder) if p.endswith(".tmp")]
    assert set(output.files) >= {folder / n for n in FIGURES} | {replay, folder / "numbers.json"}


def test_the_infeasible_reference_is_reported_not_dropped(smoke):
    _, _, study, saved = smoke
    n = study.numbers
    lissajous = study_module._reference(n, "lissajous", 5.0)
    assert not lissajous["feasible"]
    assert "beyond controller.max_tilt = 0.8 rad" in lissajous["message"]
    assert saved["summary"]["infeasible"][0]["message"] == lissajous["message"]
    flown = {r["mode"] for r in study_module._rows(n, group="main", path="lissajous")}
    assert flown == {"target", "preview"}  # no reference to check: they fly
    table = n["report_tables"][0]
    rows = [r for r in table["rows"] if r[0] == "lissajous"]
    assert len(rows) == 2 and all(r[5] == r[6] == "infeasible" for r in rows)
    assert study_module._reference(n, "figure_eight", 5.0)["feasible"]


def test_cases_cover_modes_conditions_and_side_groups(smoke):
    _, _, study, _ = smoke
    n = study.numbers
    main = study_module._rows(n, group="main")
    # figure-eight: 4 modes × 2 conditions + along the reference with the thrust offset; Lissajous: 2 × 2
    assert len(main) == 4 * 2 + 1 + 2 * 2
    assert len(study_module._rows(n, group="euler")) == 2  # the feed-forward modes, nominal
    assert len(study_module._rows(n, group="hard_case")) == len(study_module.SMOKE_HARD_CASE_RUNS)
    assert n["flights"] == len(n["runs"]) == len(main) + 2 + len(study_module.SMOKE_HARD_CASE_RUNS)
    for r in n["runs"]:
        assert r["duration"] == pytest.approx(study_module.SMOKE_DURATION)
        assert r["window"][0] == pytest.approx(study_module.WINDOW_START)
        assert r["max_tilt"] == 0.8 and r["a_max"] == 9.0


def test_full_cases_without_flying():
    refs = {(p, s): {"feasible": not (s == 5.0 and p in ("lissajous", "helix", "zigzag")), "end_time": 10.0}
            for p in study_module.PATHS for s in study_module.SPEEDS}
    cases = study_module.cases(refs, smoke=False)
    groups = [c.group for c in cases]
    assert groups.count("main") == 5 * 3 * 4 * 2 - 3 * 2 * 2 + 12  # + the thrust offset, along the reference
    assert groups.count("euler") == 3 * 2 * 2
    assert groups.count("hard_case") == len(study_module.HARD_CASE_RUNS)
    assert len({c.key for c in cases}) == len(cases)
    assert [c.replay for c in cases].count(True) == 1
    for c in cases:
        s = c.scenario
        assert s.duration == pytest.approx(10.0 + study_module.SETTLE)
        assert (s.dt, s.controller.mpc.horizon, s.controller.mpc.terminal) == (0.1, 10, "cost")
        assert s.discretization == ("euler" if c.group == "euler" else "zoh")
        assert s.path.profile == "min_snap" and s.plant == "nonlinear"
        if c.condition == "nominal":
            assert s.disturbance.model == "none" and s.plant_errors.mass_scale == 1.0
        if c.condition in ("wind_mass", study_module.THRUST):
            assert s.disturbance.wind_force == (0.5, -0.3, 0.0) and s.plant_errors.mass_scale == 1.1
            assert s.disturbance.model == "input"
            assert s.disturbance.thrust_offset == (c.condition == study_module.THRUST)
        if c.condition == study_module.THRUST:
            assert c.mode == "feedforward_along"
    hard = [c for c in cases if c.group == "hard_case" and c.q_position == 10.0]
    assert hard and all(np.array_equal(np.diag(c.scenario.controller.mpc.Q), (10.0,) * 3 + (0.1,) * 9) for c in hard)


def test_metrics_invariants(smoke):
    _, _, study, _ = smoke
    for r in study.numbers["runs"]:
        assert 0.0 <= r["rmse"] <= r["max_error"] + 1e-12
        assert r["contour_rmse"] <= r["rmse"] + 1e-12 and r["contour_max"] <= r["max_error"] + 1e-12
        assert r["lag_rmse"] <= r["rmse"] + 1e-9  # τ = 0 is one of the shifts searched
        assert study_module.LAG_RANGE[0] <= r["lag"] <= study_module.LAG_RANGE[1]
        assert 0.0 < r["solve_time_median"] <= r["solve_time_p95"] <= r["solve_time_max"]
        assert r["verdict"] in ("ok", "degraded", "failed")
        if r["condition"] == "nominal":
            assert r["d_hat_late_mean"] == [0.0, 0.0, 0.0] and r["d_hat_late_swing"] == 0.0


def test_smoke_flights_still_show_the_effect(smoke):
    """Even 2.5 s at 5 m/s: the hover targets lag by about a second, the feed-forward not
    at all, and the model along the reference beats the hover model (nominal)."""
    n = smoke[2].numbers
    get = lambda mode: study_module._main(n, "figure_eight", 5.0, mode, "nominal")  # noqa: E731
    assert get("target")["lag"] > 0.8 > get("preview")["lag"] > 0.2
    assert abs(get("feedforward_hover")["lag"]) <= 0.1 and abs(get("feedforward_along")["lag"]) <= 0.1
    assert get("feedforward_along")["rmse"] < 0.1 * get("feedforward_hover")["rmse"] < get("preview")["rmse"]


def test_tables_and_claims_follow_from_the_numbers(smoke):
    _, _, study, _ = smoke
    n = study.numbers
    titles = [t["title"] for t in n["report_tables"]]
    assert len(titles) == 4
    main = n["report_tables"][0]
    along = study_module._main(n, "figure_eight", 5.0, "feedforward_along", "nominal")
    row = next(r for r in main["rows"] if r[0] == "figure_eight" and r[2] == "nominal")
    assert row[6] == f"{100 * along['rmse']:.3g} / {100 * along['max_error']:.3g}"
    solve = next(c for c in study.claims if "median solve" in c.text)
    assert solve.holds == (max(r["solve_time_median"] for r in n["runs"]) <= 1e-3)
    lag = next(c for c in study.claims if "removes the lag" in c.text)
    ff = [r for r in n["runs"] if r["group"] == "main" and r["mode"] in study_module.FEEDFORWARD]
    assert lag.holds == all(abs(r["lag"]) <= 0.1 for r in ff)
    assert all(c.number == 0 and c.holds in (True, False, None) for c in study.claims)
    assert not [c for c in study.claims if "figure-eight at" in c.text]  # 1 and 2 m/s: not flown in smoke
    report = render_report([study], smoke=True, seconds=1.0, machine={})
    for title in titles:
        assert f"### {title}" in report
    assert "## Beyond the paper" in report


def _reference(shape: str):
    return build_trajectory(Scenario(path=PathSpec(shape=shape, profile="min_snap", v_max=2.0, a_max=3.0)))


def test_contour_of_points_off_a_helix_is_their_offset():
    """The helix (about the z axis, no two turns close): points pushed along the horizontal
    radius, which is normal to the curve, are that far from it."""
    trajectory = _reference("helix")
    t = np.linspace(3.0, 13.0, 200)
    p = trajectory.position(t)
    radial = p * np.array([1.0, 1.0, 0.0]) / np.linalg.norm(p[:, :2], axis=1)[:, None]
    offset = np.linspace(-0.3, 0.3, len(t))
    # the min-snap helix departs from radius 2 m by millimetres between its waypoints
    expected = np.abs(offset)
    assert study_module.contour_errors(trajectory, p + offset[:, None] * radial) == pytest.approx(expected, abs=5e-3)
    # 0.1 mm along the in-plane normal of the tangent: the distance is 0.1 mm up to the
    # refined polyline's sagitta, chord²/(8·radius) with chords of v_max·CONTOUR_FINE and a
    # radius of curvature ≥ 2 m (the helix's), 2.5e-7 m
    v = trajectory.velocity(t)
    normal = np.column_stack([v[:, 1], -v[:, 0], np.zeros(len(t))]) / np.linalg.norm(v[:, :2], axis=1)[:, None]
    exact = study_module.contour_errors(trajectory, p + 1e-4 * normal, t)
    sagitta = (2.0 * study_module.CONTOUR_FINE) ** 2 / (8.0 * 2.0)
    assert np.all(exact <= 1e-4 + 1e-12) and np.all(exact >= 1e-4 - sagitta - 1e-9)


def test_contour_sees_the_whole_curve_and_never_exceeds_the_time_aligned_error():
    """The circle's two turns: a point near the first turn is near the second one too,
    whatever the time it is compared at; and y_ref(t) itself bounds the distance."""
    trajectory = _reference("circle")
    t = np.linspace(3.0, 20.0, 100)
    late = trajectory.position(t + 9.0)  # flown far off in time but on the curve
    assert study_module.contour_errors(trajectory, late, t).max() < 1e-6
    p = trajectory.position(t) + np.array([0.0, 0.0, 0.05])
    assert np.all(study_module.contour_errors(trajectory, p, t) <= 0.05 + 1e-12)


def test_lag_recovers_a_delay_and_flags_the_bound():
    trajectory = _reference("helix")  # climbs: no shift but the true one fits (a circle is periodic)
    t = np.arange(2.0, 16.0, 0.1)
    for delay in (0.0, 0.37, 1.234):
        tau, rms, at_bound = study_module.lag(trajectory, t, trajectory.position(t - delay))
        assert tau == pytest.approx(delay, abs=1.5e-3) and rms < 5e-3 and not at_bound
    tau, _, at_bound = study_module.lag(trajectory, t, trajectory.position(t - 9.0))
    assert at_bound and tau == pytest.approx(study_module.LAG_RANGE[1])
    assert math.isfinite(tau)


README = os.path.join(os.path.dirname(__file__), os.pardir, "README.md")
RESULTS = os.path.join(os.path.dirname(__file__), os.pardir, "results", "tracking", "numbers.json")


def test_readme_tables_are_the_studys_measured_numbers():
    """README.md's tracking tables are exactly those of results/tracking/numbers.json
    (regenerate with drake_quad_experiments.tracking.readme_tables after `drake-quad reproduce`)."""
    with open(RESULTS) as f:
        numbers = json.load(f)
    assert not numbers["settings"]["smoke_duration"]  # the committed results are a full run
    with open(README) as f:
        readme = f.read()
    assert study_module.readme_tables(numbers) in readme


def test_readme_tracking_examples_are_valid_scenarios():
    import re

    from drake_quad.cli import build_parser, scenario_from_args
    from drake_quad.simulation.flight_setup import check_scenario
    with open(README) as f:
        readme = f.read()
    section = readme[readme.index("### Tracking a trajectory"):readme.index("### Every flight gets a verdict")]
    yaml = re.search(r"```yaml\n# fig8.yaml\n(.*?)```", section, re.S).group(1)
    from_file = Scenario.loads(yaml)
    command = re.search(r"(drake-quad fly --path figure_eight .*?--out out/fig8)", section, re.S).group(1)
    argv = command.replace("\\\n", " ").split()[1:]
    from_flags = scenario_from_args(build_parser().parse_args(argv))
    for scenario in (from_file, from_flags):
        assert scenario.controller.model == "along_reference" and scenario.controller.tracking == "feedforward"
        assert scenario.discretization == "zoh" and scenario.controller.mpc.horizon == 10
        assert scenario.path.shape == "figure_eight" and scenario.path.profile == "min_snap"
        check_scenario(scenario)  # the reference is feasible

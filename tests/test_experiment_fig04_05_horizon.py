"""Smoke test of experiments/fig04_05_horizon.py (Figs. 4–5): the horizon study's files, runs and claims."""


from drake_quad_experiments import fig04_05_horizon
from drake_quad_experiments.common import StudyOutput


def test_horizon_study_smoke(tmp_path):
    study = fig04_05_horizon.run(StudyOutput(tmp_path, "fig04_05_horizon"), smoke=True)
    names = {p.name for p in study.files}
    assert {"horizon_none.png", "horizon_cost_set.png", "numbers.json", "fig05_horizon_N5_terminal_set.html"} <= names
    runs = study.numbers["runs"]
    assert len(runs) == 2 * 2 * 2
    by = {(r["plant"], r["terminal"], r["horizon"]): r for r in runs}
    # Without terminal ingredients a short horizon is slower than a long one.
    assert by[("nonlinear", "none", 5)]["iae"] > by[("nonlinear", "none", 20)]["iae"]
    assert {c.plant for c in study.claims} == {"nonlinear", "linear"} and all(c.number == 1 for c in study.claims)

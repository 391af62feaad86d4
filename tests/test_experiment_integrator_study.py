"""experiments/integrator_study.py: the study behind the default integrator (smoke size)."""

import json

from drake_quad.simulation.scenario import DEFAULT_SIMULATOR_CONFIG
from drake_quad_experiments import integrator_study as study


def test_the_study_compares_each_candidate_with_the_reference_solution():
    flights = study.standard_flights(smoke=True)
    assert len(flights) == 3
    result = study.study(flights, {"rk5 1e-8": study.CANDIDATES["rk5 1e-8"],
                                   "rk2 fixed 0.1 s": {"integration_scheme": "runge_kutta2",
                                                       "use_error_control": False}})
    rows = {(r["flight"], r["candidate"]): r for r in result["rows"]}
    assert len(rows) == 6
    for r in rows.values():
        assert r["cpu_s"] > 0 and r["steps"] >= r["ticks"] - 1 and r["derivatives"] >= r["steps"]
    # RK5 at 1e-8 stays far inside the tolerance; second-order fixed steps of dt do not.
    assert result["summary"]["rk5 1e-8"]["within_tolerance"]
    assert result["summary"]["rk5 1e-8"]["max_position_error_m"] < 1e-8
    assert not result["summary"]["rk2 fixed 0.1 s"]["within_tolerance"]
    assert result["summary"]["rk2 fixed 0.1 s"]["max_position_error_m"] > study.TOLERANCE


def test_the_default_is_a_candidate_of_the_study():
    chosen = [name for name, fields in study.CANDIDATES.items()
              if {**{"max_step_size": 0.1, "use_error_control": True}, **fields} == DEFAULT_SIMULATOR_CONFIG]
    assert chosen, DEFAULT_SIMULATOR_CONFIG


def test_the_smoke_run_writes_its_table_and_json(tmp_path, capsys):
    out = tmp_path / "study.json"
    assert study.main(["--smoke", "--out", str(out)]) == 0
    saved = json.loads(out.read_text())
    assert set(saved["summary"]) == set(study.SMOKE_CANDIDATES) and saved["tolerance_m"] == 1e-6
    assert "| rk5 1e-8 |" in capsys.readouterr().out

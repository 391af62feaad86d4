"""Running a campaign in-process: outputs, failed flights, resume, worst.yaml, the CLI."""

import concurrent.futures as cf
import csv
import json
import math

import numpy as np
import pytest

from drake_quad.campaign import run as campaign_run
from drake_quad.campaign.executors import SerialExecutor
from drake_quad.campaign.run import FLIGHT_METRICS, JOURNAL_NAME, TIMING_FIELDS, read_journal, run_campaign
from drake_quad.campaign.spec import CampaignSpec
from drake_quad.cli import main
from drake_quad.io.typed_yaml import ConfigError

# Short flights (2 s, N = 5): a tenth of a second each.
TINY = """
base:
  duration: 2.0
  controller: {mpc: {horizon: 5, terminal: cost, beta: 4.0}}
  noise_std: 0.01
count: 6
seed: 11
vary:
  plant_errors.mass_scale: {uniform: [0.8, 1.2]}
  disturbance.wind_force: {normal: {mean: [0.0, 0.0, 0.0], std: [0.3, 0.3, 0.0]}}
  seed: {uniform: [0, 1000]}
  disturbance.model: {grid: [output, input]}
"""


def _spec(tmp_path, text=TINY, name="tiny.yaml") -> CampaignSpec:
    path = tmp_path / name
    path.write_text(text)
    return CampaignSpec.load(path)


def _same(a: dict, b: dict) -> bool:
    """Two records equal bit for bit, except the wall-clock measurements."""
    keys = set(a) | set(b)
    for k in keys - set(TIMING_FIELDS):
        x, y = a.get(k), b.get(k)
        if not (x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))):
            return False
    return True


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """One serial run of TINY, shared by the tests that only read it."""
    folder = tmp_path_factory.mktemp("campaign")
    spec = _spec(folder)
    return run_campaign(spec, folder / "out", workers=1)


def test_outputs_are_written_and_consistent(serial):
    out = serial.out
    names = {p.name for p in out.iterdir()}
    assert {"flights.csv", "campaign.json", "worst.yaml", "histograms.png", "success_rate.png",
            "vs_plant_errors.mass_scale.png", "vs_disturbance.wind_force.png", "vs_seed.png",
            "vs_disturbance.model.png"} <= names
    assert JOURNAL_NAME not in names
    assert sorted(p.name for p in serial.files) == sorted(n for n in names if not n.startswith("."))
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert [int(r["index"]) for r in rows] == list(range(6))
    header = list(rows[0])
    assert header[:7] == ["index", "plant_errors.mass_scale", "disturbance.wind_force[0]",
                          "disturbance.wind_force[1]", "disturbance.wind_force[2]", "seed", "disturbance.model"]
    assert {"final_error", "rmse", "settling_time", "max_tilt", "fallback_count", "solve_time_p99",
            "verdict"} <= set(header)
    for row, record, flight in zip(rows, serial.records, serial.flights):
        assert float(row["plant_errors.mass_scale"]) == flight.scenario.plant_errors.mass_scale  # bit for bit
        assert float(row["disturbance.wind_force[1]"]) == flight.scenario.disturbance.wind_force[1]
        assert int(row["seed"]) == flight.scenario.seed
        assert row["disturbance.model"] == flight.scenario.disturbance.model
        for m in FLIGHT_METRICS:
            assert float(row[m]) == record[m] or math.isnan(record[m])
        assert row["verdict"] in ("ok", "degraded", "failed") and row["error"] == ""
    info = json.loads((out / "campaign.json").read_text())
    assert info["fingerprint"] == serial.spec.fingerprint() and info["spec"]["count"] == 6
    assert info["executor"] == {"engine": "serial", "workers": 1}
    assert info["versions"]["drake"] and info["versions"]["drake_quad"]
    s = info["summary"]
    assert s["flights"] == 6 and s["ok"] + s["degraded"] + s["failed"] == 6
    assert s["success_rate"] == pytest.approx(s["ok"] / 6)
    finals = sorted(r["final_error"] for r in serial.records)
    assert s["metrics"]["final_error"]["max"] == finals[-1] and s["metrics"]["final_error"]["p50"] in finals
    assert set(s["by_field"]) >= {"plant_errors.mass_scale", "disturbance.model", "|disturbance.wind_force|"}
    assert sum(s["by_field"]["disturbance.model"]["flights"]) == 6


def test_a_flight_is_a_pure_function_of_spec_and_index(serial):
    """Flying flight 4 alone gives its record in the campaign."""
    flight = serial.flights[4]
    assert _same(campaign_run.fly_flight(4, flight.scenario), serial.records[4])
    assert flight.scenario == serial.spec.scenario(4)


def test_worst_yaml_flies_the_worst_flight_again(serial, tmp_path):
    worst = serial.summary["worst"]["index"]
    severity = {"ok": 0, "degraded": 1, "failed": 2}
    for r in serial.records:  # the most severe verdict, then the largest final error
        assert (severity[r["verdict"]], r["final_error"]) <= (severity[serial.records[worst]["verdict"]],
                                                              serial.records[worst]["final_error"])
    out = tmp_path / "fly"
    assert main(["fly", "--scenario", str(serial.out / "worst.yaml"), "--out", str(out), "--no-replay",
                 "--no-plots", "--quiet"]) in (0, 3)  # 3: fly's exit code for a failed verdict
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["final_error"] == serial.records[worst]["final_error"]
    assert metrics["rmse"] == serial.records[worst]["rmse"]


def test_a_flight_that_raises_is_recorded_not_fatal(tmp_path, monkeypatch):
    import drake_quad.simulation.closed_loop as closed_loop
    real = closed_loop.simulate

    def sometimes_raises(scenario, **kw):
        if scenario.disturbance.model == "input" and scenario.plant_errors.mass_scale > 1.0:
            raise RuntimeError("integrator exploded (test)")
        return real(scenario, **kw)

    monkeypatch.setattr(closed_loop, "simulate", sometimes_raises)
    spec = _spec(tmp_path)
    run = run_campaign(spec, tmp_path / "out", workers=1, figures=False)
    raised = [r for r, f in zip(run.records, run.flights)
              if f.scenario.disturbance.model == "input" and f.scenario.plant_errors.mass_scale > 1.0]
    assert raised, "the spec's draws should include such a flight"
    for r in raised:
        assert r["verdict"] == "failed" and r["reasons"] == ["raised"]
        assert r["error"].startswith("RuntimeError: integrator exploded (test)") and math.isnan(r["final_error"])
    assert run.summary["raised"] == len(raised) and len(run.records) == 6
    rows = list(csv.DictReader((tmp_path / "out" / "flights.csv").open()))
    assert sum(r["error"].startswith("RuntimeError") for r in rows) == len(raised)
    assert run.summary["worst"]["index"] == min(r["index"] for r in raised)  # a raise counts as infinitely far


def test_a_lost_task_is_recorded_as_failed(tmp_path):
    """A future that raises (a worker that died, a cancelled task) is a failed flight."""

    class Flaky(cf.Executor):
        def submit(self, fn, /, *args, **kwargs):
            future = cf.Future()
            if args[0] == 2:
                future.set_exception(OSError("worker lost (test)"))
            else:
                future.set_result(fn(*args, **kwargs))
            return future

    run = run_campaign(_spec(tmp_path), tmp_path / "out", executor=Flaky(), figures=False)
    assert run.records[2]["verdict"] == "failed" and "OSError: worker lost (test)" in run.records[2]["error"]
    assert all(not r["error"] for i, r in enumerate(run.records) if i != 2)


class _Stop(KeyboardInterrupt):
    pass


def test_an_interrupted_campaign_resumes_without_flying_finished_flights(tmp_path, monkeypatch, serial):
    spec = _spec(tmp_path)
    out = tmp_path / "out"
    (out).mkdir()
    flown = []
    real = campaign_run.fly_flight

    def counting(index, scenario):
        flown.append(index)
        return real(index, scenario)

    monkeypatch.setattr(campaign_run, "fly_flight", counting)

    def interrupt_after_3(done, total, failed):
        if done == 3:
            raise _Stop()

    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, progress=interrupt_after_3, figures=False)
    assert flown == [0, 1, 2] and not any(out.iterdir())  # the output folder is untouched
    staging = [p for p in tmp_path.iterdir() if p.name.startswith(".out.staging-")]
    assert len(staging) == 1 and set(read_journal(staging[0] / JOURNAL_NAME, spec)) == {0, 1, 2}
    # A torn last line (a killed writer) is ignored.
    with (staging[0] / JOURNAL_NAME).open("a") as f:
        f.write('{"index": 3, "final_err')
    flown.clear()
    progress = []
    run = run_campaign(spec, out, workers=1, resume=True, figures=False, progress=lambda *a: progress.append(a))
    assert flown == [3, 4, 5] and run.resumed == 3 and progress[0] == (3, 6, progress[0][2])
    assert all(_same(a, b) for a, b in zip(run.records, serial.records))
    assert (out / "flights.csv").is_file() and not [p for p in tmp_path.iterdir() if "staging" in p.name]
    # Without --resume an interrupted run starts over.
    flown.clear()
    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, progress=interrupt_after_3, figures=False)
    assert (out / "flights.csv").is_file()  # the previous complete campaign is still there
    flown.clear()
    run_campaign(spec, out, workers=1, figures=False)
    assert flown == list(range(6))


def test_resume_refuses_another_spec(tmp_path):
    spec = _spec(tmp_path)
    out = tmp_path / "out"

    def interrupt(done, total, failed):
        if done == 1:
            raise _Stop()

    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, progress=interrupt, figures=False)
    other = _spec(tmp_path, TINY.replace("seed: 11", "seed: 12"), name="other.yaml")
    with pytest.raises(ConfigError, match="resume: the interrupted campaign was for another spec"):
        run_campaign(other, out, workers=1, resume=True)
    # --resume with nothing to resume simply flies everything.
    run = run_campaign(spec, tmp_path / "fresh", workers=1, resume=True, figures=False)
    assert run.resumed == 0 and len(run.records) == 6


def test_invalid_flights_fail_before_any_flight_or_folder(tmp_path, monkeypatch):
    spec = _spec(tmp_path, TINY.replace("{uniform: [0.8, 1.2]}", "{normal: {mean: 0.2, std: 0.5}}"))
    monkeypatch.setattr(campaign_run, "fly_flight", lambda *a: pytest.fail("a flight was flown"))
    with pytest.raises(ConfigError, match=r"tiny.yaml: flight \d+: plant_errors.mass_scale: must be > 0"):
        run_campaign(spec, tmp_path / "out", executor=SerialExecutor())
    assert not (tmp_path / "out").exists()


def test_cli_campaign(tmp_path, capsys):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(TINY.replace("count: 6", "count: 2"))
    out = tmp_path / "out"
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "drake-quad campaign: 2 flights (2 flown in" in text and "in this process" in text
    assert "worst: flight" in text
    assert (out / "flights.csv").is_file() and not list(out.glob("*.png"))
    for argv, message in (
        (["--spec", str(tmp_path / "nope.yaml"), "--out", str(out)], "--spec " + str(tmp_path / "nope.yaml")),
        (["--out", str(out)], "the following arguments are required: --spec"),
        (["--spec", str(spec), "--out", str(out), "--workers", "0"], "--workers: must be an integer >= 1"),
        (["--spec", str(spec), "--out", str(out), "--workers", "2", "--scheduler", "tcp://h:1"],
         "argument --scheduler: not allowed with argument --workers"),
        (["--spec", str(spec), "--out", ""], "--out '': empty folder name"),
    ):
        assert main(["campaign", *argv]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err, err


def test_the_failure_boundary_finds_where_most_flights_go_bad():
    from drake_quad.campaign.report import boundary

    rng = np.random.default_rng(0)
    x = rng.uniform(0.5, 2.0, 400)
    # Every flight below 0.8 fails; elsewhere 10 % fail at random (other causes).
    verdicts = np.where((x < 0.8) | (rng.uniform(size=400) < 0.1), "failed", "ok")
    b = boundary(x, verdicts, 1.0)
    w = b["window"]
    assert w == 50 and b["above"] is None and not b["from_nominal"]
    # The innermost mostly-failed run of 50 sorted flights is centred within half a run of 0.8.
    spacing = 1.5 / 400
    assert 0.8 - 0.5 * w * spacing - 0.05 <= b["below"] <= 0.8 + 0.05
    assert b["share_at_nominal"] < 0.5 and b["sampled"] == [x.min(), x.max()]
    # A bad stretch in the middle, not reaching the end, is not a boundary.
    mid = np.where(np.abs(x - 1.5) < 0.1, "failed", "ok")
    assert boundary(x, mid, 1.0)["above"] is None
    # Bad everywhere: flagged as bad from the nominal value on.
    everywhere = boundary(x, np.full(400, "degraded"), 1.0, ("failed", "degraded"))
    assert everywhere["from_nominal"] and everywhere["below"] is not None and everywhere["above"] is not None
    # All fine: no boundary.
    fine = boundary(x, np.full(400, "ok"), 1.0)
    assert fine["below"] is None and fine["above"] is None and fine["bad_flights"] == 0

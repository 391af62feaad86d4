"""Running a campaign with one worker: outputs, flights that fail in every way, resume, worst.yaml, the CLI."""

import concurrent.futures as cf
import csv
import errno
import json
import math
import signal
import subprocess
import sys
import time

import campaign_faults
import numpy as np
import pytest

from drake_quad.campaign import isolation
from drake_quad.campaign import run as campaign_run
from drake_quad.campaign.executors import DaskExecutor, SerialExecutor
from drake_quad.campaign.run import (
    FLIGHT_METRICS,
    JOURNAL_NAME,
    TIMING_FIELDS,
    NoWorkersLeft,
    fly_flight,
    read_journal,
    run_campaign,
)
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
    assert JOURNAL_NAME in names  # the record of what was flown stays with the outputs
    assert sorted(p.name for p in serial.files) == sorted(n for n in names if not n.startswith("."))
    assert set(read_journal(out / JOURNAL_NAME, serial.spec)) == set(range(6))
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
    assert sorted(info["files"]) == sorted(n for n in names if not n.startswith("."))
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


def test_every_way_a_flight_can_fail_is_a_row_and_the_campaign_goes_on(tmp_path, serial):
    """Issue 20: a flight that raises anything (SystemExit from a Drake assertion, a
    BaseException, KeyboardInterrupt), whose process is killed by a signal, exits, runs out
    of memory or hangs past the time limit: each is a failed row with its reason, and the
    other flights are the same, bit for bit, as in a campaign where nothing went wrong."""
    spec = _spec(tmp_path, TINY.replace("count: 6", "count: 10"))
    run = run_campaign(spec, tmp_path / "out", workers=1, figures=False, time_limit=20.0,
                       fly=campaign_faults.every_fault)
    assert [r["index"] for r in run.records] == list(range(10))
    for index, (reason, error) in campaign_faults.EXPECTED.items():
        record = run.records[index]
        assert record["verdict"] == "failed" and record["reasons"] == [reason], (index, record)
        assert record["error"].startswith(error), (index, record["error"])
        assert math.isnan(record["final_error"]) and record["reason_texts"][0].endswith(record["error"])
    assert run.records[7]["wall_time"] >= 20.0  # stopped at the time limit, not before
    for index in (0, 9):  # untouched flights, after every kind of fault
        assert _same(run.records[index], fly_flight(index, spec.scenario(index)))
    rows = list(csv.DictReader((tmp_path / "out" / "flights.csv").open()))
    assert [r["verdict"] for r in rows].count("failed") == 8 and rows[5]["reasons"] == "killed"
    assert run.summary["raised"] == 8 and run.summary["worst"]["index"] == 1  # did not end: infinitely far
    assert {r["reasons"][0] for r in run.records if r["verdict"] == "failed"} == {"raised", "killed", "time_limit"}


def test_a_flight_function_that_cannot_reach_a_flight_process_is_refused_before_any_flight(tmp_path):
    with pytest.raises(ConfigError, match="^fly: must be a module-level function"):
        campaign_run.fly_campaign(_spec(tmp_path), SerialExecutor(), fly=lambda index, scenario: {})
    with pytest.raises(ValueError, match="^fn: cannot be sent to a flight process"):
        isolation.call_isolated(lambda: 1, (), time_limit=1.0)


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
    isolation.shutdown_flight_processes()
    assert run.records[2]["verdict"] == "failed" and run.records[2]["reasons"] == ["lost"]
    assert "OSError: worker lost (test)" in run.records[2]["error"]
    assert all(not r["error"] for i, r in enumerate(run.records) if i != 2)


class _Never(cf.Executor):
    """An executor that loses some flights: their futures never complete."""

    def __init__(self, lost=(1,)):
        self.lost = set(lost)

    def submit(self, fn, /, *args, **kwargs):
        future = cf.Future()
        if args[0] not in self.lost:
            future.set_result(fn(*args, **kwargs))
        return future


def test_a_lost_flight_does_not_hang_the_campaign(tmp_path, monkeypatch):
    """No flight finishing for twice the time limit plus the start-up allowance: the flights
    the executor holds are recorded as lost, and the campaign ends."""
    assert campaign_run._stall_seconds(600.0) == 1200.0 + isolation.STARTUP_SECONDS
    monkeypatch.setattr(campaign_run, "_stall_seconds", lambda time_limit: 8.0)  # not 23 minutes, for the test
    monkeypatch.setattr(campaign_run, "_POLL_SECONDS", 0.1)
    monkeypatch.setattr(campaign_run, "_window", lambda executor: 8)
    start = time.monotonic()
    run = run_campaign(_spec(tmp_path), tmp_path / "out", executor=_Never({1, 4}), figures=False)
    isolation.shutdown_flight_processes()
    assert time.monotonic() - start < 90.0
    for index in (1, 4):
        record = run.records[index]
        assert record["reasons"] == ["lost"] and record["error"].startswith("no result came back within 8 s")
    assert sum(r["verdict"] == "failed" for r in run.records) == 2


def test_a_cluster_without_workers_stops_the_campaign_keeping_the_finished_flights(tmp_path, monkeypatch):
    class Empty(DaskExecutor):
        def __init__(self):
            self.cluster, self.address = None, "tcp://nowhere:8786"

        def submit(self, fn, /, *args, **kwargs):
            future = cf.Future()
            if args[0] < 2:
                future.set_result(fn(*args, **kwargs))
            return future

        @property
        def num_workers(self):
            return 0

    monkeypatch.setattr(campaign_run, "_stall_seconds", lambda time_limit: 3.0)
    monkeypatch.setattr(campaign_run, "_POLL_SECONDS", 0.1)
    monkeypatch.setattr(campaign_run, "describe_executor", lambda e: {"engine": "dask"})
    spec = _spec(tmp_path)
    with pytest.raises(NoWorkersLeft, match="no worker is left to fly the campaign"):
        run_campaign(spec, tmp_path / "out", executor=Empty(), figures=False)
    isolation.shutdown_flight_processes()
    staging = [p for p in tmp_path.iterdir() if p.name.startswith(".out.staging-")]
    assert len(staging) == 1 and set(read_journal(staging[0] / JOURNAL_NAME, spec)) == {0, 1}


class _Stop(KeyboardInterrupt):
    pass


def _flown_file(tmp_path, monkeypatch):
    path = tmp_path / "flown.txt"
    monkeypatch.setenv("DRAKE_QUAD_TEST_FLOWN", str(path))
    return path


def test_an_interrupted_campaign_resumes_without_flying_finished_flights(tmp_path, monkeypatch, serial):
    spec = _spec(tmp_path)
    out = tmp_path / "out"
    (out).mkdir()
    flown = _flown_file(tmp_path, monkeypatch)

    def interrupt_after_3(done, total, failed):
        if done == 3:
            raise _Stop()

    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, progress=interrupt_after_3, figures=False, fly=campaign_faults.counted)
    assert campaign_faults.flown(flown) == [0, 1, 2] and not any(out.iterdir())  # the output folder is untouched
    staging = [p for p in tmp_path.iterdir() if p.name.startswith(".out.staging-")]
    assert len(staging) == 1 and set(read_journal(staging[0] / JOURNAL_NAME, spec)) == {0, 1, 2}
    # A torn last line (a killed writer) is ignored, and cut off before the next append.
    with (staging[0] / JOURNAL_NAME).open("a") as f:
        f.write('{"index": 3, "final_err')
    flown.unlink()
    progress = []
    run = run_campaign(spec, out, workers=1, resume=True, figures=False, progress=lambda *a: progress.append(a),
                       fly=campaign_faults.counted)
    assert campaign_faults.flown(flown) == [3, 4, 5] and run.resumed == 3 and progress[0] == (3, 6, progress[0][2])
    assert all(_same(a, b) for a, b in zip(run.records, serial.records))
    assert (out / "flights.csv").is_file() and not [p for p in tmp_path.iterdir() if "staging" in p.name]
    lines = (out / JOURNAL_NAME).read_text().splitlines()
    assert len(lines) == 7 and all(json.loads(line) for line in lines)  # the torn line is gone
    # Without --resume an interrupted run starts over.
    flown.unlink()
    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, progress=interrupt_after_3, figures=False, fly=campaign_faults.counted)
    assert (out / "flights.csv").is_file()  # the previous complete campaign is still there
    flown.unlink()
    run_campaign(spec, out, workers=1, figures=False, fly=campaign_faults.counted)
    assert campaign_faults.flown(flown) == list(range(6))


def test_resume_of_a_finished_campaign_flies_nothing_and_leaves_it(tmp_path, monkeypatch, serial, capsys):
    """Issue 20: --resume on a finished folder of the same spec re-flew everything."""
    flown = _flown_file(tmp_path, monkeypatch)
    before = {p.name: p.stat().st_mtime_ns for p in serial.out.iterdir()}
    run = run_campaign(serial.spec, serial.out, workers=1, resume=True, fly=campaign_faults.counted)
    assert campaign_faults.flown(flown) == [] and run.resumed == 6 and run.executor == {"engine": "none"}
    assert all(_same(a, b) for a, b in zip(run.records, serial.records))
    assert run.summary["worst"]["index"] == serial.summary["worst"]["index"]
    assert {p.name: p.stat().st_mtime_ns for p in serial.out.iterdir()} == before  # not rewritten
    assert main(["campaign", "--spec", serial.spec.source, "--out", str(serial.out), "--resume",
                 "--workers", "1"]) == 0
    text = capsys.readouterr().out
    assert f"{serial.out} already holds this spec's complete campaign (6 flights); nothing was flown" in text
    assert campaign_faults.flown(flown) == []


def test_resume_refuses_another_spec_interrupted_or_finished_journal_or_not(tmp_path, serial, capsys):
    """Issue 20: --resume on a finished folder of another spec silently replaced its results."""
    spec = _spec(tmp_path)
    out = tmp_path / "out"

    def interrupt(done, total, failed):
        if done == 1:
            raise _Stop()

    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, progress=interrupt, figures=False)
    other = _spec(tmp_path, TINY.replace("seed: 11", "seed: 12"), name="other.yaml")
    with pytest.raises(ConfigError, match="resume: the journal .* is of another spec"):
        run_campaign(other, out, workers=1, resume=True)
    # A finished folder of another spec, with its journal and without.
    with pytest.raises(ConfigError, match=f"resume: the journal of the campaign in '{serial.out}' is of another spec"):
        run_campaign(other, serial.out, workers=1, resume=True)
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("flights.csv", "campaign.json", ".drake-quad-output"):
        (bare / name).write_bytes((serial.out / name).read_bytes())
    with pytest.raises(ConfigError, match=f"resume: '{bare}' holds a campaign without its journal"):
        run_campaign(serial.spec, bare, workers=1, resume=True)
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    for entry in serial.out.iterdir():
        (damaged / entry.name).write_bytes(entry.read_bytes())
    (damaged / JOURNAL_NAME).write_text("not json\n")
    with pytest.raises(ConfigError, match=f"resume: the journal of the campaign in '{damaged}' is not a campaign "
                                          "journal this version reads"):
        run_campaign(serial.spec, damaged, workers=1, resume=True)
    before = (serial.out / "flights.csv").read_bytes()
    assert main(["campaign", "--spec", str(tmp_path / "other.yaml"), "--out", str(serial.out), "--resume",
                 "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"the journal of the campaign in '{serial.out}' is of another spec" in err and "\n" not in err
    assert (serial.out / "flights.csv").read_bytes() == before
    # --resume with nothing to resume simply flies everything.
    run = run_campaign(spec, tmp_path / "fresh", workers=1, resume=True, figures=False)
    assert run.resumed == 0 and len(run.records) == 6


def _cli(*args, cwd=None):
    return subprocess.Popen([sys.executable, "-m", "drake_quad.cli", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, timeout=180.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_a_kill_at_any_moment_keeps_the_resume_record(tmp_path, serial):
    """SIGKILL the campaign while it flies, then while it writes its outputs (flights.csv is in
    the staging folder, the figures are being drawn): each time --resume carries on from the
    journal, flies only what is missing (nothing the second time), and the numbers are the
    uninterrupted run's."""
    spec_file = tmp_path / "tiny.yaml"
    spec_file.write_text(TINY)
    out = tmp_path / "out"
    common = ["campaign", "--spec", spec_file, "--out", out, "--workers", "1", "--quiet"]

    def staged(name):
        return [p for p in tmp_path.glob(".out.staging-*") if (p / name).exists()]

    def journal_lines():
        found = staged(JOURNAL_NAME)
        return len(found[0].joinpath(JOURNAL_NAME).read_text().splitlines()) - 1 if found else 0

    p = _cli(*common)
    assert _wait_for(lambda: journal_lines() >= 2), p.communicate()
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    done_before = journal_lines()
    assert 2 <= done_before < 6 and not out.exists()
    p = _cli(*common, "--resume")
    assert _wait_for(lambda: staged("flights.csv")), p.communicate()
    p.send_signal(signal.SIGKILL)  # while the figures are drawn
    p.wait(timeout=30)
    assert journal_lines() == 6 and not (out / "flights.csv").exists()
    p = _cli(*common, "--resume")
    assert p.wait(timeout=300) == 0, p.communicate()
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert [float(r["final_error"]) for r in rows] == [r["final_error"] for r in serial.records]
    assert (out / "histograms.png").is_file() and not list(tmp_path.glob(".out.staging-*"))
    assert len(read_journal(out / JOURNAL_NAME, _spec(tmp_path))) == 6


def test_ctrl_c_is_one_line_exit_130_and_resume_carries_on(tmp_path):
    spec_file = tmp_path / "tiny.yaml"
    spec_file.write_text(TINY)
    out = tmp_path / "out"
    common = ["campaign", "--spec", spec_file, "--out", out, "--workers", "1", "--quiet"]
    p = _cli(*common)
    assert _wait_for(lambda: any(len((st / JOURNAL_NAME).read_text().splitlines()) >= 2
                                 for st in tmp_path.glob(".out.staging-*") if (st / JOURNAL_NAME).exists()))
    p.send_signal(signal.SIGINT)
    assert p.wait(timeout=60) == 130
    err = p.stderr.read().strip()
    assert err == ("drake-quad campaign: interrupted; the finished flights are kept: run the same command with "
                   "--resume to carry on"), err
    p = _cli(*common[:-1], "--resume", "--no-figures")
    assert p.wait(timeout=300) == 0, p.communicate()
    assert "from the journal" in p.stdout.read()


def test_a_full_disk_names_the_folder_and_says_resume(tmp_path, monkeypatch, capsys):
    """Issue 20: a campaign on a full disk said only 'No space left on device'."""
    spec = tmp_path / "tiny.yaml"
    spec.write_text(TINY.replace("count: 6", "count: 2"))
    out = tmp_path / "out"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(out / "histograms.png"))

    monkeypatch.setattr(campaign_run, "write_outputs", full)
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == (f"drake-quad campaign: error: writing the campaign into '{out}' failed: No space left on device; "
                   "the flights finished so far are kept beside it: free the space and run again with --resume")
    monkeypatch.undo()
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--workers", "1", "--resume"]) == 0
    assert "(0 flown in" in capsys.readouterr().out and (out / "flights.csv").is_file()


def test_invalid_flights_fail_before_any_flight_or_folder(tmp_path, monkeypatch):
    spec = _spec(tmp_path, TINY.replace("{uniform: [0.8, 1.2]}", "{normal: {mean: 0.2, std: 0.5}}"))
    monkeypatch.setattr(isolation, "call_isolated", lambda *a, **k: pytest.fail("a flight was flown"))
    with pytest.raises(ConfigError, match=r"tiny.yaml: flight \d+: plant_errors.mass_scale: must be > 0"):
        run_campaign(spec, tmp_path / "out", executor=SerialExecutor())
    assert not (tmp_path / "out").exists()


def test_cli_campaign(tmp_path, capsys):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(TINY.replace("count: 6", "count: 2"))
    out = tmp_path / "out"
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "drake-quad campaign: 2 flights (2 flown in" in text and "in one flight process, without Dask" in text
    assert "worst: flight" in text
    assert (out / "flights.csv").is_file() and not list(out.glob("*.png"))
    for argv, message in (
        (["--spec", str(tmp_path / "nope.yaml"), "--out", str(out)], "--spec " + str(tmp_path / "nope.yaml")),
        (["--out", str(out)], "the following arguments are required: --spec"),
        (["--spec", str(spec), "--out", str(out), "--workers", "0"], "--workers: must be an integer >= 1"),
        (["--spec", str(spec), "--out", str(out), "--workers", "2", "--scheduler", "tcp://h:1"],
         "argument --scheduler: not allowed with argument --workers"),
        (["--spec", str(spec), "--out", ""], "--out '': empty folder name"),
        (["--spec", str(spec), "--out", str(out), "--time-limit", "0"], "--time-limit: must be a finite number"),
        (["--spec", str(spec), "--out", str(out), "--time-limit", "nan"], "--time-limit: must be a finite number"),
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

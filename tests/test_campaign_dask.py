"""Campaigns and studies on a real 2-worker Dask LocalCluster: the same numbers as in-process, and
every fault of a flight isolated (issue 20).

One cluster for the module (starting one costs a few seconds)."""

import csv
import json
import math
import time

import pytest

pytest.importorskip("distributed")

import campaign_faults  # noqa: E402

from drake_quad.campaign.executors import DaskExecutor, describe_executor, make_executor  # noqa: E402
from drake_quad.campaign.run import TIMING_FIELDS, fly_flight, run_campaign  # noqa: E402
from drake_quad.campaign.spec import CampaignSpec  # noqa: E402
from drake_quad.cli import main  # noqa: E402

SPEC = """
base:
  duration: 2.0
  controller: {mpc: {horizon: 5, terminal: cost, beta: 4.0}}
  noise_std: 0.01
count: 8
seed: 5
vary:
  plant_errors.mass_scale: {uniform: [0.8, 1.2]}
  plant_errors.inertia_scale: {uniform: [0.7, 1.5]}
  disturbance.wind_force: {normal: {mean: [0.0, 0.0, 0.0], std: [0.3, 0.3, 0.0]}}
  initial_position: {uniform: [[-0.5, -0.5, 0.0], [0.5, 0.5, 0.5]]}
  seed: {uniform: [0, 1000000]}
  disturbance.model: {grid: [output, input]}
"""


@pytest.fixture(scope="module")
def cluster():
    executor = make_executor(2, local="dask")
    assert isinstance(executor, DaskExecutor)
    yield executor
    executor.shutdown()


def _rows(path):
    rows = list(csv.DictReader(path.open()))
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


def _same(a, b):
    for k in set(a) | set(b):
        if k in TIMING_FIELDS:
            continue
        x, y = a[k], b[k]
        if not (x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))):
            return False
    return True


def test_the_cluster_has_two_worker_processes(cluster):
    info = describe_executor(cluster)
    assert info["engine"] == "dask" and info["workers"] == 2 and info["local_cluster"] is True
    memory = cluster.worker_memory()
    assert len(memory) == 2 and all(rss > 10e6 for rss in memory.values())


def test_a_campaign_gives_the_same_numbers_serially_on_the_cluster_and_via_its_address(cluster, tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC)
    spec = CampaignSpec.load(path)
    from distributed import get_task_stream

    serial = run_campaign(spec, tmp_path / "serial", workers=1, figures=False)
    with get_task_stream(client=cluster.client) as stream:
        local = run_campaign(spec, tmp_path / "local", executor=cluster, figures=False)
    # The cluster's two workers flew them, not this process.
    flown = [t for t in stream.data if t["key"].startswith("fly_isolated")]
    assert len(flown) == 8 and len({t["worker"] for t in flown}) == 2
    remote = run_campaign(spec, tmp_path / "remote", scheduler=cluster.address, figures=False)
    assert remote.executor["engine"] == "dask" and remote.executor["scheduler"] == cluster.address
    assert not remote.executor["local_cluster"]  # connected by address, as to a remote cluster
    for other in (local, remote):
        assert all(_same(a, b) for a, b in zip(serial.records, other.records))
        assert _rows(tmp_path / "serial" / "flights.csv") == _rows(other.out / "flights.csv")
    assert len({r["final_error"] for r in serial.records}) == 8
    # The executor given in is not shut down by the campaign.
    assert cluster.submit(pow, 3, 3).result() == 27


def test_cli_campaign_on_the_scheduler(cluster, tmp_path, capsys):
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC.replace("count: 8", "count: 2"))
    out = tmp_path / "out"
    assert main(["campaign", "--spec", str(path), "--out", str(out), "--scheduler", cluster.address,
                 "--no-figures"]) == 0
    assert f"on Dask (2 workers at {cluster.address})" in capsys.readouterr().out
    assert len(_rows(out / "flights.csv")) == 2


def test_reproduce_on_the_scheduler_gives_todays_numbers(cluster, tmp_path):
    """A study (robustness, smoke) in-process and on the cluster: identical numbers.json."""
    common = ["reproduce", "--smoke", "--only", "robustness"]
    assert main(common + ["--workers", "1", "--out", str(tmp_path / "a"), "--replays", str(tmp_path / "ra")]) == 0
    assert main(common + ["--scheduler", cluster.address, "--out", str(tmp_path / "b"),
                          "--replays", str(tmp_path / "rb")]) == 0
    a = json.loads((tmp_path / "a" / "robustness" / "numbers.json").read_text())
    b = json.loads((tmp_path / "b" / "robustness" / "numbers.json").read_text())
    assert a == b and len(a["runs"]) == 8


def test_the_benchmark_runs_on_the_cluster_and_writes_its_json(cluster, tmp_path):
    from drake_quad_experiments import bench_campaign

    out = tmp_path / "bench" / "bench_campaign.json"
    assert bench_campaign.main(["--count", "4", "--scheduler", cluster.address, "--validate", "100",
                                "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["settings"]["count"] == 4 and report["settings"]["workers"] == 2
    res = report["results"]
    assert res["identical_numbers"] is True
    rep = report["repetitions"][0]
    assert rep["efficiency"] == pytest.approx(rep["cluster"]["flights_per_second"]
                                              / (2 * rep["serial"]["flights_per_second"]))
    assert res["efficiency"] == rep["efficiency"] and res["speedup"] == pytest.approx(2 * rep["efficiency"])
    assert set(rep["cluster"]["memory"]) == set(cluster.worker_memory())  # one entry per worker
    assert all(m["start_mb"] > 10 for m in rep["cluster"]["memory"].values())
    est = report["estimate_10k"]
    assert est["one_worker_hours"] == pytest.approx(10_000 / res["serial_flights_per_second"] / 3600)
    assert report["targets"]["efficiency"]["target"] == ">= 0.85"


def _workers_back(cluster, n=2, timeout=120.0) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end and cluster.num_workers < n:
        time.sleep(0.5)
    return cluster.num_workers


def test_every_fault_of_a_flight_is_a_row_on_the_cluster_and_its_workers_live_on(cluster, tmp_path):
    """Issue 20: each SystemExit (a Drake assertion) killed a worker and recorded KilledWorker, and
    the campaign then stopped progressing. On a real 2-worker LocalCluster: exceptions of every
    kind, a flight process killed by SIGKILL or exiting, one out of memory and one past the time
    limit are failed rows with their reasons; the other flights' numbers are the serial run's;
    no worker died."""
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC.replace("count: 8", "count: 10"))
    spec = CampaignSpec.load(path)
    pids = set(cluster.client.run(lambda: __import__("os").getpid()).values())
    run = run_campaign(spec, tmp_path / "out", executor=cluster, figures=False, time_limit=20.0,
                       fly=campaign_faults.every_fault)
    for index, (reason, error) in campaign_faults.EXPECTED.items():
        record = run.records[index]
        assert record["verdict"] == "failed" and record["reasons"] == [reason], (index, record)
        assert record["error"].startswith(error), (index, record["error"])
    for index in (0, 9):
        assert _same(run.records[index], fly_flight(index, spec.scenario(index)))
    assert set(cluster.client.run(lambda: __import__("os").getpid()).values()) == pids  # the same two workers


def test_a_worker_killed_under_a_flight_is_replaced_and_the_campaign_goes_on(cluster, tmp_path):
    """A flight that kills the Dask worker running it (as the out-of-memory killer would): the
    nanny starts a new worker, the flight is retried once on another worker (which it kills
    too), then recorded as lost (KilledWorker); every other flight flies, and the cluster has
    its two workers again."""
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC)
    spec = CampaignSpec.load(path)
    start = time.monotonic()
    run = run_campaign(spec, tmp_path / "out", executor=cluster, figures=False, fly=campaign_faults.kills_its_worker)
    assert time.monotonic() - start < 300
    record = run.records[2]
    assert record["verdict"] == "failed" and record["reasons"] == ["lost"], record
    assert record["error"].startswith("KilledWorker"), record["error"]
    assert all(not r["error"] for r in run.records if r["index"] != 2)  # flown to their own verdicts
    assert len(run.records) == 8 and _workers_back(cluster) == 2
    assert cluster.submit(pow, 2, 5).result() == 32

"""Benchmark of a campaign (issue 13): flights per second serially and on a 2-worker Dask
LocalCluster, the scaling efficiency, the memory of each worker over the campaign, and
what a 10,000-flight campaign costs.

The flights are the first ``--count`` (default 200) of experiments/campaigns/robustness.yaml
(the report's campaign: random mass, inertia, wind, start and noise seed, both
disturbance models, 10 s flights; tumbling flights are stopped early by the watchdog,
so flight times vary). Each repetition flies them once in this process
(SerialExecutor: one flight process) and once on the cluster, alternating which goes
first; every flight runs in a flight process of its worker (drake_quad.campaign.isolation),
as a campaign runs it. Before the clock starts every worker has flown one warm-up flight
(the flight process started, imports, first builds), and the cluster's start-up is timed
on its own. Wall time covers the whole
``fly_campaign`` (submission, the flights, collecting the records), not the outputs.

Scaling efficiency = (flights/s on W workers) / (W × flights/s serially), per repetition
(its two runs are back to back), and the median over the repetitions; target ≥ 0.85.
Memory: the resident set (RSS) of each worker with its flight process after the warm-up, at each quarter of the
campaign and at the end (and this process's for the serial run): it should stay flat.
The 10,000-flight estimate: 10,000 × the measured serial seconds per flight (one
worker), and divided by W × efficiency for W workers, plus building and validating the
10,000 Scenarios (timed; ``--validate N`` builds N and scales).

The per-flight numbers are checked to be identical between the two runs (except the
wall-clock measurements).

Run:  python -m drake_quad_experiments.bench_campaign [--count 200] [--workers 2] [--repeats 1]
                                           [--scheduler ADDRESS] [--validate 10000] [--smoke] [--out FILE]
The machine is shared: the JSON records the load average before and after.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time

import numpy as np

from drake_quad_experiments.common import benchmark_parser, run_benchmark_into

DEFAULT_COUNT = 200
DEFAULT_WORKERS = 2
DEFAULT_OUT = os.path.join("bench_results", "bench_campaign.json")
EFFICIENCY_TARGET = 0.85
ESTIMATE_FLIGHTS = 10_000
QUARTERS = (0.25, 0.5, 0.75)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _rss_self() -> int:
    from drake_quad.campaign.executors import process_memory

    return process_memory()


def _load() -> list[float]:
    try:
        return [float(x) for x in open("/proc/loadavg").read().split()[:3]]
    except OSError:
        return []


def _spec(count: int):
    from drake_quad.campaign.spec import CampaignSpec
    from drake_quad_experiments.robustness_campaign import SPEC

    spec = CampaignSpec.load(SPEC)
    return dataclasses.replace(spec, count=count)


def _warm_up(spec, executor, workers: int) -> None:
    """One flight per worker (its flight process started, imports, first builds) before the clock starts."""
    from drake_quad.campaign.run import fly_isolated
    from drake_quad.io import work_limits

    limit = work_limits.MAX_FLIGHT_SECONDS.value()
    futures = [executor.submit(fly_isolated, 0, spec.scenario(0), limit) for _ in range(workers)]
    for f in futures:
        f.result()


def _fly(spec, executor, memory) -> tuple[float, list[dict], list[dict]]:
    """Fly the campaign; memory() is sampled after the warm-up, at each quarter, at the end."""
    from drake_quad.campaign.run import fly_campaign

    samples = [{"done": 0, "rss": memory()}]
    marks = {math.ceil(q * spec.count) for q in QUARTERS}

    def progress(done, total, failed):
        if done in marks:
            marks.discard(done)
            samples.append({"done": done, "rss": memory()})

    start = time.perf_counter()
    run = fly_campaign(spec, executor, progress=progress)
    seconds = time.perf_counter() - start
    samples.append({"done": spec.count, "rss": memory()})
    return seconds, run.records, samples


def _same(a: list[dict], b: list[dict]) -> bool:
    from drake_quad.campaign.run import TIMING_FIELDS

    for x, y in zip(a, b):
        for k in set(x) | set(y):
            if k in TIMING_FIELDS:
                continue
            u, v = x.get(k), y.get(k)
            if not (u == v or (isinstance(u, float) and isinstance(v, float) and math.isnan(u) and math.isnan(v))):
                return False
    return len(a) == len(b)


def _memory_summary(samples: list[dict]) -> dict:
    """Per process: RSS after warm-up and at the end (MB), growth (MB) and its largest sample."""
    keys = sorted(samples[0]["rss"]) if isinstance(samples[0]["rss"], dict) else ["this process"]
    out = {}
    for k in keys:
        series = [s["rss"][k] if isinstance(s["rss"], dict) else s["rss"] for s in samples
                  if not isinstance(s["rss"], dict) or k in s["rss"]]
        out[k] = {"start_mb": series[0] / 1e6, "end_mb": series[-1] / 1e6, "max_mb": max(series) / 1e6,
                  "growth_mb": (series[-1] - series[0]) / 1e6, "samples_mb": [x / 1e6 for x in series]}
    return out


def run_benchmark(*, count: int, workers: int, repeats: int, scheduler: str | None = None,
                  validate: int = ESTIMATE_FLIGHTS) -> dict:
    from drake_quad.campaign.executors import SerialExecutor, describe_executor, make_executor
    from drake_quad.evaluation.machine import machine_info

    spec = _spec(count)
    load_before = _load()
    t0 = time.perf_counter()
    dataclasses.replace(spec, count=validate).flights()
    validate_10k = (time.perf_counter() - t0) * ESTIMATE_FLIGHTS / validate  # linear in the count

    t0 = time.perf_counter()
    cluster = make_executor(workers, local="dask") if scheduler is None else make_executor(scheduler=scheduler)
    startup = time.perf_counter() - t0
    serial = SerialExecutor()
    try:
        n_workers = cluster.num_workers
        t0 = time.perf_counter()
        _warm_up(spec, cluster, n_workers)
        warm_cluster = time.perf_counter() - t0
        _warm_up(spec, serial, 1)
        reps = []
        for r in range(repeats):
            order = ("serial", "cluster") if r % 2 == 0 else ("cluster", "serial")
            rep = {"order": list(order)}
            for name in order:
                _log(f"[bench_campaign] repetition {r + 1}/{repeats}: {name}, {count} flights")
                executor, memory = ((serial, lambda: {"this process": _rss_self()}) if name == "serial"
                                    else (cluster, cluster.worker_memory))
                seconds, records, samples = _fly(spec, executor, memory)
                rep[name] = {"seconds": seconds, "flights_per_second": count / seconds,
                             "memory": _memory_summary(samples), "records": records}
            rep["identical"] = _same(rep["serial"]["records"], rep["cluster"]["records"])
            rep["efficiency"] = rep["cluster"]["flights_per_second"] / (n_workers * rep["serial"]["flights_per_second"])
            reps.append(rep)
        cluster_info = describe_executor(cluster)
    finally:
        cluster.shutdown()
    load_after = _load()

    fps_serial = float(np.median([r["serial"]["flights_per_second"] for r in reps]))
    fps_cluster = float(np.median([r["cluster"]["flights_per_second"] for r in reps]))
    # Each repetition's serial and cluster runs are back to back: their ratio is the
    # estimate least disturbed by a load that changes over minutes (a shared machine).
    efficiencies = [r["efficiency"] for r in reps]
    efficiency = float(np.median(efficiencies))
    records = reps[0]["serial"]["records"]
    walls = np.array([r["wall_time"] for r in records])
    verdicts = [r["verdict"] for r in records]
    per_flight = 1.0 / fps_serial
    growth = max(m["growth_mb"] for m in reps[-1]["cluster"]["memory"].values())
    first_to_last = {k: (reps[-1]["cluster"]["memory"][k]["end_mb"] - reps[0]["cluster"]["memory"][k]["start_mb"])
                     for k in reps[0]["cluster"]["memory"] if k in reps[-1]["cluster"]["memory"]}
    report = {
        "benchmark": "bench_campaign",
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": machine_info(),
        "load_average": {"before": load_before, "after": load_after},
        "settings": {"count": count, "workers": n_workers, "repeats": repeats, "spec": "experiments/campaigns/"
                     "robustness.yaml (first count flights)", "fingerprint": spec.fingerprint(),
                     "cluster": cluster_info, "scheduler_given": scheduler is not None},
        "startup": {"cluster_seconds": startup, "warm_up_seconds": warm_cluster},
        "flights": {"verdicts": {v: verdicts.count(v) for v in ("ok", "degraded", "failed")},
                    "wall_time_s": {"median": float(np.median(walls)), "p95": float(np.percentile(walls, 95)),
                                    "max": float(walls.max()), "mean": float(walls.mean())}},
        "repetitions": [{k: ({kk: vv for kk, vv in v.items() if kk != "records"} if isinstance(v, dict) else v)
                         for k, v in rep.items()} for rep in reps],
        "results": {"serial_flights_per_second": fps_serial, "cluster_flights_per_second": fps_cluster,
                    "speedup": efficiency * n_workers, "efficiency": efficiency,
                    "efficiency_per_repetition": efficiencies,
                    "identical_numbers": all(r["identical"] for r in reps),
                    "max_worker_rss_growth_mb": growth, "worker_rss_first_to_last_mb": first_to_last},
        "estimate_10k": {"flights": ESTIMATE_FLIGHTS, "seconds_per_flight_one_worker": per_flight,
                         "one_worker_hours": ESTIMATE_FLIGHTS * per_flight / 3600,
                         f"{n_workers}_workers_hours": ESTIMATE_FLIGHTS * per_flight / (n_workers * efficiency) / 3600,
                         "validate_scenarios_seconds": validate_10k, "validate_measured_on": validate},
        "targets": {"efficiency": {"value": efficiency, "target": f">= {EFFICIENCY_TARGET}",
                                   "met": efficiency >= EFFICIENCY_TARGET}},
    }
    return report


def format_table(report: dict) -> str:
    res, est, s = report["results"], report["estimate_10k"], report["settings"]
    w = s["workers"]
    lines = [f"{s['count']} flights of the robustness campaign; {w} Dask workers "
             f"({'given scheduler' if s['scheduler_given'] else 'LocalCluster'}); "
             f"{s['repeats']} repetition(s), medians",
             "", f"{'run':<10} | {'seconds':>8} | {'flights/s':>9} | {'efficiency':>10} | "
                 "RSS start → end per process (MB)",
             "-" * 86]
    for i, rep in enumerate(report["repetitions"]):
        for name in ("serial", "cluster"):
            r = rep[name]
            mem = ", ".join(f"{m['start_mb']:.0f} → {m['end_mb']:.0f}" for m in r["memory"].values())
            eff = f"{rep['efficiency']:.2f}" if name == "cluster" else ""
            lines.append(f"{name + f' #{i + 1}':<10} | {r['seconds']:>8.1f} | {r['flights_per_second']:>9.2f} | "
                         f"{eff:>10} | {mem}")
    lines += ["", f"speed-up {res['speedup']:.2f} on {w} workers, efficiency {res['efficiency']:.2f} per worker "
                  f"(median of the repetitions' {', '.join(f'{e:.2f}' for e in res['efficiency_per_repetition'])}; "
                  f"target >= {EFFICIENCY_TARGET}: {'met' if report['targets']['efficiency']['met'] else 'NOT met'})",
              f"identical per-flight numbers serial vs cluster: {res['identical_numbers']}; "
              f"largest worker RSS growth over the last repetition {res['max_worker_rss_growth_mb']:.1f} MB, from the "
              f"first to the last sample {', '.join(f'{v:+.0f}' for v in res['worker_rss_first_to_last_mb'].values())}"
              " MB",
              f"cluster start-up {report['startup']['cluster_seconds']:.1f} s, warm-up "
              f"{report['startup']['warm_up_seconds']:.1f} s",
              f"flight wall time: median {report['flights']['wall_time_s']['median']:.3f} s, p95 "
              f"{report['flights']['wall_time_s']['p95']:.3f} s; verdicts {report['flights']['verdicts']}",
              f"10,000 flights: {est['one_worker_hours']:.2f} h on one worker, {est[f'{w}_workers_hours']:.2f} h on "
              f"{w}; building and validating their Scenarios {est['validate_scenarios_seconds']:.1f} s",
              f"load average before {report['load_average']['before']}, after {report['load_average']['after']} "
              f"({report['machine'].get('cores')} cores)"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = benchmark_parser(__doc__, default_out=DEFAULT_OUT, smoke="tiny run: 8 flights, 1 repetition, 1000 validated")
    ap.add_argument("--count", type=int, default=None, help=f"flights (default {DEFAULT_COUNT}; even)")
    ap.add_argument("--workers", type=int, default=DEFAULT_WORKERS, help="LocalCluster workers (default 2)")
    ap.add_argument("--scheduler", default=None, help="use this Dask scheduler instead of a LocalCluster")
    ap.add_argument("--repeats", type=int, default=1, help="repetitions, serial and cluster alternating (default 1)")
    ap.add_argument("--validate", type=int, default=ESTIMATE_FLIGHTS,
                    help="Scenarios built to time the validation of 10,000 (scaled linearly; default 10000)")
    args = ap.parse_args(argv)
    count = args.count or (8 if args.smoke else DEFAULT_COUNT)

    def run() -> dict:
        report = run_benchmark(count=count, workers=args.workers, repeats=1 if args.smoke else args.repeats,
                               scheduler=args.scheduler,
                               validate=min(args.validate, 1000) if args.smoke else args.validate)
        report["settings"]["smoke"] = bool(args.smoke)
        return report
    return run_benchmark_into(args.out, "bench_campaign", run, format_table)


if __name__ == "__main__":
    sys.exit(main())

"""Measure issue 14's "mixed outputs" and "results that do not round-trip" cases.

    python experiments/output_trust.py [--quick] [--only CASE ...] [--out FILE]

Runs each case of the issue against the drake_quad that ``import drake_quad`` finds (so the
same script measures an older checkout with ``PYTHONPATH=<checkout>``), with real processes
(``python -m drake_quad.cli``) for the races and interrupts, and prints one line per case;
``--out`` writes the numbers as JSON. Every random choice comes from a fixed seed.

Cases: concurrent_fly, torn_save, racing_readers, interrupt, full_disk, stale_outputs,
empty_out, file_out, killed_save, json_bit_flips, npz_bit_flips, round_trip, memory,
memory_collected.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

CLI = [sys.executable, "-m", "drake_quad.cli"]
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")


def fly_args(out, target, *extra, duration=None):
    args = [*CLI, "fly", "--out", str(out), "--target", *map(str, target), "--quiet"]
    if duration is not None:
        args += ["--duration", str(duration)]
    return args + list(extra)


def snapshot(folder: Path) -> dict:
    """{name: bytes} of the visible files of a folder (hidden ones are listed separately)."""
    if not folder.is_dir():
        return {}
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file() and not p.name.startswith(".")}


def hidden(folder: Path) -> list[str]:
    """Hidden leftovers beside and inside ``folder`` (staging folders, temporaries, locks)."""
    names = [e for e in os.listdir(folder.parent) if e.startswith(".") and folder.name in e]
    if folder.is_dir():
        names += [f"{folder.name}/{e}" for e in os.listdir(folder)
                  if e.startswith(".") and e != ".drake-quad-output"]
    return sorted(names)


def ticks_of(name: str, data: bytes):
    """The number of ticks a result/metrics file describes (which run wrote it)."""
    if name in ("result.json", "metrics.json"):
        meta = json.loads(data)
        return meta.get("num_ticks", meta.get("metrics", {}).get("num_ticks"))
    if name == "result.npz":
        import io
        with np.load(io.BytesIO(data)) as z:
            return len(z["t"])
    return None


def attribute(final: dict, refs: dict) -> dict:
    """{file: run label or '?'}: json/npz by their tick counts, other files by equal bytes
    (solve_time.png holds wall times, which differ between runs: left out)."""
    out = {}
    for name, data in final.items():
        if name == "solve_time.png":
            continue
        ticks = ticks_of(name, data)
        out[name] = "?"
        for run, ref in refs.items():
            if name in ref and (ticks == ticks_of(name, ref[name]) if ticks is not None else ref[name] == data):
                out[name] = run
    return out


# -- cases ------------------------------------------------------------------------------------------

def case_concurrent_fly(work: Path, trials: int) -> dict:
    """Two fly runs into one --out, started 0.5 s apart (A: [1,1,1] for 10 s, B: [2,2,2] for 2 s,
    so that B's writes fall between A's)."""
    runs = {"A": ([1, 1, 1], 10.0), "B": ([2, 2, 2], 2.0)}
    refs = {}
    for label, (target, duration) in runs.items():
        ref = work / f"ref_{label}"
        subprocess.run(fly_args(ref, target, duration=duration), env=ENV, check=True, capture_output=True)
        refs[label] = snapshot(ref)
    rows = []
    for trial in range(trials):
        out = work / f"concurrent_{trial}"
        a = subprocess.Popen(fly_args(out, runs["A"][0], duration=runs["A"][1]), env=ENV,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(0.5)
        t0 = time.perf_counter()
        b = subprocess.Popen(fly_args(out, runs["B"][0], duration=runs["B"][1]), env=ENV,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        b_err = b.communicate()[1]
        b_seconds = time.perf_counter() - t0
        a_err = a.communicate()[1]
        owners = attribute(snapshot(out), refs)
        rows.append({"rc_a": a.returncode, "rc_b": b.returncode, "b_seconds": round(b_seconds, 2),
                     "b_stderr": b_err.strip().splitlines()[-1:] if b_err.strip() else [],
                     "a_stderr_lines": len(a_err.strip().splitlines()),
                     "owners": sorted(set(owners.values())), "files": len(owners)})
    mixed = sum(len(r["owners"]) > 1 or "?" in r["owners"] for r in rows)
    return {"trials": trials, "mixed": mixed, "rows": rows,
            "summary": f"{mixed}/{trials} folders mixed; exit codes (A, B) "
                       f"{sorted({(r['rc_a'], r['rc_b']) for r in rows})}; B took "
                       f"{max(r['b_seconds'] for r in rows):.1f} s at most"}


SYNTHETIC = textwrap.dedent("""
    import numpy as np
    from drake_quad.simulation.result import SimulationResult

    def synthetic(writer, ticks=101, horizon=20):
        rng = np.random.default_rng(0 if writer == "A" else 1)
        T = ticks
        r = SimulationResult(
            t=np.arange(T) * 0.1, state=rng.normal(size=(T, 12)), u=rng.normal(size=(T, 4)),
            y=rng.normal(size=(T, 3)), y_ref=rng.normal(size=(T, 3)), d=np.zeros((T, 3)),
            d_hat=rng.normal(size=(T, 3)), x_ref=rng.normal(size=(T, 12)), u_ref=rng.normal(size=(T, 4)),
            status=np.zeros(T, int), fallback=np.zeros(T, int), solve_time=rng.random(T),
            cost=rng.random(T), plan=rng.normal(size=(T, horizon + 1, 12)),
            metrics={"writer": writer, "marker": 1.0 if writer == "A" else 2.0})
        r.u[:, 0] = 1.0 if writer == "A" else 2.0  # the arrays' own marker
        return r
""")


def pair_owners(stem: Path) -> tuple:
    """(json writer, npz writer) of the pair on disk, read directly."""
    meta = json.loads(stem.with_suffix(".json").read_text())
    with np.load(stem.with_suffix(".npz")) as z:
        u0 = float(z["u"][0, 0])
    return meta["metrics"]["writer"], {1.0: "A", 2.0: "B"}.get(u0, "?")


def case_torn_save(work: Path, trials: int) -> dict:
    """Two processes call SimulationResult.save on one name three times each, from the same instant."""
    script = SYNTHETIC + textwrap.dedent("""
        import sys, time
        r = synthetic(sys.argv[2])
        start = float(sys.argv[3])
        while time.time() < start:
            pass
        for _ in range(3):
            r.save(sys.argv[1])
    """)
    torn = 0
    for trial in range(trials):
        stem = work / f"torn_{trial}" / "result"
        stem.parent.mkdir()
        start = time.time() + 2.0
        procs = [subprocess.Popen([sys.executable, "-c", script, str(stem), w, str(start)], env=ENV)
                 for w in ("A", "B")]
        for p in procs:
            p.wait()
        j, n = pair_owners(stem)
        torn += j != n
    return {"trials": trials, "torn": torn, "summary": f"{torn}/{trials} pairs torn"}


def case_racing_readers(work: Path, seconds: float) -> dict:
    """Two writers save A/B to one name in a loop; two readers load it meanwhile."""
    stem = work / "race" / "result"
    stem.parent.mkdir()
    writer = SYNTHETIC + textwrap.dedent("""
        import sys, time
        r = synthetic(sys.argv[2], ticks=21, horizon=5)
        end = time.time() + float(sys.argv[3])
        while time.time() < end:
            r.save(sys.argv[1])
    """)
    reader = textwrap.dedent("""
        import sys, time, json
        from drake_quad.io.result_files import ResultFileError
        from drake_quad.simulation.result import SimulationResult
        end = time.time() + float(sys.argv[2])
        loads = torn = errors = 0
        while time.time() < end:
            try:
                r = SimulationResult.load(sys.argv[1])
            except (ResultFileError, OSError):
                errors += 1
                continue
            loads += 1
            torn += {1.0: "A", 2.0: "B"}.get(float(r.u[0, 0])) != r.metrics["writer"]
        print(json.dumps({"loads": loads, "torn": torn, "errors": errors}))
    """)
    subprocess.run([sys.executable, "-c", SYNTHETIC + f"synthetic('A', ticks=21, horizon=5).save({str(stem)!r})"],
                   env=ENV, check=True)
    writers = [subprocess.Popen([sys.executable, "-c", writer, str(stem), w, str(seconds + 3)], env=ENV)
               for w in ("A", "B")]
    time.sleep(2.0)  # the writers are importing
    readers = [subprocess.Popen([sys.executable, "-c", reader, str(stem), str(seconds)], env=ENV,
                                stdout=subprocess.PIPE, text=True) for _ in range(2)]
    counts = [json.loads(p.communicate()[0]) for p in readers]
    for w in writers:
        w.wait()
    total = {k: sum(c[k] for c in counts) for k in ("loads", "torn", "errors")}
    return {**total, "summary": f"{total['torn']} torn of {total['loads']} loads, {total['errors']} load errors"}


def case_interrupt(work: Path, delays) -> dict:
    """SIGINT / SIGKILL a fly run 2–3 s in, over a folder holding a complete earlier run."""
    rows = []
    for sig in (signal.SIGINT, signal.SIGKILL):
        for delay in delays:
            out = work / f"interrupt_{sig.name}_{delay}"
            subprocess.run(fly_args(out, [1, 1, 1]), env=ENV, check=True, capture_output=True)
            old = snapshot(out)
            p = subprocess.Popen(fly_args(out, [2, 2, 2]), env=ENV, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
            time.sleep(delay)
            p.send_signal(sig)
            err = p.communicate()[1]
            now = snapshot(out)
            changed = sorted(n for n in now if old.get(n) != now[n])
            missing = sorted(set(old) - set(now))
            state = "old" if not changed and not missing else ("new" if set(changed) == set(old) == set(now)
                                                                  else "mixed")
            left = hidden(out)
            # what the next run finds and leaves
            subprocess.run(fly_args(out, [1, 1, 1], "--no-replay", "--no-plots", duration=1.0), env=ENV,
                           capture_output=True)
            rows.append({"signal": sig.name, "delay": delay, "rc": p.returncode, "state": state,
                         "changed": changed, "missing": missing, "leftovers": left,
                         "leftovers_after_next_run": hidden(out),
                         "stderr_lines": len(err.strip().splitlines())})
    mixed = sum(r["state"] == "mixed" for r in rows)
    leftover = sum(bool(r["leftovers_after_next_run"]) for r in rows)
    return {"rows": rows, "mixed": mixed, "summary": f"{mixed}/{len(rows)} folders mixed after the signal; "
            f"{leftover}/{len(rows)} with hidden leftovers after the next run"}


def case_full_disk(work: Path) -> dict:
    """fly into a folder on a 3 MB tmpfs that holds a complete run without plots (2.6 MB): the new
    run's replay does not fit."""
    mount = work / "small_disk"
    mount.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount)],
                                           capture_output=True).returncode != 0:
        return {"summary": "skipped: cannot mount a small tmpfs (needs root)"}
    try:
        out = mount / "out"
        first = subprocess.run(fly_args(out, [1, 1, 1], "--no-plots", duration=3.0), env=ENV, capture_output=True)
        old = snapshot(out)
        p = subprocess.run(fly_args(out, [2, 2, 2], duration=4.0), env=ENV, capture_output=True, text=True)
        now = snapshot(out)
        changed = sorted(n for n in now if old.get(n) != now[n])
        err = p.stderr.strip().splitlines()
        return {"first_rc": first.returncode, "rc": p.returncode, "stderr_lines": len(err),
                "traceback": any("Traceback" in line for line in err), "last_line": err[-1:] if err else [],
                "changed": changed, "kept": sorted(set(old) & set(now) - set(changed)),
                "leftovers": hidden(out),
                "summary": f"exit {p.returncode}, {len(err)} stderr lines"
                           f"{' (traceback)' if any('Traceback' in x for x in err) else ''}; changed {changed}, "
                           f"kept old {sorted(set(old) & set(now) - set(changed))}"}
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


def case_stale_outputs(work: Path) -> dict:
    """A full fly, then --no-replay --no-plots into the same folder."""
    out = work / "stale"
    subprocess.run(fly_args(out, [1, 1, 1]), env=ENV, check=True, capture_output=True)
    old = snapshot(out)
    p = subprocess.run([a for a in fly_args(out, [2, 2, 2], "--no-replay", "--no-plots") if a != "--quiet"],
                       env=ENV, capture_output=True, text=True)
    now = snapshot(out)
    stale = sorted(n for n in now if old.get(n) == now[n])
    report = [line for line in p.stdout.splitlines() if "files in" in line]
    return {"rc": p.returncode, "stale": stale, "files": sorted(now), "report": report,
            "summary": f"{len(stale)} stale files kept ({', '.join(stale) or 'none'}); says {report}"}


def case_empty_out(work: Path) -> dict:
    cwd = work / "cwd"
    cwd.mkdir()
    p = subprocess.run(fly_args("", [1, 1, 1], "--no-replay", "--no-plots", duration=1.0), env=ENV, cwd=cwd,
                       capture_output=True, text=True)
    written = sorted(os.listdir(cwd))
    return {"rc": p.returncode, "written_into_cwd": written, "stderr": p.stderr.strip()[-300:],
            "summary": f"exit {p.returncode}; {len(written)} files written into the current folder; "
                       f"{p.stderr.strip().splitlines()[-1] if p.stderr.strip() else ''}"}


def case_file_out(work: Path) -> dict:
    path = work / "a_file"
    path.write_text("precious")
    p = subprocess.run(fly_args(path, [1, 1, 1], duration=1.0), env=ENV, capture_output=True, text=True)
    return {"rc": p.returncode, "stderr": p.stderr.strip(), "kept": path.read_text() == "precious",
            "summary": f"exit {p.returncode}: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else ''}"}


def case_killed_save(work: Path, kills: int) -> dict:
    """SIGKILL a process in the middle of saves to one name, ``kills`` times; then one save."""
    folder = work / "killed"
    folder.mkdir()
    script = SYNTHETIC + textwrap.dedent("""
        import sys
        r = synthetic("A", ticks=301, horizon=20)
        print("ready", flush=True)
        while True:
            r.save(sys.argv[1])
    """)
    rng = np.random.default_rng(14)
    for _ in range(kills):
        p = subprocess.Popen([sys.executable, "-c", script, str(folder / "result")], env=ENV,
                             stdout=subprocess.PIPE, text=True)
        p.stdout.readline()
        time.sleep(0.3 + 0.4 * rng.random())
        p.kill()
        p.wait()
    def temporaries():
        return [p for p in folder.iterdir() if p.name.endswith(".tmp") or ".tmp-" in p.name]
    left = temporaries()
    size = sum(p.stat().st_size for p in left)
    subprocess.run([sys.executable, "-c", SYNTHETIC + f"synthetic('B').save({str(folder / 'result')!r})"],
                   env=ENV, check=True)
    after = temporaries()
    return {"kills": kills, "temporaries": len(left), "bytes": size, "after_next_save": len(after),
            "summary": f"{len(left)} temporaries ({size / 1e3:.0f} kB) after {kills} kills; "
                       f"{len(after)} after the next save"}


def _flip_trials(stem: Path, which: str, trials: int, seed: int) -> dict:
    from drake_quad.simulation.result import SimulationResult
    original = SimulationResult.load(stem)
    path = stem.with_suffix(which)
    data = path.read_bytes()
    rng = np.random.default_rng(seed)
    counts = {"error": 0, "unchanged": 0, "silently_changed": 0}
    for _ in range(trials):
        i, bit = int(rng.integers(len(data))), int(rng.integers(8))
        flipped = bytearray(data)
        flipped[i] ^= 1 << bit
        path.write_bytes(bytes(flipped))
        try:
            back = SimulationResult.load(stem)
        except Exception:  # noqa: BLE001 - any error counts as detected
            counts["error"] += 1
            continue
        same = (json.dumps(_plain(back.metrics), sort_keys=True) == json.dumps(_plain(original.metrics),
                                                                               sort_keys=True)
                and _scenario_dict(back) == _scenario_dict(original)
                and all(np.array_equal(getattr(back, n), getattr(original, n), equal_nan=True)
                        for n in ("t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref", "status",
                                  "fallback", "solve_time", "cost", "plan")))
        counts["unchanged" if same else "silently_changed"] += 1
    path.write_bytes(data)
    return counts


def _plain(metrics):
    return {k: (repr(float(v)) if isinstance(v, float) else v) for k, v in metrics.items()}


def _scenario_dict(result):
    s = result.scenario
    return s if isinstance(s, dict) or s is None else s.to_dict()


def _saved_flight(work: Path) -> Path:
    stem = work / "flips" / "result"
    if not stem.with_suffix(".json").exists():
        stem.parent.mkdir(exist_ok=True)
        import drake_quad as dq
        dq.simulate(dq.Scenario(duration=3.0, controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=5)))).save(stem)
    return stem


def case_json_bit_flips(work: Path, trials: int) -> dict:
    counts = _flip_trials(_saved_flight(work), ".json", trials, seed=300)
    return {**counts, "trials": trials,
            "summary": f"{counts['silently_changed']}/{trials} loaded with silently changed numbers "
                       f"({counts['error']} errors, {counts['unchanged']} unchanged)"}


def case_npz_bit_flips(work: Path, trials: int) -> dict:
    counts = _flip_trials(_saved_flight(work), ".npz", trials, seed=301)
    return {**counts, "trials": trials,
            "summary": f"{counts['silently_changed']}/{trials} loaded with silently changed numbers "
                       f"({counts['error']} errors, {counts['unchanged']} unchanged)"}


def case_round_trip(work: Path) -> dict:
    import drake_quad as dq
    from drake_quad.simulation.result import SimulationResult
    out = work / "round_trip"
    # N = 1 without terminal ingredients never settles: settling_time = inf
    subprocess.run(fly_args(out, [1, 1, 1], "--no-replay", "--no-plots", "--horizon", "1", "--terminal", "none",
                            duration=2.0), env=ENV, check=True, capture_output=True)
    row = {}
    try:
        back = SimulationResult.load(out)
        row["load_folder"] = "ok"
    except Exception as e:  # noqa: BLE001
        row["load_folder"] = f"{type(e).__name__}: {str(e)[:80]}"
        back = SimulationResult.load(out / "result")
    row["settling_time"] = f"{type(back.metrics['settling_time']).__name__} {back.metrics['settling_time']!r}"
    r = dq.simulate(dq.Scenario(duration=1.0, controller=dq.ControllerSpec(kind="lqr")))
    r.metrics["a_nan_metric"] = math.nan
    r.save(work / "nan_result")
    nan_back = SimulationResult.load(work / "nan_result").metrics["a_nan_metric"]
    row["nan_metric"] = f"{type(nan_back).__name__} {nan_back!r}"
    row["scenario"] = type(back.scenario).__name__
    row["summary"] = (f"load(folder): {row['load_folder']}; settling_time: {row['settling_time']}; "
                      f"NaN metric: {row['nan_metric']}; scenario: {row['scenario']}")
    return row


def case_memory(work: Path, flights: int, collect: bool = False) -> dict:
    """RSS after each of ``flights`` default flights in one process (a fresh interpreter),
    with a full garbage collection after each flight if ``collect``."""
    script = textwrap.dedent(f"""
        import gc, json
        import drake_quad as dq
        def rss():
            for line in open("/proc/self/status"):
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
        out = []
        for i in range({flights}):
            dq.simulate(dq.Scenario(duration=2.0))
            if {collect}:
                gc.collect()
            out.append(rss())
        print(json.dumps(out))
    """)
    p = subprocess.run([sys.executable, "-c", script], env=ENV, capture_output=True, text=True, check=True)
    rss = json.loads(p.stdout.strip().splitlines()[-1])
    per_flight = (rss[-1] - rss[9]) / (len(rss) - 10)
    return {"rss_mb": [round(x, 1) for x in rss], "per_flight_mb": round(per_flight, 2),
            "summary": f"RSS {rss[0]:.0f} MB after flight 1, {rss[9]:.0f} after 10, {rss[-1]:.0f} after "
                       f"{len(rss)}: {per_flight:.2f} MB per flight after the 10th"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer trials")
    p.add_argument("--only", nargs="+")
    p.add_argument("--out", help="JSON file for the numbers")
    a = p.parse_args(argv)
    q = a.quick
    cases = {
        "concurrent_fly": lambda w: case_concurrent_fly(w, 1 if q else 3),
        "torn_save": lambda w: case_torn_save(w, 5 if q else 20),
        "racing_readers": lambda w: case_racing_readers(w, 3.0 if q else 10.0),
        "interrupt": lambda w: case_interrupt(w, (2.5,) if q else (2.0, 2.5, 3.0)),
        "full_disk": case_full_disk,
        "stale_outputs": case_stale_outputs,
        "empty_out": case_empty_out,
        "file_out": case_file_out,
        "killed_save": lambda w: case_killed_save(w, 3 if q else 10),
        "json_bit_flips": lambda w: case_json_bit_flips(w, 50 if q else 300),
        "npz_bit_flips": lambda w: case_npz_bit_flips(w, 50 if q else 300),
        "round_trip": case_round_trip,
        "memory": lambda w: case_memory(w, 20 if q else 50),
        "memory_collected": lambda w: case_memory(w, 20 if q else 50, collect=True),
    }
    import drake_quad
    results = {"drake_quad": str(Path(drake_quad.__file__).parent)}
    print(f"drake_quad from {results['drake_quad']}", flush=True)
    with tempfile.TemporaryDirectory(prefix="output_trust-") as tmp:
        for name, fn in cases.items():
            if a.only and name not in a.only:
                continue
            work = Path(tmp) / name
            work.mkdir()
            t0 = time.perf_counter()
            results[name] = fn(work)
            print(f"{name:<16} {results[name]['summary']}  [{time.perf_counter() - t0:.0f} s]", flush=True)
            shutil.rmtree(work, ignore_errors=True)
    if a.out:
        Path(a.out).write_text(json.dumps(results, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

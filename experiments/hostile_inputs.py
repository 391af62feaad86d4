"""Hostile inputs: a catalogue of bad and strange inputs, each run as a user would, and the tally.

Every case is one real command (``python -m drake_quad.cli ...``, or a few lines of the Python API)
run in a fresh working folder with a time limit. Each is classified from what the user sees:

* **good**: a refusal (``expect="refuse"``) exits 2 with one line on stderr that names the flag,
  field or file (``needle``); a case the program may either fly or refuse (``expect="either"``)
  exits 0, or 3 (a flight that failed, said in one line, its outputs written), or refuses as
  above; nothing else is left in the working folder.
* **weak**: handled (no traceback, not an internal error, within the time limit, no stray files) but
  the message misses the needle, spans several lines, or the exit code is not 2.
* **bad**: a traceback or an internal error, a hang (the time limit), exit 0 for a refusal case, or
  files left where they should not be.

Run: ``python -m drake_quad_experiments.hostile_inputs`` (about 100 cases, a few minutes on 2 cores;
``--smoke`` runs a handful); writes a JSON report (``--out``) and prints the tally and every case
that is not good. The catalogue grows with what is found: a new hostile input is a new ``Case``.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from drake_quad.cli import FLIGHT_FAILED

__all__ = ["CASES", "Case", "Outcome", "classify", "main", "run_case", "run_catalogue", "tally"]

CLI = [sys.executable, "-m", "drake_quad.cli"]
SHORT = ["--duration", "0.5", "--no-replay", "--no-plots", "--quiet"]
DEFAULT_TIMEOUT = 120.0  # s of wall time per case; a flight of the catalogue takes a few seconds
DEFAULT_OUT = "results/hostile_inputs.json"
VERDICTS = ("good", "weak", "bad")


@dataclass(frozen=True)
class Case:
    """One hostile input.

    Fields:
        name: short and unique. group: what it attacks (fly flags, scenario YAML, path files,
        output folders, campaigns, result files).
        argv: the command's arguments after ``drake-quad`` (``{dir}`` is replaced by the case's
            working folder), or None with ``python``.
        python: with argv None, Python source run with ``python -c`` in the working folder; it
            should exit 2 and print one line for a refusal (the way an API user would).
        files: {relative name: text or bytes} written into the working folder first.
        expect: "refuse" (exit 2, one line naming ``needle``) or "either" (fly, exit 0, or refuse so).
        needle: what the line must name (case-insensitive); "" accepts any one line.
        keep: names the run may leave in the working folder (its --out, for a flight).
    """

    name: str
    group: str
    argv: tuple[str, ...] | None = None
    python: str | None = None
    files: dict = field(default_factory=dict)
    expect: str = "refuse"
    needle: str = ""
    keep: tuple[str, ...] = ("out",)


@dataclass(frozen=True)
class Outcome:
    """What one case did: its exit code (None: killed at the time limit), stderr, wall time (s), the
    entries it left in its working folder that it should not have, and the verdict with its reason."""

    case: str
    group: str
    returncode: int | None
    stderr: str
    seconds: float
    stray: tuple[str, ...]
    verdict: str
    reason: str


def classify(case: Case, returncode: int | None, stderr: str, stray: Sequence[str]) -> tuple[str, str]:
    """(verdict, reason) for a case's exit code, stderr and stray entries (module docstring)."""
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    if returncode is None:
        return "bad", "hung: killed at the time limit"
    if "Traceback (most recent call last)" in stderr or "internal error" in stderr:
        return "bad", "a traceback or an internal error"
    if returncode < 0:
        return "bad", f"killed by signal {-returncode}"
    if stray:
        return "bad", f"left {', '.join(sorted(stray))} in the working folder"
    if returncode == 0:
        if case.expect == "refuse":
            return "bad", "exit 0: accepted"
        return "good", "flown"
    if returncode == FLIGHT_FAILED and case.expect == "either" and len(lines) == 1:
        return "good", "flown, and failed in one line (its outputs written)"
    named = case.needle.lower() in stderr.lower()
    if returncode == 2 and len(lines) == 1 and named:
        return "good", "refused in one line"
    if not named:
        return "weak", f"exit {returncode}: the message does not name {case.needle!r}"
    if len(lines) != 1:
        return "weak", f"exit {returncode}: {len(lines)} lines on stderr"
    return "weak", f"exit {returncode} (2 expected)"


def run_case(case: Case, *, timeout: float = DEFAULT_TIMEOUT) -> Outcome:
    """Run ``case`` in a fresh working folder and classify it."""
    work = Path(tempfile.mkdtemp(prefix=f"hostile-{case.name}-"))
    try:
        for name, content in case.files.items():
            path = work / name
            path.parent.mkdir(parents=True, exist_ok=True)
            (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
        before = set(os.listdir(work))
        if case.argv is not None:
            command = [*CLI, *(a.replace("{dir}", str(work)) for a in case.argv)]
        else:
            command = [sys.executable, "-c", case.python]
        start = time.monotonic()
        try:
            done = subprocess.run(command, cwd=work, capture_output=True, text=True, timeout=timeout,
                                  stdin=subprocess.DEVNULL)
            returncode, stderr = done.returncode, done.stderr
        except subprocess.TimeoutExpired as e:
            returncode = None
            stderr = e.stderr.decode(errors="replace") if isinstance(e.stderr, bytes) else (e.stderr or "")
        seconds = time.monotonic() - start
        stray = tuple(sorted(set(os.listdir(work)) - before - set(case.keep)))
        verdict, reason = classify(case, returncode, stderr, stray)
        return Outcome(case.name, case.group, returncode, stderr.strip()[-2000:], seconds, stray, verdict, reason)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_catalogue(cases: Sequence[Case], *, workers: int = 2, timeout: float = DEFAULT_TIMEOUT,
                  progress: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Every case (``workers`` at a time; each is a process of its own), in the catalogue's order."""
    with cf.ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        futures = [pool.submit(run_case, c, timeout=timeout) for c in cases]
        outcomes = []
        for future in futures:
            outcomes.append(future.result())
            if progress is not None:
                progress(outcomes[-1])
    return outcomes


def tally(outcomes: Sequence[Outcome]) -> dict:
    """{"tried", "good", "weak", "bad"}, and the same per group."""
    def count(items):
        return {"tried": len(items), **{v: sum(o.verdict == v for o in items) for v in VERDICTS}}
    groups = sorted({o.group for o in outcomes})
    return {**count(outcomes), "groups": {g: count([o for o in outcomes if o.group == g]) for g in groups}}


def format_report(outcomes: Sequence[Outcome]) -> str:
    t = tally(outcomes)
    lines = [f"hostile inputs: {t['tried']} tried, {t['good']} good, {t['weak']} weak, {t['bad']} bad", "",
             f"{'group':<18} {'tried':>5} {'good':>5} {'weak':>5} {'bad':>5}"]
    lines += [f"{g:<18} {c['tried']:>5} {c['good']:>5} {c['weak']:>5} {c['bad']:>5}" for g, c in t["groups"].items()]
    rest = [o for o in outcomes if o.verdict != "good"]
    if rest:
        lines += ["", "not good:"]
        for o in rest:
            last = o.stderr.strip().splitlines()[-1] if o.stderr.strip() else "(no stderr)"
            lines.append(f"  {o.verdict:<4} {o.group}/{o.case}: {o.reason}; last line: {last[:160]}")
    return "\n".join(lines)


# -- the catalogue ---------------------------------------------------------------------------------

def _fly(*flags: str) -> tuple[str, ...]:
    return ("fly", "--out", "out", *SHORT, *flags)


_FLAG_CASES = [  # (name, flags, needle, expect)
    ("target_nan", ("--target", "nan", "0", "1"), "--target", "refuse"),
    ("target_inf", ("--target", "inf", "0", "1"), "--target", "refuse"),
    ("target_1e300", ("--target", "1e300", "0", "1"), "--target", "refuse"),
    ("target_two_numbers", ("--target", "1", "2"), "--target", "refuse"),
    ("target_word", ("--target", "one", "2", "3"), "--target", "refuse"),
    ("horizon_0", ("--horizon", "0"), "--horizon", "refuse"),
    ("horizon_negative", ("--horizon", "-3"), "--horizon", "refuse"),
    ("horizon_fraction", ("--horizon", "2.5"), "--horizon", "refuse"),
    ("horizon_huge", ("--horizon", "1000000"), "--horizon", "refuse"),
    ("beta_negative", ("--beta", "-1"), "--beta", "refuse"),
    ("beta_nan", ("--beta", "nan"), "--beta", "refuse"),
    ("dt_0", ("--dt", "0"), "--dt", "refuse"),
    ("dt_negative", ("--dt", "-0.1"), "--dt", "refuse"),
    ("dt_huge", ("--dt", "1e6"), "--dt", "refuse"),
    ("duration_0", ("--duration", "0"), "--duration", "refuse"),
    ("duration_negative", ("--duration", "-5"), "--duration", "refuse"),
    ("duration_inf", ("--duration", "inf"), "--duration", "refuse"),
    ("duration_1e12", ("--duration", "1e12"), "--duration", "refuse"),
    ("q_weight_0", ("--q-weight", "0"), "--q-weight", "refuse"),
    ("q_weight_1e300", ("--q-weight", "1e300"), "--q-weight", "refuse"),
    ("q_weight_negative", ("--q-weight", "-1"), "--q-weight", "refuse"),
    ("q_weight_two_numbers", ("--q-weight", "1", "2"), "--q-weight", "refuse"),
    ("r_weight_0", ("--r-weight", "0"), "--r-weight", "refuse"),
    ("r_weight_nan", ("--r-weight", "nan"), "--r-weight", "refuse"),
    ("max_tilt_0", ("--max-tilt", "0"), "--max-tilt", "refuse"),
    ("max_tilt_2", ("--max-tilt", "2"), "--max-tilt", "refuse"),
    ("noise_negative", ("--noise", "-0.1"), "--noise", "refuse"),
    ("noise_nan", ("--noise", "nan"), "--noise", "refuse"),
    ("state_noise_three", ("--state-noise", "1", "2", "3"), "--state-noise", "refuse"),
    ("state_noise_negative", ("--state-noise", "-1", "0", "0", "0"), "--state-noise", "refuse"),
    ("observer_gain_0", ("--observer-gain", "0"), "--observer-gain", "either"),
    ("observer_gain_2", ("--observer-gain", "2"), "--observer-gain", "refuse"),
    ("mass_scale_0", ("--mass-scale", "0"), "--mass-scale", "refuse"),
    ("mass_scale_negative", ("--mass-scale", "-1"), "--mass-scale", "refuse"),
    ("inertia_scale_nan", ("--inertia-scale", "nan"), "--inertia-scale", "refuse"),
    ("rotor_drag_negative", ("--rotor-drag", "-1", "0", "0"), "--rotor-drag", "refuse"),
    ("motor_time_constant_negative", ("--motor-time-constant", "-0.01"), "--motor-time-constant", "refuse"),
    ("motor_time_constant_nan", ("--motor-time-constant", "nan"), "--motor-time-constant", "refuse"),
    ("input_delay_negative", ("--input-delay", "-0.01"), "--input-delay", "refuse"),
    ("input_delay_1e9", ("--input-delay", "1e9"), "--input-delay", "refuse"),
    ("yaw_1e20", ("--yaw", "1e20"), "--yaw", "refuse"),
    ("yaw_word", ("--yaw", "banana"), "--yaw", "refuse"),
    ("yaw_list_wrong_length", ("--path", "circle", "--yaw=0,1"), "--yaw", "refuse"),
    ("v_max_0", ("--path", "circle", "--v-max", "0"), "--v-max", "refuse"),
    ("v_max_1e9", ("--path", "circle", "--v-max", "1e9"), "", "either"),
    ("a_max_0", ("--path", "circle", "--a-max", "0"), "--a-max", "refuse"),
    ("profile_with_target", ("--target", "1", "1", "1", "--profile", "min_snap"), "--profile", "refuse"),
    ("path_file_without_file_path", ("--path", "file"), "--path-file", "refuse"),
    ("path_file_missing", ("--path", "file", "--path-file", "missing.csv"), "missing.csv", "refuse"),
    ("path_file_dev_zero", ("--path", "file", "--path-file", "/dev/zero"), "/dev/zero", "refuse"),
    ("path_file_is_a_folder", ("--path", "file", "--path-file", "."), "--path-file", "refuse"),
    ("solver_unknown", ("--solver", "nonsense"), "--solver", "refuse"),
    ("seed_negative", ("--seed", "-1"), "--seed", "refuse"),
    ("seed_fraction", ("--seed", "1.5"), "--seed", "refuse"),
    ("rate_without_live", ("--rate", "2"), "--rate", "refuse"),
    ("linear_plant_motor_lag", ("--plant", "linear", "--motor-time-constant", "0.03"), "--motor-time-constant",
     "refuse"),
    ("linear_plant_fractional_delay", ("--plant", "linear", "--input-delay", "0.05"), "--input-delay", "refuse"),
    ("initial_position_nan", ("--initial-position", "nan", "0", "0"), "--initial-position", "refuse"),
    ("preset_unknown", ("--preset", "nonsense"), "--preset", "refuse"),
    ("lqr_with_horizon", ("--controller", "lqr", "--horizon", "5"), "--horizon", "either"),
    ("unknown_flag", ("--horizn", "5"), "--horizn", "refuse"),
    ("horizon_word", ("--horizon", "ten"), "--horizon", "refuse"),
    ("terminal_unknown", ("--terminal", "both"), "--terminal", "refuse"),
    ("rate_negative_live", ("--live", "--rate", "-1"), "--rate", "refuse"),
    ("wind_nan", ("--wind", "nan", "0", "0"), "--wind", "refuse"),
    ("wind_huge", ("--wind", "1e30", "0", "0"), "", "either"),
    ("output_offset_inf", ("--output-offset", "inf", "0", "0"), "--output-offset", "refuse"),
    ("disturbance_rate_std_0", ("--disturbance-rate-std", "0"), "--disturbance-rate-std", "refuse"),
    ("model_error_std_negative", ("--model-error-std", "-1"), "--model-error-std", "refuse"),
    ("model_error_and_noise_zero", ("--model-error-std", "0"), "--model-error-std", "either"),
]

_OTHER_COMMAND_CASES = [  # (name, argv, needle)
    ("fly_without_out", ("fly", "--target", "1", "1", "1"), "--out"),
    ("unknown_command", ("flyy",), "flyy"),
    ("diagrams_depth_negative", ("diagrams", "--out", "out", "--depth", "-1"), "--depth"),
    ("diagrams_depth_word", ("diagrams", "--out", "out", "--depth", "deep"), "--depth"),
    ("reproduce_only_unknown_study", ("reproduce", "--out", "out", "--only", "nonsense"), "nonsense"),
    ("reproduce_workers_0", ("reproduce", "--out", "out", "--workers", "0"), "--workers"),
]

_CSV_CIRCLE = "".join(f"{1.5 * math.cos(k / 10):.6f},{1.5 * math.sin(k / 10):.6f},1.0\n" for k in range(63))
_PATH_FILE_CASES = [  # (name, file name, content, needle, expect)
    ("csv_with_nan", "p.csv", "0,0,1\nnan,1,1\n2,2,1\n", "p.csv", "refuse"),
    ("csv_one_row", "p.csv", "0,0,1\n", "p.csv", "refuse"),
    ("csv_four_columns", "p.csv", "0,0,1,4\n1,1,1,4\n2,2,1,4\n3,3,1,4\n", "p.csv", "refuse"),
    # three rows of four: one coordinate per row (3×M, documented), so four waypoints
    ("csv_three_rows_of_four", "p.csv", "0,1,2,3\n0,0,1,1\n1,1,1,1\n", "p.csv", "either"),
    ("csv_empty", "p.csv", "", "p.csv", "refuse"),
    ("csv_words", "p.csv", "x,y,z\na,b,c\n", "p.csv", "refuse"),
    ("csv_huge_coordinates", "p.csv", "0,0,1\n1e7,0,1\n2e7,0,1\n", "p.csv", "refuse"),
    ("csv_repeated_points", "p.csv", "0,0,1\n0,0,1\n1,0,1\n1,0,1\n2,0,1\n", "p.csv", "either"),
    ("csv_out_and_back", "p.csv", "0,0,1\n1,0,1\n2,0,1\n1,0,1\n0,0,1\n", "p.csv", "either"),
    ("csv_all_the_same_point", "p.csv", "1,1,1\n1,1,1\n1,1,1\n", "p.csv", "either"),
    ("csv_a_circle", "p.csv", _CSV_CIRCLE, "", "either"),
    ("npy_garbage", "p.npy", b"\x93NUMPY garbage that is no header", "p.npy", "refuse"),
    ("npy_pickled_objects", "p.npy", None, "p.npy", "refuse"),  # content made in CASES below
    ("binary_csv", "p.csv", bytes(range(256)) * 8, "p.csv", "refuse"),
]


def _pickled_npy() -> bytes:
    import io

    import numpy as np
    buffer = io.BytesIO()
    np.save(buffer, np.array([{"a": 1}, None, 3], dtype=object), allow_pickle=True)
    return buffer.getvalue()


_LAUGHS = "a: &a ['lol','lol','lol','lol','lol','lol','lol','lol','lol']\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)},*{chr(97 + i)},*{chr(97 + i)},*{chr(97 + i)},*{chr(97 + i)},"
    f"*{chr(97 + i)},*{chr(97 + i)},*{chr(97 + i)},*{chr(97 + i)}]\n" for i in range(8))
_YAML_CASES = [  # (name, content, needle, expect)
    ("empty_file", "", "s.yaml", "either"),
    ("unknown_key", "durration: 5\n", "durration", "refuse"),
    ("unknown_nested_key", "controller: {mpc: {horizn: 5}}\n", "horizn", "refuse"),
    ("wrong_type", "controller: {mpc: {horizon: ten}}\n", "horizon", "refuse"),
    ("negative_weight", "controller: {mpc: {Q: [-1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]}}\n", "Q", "refuse"),
    ("billion_laughs", _LAUGHS, "s.yaml", "refuse"),
    ("deep_nesting", "a: " + "[" * 200 + "]" * 200 + "\n", "s.yaml", "refuse"),
    ("huge_file", "# " + "x" * 2_000_000 + "\n", "s.yaml", "refuse"),
    ("python_tag", "duration: !!python/object/apply:os.system ['echo hacked']\n", "s.yaml", "refuse"),
    ("top_level_list", "- 1\n- 2\n", "s.yaml", "refuse"),
    ("binary_bytes", None, "s.yaml", "refuse"),
    ("tabs_and_garbage", "duration:\t[5\n", "s.yaml", "refuse"),
    ("path_file_missing", "path: {shape: file, file: nowhere.csv}\n", "nowhere.csv", "refuse"),
    ("preset_unknown", "preset: nonsense\n", "preset", "refuse"),
    ("plant_errors_wrong_length", "plant_errors: {rotor_drag: [0.1, 0.1]}\n", "rotor_drag", "refuse"),
    ("duplicate_key", "duration: 5\nduration: 6\n", "duration", "either"),
]

_OUT_CASES = [  # (name, argv after fly, files, needle)
    ("out_is_a_file", ("fly", "--out", "taken", *SHORT), {"taken": "a file"}, "--out"),
    ("out_empty_string", ("fly", "--out", "", *SHORT), {}, "--out"),
    ("out_root", ("fly", "--out", "/", *SHORT), {}, "--out"),
    ("out_under_proc", ("fly", "--out", "/proc/drake_quad_out", *SHORT), {}, "--out"),
    ("out_with_foreign_files", ("fly", "--out", "mine", *SHORT), {"mine/thesis.tex": "years of work"}, "--out"),
    ("out_under_a_file", ("fly", "--out", "taken/out", *SHORT), {"taken": "a file"}, "--out"),
]

_TINY_SPEC = """base:
  duration: 0.5
  controller: {mpc: {horizon: 5}}
count: 2
seed: 1
vary:
  plant_errors.mass_scale: {uniform: [0.9, 1.1]}
"""
_CAMPAIGN_CASES = [  # (name, spec text or None, extra flags, needle)
    ("spec_missing", None, ("--spec", "nowhere.yaml"), "nowhere.yaml"),
    ("spec_unknown_field", _TINY_SPEC + "colour: blue\n", (), "colour"),
    ("vary_unknown_field", _TINY_SPEC + "  controller.mpc.horizn: {grid: [5, 10]}\n", (), "horizn"),
    ("count_0", _TINY_SPEC.replace("count: 2", "count: 0"), (), "count"),
    ("count_negative", _TINY_SPEC.replace("count: 2", "count: -4"), (), "count"),
    ("vary_bad_distribution", _TINY_SPEC + "  seed: {uniform: [5]}\n", (), "seed"),
    ("vary_path_file_without_a_base_path", _TINY_SPEC + "  path.file: {grid: [p.csv]}\n", (), "base.path"),
    ("vary_path_dev_zero", _TINY_SPEC.replace("base:\n", "base:\n  path: {shape: file, file: p.csv}\n")
     + "  path.file: {grid: [p.csv, /dev/zero]}\n", (), "/dev/zero"),
    ("workers_1000", _TINY_SPEC, ("--workers", "1000"), "--workers"),
    ("workers_0", _TINY_SPEC, ("--workers", "0"), "--workers"),
    ("scheduler_nobody_listens", _TINY_SPEC, ("--scheduler", "tcp://127.0.0.1:9"), "--scheduler"),
    ("base_bad_field", "base: {controller: {mpc: {horizon: -1}}}\ncount: 2\nseed: 1\n", (), "horizon"),
]

_RESULT_SETUP = """
import sys
from drake_quad.io.result_files import ResultFileError
from drake_quad.simulation.result import SimulationResult
try:
    SimulationResult.load(sys.argv[1] if len(sys.argv) > 1 else 'r')
except ResultFileError as e:
    print(' '.join(str(e).split()), file=sys.stderr)
    sys.exit(2)
"""


def _result_case(name: str, tamper: str, needle: str) -> Case:
    """A result saved by a real (short) flight, then tampered with by ``tamper`` (Python source with
    ``Path`` and ``json`` in scope), then loaded through the API."""
    source = f"""
import json, sys
from pathlib import Path
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.scenario import Scenario
simulate(Scenario(duration=0.3)).save('r')
{tamper}
{_RESULT_SETUP}
"""
    return Case(name, "result files", python=source, needle=needle, keep=("r.npz", "r.json"))


_RESULT_CASES = [
    _result_case("npz_bytes_flipped", "p = Path('r.npz'); b = bytearray(p.read_bytes()); b[len(b) // 2] ^= 0xFF; "
                 "p.write_bytes(bytes(b))", "r."),
    _result_case("json_truncated", "p = Path('r.json'); p.write_text(p.read_text()[:40])", "r.json"),
    _result_case("json_deeply_nested", "Path('r.json').write_text('[' * 100000 + ']' * 100000)", "r.json"),
    _result_case("json_format_1", "p = Path('r.json'); d = json.loads(p.read_text()); d['format'] = 1; "
                 "p.write_text(json.dumps(d))", "r.json"),
    _result_case("npz_missing", "Path('r.npz').unlink()", "r.npz"),
]


def _cases() -> list[Case]:
    cases = [Case(f"flag_{name}", "fly flags", argv=_fly(*flags), needle=needle, expect=expect)
             for name, flags, needle, expect in _FLAG_CASES]
    cases += [Case(name, "other commands", argv=argv, needle=needle) for name, argv, needle in _OTHER_COMMAND_CASES]
    for name, file, content, needle, expect in _PATH_FILE_CASES:
        content = _pickled_npy() if content is None else content
        cases.append(Case(f"path_{name}", "path files", argv=_fly("--path", "file", "--path-file", file),
                          files={file: content}, needle=needle, expect=expect))
    for name, content, needle, expect in _YAML_CASES:
        content = bytes(range(256)) * 4 if content is None else content
        cases.append(Case(f"yaml_{name}", "scenario YAML", argv=_fly("--scenario", "s.yaml"), files={"s.yaml": content},
                          needle=needle, expect=expect))
    for name, argv, files, needle in _OUT_CASES:
        cases.append(Case(name, "output folders", argv=argv, files=files, needle=needle,
                          keep=tuple({Path(f).parts[0] for f in files})))
    for name, spec, flags, needle in _CAMPAIGN_CASES:
        files = {} if spec is None else {"spec.yaml": spec, "p.csv": _CSV_CIRCLE}
        argv = ("campaign", "--out", "out", "--quiet", "--no-figures", *(flags if "--spec" in flags else
                                                                          ("--spec", "spec.yaml", *flags)))
        cases.append(Case(f"campaign_{name}", "campaigns", argv=argv, files=files, needle=needle))
    cases += _RESULT_CASES
    names = [c.name for c in cases]
    assert len(names) == len(set(names)), "case names must be unique"
    return cases


CASES = _cases()
SMOKE = ("flag_target_nan", "flag_q_weight_1e300", "path_csv_with_nan", "yaml_billion_laughs", "out_is_a_file",
         "campaign_vary_unknown_field")


def main(argv=None) -> int:
    from drake_quad_experiments.common import benchmark_parser, run_benchmark_into
    ap = benchmark_parser(__doc__, default_out=DEFAULT_OUT, smoke=f"the {len(SMOKE)} cases {', '.join(SMOKE)}")
    ap.add_argument("--only", nargs="+", default=None, help="run these cases (names or groups)")
    ap.add_argument("--workers", type=int, default=2, help="cases run at a time (default 2)")
    args = ap.parse_args(argv)
    wanted = set(SMOKE) if args.smoke else (set(args.only) if args.only else None)
    cases = [c for c in CASES if wanted is None or c.name in wanted or c.group in wanted]
    if not cases:
        ap.error(f"--only: no case or group named {sorted(wanted)}")

    def progress(o: Outcome) -> None:
        print(f"[hostile_inputs] {o.verdict:<4} {o.group}/{o.case} ({o.seconds:.1f} s)", file=sys.stderr, flush=True)

    def run() -> dict:
        outcomes = run_catalogue(cases, workers=args.workers, progress=progress)
        return {"tally": tally(outcomes), "cases": [o.__dict__ for o in outcomes],
                "settings": {"smoke": bool(args.smoke), "only": args.only, "timeout_s": DEFAULT_TIMEOUT}}

    def table(report: dict) -> str:
        return format_report([Outcome(**c) for c in report["cases"]])
    return run_benchmark_into(args.out, "hostile_inputs", run, table)


if __name__ == "__main__":
    sys.exit(main())

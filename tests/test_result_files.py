"""Result files (format 2, the only one): checksums, shapes, malformed files, concurrent writers and
readers, killed saves, round trips."""

import errno
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from disk_faults import full_disk_on_call
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import drake_quad as dq
from drake_quad.control.mpc_config import MpcConfig
from drake_quad.io.output_folder import FileLock
from drake_quad.io.result_files import FORMAT_VERSION, ResultFileError, jsonable, restore_floats
from drake_quad.simulation.closed_loop import simulate
from drake_quad.simulation.result import SimulationResult
from drake_quad.simulation.scenario import ControllerSpec, Scenario
from drake_quad_experiments.output_trust import SYNTHETIC

DATA = Path(__file__).parent / "data"

# One synthetic writer for these tests and for experiments/output_trust.py's measurements: a result
# whose JSON (metrics["writer"]) and arrays (u[:, 0]) both say who wrote it.
namespace: dict = {}
exec(SYNTHETIC, namespace)
synthetic = namespace["synthetic"]


def owner_of_arrays(result) -> str:
    return {1.0: "A", 2.0: "B"}[float(result.u[0, 0])]


@pytest.fixture(scope="module")
def flight():
    result = dq.simulate(dq.Scenario(duration=0.5,
                                     controller=dq.ControllerSpec(mpc=dq.MpcConfig(horizon=3, terminal="cost"))))
    result.metrics["a_nan_metric"] = math.nan
    result.metrics["minus_inf"] = -math.inf
    return result


def test_the_json_carries_both_checksums(flight, tmp_path):
    import hashlib
    npz, js = flight.save(tmp_path / "run")
    meta = json.loads(js.read_text())
    assert meta["format_version"] == FORMAT_VERSION == 2
    assert meta["arrays_sha256"] == hashlib.sha256(npz.read_bytes()).hexdigest()
    assert len(meta["sha256"]) == 64
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json", "run.npz"]  # no lock, no temporaries


def test_one_flipped_bit_in_the_json_is_an_error_naming_it_or_changes_nothing(flight, tmp_path):
    """300 seeded one-bit flips anywhere in result.json: each is a ResultFileError naming the
    file, or (a flip that leaves the same JSON value, e.g. 1e-05 → 1E-05) loads unchanged."""
    _, js = flight.save(tmp_path / "run")
    original = js.read_bytes()
    rng = np.random.default_rng(14)
    errors = 0
    for _ in range(300):
        i, bit = int(rng.integers(len(original))), int(rng.integers(8))
        damaged = bytearray(original)
        damaged[i] ^= 1 << bit
        js.write_bytes(bytes(damaged))
        try:
            back = SimulationResult.load(tmp_path / "run")
        except ResultFileError as e:
            assert str(js) in str(e)
            errors += 1
            continue
        assert json.dumps(jsonable(back.metrics, nan_as_string=True), sort_keys=True) == json.dumps(
            jsonable(flight.metrics, nan_as_string=True), sort_keys=True)
        assert back.scenario == flight.scenario
    assert errors >= 290


def test_one_flipped_bit_in_the_arrays_is_an_error_naming_them(flight, tmp_path):
    npz, _ = flight.save(tmp_path / "run")
    original = npz.read_bytes()
    rng = np.random.default_rng(15)
    for _ in range(50):
        damaged = bytearray(original)
        damaged[int(rng.integers(len(original)))] ^= 1 << int(rng.integers(8))
        npz.write_bytes(bytes(damaged))
        with pytest.raises(ResultFileError, match=re.escape(str(npz))):
            SimulationResult.load(tmp_path / "run")


def test_a_pair_from_two_saves_is_detected(tmp_path):
    synthetic("A").save(tmp_path / "a")
    synthetic("B").save(tmp_path / "b")
    shutil.copy(tmp_path / "b.npz", tmp_path / "a.npz")
    with pytest.raises(ResultFileError, match=r"a\.npz: damaged: its checksum does not match the one in .*a\.json"):
        SimulationResult.load(tmp_path / "a")


def test_metrics_and_the_scenario_round_trip(flight, tmp_path):
    flight.save(tmp_path / "run")
    back = SimulationResult.load(tmp_path / "run.json")
    assert math.isnan(back.metrics["a_nan_metric"]) and back.metrics["minus_inf"] == -math.inf
    assert isinstance(back.metrics["settling_time"], float) and back.metrics["settling_time"] == math.inf
    for key, value in flight.metrics.items():
        assert type(back.metrics[key]) is type(value), key
        assert back.metrics[key] == value or (math.isnan(value) and math.isnan(back.metrics[key])), key
    assert isinstance(back.scenario, dq.Scenario) and back.scenario == flight.scenario
    assert back.scenario_dict == flight.scenario.to_dict()


def test_load_takes_a_fly_out_folder(tmp_path):
    from drake_quad.cli import main
    out = tmp_path / "run"
    assert main(["fly", "--out", str(out), "--duration", "0.5", "--horizon", "2", "--target", "0.3", "0", "0",
                 "--no-replay", "--no-plots", "--quiet"]) == 0
    back = SimulationResult.load(out)
    assert back.num_ticks == 6 and back.scenario.target == (0.3, 0.0, 0.0)
    assert back.metrics["settling_time"] == math.inf  # 0.5 s is too short to settle: a float, not 'inf'
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["settling_time"] == "inf"
    assert restore_floats(metrics)["settling_time"] == math.inf


def _signed(meta: dict, npz: bytes) -> bytes:
    """A result JSON with both checksums right: damage the checksums cannot see."""
    import hashlib

    from drake_quad.io.result_files import _self_checksum

    meta = {**meta, "arrays_sha256": hashlib.sha256(npz).hexdigest()}
    return json.dumps({**meta, "sha256": _self_checksum(meta)}).encode()


def _resigned(tmp_path, *, meta=None, arrays=None):
    """Rewrite run.npz/run.json of tmp_path with changed arrays or JSON and valid checksums."""
    import io

    meta = meta if meta is not None else json.loads((tmp_path / "run.json").read_text())
    if arrays is not None:
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        (tmp_path / "run.npz").write_bytes(buffer.getvalue())
    (tmp_path / "run.json").write_bytes(_signed(meta, (tmp_path / "run.npz").read_bytes()))


def test_a_format_1_file_is_refused_naming_it(flight, tmp_path):
    """Format 1 had no checksums: a file that claims it is refused, however it was made
    (its arrays could have been changed without a trace)."""
    flight.save(tmp_path / "run")
    meta = json.loads((tmp_path / "run.json").read_text())
    meta["format_version"] = 1
    for key in ("sha256", "arrays_sha256"):
        meta.pop(key)
    (tmp_path / "run.json").write_text(json.dumps(meta))
    with pytest.raises(ResultFileError, match=re.escape(str(tmp_path / "run.json")) + r": format version 1 is "
                       r"not read by this drake_quad \(it reads format 2, with checksums\); fly the scenario again"):
        SimulationResult.load(tmp_path / "run")


def test_a_string_format_version_says_what_is_wrong(flight, tmp_path):
    flight.save(tmp_path / "run")
    meta = json.loads((tmp_path / "run.json").read_text())
    meta["format_version"] = "2"
    _resigned(tmp_path, meta=meta)
    with pytest.raises(ResultFileError, match=r'format_version must be the integer 2, got str "2"'):
        SimulationResult.load(tmp_path / "run")


@pytest.mark.parametrize("name,change,message", [
    ("state", lambda a: a[:, :11], r"state: expected shape T×12 \(one row per tick\), got shape \(6, 11\)"),
    ("u", lambda a: a[:-1], r"u: expected 6 rows \(one per tick, as t\), got shape \(5, 4\)"),
    ("t", lambda a: a[:, None], r"t: expected shape T \(one row per tick\), got shape \(6, 1\)"),
    ("plan", lambda a: a[:, :, :3], r"plan: expected shape T×any×12"),
    ("wind", lambda a: a[:, :2], r"wind: expected shape T×3"),
    ("status", lambda a: np.array(["ok"] * len(a)), r"status: must hold numbers, got dtype <U2"),
])
def test_arrays_of_inconsistent_shapes_are_refused_naming_the_file_and_array(flight, tmp_path, name, change,
                                                                            message):
    flight.save(tmp_path / "run")
    arrays = dict(np.load(tmp_path / "run.npz"))
    arrays[name] = change(arrays[name])
    _resigned(tmp_path, arrays=arrays)
    with pytest.raises(ResultFileError, match=re.escape(str(tmp_path / "run.npz")) + ": malformed: " + message):
        SimulationResult.load(tmp_path / "run")


def test_a_result_checks_its_shapes_when_built(flight):
    fields = {n: getattr(flight, n) for n in ("t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref",
                                              "status", "fallback", "solve_time", "cost", "plan")}
    with pytest.raises(ValueError, match=r"^y: expected shape T×3 \(one row per tick\), got shape \(6, 2\)"):
        SimulationResult(**{**fields, "y": flight.y[:, :2]})
    with pytest.raises(ValueError, match="^scenario: must be a Scenario, a dict or None, got int"):
        SimulationResult(**fields, scenario=3)


def test_an_empty_stem_is_refused_and_nothing_is_written(flight, tmp_path, monkeypatch):
    """save('') wrote result.npz into the current folder; an empty name is now an error."""
    stem = ""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"^path: empty; name the result's files, e\.g\. out/result"):
        flight.save(stem)
    with pytest.raises(ResultFileError, match=r"^path: empty"):
        SimulationResult.load(stem)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("text,message", [
    (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
    (b'{"format_version": 2, "a": ' + b"[" * 100_000 + b"]" * 100_000 + b"}", "nested too deeply"),
    (b"\xff\xfe{}", "not a valid results file"),
    (b"1e999999", "has no format_version"),
    (b"null", "has no format_version"),
    (b'{"format_version": 2, "sha256": "x"}', "damaged: its checksum does not match its content"),
])
def test_any_malformed_json_is_a_result_file_error_naming_it(flight, tmp_path, text, message):
    flight.save(tmp_path / "run")
    (tmp_path / "run.json").write_bytes(text)
    with pytest.raises(ResultFileError, match=re.escape(str(tmp_path / "run.json")) + ".*" + message):
        SimulationResult.load(tmp_path / "run")


def test_a_deeply_nested_json_with_valid_checksums_is_a_result_file_error(flight, tmp_path):
    """Nesting that parses but is too deep to walk (metrics within metrics) is refused too."""
    flight.save(tmp_path / "run")
    meta = json.loads((tmp_path / "run.json").read_text())
    deep = "x"
    for _ in range(900):
        deep = [deep]
    meta["metrics"] = {"deep": deep}
    (tmp_path / "run.json").write_text(json.dumps(meta))  # no valid checksum can be made of it either way
    with pytest.raises(ResultFileError, match=re.escape(str(tmp_path / "run.json"))):
        SimulationResult.load(tmp_path / "run")


def test_wrong_types_in_the_json_are_refused_naming_the_key(flight, tmp_path):
    flight.save(tmp_path / "run")
    original = json.loads((tmp_path / "run.json").read_text())
    for key, value, message in (("num_ticks", "6", "'num_ticks' must be int, got str"),
                                ("num_ticks", True, "'num_ticks' must be int, got bool"),
                                ("metrics", None, "'metrics' must be a mapping, got NoneType"),
                                ("scenario", [1], "'scenario' must be a mapping or null, got list")):
        _resigned(tmp_path, meta={**original, key: value})
        with pytest.raises(ResultFileError, match=re.escape(f"{tmp_path / 'run.json'}: {message}")):
            SimulationResult.load(tmp_path / "run")


def test_a_huge_json_or_a_decompression_bomb_is_refused_before_it_is_read(flight, tmp_path, monkeypatch):
    flight.save(tmp_path / "run")
    with open(tmp_path / "run.json", "ab") as f:
        f.truncate(17 * 1024**2)
    with pytest.raises(ResultFileError, match=r"run\.json: larger than 16 MiB; not a drake_quad results file"):
        SimulationResult.load(tmp_path / "run")
    flight.save(tmp_path / "run")
    arrays = dict(np.load(tmp_path / "run.npz"))
    arrays["t"] = np.zeros(len(arrays["t"]))
    import io
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays, padding=np.zeros(3 * 1024**2))  # 24 MB of zeros in a few kB
    (tmp_path / "run.npz").write_bytes(buffer.getvalue())
    (tmp_path / "run.json").write_bytes(_signed(json.loads((tmp_path / "run.json").read_text()),
                                                buffer.getvalue()))
    monkeypatch.setenv("DRAKE_QUAD_MAX_MEMORY_BYTES", str(16 * 1024**2))
    with pytest.raises(ResultFileError, match=r"run\.npz: its arrays claim 25,1\d\d,\d\d\d bytes \(24 MiB\) once "
                                              r"decompressed, beyond the limit of 16 MiB"):
        SimulationResult.load(tmp_path / "run")


def test_a_file_without_an_array_is_refused_naming_it(flight, tmp_path):
    flight.save(tmp_path / "run")
    arrays = dict(np.load(tmp_path / "run.npz"))
    arrays.pop("wind")
    _resigned(tmp_path, arrays=arrays)
    with pytest.raises(ResultFileError, match=re.escape(str(tmp_path / "run.npz")) + ": missing array 'wind'"):
        SimulationResult.load(tmp_path / "run")


def test_io_knows_arrays_and_dicts_and_the_scenario_converts_itself(flight, tmp_path):
    """The file format's FlightLog gives the scenario as the file's dict; SimulationResult
    (drake_quad.simulation.result) gives the Scenario."""
    from drake_quad.io.result_files import FlightLog
    flight.save(tmp_path / "run")
    log = FlightLog.load(tmp_path / "run")
    assert type(log) is FlightLog and isinstance(log.scenario, dict)
    assert log.scenario == flight.scenario.to_dict() == log.scenario_dict
    back = SimulationResult.load(tmp_path / "run")
    assert isinstance(back, FlightLog) and back.scenario == flight.scenario
    assert dq.SimulationResult is SimulationResult


# -- real processes ---------------------------------------------------------------------------------

def run_python(code: str, *args, **kw):
    return subprocess.Popen([sys.executable, "-c", SYNTHETIC + textwrap.dedent(code), *map(str, args)], **kw)


def test_concurrent_saves_never_tear_a_pair_and_readers_never_get_one(tmp_path):
    """Two processes save A and B to one name in a loop while two others load it: every
    load is one save's pair (or, rarely, ResultFileError after its retries: counted, must
    be 0 here) and the pair left on disk is whole."""
    stem = tmp_path / "result"
    synthetic("A").save(stem)
    # Each process says it is ready and waits for "go", so that all four race for the same
    # 1.5 s however slowly the interpreters start.
    wait_for_go = """
        import os, sys, time
        from pathlib import Path
        Path(sys.argv[-1], f"ready_{os.getpid()}").touch()
        while not Path(sys.argv[-1], "go").exists():
            time.sleep(0.005)
        end = time.time() + 1.5
    """
    writer = wait_for_go + """
        r = synthetic(sys.argv[1])
        while time.time() < end:
            r.save(sys.argv[2])
    """
    reader = wait_for_go + """
        import json
        from drake_quad.io.result_files import ResultFileError
        from drake_quad.simulation.result import SimulationResult
        loads = torn = errors = 0
        while time.time() < end:
            try:
                r = SimulationResult.load(sys.argv[1])
            except ResultFileError:
                errors += 1
                continue
            loads += 1
            torn += {1.0: "A", 2.0: "B"}[float(r.u[0, 0])] != r.metrics["writer"]
        print(json.dumps({"loads": loads, "torn": torn, "errors": errors}))
    """
    barrier = tmp_path.parent / f"{tmp_path.name}_barrier"
    barrier.mkdir()
    writers = [run_python(writer, w, stem, barrier) for w in ("A", "B")]
    readers = [run_python(reader, stem, barrier, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    deadline = time.monotonic() + 120
    while len(list(barrier.glob("ready_*"))) < 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    (barrier / "go").touch()
    counts = [json.loads(p.communicate(timeout=120)[0]) for p in readers]
    for w in writers:
        assert w.wait(timeout=120) == 0
    loads = sum(c["loads"] for c in counts)
    assert loads > 20 and sum(c["torn"] for c in counts) == 0 and sum(c["errors"] for c in counts) == 0, counts
    back = SimulationResult.load(stem)
    assert owner_of_arrays(back) == back.metrics["writer"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json", "result.npz"]


def test_temporaries_of_killed_saves_are_removed_by_the_next_save(tmp_path):
    """A save SIGKILLed while it writes (held there: its fsync of the .npz temporary says so
    and waits) leaves its temporary; the next save removes it, so three kills leave one, not
    three, and a completed save none."""
    saver = """
        import os, sys, time
        def stuck(fd):
            print("writing", flush=True)
            time.sleep(60)
        os.fsync = stuck
        synthetic("A", ticks=301, horizon=20).save(sys.argv[1])
    """
    for _ in range(3):
        p = run_python(saver, tmp_path / "result", stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "writing"
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        left = [n for n in os.listdir(tmp_path) if ".saving-" in n]
        assert len(left) == 1 and left[0].startswith(".result.npz.saving-"), left
    synthetic("B").save(tmp_path / "result")
    assert sorted(os.listdir(tmp_path)) == ["result.json", "result.npz"]


def test_a_live_writers_temporaries_are_kept(tmp_path):
    """Temporaries of a stem whose lock another writer holds are not touched by a save of
    another stem in the same folder; once the lock is free, they are removed."""
    fake = tmp_path / ".other.npz.saving-0123456789ab"
    fake.write_bytes(b"being written")
    lock = FileLock.take(tmp_path / ".other.result.lock")  # a live writer of 'other'
    try:
        synthetic("A").save(tmp_path / "mine")
        assert fake.exists()
    finally:
        lock.release()
    synthetic("A").save(tmp_path / "mine")
    assert not fake.exists()
    other = tmp_path / ".mine.npz.ab12cd34.tmp"  # not a name save() writes: never touched
    other.write_bytes(b"x")
    synthetic("A").save(tmp_path / "mine")
    assert other.exists()


# --- Whole or nothing on a full disk, clear errors on damaged files --------------------------------------


DERANDOMIZED = settings(derandomize=True, database=None, deadline=None, max_examples=30,
                        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


# ----------------------------------------------------------------------------
# Files: whole or nothing, clear errors on load
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flight_of_1s():
    return simulate(Scenario(duration=1.0, controller=ControllerSpec(mpc=MpcConfig(horizon=3, terminal="cost"))))


def _listing(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@pytest.mark.parametrize("failing_file", [1, 2], ids=["npz", "json"])
def test_a_full_disk_while_saving_changes_nothing(flight_of_1s, tmp_path, monkeypatch, failing_file):
    """The .npz, then the .json, is written; either failing leaves the previous result
    (here a 1-tick one) exactly as it was, and no temporary file."""
    old = SimulationResult(**{n: getattr(flight_of_1s, n)[:1] for n in
                              ("t", "state", "u", "y", "y_ref", "d", "d_hat", "x_ref", "u_ref", "status", "fallback",
                               "solve_time", "cost", "plan")})
    old.save(tmp_path / "run")
    before = _listing(tmp_path)
    full_disk_on_call(monkeypatch, failing_file)
    with pytest.raises(OSError) as error:
        flight_of_1s.save(tmp_path / "run")
    monkeypatch.undo()
    assert error.value.errno == errno.ENOSPC
    assert str(tmp_path / "run.") in str(error.value)
    assert _listing(tmp_path) == before, "the previous result changed or a temporary file was left"
    assert SimulationResult.load(tmp_path / "run").num_ticks == 1


def test_a_full_disk_while_saving_a_first_result_leaves_nothing(flight_of_1s, tmp_path, monkeypatch):
    full_disk_on_call(monkeypatch, 2)
    with pytest.raises(OSError, match="No space left"):
        flight_of_1s.save(tmp_path / "run")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_saving_into_an_unwritable_folder_names_it_and_leaves_nothing(flight_of_1s, unwritable_folder):
    folder = unwritable_folder
    with pytest.raises(OSError, match=re.escape(f"folder '{folder}': is not writable")):
        flight_of_1s.save(folder / "run")
    assert not any(p.name.startswith((".run", "run.")) for p in folder.iterdir())


@pytest.fixture(scope="module")
def saved(flight_of_1s, tmp_path_factory):
    folder = tmp_path_factory.mktemp("saved")
    npz, js = flight_of_1s.save(folder / "run")
    return npz.read_bytes(), js.read_bytes()


@DERANDOMIZED
@given(which=st.sampled_from(("npz", "json")), fraction=st.floats(0.0, 1.0, exclude_max=True))
def test_a_truncated_results_file_is_a_result_file_error(saved, tmp_path_factory, which, fraction):
    folder = tmp_path_factory.mktemp("cut")
    data = dict(zip(("npz", "json"), saved))
    data[which] = data[which][: int(fraction * len(data[which]))]
    for suffix, content in data.items():
        (folder / f"run.{suffix}").write_bytes(content)
    with pytest.raises(ResultFileError, match=re.escape(str(folder / f"run.{which}"))):
        SimulationResult.load(folder / "run")


@DERANDOMIZED
@given(position=st.floats(0.0, 1.0, exclude_max=True), flip=st.integers(1, 255))
def test_a_corrupted_npz_is_an_error_or_loads_unchanged(saved, flight_of_1s, tmp_path_factory, position, flip):
    """Any damaged byte is a ResultFileError, unless it hits a field that zip does
    not check (a timestamp, say) and the arrays load exactly as saved."""
    folder = tmp_path_factory.mktemp("flip")
    npz = bytearray(saved[0])
    npz[int(position * len(npz))] ^= flip
    (folder / "run.npz").write_bytes(bytes(npz))
    (folder / "run.json").write_bytes(saved[1])
    try:
        back = SimulationResult.load(folder / "run")
    except ResultFileError as e:
        assert str(folder / "run.npz") in str(e)
        return
    for name in ("t", "state", "u", "plan", "status"):
        np.testing.assert_array_equal(getattr(back, name), getattr(flight_of_1s, name))


@pytest.mark.parametrize("version,message", [
    (3, "format version 3 is newer"), (10**6, "is newer"), (0, "format version 0 is not read by this drake_quad"),
    (1, "format version 1 is not read by this drake_quad (it reads format 2, with checksums)"),
    (-1, "format version -1 is not read"), (True, "format_version must be the integer 2, got bool true"),
    ("1", 'format_version must be the integer 2, got str "1"'),
    (1.0, "format_version must be the integer 2, got float 1.0"),
    (None, "format_version must be the integer 2, got NoneType null"),
])
def test_a_wrong_format_version_is_a_clear_error(saved, tmp_path, version, message):
    meta = json.loads(saved[1])
    meta["format_version"] = version
    (tmp_path / "run.npz").write_bytes(saved[0])
    (tmp_path / "run.json").write_text(json.dumps(meta))
    with pytest.raises(ResultFileError, match=re.escape(message)):
        SimulationResult.load(tmp_path / "run")


def test_other_damaged_results_are_clear_errors(saved, flight_of_1s, tmp_path):
    def write(npz=saved[0], js=saved[1]):
        for p in tmp_path.iterdir():
            if p.is_dir():
                p.rmdir()
            else:
                p.unlink()
        if npz is not None:
            (tmp_path / "run.npz").write_bytes(npz)
        if js is not None:
            (tmp_path / "run.json").write_bytes(js)

    def fails(match):
        with pytest.raises(ResultFileError, match=match):
            SimulationResult.load(tmp_path / "run")

    write(npz=None)
    fails(r"run\.npz: no such results file")
    write(js=None)
    fails(r"run\.json: no such results file")
    write(js=None)
    (tmp_path / "run.json").mkdir()  # a folder where the file should be
    fails(r"run\.json: cannot be read")
    # Damage that the checksums do not see (files written with matching checksums):
    # one array with a row too few, named as the file's fault.
    import hashlib
    import io

    from drake_quad.io.result_files import _self_checksum

    def signed(meta, npz=saved[0]):
        meta = {**meta, "arrays_sha256": hashlib.sha256(npz).hexdigest()}
        return json.dumps({**meta, "sha256": _self_checksum(meta)}).encode()

    arrays = dict(np.load(tmp_path / "run.npz"))
    arrays["u"] = arrays["u"][:-1]
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write(npz=buffer.getvalue(), js=signed(json.loads(saved[1]), buffer.getvalue()))
    fails(r"run\.npz: malformed: u: expected 11 rows")
    meta = json.loads(saved[1])
    meta["metrics"] = [1, 2]
    write(js=signed(meta))
    fails(r"run\.json: 'metrics' must be a mapping, got list")
    meta = json.loads(saved[1])
    meta["num_ticks"] = 5
    write(js=signed(meta))
    fails(r"holds 11 ticks, .*run\.json says 5")
    meta["num_ticks"] = 11
    meta["scenario"]["dt"] = -1
    write(js=signed(meta))
    fails(r"run\.json: its scenario is not a valid scenario: .*dt")
    write(js=json.dumps(meta).encode())  # changed without a new checksum
    fails(r"run\.json: damaged: its checksum does not match its content")
    write(js=b"[]")
    fails("has no format_version")

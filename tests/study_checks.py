"""Checks shared by the smoke tests of the studies (tests/test_experiment_*.py): the files a study
writes and the claims it states."""

import json
import os

from drake_quad_experiments.common import Claim, StudyOutput, StudyResult

VERDICTS = (True, False, None)


def run_smoke(module, tmp_path_factory, name):
    out = tmp_path_factory.mktemp(name)
    study = module.run(StudyOutput(out, name), smoke=True)
    assert isinstance(study, StudyResult) and study.name == name
    folder = out / name
    with open(folder / "numbers.json") as f:
        saved = json.load(f)
    assert not [p for p in os.listdir(folder) if p.endswith(".tmp")]
    return study, folder, saved


def run_smoke_with_replays(module, tmp_path_factory, name):
    """``module``'s smoke run in process, replays beside it: (out, output, study, numbers.json)."""
    out = tmp_path_factory.mktemp(name)
    output = StudyOutput(out, name, replays=out / "replays")
    study = module.run(output, smoke=True)  # executor=None: in-process
    with open(out / name / "numbers.json") as f:
        saved = json.load(f)
    return out, output, study, saved


def check_claims_cover(claims, numbers):
    assert claims and {c.number for c in claims} == set(numbers)
    for c in claims:
        assert isinstance(c, Claim)
        assert c.holds in (True, False, None)
        assert c.plant in ("nonlinear", "linear")
        assert c.measured and c.reason
        if c.number == 0:
            assert c.text.startswith("beyond the paper")


def check_png(path):
    assert path.is_file() and path.stat().st_size > 10_000
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def check_claims_of(claims, number, plants):
    assert claims and all(c.number == number for c in claims)
    assert {c.plant for c in claims} == set(plants)
    for c in claims:
        assert c.holds in VERDICTS and c.measured and c.reason
        if number == 0:
            assert c.text  # the report prints the text of claims beyond the paper


def check_files(study, output, names):
    on_disk = {p.name for p in output.files if p.exists() and p.stat().st_size > 0}
    assert set(names) <= on_disk
    saved = json.loads((output.folder / "numbers.json").read_text())
    assert set(study.numbers) <= set(saved)

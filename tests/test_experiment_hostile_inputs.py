"""experiments/hostile_inputs.py: the classification of what a user sees, and the smoke catalogue."""

import json

import pytest

from drake_quad_experiments import hostile_inputs as hi

REFUSE = hi.Case("c", "g", argv=("fly",), needle="--dt")
EITHER = hi.Case("e", "g", argv=("fly",), needle="--dt", expect="either")


@pytest.mark.parametrize("case,rc,stderr,stray,verdict", [
    (REFUSE, 2, "drake-quad fly: --dt: must be > 0\n", (), "good"),
    (REFUSE, 2, "drake-quad fly: --duration: too short\n", (), "weak"),  # the flag is not named
    (REFUSE, 2, "usage: drake-quad fly ...\ndrake-quad fly: --dt: bad\n", (), "weak"),  # two lines
    (REFUSE, 1, "drake-quad: error: --dt: cannot\n", (), "weak"),  # named, but not exit 2
    (REFUSE, 0, "", (), "bad"),  # accepted
    (REFUSE, 2, "Traceback (most recent call last):\n  ...\nValueError: --dt\n", (), "bad"),
    (REFUSE, 1, "drake-quad: internal error (please report): Failure at --dt\n", (), "bad"),
    (REFUSE, None, "", (), "bad"),  # hung
    (REFUSE, -9, "", (), "bad"),  # killed
    (REFUSE, 2, "drake-quad fly: --dt: bad\n", ("result.npz",), "bad"),  # wrote beside the folder
    (EITHER, 0, "", (), "good"),
    (EITHER, 3, "drake-quad fly: error: the flight failed (diverged: ...)\n", (), "good"),
    (EITHER, 3, "line one\nline two\n", (), "weak"),
], ids=["refused", "not_named", "two_lines", "exit_1", "accepted", "traceback", "internal_error", "hung",
        "killed", "stray_files", "flown", "flown_and_failed", "failed_in_two_lines"])
def test_classify(case, rc, stderr, stray, verdict):
    assert hi.classify(case, rc, stderr, stray)[0] == verdict


def test_the_catalogue_has_unique_names_groups_and_needles():
    names = [c.name for c in hi.CASES]
    assert len(names) == len(set(names)) >= 100
    assert all(c.group and (c.argv is None) != (c.python is None) for c in hi.CASES)
    assert all(c.needle for c in hi.CASES if c.expect == "refuse")
    assert set(hi.SMOKE) <= set(names)


def test_a_stray_file_in_the_working_folder_is_caught(tmp_path):
    case = hi.Case("writes_beside", "g", python="open('stray.txt', 'w').write('x')", expect="either")
    outcome = hi.run_case(case, timeout=60)
    assert outcome.verdict == "bad" and outcome.stray == ("stray.txt",)


def test_the_smoke_catalogue_is_all_good_and_written_as_json(tmp_path, capsys):
    out = tmp_path / "hostile.json"
    assert hi.main(["--smoke", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["tally"]["tried"] == len(hi.SMOKE)
    assert report["tally"]["good"] == len(hi.SMOKE), capsys.readouterr().out
    assert "hostile inputs: 6 tried, 6 good, 0 weak, 0 bad" in capsys.readouterr().out

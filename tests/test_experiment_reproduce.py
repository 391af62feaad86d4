"""`drake-quad reproduce --smoke`: every study runs, REPORT.md states every claim."""

import json
from pathlib import Path

from drake_quad.cli import main
from drake_quad_experiments.reproduce import CLAIMS, STUDIES


def test_reproduce_smoke_writes_the_report_and_every_study(tmp_path):
    out, replays = tmp_path / "results", tmp_path / "replays"
    assert main(["reproduce", "--smoke", "--workers", "1", "--out", str(out), "--replays", str(replays)]) == 0
    report = (out / "REPORT.md").read_text()
    assert "Smoke run" in report
    for number in CLAIMS:
        assert f"## Claim {number}" in report
    assert "Not measured in this run" not in report  # every claim has numbers
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["studies"]) == set(STUDIES)
    for name in STUDIES:
        assert (out / name / "numbers.json").is_file(), name
        assert any((out / name).glob("*.png")), name
    assert len(list(replays.glob("*.html"))) >= len(STUDIES) - 1
    verdicts = [c["holds"] for s in summary["studies"].values() for c in s["claims"]]
    assert verdicts and all(v in (True, False, None) for v in verdicts)
    # The outputs are committed: they must not name the checkout they were made in.
    checkout = str(Path(__file__).resolve().parents[1])
    for path in out.rglob("*"):
        if path.suffix in {".md", ".json", ".csv", ".yaml"}:
            assert checkout not in path.read_text(), path


def test_reproduce_rejects_an_unknown_study(tmp_path, capsys):
    assert main(["reproduce", "--smoke", "--only", "fig99", "--out", str(tmp_path)]) == 2
    assert "unknown studies ['fig99']" in capsys.readouterr().err


def test_a_failing_study_leaves_the_previous_outputs_untouched(tmp_path, monkeypatch):
    import types

    import pytest

    from drake_quad.io.output_folder import MARKER
    from drake_quad_experiments import reproduce as rp
    out = tmp_path / "results"
    (out / "fig03_terminal_set").mkdir(parents=True)
    (out / MARKER).write_text("a previous run's results")  # what a run leaves in its folder
    (out / "fig03_terminal_set" / "numbers.json").write_text("old")
    (out / "REPORT.md").write_text("old report")

    def boom(output, *, smoke, executor):
        (output.folder / "half.png").write_bytes(b"partial")
        raise RuntimeError("study failed")

    monkeypatch.setattr(rp, "_module", lambda name: types.SimpleNamespace(run=boom))
    with pytest.raises(RuntimeError, match="study failed"):
        rp.reproduce(out, smoke=True, workers=1, only=["fig03_terminal_set"], replays=tmp_path / "r")
    assert (out / "fig03_terminal_set" / "numbers.json").read_text() == "old"
    assert (out / "REPORT.md").read_text() == "old report"
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "REPORT.md", "fig03_terminal_set"])  # no staging


def _fake_study(value):
    """A study module whose run writes one figure and one claim measuring ``value``."""
    import types

    from drake_quad_experiments.common import Claim, StudyResult

    def run(output, *, smoke, executor):
        (output.folder / "fig.png").write_bytes(b"png")
        output.files.append(output.folder / "fig.png")
        return StudyResult(output.name, numbers={"value": value},
                           claims=[Claim(0, f"{output.name} finding", "linear", f"measured {value}", True)])
    return types.SimpleNamespace(run=run)


def test_only_keeps_the_other_studies_in_the_report(tmp_path, monkeypatch, capsys):
    from drake_quad_experiments import reproduce as rp
    out, replays = tmp_path / "results", tmp_path / "r"
    monkeypatch.setattr(rp, "_module", lambda name: _fake_study(1))
    rp.reproduce(out, smoke=True, workers=1, only=["fig03_terminal_set", "fig10_compute_time"], replays=replays)
    monkeypatch.setattr(rp, "_module", lambda name: _fake_study(2))
    rp.reproduce(out, smoke=True, workers=1, only=["fig03_terminal_set"], replays=replays)
    report = (out / "REPORT.md").read_text()
    assert "fig03_terminal_set finding measured 2" in report
    assert "fig10_compute_time finding measured 1" in report  # kept from the first run
    assert "This run re-ran fig03_terminal_set" in report
    assert "[fig.png](fig10_compute_time/fig.png)" in report
    summary = json.loads((out / "summary.json").read_text())
    assert {k: v["numbers"] for k, v in summary["studies"].items()} == {
        "fig03_terminal_set": {"value": 2}, "fig10_compute_time": {"value": 1}}
    # A full run does not mix in a smoke run's numbers.
    rp.reproduce(out, smoke=False, workers=1, only=["fig03_terminal_set"], replays=replays)
    assert "fig10_compute_time finding" not in (out / "REPORT.md").read_text()
    assert "is from a smoke run" in capsys.readouterr().err

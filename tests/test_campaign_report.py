"""What a campaign writes (drake_quad/campaign/report.py): readable figures, worst.yaml's criterion.

The figures are drawn from a synthetic campaign (no flights): 400 records whose metrics span
many decades, infinite settling times, a categorical and a vector field, large coordinates."""

import math

import numpy as np
import pytest
from figure_layout import layout_problems

from drake_quad.campaign import report
from drake_quad.campaign.records import FLIGHT_METRICS, CampaignRun
from drake_quad.campaign.spec import CampaignSpec

SPEC = """
base: {duration: 2.0, controller: {mpc: {horizon: 5, terminal: cost}}}
count: 400
seed: 3
vary:
  plant_errors.mass_scale: {uniform: [0.7, 1.3]}
  plant_errors.inertia_scale: {uniform: [0.5, 2.0]}
  disturbance.wind_force: {uniform: [[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0]]}
  initial_position: {uniform: [[-1000.0, -1.0, 0.0], [3000.0, 3.0, 2.0]]}
  seed: {uniform: [0, 1000000]}
  controller.mpc.horizon: {choice: [5, 10, 20, 40]}
  disturbance.model: {grid: [output, input]}
"""


def synthetic_run(text=SPEC, seed=0) -> CampaignRun:
    spec = CampaignSpec.loads(text)
    flights = spec.flights()
    rng = np.random.default_rng(seed)
    records = []
    for f in flights:
        r = {m: float(rng.lognormal(0, 3)) for m in FLIGHT_METRICS}
        r.update(final_error=float(10 ** rng.uniform(-6, 3)), solve_time_p99=float(rng.uniform(1e-4, 3e-3)),
                 settling_time=math.inf if rng.uniform() < 0.3 else float(rng.uniform(0, 10)),
                 fallback_count=int(rng.integers(0, 2000)), max_tilt=float(rng.uniform(0, 1.6)))
        verdict = str(rng.choice(["ok", "degraded", "failed"]))
        r.update(index=f.index, verdict=verdict, reasons=[] if verdict == "ok" else ["tumbled"], reason_texts=[],
                 error="", wall_time=0.1)
        records.append(r)
    return CampaignRun(spec=spec, records=records, flights=flights, seconds=1.0)


@pytest.fixture(scope="module")
def run():
    return synthetic_run()


def _figures(run):
    columns = report.analysis_columns(run)
    yield "histograms", report.plot_histograms(run)
    yield "success_rate", report.plot_success_rates(run, columns)
    for v in run.spec.vary:
        if any(c["field"] == v.field for c in columns.values()):
            yield f"vs_{v.field}", report.plot_against_field(run, v.field, columns)


def test_no_figure_clips_a_title_or_overlaps_its_tick_labels(run):
    """Issue 20: the vs_<field>.png titles were clipped and histograms.png's tick labels overlapped."""
    names = []
    for name, fig in _figures(run):
        names.append(name)
        assert layout_problems(fig) == [], name
    assert len(names) == 9


def test_the_layout_check_sees_a_clipped_title_and_overlapping_labels():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.set_xticks(range(10), [f"label number {i}" for i in range(10)])
    fig.suptitle("a title far too long for a figure only three inches wide, which is clipped at both sides")
    problems = layout_problems(fig)
    assert any(p.startswith("clipped: 'a title far too long") for p in problems)
    assert any("x tick labels overlap" in p for p in problems)


def test_solve_times_are_drawn_in_ms(run):
    fig = report.plot_histograms(run)
    ax = [a for a in fig.axes if a.get_title() == "solve_time_p99"][0]
    assert ax.get_xlabel() == "solve_time_p99 (ms)" and ax.get_xlim()[1] < 5.0


def test_worst_yaml_states_its_criterion_and_follows_the_main_metric(run, tmp_path):
    """Issue 20: worst.yaml did not say what "worst" means. For a fixed target the main metric is
    the final error; for a path, the RMSE along it."""
    assert report.main_metric(run.spec) == "final_error"
    summary = report.summarize(run)
    worst = summary["worst"]
    failed = [r for r in run.records if r["verdict"] == "failed"]
    assert worst["index"] == max(failed, key=lambda r: r["final_error"])["index"]
    assert worst["criterion"] == report.worst_criterion(run.spec) and summary["main_metric"] == "final_error"
    run.summary = summary
    text = report._worst_yaml(run, worst["position"]).decode()
    header = " ".join(line[2:] for line in text.splitlines() if line.startswith("# "))
    assert ("Worst means the most severe verdict (failed, then degraded, then ok), then the largest final_error "
            "(a flight that did not end normally counts as infinitely far), then the lowest index.") in header
    path_run = synthetic_run(SPEC.replace("base: {duration: 2.0,", "base: {duration: 2.0, path: {shape: helix},"))
    assert report.main_metric(path_run.spec) == "rmse"
    failed = [r for r in path_run.records if r["verdict"] == "failed"]
    assert report.summarize(path_run)["worst"]["index"] == max(failed, key=lambda r: r["rmse"])["index"]
    assert "then the largest rmse" in report.worst_criterion(path_run.spec)

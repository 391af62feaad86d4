"""What a campaign writes: flights.csv, campaign.json, figures and worst.yaml.

Files (in the campaign's output folder):

* ``flights.csv`` — one row per flight, by index: ``index``, every varied field
  (vectors as ``field[0]``, ``field[1]``, …), the flight's metrics (FLIGHT_METRICS:
  m, s, rad, counts), ``verdict``, ``reasons`` (joined by ";"), ``error`` (the
  exception of a flight that raised) and ``wall_time`` (s). Floats are written with
  ``repr`` (they read back bit for bit); "inf" is a flight that never settled,
  "nan" a metric a failed flight does not have.
* ``campaign.json`` — the spec (its base Scenario in full), its fingerprint, the
  versions of the software, what ran the flights, the wall time, and ``summary``
  (see summarize): the success rate, percentiles of the main metrics, the success
  rate against each varied field, and the worst flight.
* ``histograms.png`` — the main metrics' distributions, stacked by verdict;
  ``vs_<field>.png`` — each main metric against each varied field (every
  component of a vector, and its norm); ``success_rate.png`` — the share of ok,
  degraded and failed flights against each varied field.
* ``worst.yaml`` — the worst flight's Scenario, which ``drake-quad fly --scenario
  worst.yaml`` flies again: the most severe verdict (failed, then degraded, then ok), then
  the largest value of the campaign's main metric (``main_metric``: the final error for a
  fixed target, the RMSE for a path; a flight that did not end normally counts as
  infinitely far), then the lowest index. Its header says so, and why it is the worst.
* ``journal.jsonl`` — every flight's record, one JSON line each (drake_quad.campaign.run
  writes it as the flights finish; ``--resume`` reads it).
"""

from __future__ import annotations

import csv
import io
import json
import math
import textwrap
import time
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump

from drake_quad.campaign.records import FLIGHT_METRICS, VERDICTS, CampaignRun
from drake_quad.evaluation.machine import machine_info
from drake_quad.io.result_files import atomic_write_bytes, jsonable

__all__ = [
    "MAIN_METRICS",
    "analysis_columns",
    "boundary",
    "flight_table",
    "main_metric",
    "summarize",
    "summary_lines",
    "worst_index",
    "write_outputs",
]

MAIN_METRICS = ("final_error", "rmse", "settling_time", "max_tilt", "fallback_count", "solve_time_p99")
_UNITS = {"final_error": "m", "final_output_error": "m", "rmse": "m", "max_error": "m", "settling_time": "s",
          "max_tilt": "rad", "fallback_count": "ticks", "solver_failures": "ticks", "solve_time_median": "s",
          "solve_time_p99": "s", "max_angle_violation": "rad", "max_input_violation": ""}
_PERCENTILES = (5, 25, 50, 75, 95, 99)
_COLORS = {"ok": "tab:green", "degraded": "tab:orange", "failed": "tab:red"}
_MAX_BINS = 8


# -- the table ----------------------------------------------------------------------------------

def _value_columns(run: CampaignRun) -> list[tuple[str, str, int | None]]:
    """(column name, field, component or None) for every varied field."""
    columns = []
    first = run.flights[0].values if run.flights else {}
    for v in run.spec.vary:
        value = first.get(v.field)
        if isinstance(value, tuple):
            columns += [(f"{v.field}[{k}]", v.field, k) for k in range(len(value))]
        else:
            columns.append((v.field, v.field, None))
    return columns


def flight_table(run: CampaignRun) -> tuple[list[str], list[list]]:
    """flights.csv's header and rows (Python values)."""
    value_columns = _value_columns(run)
    header = (["index"] + [c for c, _, _ in value_columns] + list(FLIGHT_METRICS)
              + ["verdict", "reasons", "error", "wall_time"])
    rows = []
    for flight, record in zip(run.flights, run.records):
        values = [flight.values[f] if k is None else flight.values[f][k] for _, f, k in value_columns]
        rows.append([flight.index] + values + [record[m] for m in FLIGHT_METRICS]
                    + [record["verdict"], ";".join(record.get("reasons", ())), record.get("error", ""),
                       record.get("wall_time", math.nan)])
    return header, rows


def _cell(value) -> str:
    if isinstance(value, float):
        return repr(value)  # 'inf', 'nan', and every float bit for bit
    return str(value)


def _csv_bytes(header, rows) -> bytes:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([[_cell(x) for x in row] for row in rows])
    return buffer.getvalue().encode()


# -- the numbers ----------------------------------------------------------------------------------

def analysis_columns(run: CampaignRun) -> dict[str, dict]:
    """The varied values as columns for the summary and figures: every scalar field,
    every component of a vector field that varies, and each vector's norm ``|field|``.
    Each: {"values": array or list, "categorical": bool, "field": dotted field}."""
    out = {}
    for name, field, k in _value_columns(run):
        values = [f.values[field] if k is None else f.values[field][k] for f in run.flights]
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)
        distinct = len(set(values))
        if distinct <= 1:
            continue  # a component that the distribution keeps fixed
        categorical = not numeric or distinct <= _MAX_BINS
        out[name] = {"values": np.asarray(values, float) if numeric else values, "categorical": categorical,
                     "field": field}
    for v in run.spec.vary:
        first = run.flights[0].values.get(v.field) if run.flights else None
        if isinstance(first, tuple) and len(first) > 1:
            norms = np.array([np.linalg.norm(f.values[v.field]) for f in run.flights])
            if len(set(norms.tolist())) > 1:
                out[f"|{v.field}|"] = {"values": norms, "categorical": len(set(norms.tolist())) <= _MAX_BINS,
                                       "field": v.field}
    return out


def _bins(column: dict, n: int):
    """(labels, bin index per flight, edges or None)."""
    values = column["values"]
    if column["categorical"]:
        labels = sorted(set(values.tolist() if isinstance(values, np.ndarray) else values), key=str)
        if isinstance(values, np.ndarray):
            labels = sorted(labels)
        where = {x: i for i, x in enumerate(labels)}
        seq = values.tolist() if isinstance(values, np.ndarray) else values
        return [_fmt(x) for x in labels], np.array([where[x] for x in seq]), None
    nbins = int(min(_MAX_BINS, max(2, n // 10)))
    edges = np.linspace(float(np.min(values)), float(np.max(values)), nbins + 1)
    index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, nbins - 1)
    labels = [f"[{_fmt(a)}, {_fmt(b)}]" for a, b in zip(edges[:-1], edges[1:])]
    return labels, index, edges


def _fmt(x) -> str:
    if isinstance(x, float):
        return f"{x:.3g}"
    return str(x)


def _rates_by_bin(column: dict, verdicts: list[str]) -> dict:
    labels, index, edges = _bins(column, len(verdicts))
    verdicts = np.asarray(verdicts)
    rows = {"bins": labels, "flights": [], **{f"{v}_rate": [] for v in VERDICTS}}
    if edges is not None:
        rows["edges"] = edges.tolist()
    for b in range(len(labels)):
        mine = verdicts[index == b]
        rows["flights"].append(int(len(mine)))
        for v in VERDICTS:
            rows[f"{v}_rate"].append(float(np.mean(mine == v)) if len(mine) else math.nan)
    return rows


def _nominal(run: CampaignRun, column: str, info: dict) -> float | None:
    """The base scenario's value of an analysis column (a start position left unset is
    the origin, where closed_loop starts a fixed-target flight)."""
    field = info["field"]
    value = run.spec.base
    for part in field.split("."):
        value = getattr(value, part, None) if value is not None else None
    first = run.flights[0].values[field] if run.flights else None
    if value is None and isinstance(first, tuple):
        value = (0.0,) * len(first)
    if value is None or isinstance(value, (str, bool)):
        return None
    if column.startswith("|"):
        return float(np.linalg.norm(value))
    if column.endswith("]"):
        return float(value[int(column[column.rindex("[") + 1:-1])])
    return float(value)


def boundary(values, verdicts, nominal: float, bad=("failed",), *, window: int | None = None) -> dict:
    """Where along one varied column flights start failing, on each side of the base's
    value ``nominal``: the value beyond which most neighbouring flights are bad.

    The flights are sorted by the column; each run of ``window`` consecutive flights
    (default max(10, n/8)) has a share of verdicts in ``bad`` and a centre (its median
    value). On each side of ``nominal`` the boundary is the centre of the innermost run
    such that it and every run farther out have a bad share ≥ 0.5 ("beyond here, most
    flights are bad"); None when the outermost run is mostly fine. A single unlucky run
    in the middle of the range is not a boundary.

    Returns nominal, below, above, from_nominal (True when the run nearest the nominal
    value is already part of a bad stretch: bad everywhere sampled on that side),
    share_at_nominal, sampled ([min, max]), window, bad_flights, bad.

    It is a 1-D view of a joint campaign: it finds the fields that drive the failures
    on their own (a field whose failures come from the other fields shows none).
    """
    x = np.asarray(values, float)
    is_bad = np.isin(np.asarray(verdicts), bad).astype(float)
    n = len(x)
    out = {"nominal": nominal, "bad": list(bad), "bad_flights": int(is_bad.sum()), "below": None, "above": None,
           "from_nominal": False, "share_at_nominal": None,
           "sampled": [float(x.min()), float(x.max())] if n else None}
    if not n:
        return out
    w = int(min(n, window or max(10, n // 8)))
    order = np.argsort(x, kind="stable")
    xs, bs = x[order], is_bad[order]
    share = np.convolve(bs, np.ones(w) / w, mode="valid")  # runs [i, i + w)
    centre = np.array([np.median(xs[i:i + w]) for i in range(len(share))])
    here = int(np.argmin(np.abs(centre - nominal)))
    out.update(window=w, share_at_nominal=float(share[here]))
    for side, runs in (("below", [j for j in range(len(share)) if centre[j] <= nominal]),
                       ("above", [j for j in reversed(range(len(share))) if centre[j] >= nominal])):
        # runs: outermost first; walk inward while most flights are bad
        inner = None
        for j in runs:
            if share[j] < 0.5:
                break
            inner = j
        if inner is not None:
            out[side] = float(centre[inner])
            out["from_nominal"] |= inner == here
    return out


def _boundaries(run: CampaignRun, columns: dict, verdicts: list[str]) -> dict:
    out = {}
    for name, info in columns.items():
        nominal = _nominal(run, name, info)
        if info["categorical"] and not isinstance(info["values"], np.ndarray) or nominal is None:
            continue
        out[name] = {"failed": boundary(info["values"], verdicts, nominal, ("failed",)),
                     "not_ok": boundary(info["values"], verdicts, nominal, ("failed", "degraded"))}
    return out


def main_metric(spec) -> str:
    """The metric a campaign's flights are ranked by after their verdicts: "rmse" (m, the
    error along the whole reference) when the base scenario follows a path, else
    "final_error" (m, how far from the target the flight ended: what the verdicts of a
    point-to-point flight judge)."""
    return "rmse" if spec.base.path is not None else "final_error"


def worst_criterion(spec) -> str:
    """The rule ``worst_index`` applies, in words."""
    return (f"the most severe verdict (failed, then degraded, then ok), then the largest {main_metric(spec)} "
            "(a flight that did not end normally counts as infinitely far), then the lowest index")


def worst_index(run: CampaignRun) -> int | None:
    """The position in ``run.records`` of the worst flight (``worst_criterion``)."""
    if not run.records:
        return None
    metric = main_metric(run.spec)

    def key(k):
        record = run.records[k]
        e = record.get(metric)
        e = math.inf if e is None or math.isnan(e) else e
        return (VERDICTS.index(record["verdict"]) if record["verdict"] in VERDICTS else len(VERDICTS), e,
                -record["index"])

    return max(range(len(run.records)), key=key)


def _stats(values) -> dict:
    x = np.asarray([v for v in values if v is not None and not math.isnan(v)], float)
    if not len(x):
        return {"flights": 0}
    out = {"flights": int(len(x)), "mean": float(np.mean(x)) if np.all(np.isfinite(x)) else math.inf,
           "min": float(np.min(x)), "max": float(np.max(x)), "infinite": int(np.sum(np.isinf(x)))}
    # Observed values (inverted CDF), not interpolated: "never" (inf) stays inf.
    out.update({f"p{p}": float(np.percentile(x, p, method="inverted_cdf")) for p in _PERCENTILES})
    return out


def summarize(run: CampaignRun) -> dict:
    """campaign.json's summary: counts and rates of each verdict, percentiles of the
    main metrics (over the flights that did not raise), the rates per bin of each
    varied field, the failure boundary along each numeric varied field (``boundary``,
    for the verdict "failed" and for "not ok"),
    reason counts, the worst flight.
    Percentiles are observed values (the inverted CDF), so that a flight that never
    settled (inf) does not turn a percentile into NaN."""
    n = len(run.records)
    verdicts = [r["verdict"] for r in run.records]
    counts = {v: verdicts.count(v) for v in VERDICTS}
    flown = [r for r in run.records if not r.get("error")]
    reasons: dict[str, int] = {}
    for r in run.records:
        for reason in r.get("reasons", ()):
            reasons[reason] = reasons.get(reason, 0) + 1
    columns = analysis_columns(run)
    worst = worst_index(run)
    summary = {
        "flights": n, **counts, "raised": n - len(flown),
        "success_rate": counts["ok"] / n if n else math.nan,
        "degraded_rate": counts["degraded"] / n if n else math.nan,
        "failure_rate": counts["failed"] / n if n else math.nan,
        "metrics": {m: {"unit": _UNITS.get(m, ""), **_stats([r[m] for r in flown])} for m in MAIN_METRICS},
        "reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "by_field": {name: _rates_by_bin(c, verdicts) for name, c in columns.items()},
        "boundary": _boundaries(run, columns, verdicts),
    }
    if worst is not None:
        record = run.records[worst]
        metric = main_metric(run.spec)
        summary["worst"] = {"index": record["index"], "position": worst, "verdict": record["verdict"],
                            "reasons": record.get("reasons", []), "criterion": worst_criterion(run.spec),
                            "metric": metric, metric: record[metric],
                            "final_error": record["final_error"], "error": record.get("error", ""),
                            "values": run.flights[worst].values}
    summary["main_metric"] = main_metric(run.spec)
    return summary


def summary_lines(run: CampaignRun) -> list[str]:
    """The summary ``drake-quad campaign`` prints."""
    s, n = run.summary, len(run.records)
    engine = run.executor.get("engine", "?")
    where = {"serial": "in one flight process, without Dask",
             "dask": f"on Dask ({run.executor.get('workers')} workers"
             + (", local cluster)" if run.executor.get("local_cluster") else f" at {run.executor.get('scheduler')})")}
    flown = n - run.resumed
    if engine == "none":
        lines = [f"drake-quad campaign: {run.out} already holds this spec's complete campaign ({n} flights); "
                 "nothing was flown"]
    else:
        lines = [f"drake-quad campaign: {n} flights ({flown} flown in {run.seconds:.1f} s "
                 f"{where.get(engine, engine)}" + (f", {run.resumed} from the journal" if run.resumed else "")
                 + f") in {run.out}"]
    lines.append(f"  ok {100 * s['success_rate']:.1f} %, degraded {100 * s['degraded_rate']:.1f} %, "
                 f"failed {100 * s['failure_rate']:.1f} % ({s['raised']} did not end normally)")
    for metric in ("final_error", "rmse", "settling_time", "max_tilt"):
        m = s["metrics"].get(metric, {})
        if m.get("flights"):
            lines.append(f"  {metric:<14} median {m['p50']:.3g}, p95 {m['p95']:.3g}, max {m['max']:.3g} {m['unit']}")
    worst = s.get("worst")
    if worst:
        why = ", ".join(worst["reasons"]) or "no reasons"
        lines.append(f"  worst: flight {worst['index']} ({worst['verdict']}: {why}; the most severe verdict, then "
                     f"the largest {worst['metric']}), scenario in {run.out / 'worst.yaml'}")
    return lines


# -- the figures --------------------------------------------------------------------------------

def _figure(nrows: int, ncols: int, *, width: float, height: float):
    from drake_quad.viz.figures import new_figure  # matplotlib is imported only when figures are drawn

    return new_figure(nrows, ncols, width=width, row_height=height / nrows)


def _suptitle(fig, text: str) -> None:
    """A figure title wrapped to the figure's width (a long one was clipped at both sides)."""
    chars = max(30, int(fig.get_figwidth() * 13))
    fig.suptitle(textwrap.fill(text, chars), fontsize=9)


def _few_ticks(ax, axis: str = "x") -> None:
    """At most 5 major tick labels on a linear axis, 6 on a log one (no minor labels): the
    labels of a busy axis overlapped."""
    from matplotlib.ticker import LogLocator, MaxNLocator, NullFormatter

    target = ax.xaxis if axis == "x" else ax.yaxis
    if target.get_scale() == "log":
        target.set_major_locator(LogLocator(numticks=6))
        target.set_minor_formatter(NullFormatter())
    else:
        target.set_major_locator(MaxNLocator(nbins=5))


# Metrics drawn in another unit than the records' (solve times in ms, not s).
_SHOWN = {"solve_time_p99": (1e3, "ms"), "solve_time_median": (1e3, "ms")}


def _shown(metric: str) -> tuple[float, str]:
    return _SHOWN.get(metric, (1.0, _UNITS.get(metric, "")))


def _metric_values(run: CampaignRun, metric: str) -> np.ndarray:
    """The metric of every flight in the unit it is drawn in (``_shown``)."""
    return _shown(metric)[0] * np.array([r[metric] if r[metric] is not None else math.nan for r in run.records],
                                        float)


def plot_histograms(run: CampaignRun):
    """The main metrics' histograms, stacked by verdict."""
    fig, axes = _figure(2, 3, width=12.0, height=6.4)
    verdicts = np.array([r["verdict"] for r in run.records])
    for ax, metric in zip(axes.flat, MAIN_METRICS):
        x = _metric_values(run, metric)
        finite = np.isfinite(x)
        never = int(np.sum(np.isinf(x)))
        log = metric in ("final_error",) and np.any(x[finite] > 0)
        data = x[finite]
        if log:
            data = np.maximum(data, 1e-12)
            bins = np.logspace(np.log10(data.min()), np.log10(data.max()) + 1e-9, 25) if len(data) else 10
            ax.set_xscale("log")
        else:
            bins = 25 if len(data) and np.ptp(data) > 0 else 5
        stacks = [np.maximum(x[finite & (verdicts == v)], 1e-12) if log else x[finite & (verdicts == v)]
                  for v in VERDICTS]
        ax.hist(stacks, bins=bins, stacked=True, color=[_COLORS[v] for v in VERDICTS], label=list(VERDICTS))
        unit = _shown(metric)[1]
        extra = f"; {never} never" if never else ""
        ax.set(title=f"{metric}{extra}", xlabel=f"{metric} ({unit})" if unit else metric, ylabel="flights")
        ax.grid(alpha=0.3)
        _few_ticks(ax, "x")
    axes[0][0].legend(fontsize=8)
    _suptitle(fig, f"{len(run.records)} flights: {_rate_line(run)}")
    return fig


def _rate_line(run: CampaignRun) -> str:
    n = max(1, len(run.records))
    counts = {v: sum(r["verdict"] == v for r in run.records) for v in VERDICTS}
    return ", ".join(f"{v} {100 * counts[v] / n:.1f} %" for v in VERDICTS)


_SCATTER_METRICS = ("final_error", "rmse", "settling_time", "max_tilt")


def plot_against_field(run: CampaignRun, field: str, columns: dict):
    """Each of the main metrics against one varied field (a column per component and
    the norm for a vector), points colored by verdict."""
    mine = [(name, c) for name, c in columns.items() if c["field"] == field]
    fig, axes = _figure(len(_SCATTER_METRICS), len(mine), width=max(4.5, 3.4 * len(mine)),
                        height=1.0 + 2.1 * len(_SCATTER_METRICS))
    verdicts = np.array([r["verdict"] for r in run.records])
    rng = np.random.default_rng(0)  # jitter of categorical x positions only
    for j, (name, column) in enumerate(mine):
        labels, index, _ = _bins(column, len(verdicts)) if column["categorical"] else (None, None, None)
        if column["categorical"]:
            x = index + rng.uniform(-0.2, 0.2, len(index))
        else:
            x = column["values"]
        for i, metric in enumerate(_SCATTER_METRICS):
            ax = axes[i][j]
            y = _metric_values(run, metric)
            top = np.nanmax(y[np.isfinite(y)]) if np.any(np.isfinite(y)) else 1.0
            shown = np.where(np.isinf(y), top * 1.05 if top > 0 else 1.0, y)  # "never" drawn at the top
            for v in VERDICTS:
                sel = verdicts == v
                if sel.any():
                    ax.scatter(x[sel], shown[sel], s=9, color=_COLORS[v], label=v, alpha=0.75, linewidths=0)
            if metric == "final_error" and np.any(y[np.isfinite(y)] > 0):
                ax.set_yscale("log")
            if column["categorical"]:
                ax.set_xticks(range(len(labels)), labels, fontsize=7, rotation=30 if len(labels) > 4 else 0)
            else:
                _few_ticks(ax, "x")
            _few_ticks(ax, "y")
            unit = _shown(metric)[1]
            ax.set(ylabel=f"{metric} ({unit})" if unit else metric)
            if i == len(_SCATTER_METRICS) - 1:
                ax.set_xlabel(name)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    _suptitle(fig, f"metrics against {field} ({len(run.records)} flights; 'never' settled drawn at the top)")
    return fig


def plot_success_rates(run: CampaignRun, columns: dict):
    """The share of ok / degraded / failed flights per bin of each varied field."""
    names = list(columns)
    ncols = min(3, max(1, len(names)))
    nrows = max(1, math.ceil(len(names) / ncols))
    fig, axes = _figure(nrows, ncols, width=4.3 * ncols, height=0.6 + 2.6 * nrows)
    verdicts = [r["verdict"] for r in run.records]
    for ax, name in zip(axes.flat, names):
        rates = _rates_by_bin(columns[name], verdicts)
        pos = np.arange(len(rates["bins"]))
        bottom = np.zeros(len(pos))
        for v in VERDICTS:
            share = np.nan_to_num(np.asarray(rates[f"{v}_rate"], float))
            ax.bar(pos, share, bottom=bottom, color=_COLORS[v], label=v, width=0.8)
            bottom += share
        ax.set_xticks(pos, rates["bins"], rotation=90, fontsize=6)
        ax.set(title=name, ylim=(0, 1.05), ylabel="share of flights")
        for p, count in zip(pos, rates["flights"]):
            ax.text(p, 1.01, str(count), ha="center", fontsize=6)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    if names:
        axes[0][0].legend(fontsize=7, loc="lower left")
    _suptitle(fig, f"verdicts against each varied field (numbers: flights per bin); overall {_rate_line(run)}")
    return fig


# -- writing ------------------------------------------------------------------------------------

def _worst_yaml(run: CampaignRun, position: int) -> bytes:
    record, flight = run.records[position], run.flights[position]
    index, metric = record["index"], main_metric(run.spec)
    criterion = textwrap.wrap(f"Worst means {worst_criterion(run.spec)}.", 96)
    lines = [f"# The worst flight of the campaign {run.spec.source or ''} (fingerprint "
             f"{run.spec.fingerprint()[:12]}…): flight {index},",
             f"# verdict {record['verdict']} ({', '.join(record.get('reasons', ())) or 'no reasons'}), "
             f"{metric} {record[metric]!r} m.",
             *(f"# {line}" for line in criterion),
             f"# Varied: {', '.join(f'{k} = {v!r}' for k, v in flight.values.items()) or 'nothing'}",
             "# Fly it again: drake-quad fly --scenario worst.yaml --out DIR"]
    if record.get("error"):
        lines.append(f"# It raised: {record['error'][:300]}".replace("\n", " "))
    return ("\n".join(lines) + "\n" + yaml_dump(flight.scenario.to_dict())).encode()


def write_outputs(folder: Path, run: CampaignRun, *, figures: bool | str = True) -> list[Path]:
    """Write every output of ``run`` into ``folder`` (each file whole); sets run.summary.

    figures: True or "all" (every figure), "summary" (histograms.png and
    success_rate.png only), False (none)."""
    if figures not in (True, False, "all", "summary"):
        raise ValueError(f"figures: must be True, False, 'all' or 'summary'; got {figures!r}")
    from drake_quad.viz.figures import save_figure

    folder = Path(folder)
    written = [atomic_write_bytes(folder / "flights.csv", _csv_bytes(*flight_table(run)))]
    run.summary = summarize(run)
    worst = run.summary.get("worst", {}).get("position")
    if worst is not None:
        written.append(atomic_write_bytes(folder / "worst.yaml", _worst_yaml(run, worst)))
    if figures and run.records:
        columns = analysis_columns(run)
        written.append(save_figure(plot_histograms(run), folder / "histograms.png", dpi=100))
        for v in run.spec.vary if figures != "summary" else ():
            if any(c["field"] == v.field for c in columns.values()):
                written.append(save_figure(plot_against_field(run, v.field, columns), folder / f"vs_{v.field}.png",
                                           dpi=100))
        if columns:
            written.append(save_figure(plot_success_rates(run, columns), folder / "success_rate.png", dpi=100))
    info = {
        "spec": run.spec.to_dict(), "source": run.spec.source, "fingerprint": run.spec.fingerprint(),
        "versions": machine_info(), "executor": run.executor, "wall_time": run.seconds,
        "flights_per_second": (len(run.records) - run.resumed) / run.seconds if run.seconds > 0 else None,
        "resumed_flights": run.resumed, "written_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "summary": run.summary,
        "files": sorted([p.name for p in written] + ["campaign.json"]
                        + (["journal.jsonl"] if (folder / "journal.jsonl").exists() else [])),
    }
    written.append(atomic_write_bytes(folder / "campaign.json",
                                      json.dumps(jsonable(info), indent=2, sort_keys=True).encode()))
    return written

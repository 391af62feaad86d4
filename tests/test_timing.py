"""Summary statistics of durations (drake_quad/evaluation/timing.py) and the machine they
were measured on (drake_quad/evaluation/machine.py)."""

import os

import numpy as np
import pytest

import drake_quad
from drake_quad.evaluation.machine import PACKAGES, machine_info
from drake_quad.evaluation.timing import timing_stats


def test_timing_stats_closed_form():
    seconds = np.arange(1, 101) * 1e-3  # 1…100 ms
    s = timing_stats(seconds)
    assert s == {"median_ms": pytest.approx(50.5), "p95_ms": pytest.approx(95.05), "max_ms": pytest.approx(100.0),
                 "mean_ms": pytest.approx(50.5), "min_ms": pytest.approx(1.0), "samples": 100}
    assert timing_stats([2e-6], unit="us") == {"median_us": pytest.approx(2.0), "p95_us": pytest.approx(2.0),
                                              "max_us": pytest.approx(2.0), "mean_us": pytest.approx(2.0),
                                              "min_us": pytest.approx(2.0), "samples": 1}


@pytest.mark.parametrize("bad, field", [((1.0,), "unit"), ((), "seconds")])
def test_timing_stats_refuses_what_it_cannot_summarize(bad, field):
    with pytest.raises(ValueError, match=f"^{field}"):
        timing_stats(bad, unit="minutes" if field == "unit" else "ms")


def test_machine_info_names_the_machine_and_every_package():
    info = machine_info()
    assert info["cores"] == os.cpu_count() and info["python"] and info["platform"] and info["machine"]
    assert info["drake_quad"] == drake_quad.__version__ and info["drake"] and info["numpy"] == np.__version__
    assert set(PACKAGES) <= set(info)
    assert machine_info(("no-such-package-here",))["no-such-package-here"] is None

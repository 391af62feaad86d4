"""The machine and the software a measurement ran on, for the records of benchmarks,
studies and campaigns."""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = ["PACKAGES", "machine_info"]

# The distributions whose versions are recorded (besides drake-quad itself).
PACKAGES = ("drake", "numpy", "scipy", "matplotlib", "osqp", "daqp", "clarabel", "cvxpy", "dask", "distributed")


def _version(distribution: str) -> str | None:
    try:
        return version(distribution)
    except PackageNotFoundError:
        return None


def _cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ("" where there is none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def machine_info(packages=PACKAGES) -> dict:
    """The machine and software, JSON-ready, in one flat dict.

    Keys: platform, machine (e.g. "x86_64"), cpu (model name, "" if unknown), cores,
    python, drake_quad, and one per name of ``packages``: its installed version, or
    None when it is not installed.
    """
    info = {"platform": platform.platform(), "machine": platform.machine(), "cpu": _cpu_model(),
            "cores": os.cpu_count(), "python": platform.python_version(), "drake_quad": _version("drake-quad")}
    info.update({name: _version(name) for name in packages})
    return info

"""Flight functions that misbehave, for the campaign's fault-isolation tests.

Module-level, so that flight processes and Dask workers import them by name (they get the
test process's sys.path). Each flies the flight normally unless its index is one of FAULTS.
"""

from __future__ import annotations

import os
import resource
import signal
import time

import numpy as np

from drake_quad.campaign.run import fly_flight


class OddInterrupt(BaseException):
    """Not an Exception: what a careless library might raise."""


def _raise(exc):
    raise exc


FAULTS = {
    1: lambda: _raise(RuntimeError("integrator exploded (test)")),
    2: lambda: _raise(SystemExit("Failure at external/drake+/math/discrete_algebraic_riccati_equation.cc:62 in "
                                 "DiscreteAlgebraicRiccatiEquation(): condition 'IsDetectable(A, C)' failed.")),
    3: lambda: _raise(OddInterrupt("a BaseException (test)")),
    4: lambda: _raise(KeyboardInterrupt()),
    5: lambda: os.kill(os.getpid(), signal.SIGKILL),
    6: lambda: os._exit(3),
    7: lambda: time.sleep(3600),
    8: lambda: _exhaust_memory(),
}
EXPECTED = {  # index: (reason, start of the error)
    1: ("raised", "RuntimeError: integrator exploded (test) (at campaign_faults.py:"),
    2: ("raised", "SystemExit: Failure at external/drake+/math/discrete_algebraic_riccati_equation.cc:62"),
    3: ("raised", "OddInterrupt: a BaseException (test)"),
    4: ("raised", "KeyboardInterrupt: "),
    5: ("killed", "the flight's process was killed by SIGKILL (9; the kernel's out-of-memory killer sends it too) "
                  "before the flight ended"),
    6: ("killed", "the flight's process exited with code 3 before the flight ended"),
    7: ("time_limit", "the flight did not end within its time limit of"),
    8: ("raised", "MemoryError"),
}


def _exhaust_memory():
    """Run out of memory for real: cap this process's address space 300 MB above what it
    uses, then allocate 2 GB (MemoryError; the out-of-memory killer's SIGKILL is case 5)."""
    with open("/proc/self/statm") as f:
        used = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    before = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (used + 300 * 2**20, before[1]))
    try:
        blocks = [np.ones(2**27) for _ in range(2)]  # 2 × 1 GiB
    finally:
        resource.setrlimit(resource.RLIMIT_AS, before)  # the process flies on
    return len(blocks)


def every_fault(index, scenario):
    """Flight ``index`` misbehaves as FAULTS[index] says, if it is there."""
    fault = FAULTS.get(index)
    if fault is not None:
        fault()
    return fly_flight(index, scenario)


def kills_its_worker(index, scenario):
    """Flight 2 kills the process that runs the flight process (a Dask worker), as an
    out-of-memory kill of the worker would."""
    if index == 2:
        os.kill(os.getppid(), signal.SIGKILL)
        time.sleep(60)
    return fly_flight(index, scenario)


def counted(index, scenario):
    """fly_flight, and one line per flight in the file $DRAKE_QUAD_TEST_FLOWN (which flights flew)."""
    with open(os.environ["DRAKE_QUAD_TEST_FLOWN"], "a") as f:
        f.write(f"{index}\n")
    return fly_flight(index, scenario)


def flown(path) -> list[int]:
    try:
        return [int(x) for x in open(path).read().split()]
    except FileNotFoundError:
        return []

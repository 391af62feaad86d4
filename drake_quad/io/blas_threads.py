"""One BLAS thread for a flight's small matrices, unless the user says otherwise.

Every matrix of a flight is small (12×12 models, a condensed QP of a few dozen rows, a batch
of 17×17 exponentials). OpenBLAS splits such products over threads, and on a loaded machine
those threads wait for each other: measured here, a re-condensing took 63 ms instead of
0.5 ms and the ZOH linearization of a reference 0.4–0.8 s instead of 15 ms
(docs/performance.md, "BLAS threads"). ``single_blas_thread`` limits the BLAS libraries
numpy and scipy loaded to one thread for a block of code and restores them afterwards, so
that the limit holds for a flight without changing the rest of the user's process:

    with single_blas_thread():
        ...                                   # build and fly

    @single_blas_thread()                     # or as a decorator
    def build_closed_loop(...): ...

The environment variable ``DRAKE_QUAD_BLAS_THREADS`` (read on every use) overrides it: a
positive integer is the thread limit instead of 1; ``default`` (or ``0``) leaves BLAS as it
is. Anything else is a ConfigError naming the variable. Nested uses cost nothing: only
the outermost one changes the limits (about 0.1 ms to set and to restore).
"""

from __future__ import annotations

import contextlib
import os
import threading

from drake_quad.io.validation import ConfigError

__all__ = ["ENV", "blas_thread_limit", "single_blas_thread"]

ENV = "DRAKE_QUAD_BLAS_THREADS"
_DEFAULT_WORDS = ("default", "0")
_state = threading.local()
_controller = None


def blas_thread_limit() -> int | None:
    """The BLAS thread limit for a flight: 1 unless ``DRAKE_QUAD_BLAS_THREADS`` says otherwise
    (a positive integer), None for ``default``/``0`` (BLAS left alone)."""
    raw = os.environ.get(ENV, "").strip()
    if not raw:
        return 1
    if raw.lower() in _DEFAULT_WORDS:
        return None
    try:
        limit = int(raw)
    except ValueError:
        limit = -1
    if limit < 1:
        raise ConfigError(f"{ENV}: must be a positive integer (BLAS threads for a flight) or 'default' "
                          f"(leave BLAS alone), got {raw[:40]!r}")
    return limit


def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries, made once (it inspects the process's
    shared libraries, ~2 ms). numpy and scipy's linear algebra are imported first: they are the
    BLAS users of this package, and a library loaded later would not be controlled."""
    global _controller
    if _controller is None:
        import numpy.linalg  # noqa: F401
        import scipy.linalg  # noqa: F401
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller


class single_blas_thread(contextlib.ContextDecorator):  # noqa: N801  (used like a function)
    """Limit BLAS to ``blas_thread_limit()`` threads inside the block (see the module docstring).

    The limits are the process's (BLAS has no other); the nesting count is per thread."""

    def _recreate_cm(self):  # a fresh instance per decorated call: calls may nest
        return type(self)()

    def __enter__(self):
        depth = getattr(_state, "depth", 0)
        self._limiter = None
        if depth == 0:
            limit = blas_thread_limit()  # may raise: nothing has changed yet
            if limit is not None:
                self._limiter = _blas_controller().limit(limits=limit, user_api="blas")
                self._limiter.__enter__()
        _state.depth = depth + 1
        return self

    def __exit__(self, *exc):
        _state.depth -= 1
        if self._limiter is not None:
            self._limiter.__exit__(*exc)
            self._limiter = None
        return False

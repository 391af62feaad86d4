"""The progress bar of long runs (a flight, a campaign, a study's flights), on stderr."""

from __future__ import annotations

import sys
import time

__all__ = ["ProgressBar", "duration_text"]


def duration_text(seconds: float) -> str:
    """A duration for people: "12.3 s", "4.5 min" or "1.2 h"."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


class ProgressBar:
    """A text progress line, callable with the fraction done (``bar(0.25)``) or with a
    count (``bar.count(3, 12)``).

    On a terminal: a bar with the percentage (one decimal), the elapsed time and an
    estimate of the time left, redrawn at most ``refresh`` times a second. Elsewhere (a
    log file, a pipe) it is silent unless the run takes long: then one plain line every
    ``log_period`` seconds of wall time.

    Args:
        label: what is running, at the start of the line.
        stream: where to write (default stderr).
        force: draw the bar on any stream, as on a terminal.
        width: characters of the bar. refresh: most redraws per second.
        log_period: s between the plain lines off a terminal.
        clock: the wall clock, s (for tests).
    """

    def __init__(self, label: str, *, stream=None, force: bool = False, width: int = 30,
                 refresh: float = 4.0, log_period: float = 30.0, clock=time.perf_counter):
        self.label, self.width = label, width
        self.stream = stream or sys.stderr
        self.tty = force or self.stream.isatty()
        self._clock = clock
        self._start = self._last_draw = clock()
        self._min_interval = 1.0 / refresh
        self._log_period = log_period
        self._last_text = None

    def __call__(self, fraction: float, detail: str = "") -> None:
        """Draw ``fraction`` done (0…1), with an optional ``detail`` after the times."""
        fraction = max(0.0, min(1.0, float(fraction)))
        now = self._clock()
        elapsed = now - self._start
        left = f", ~{duration_text(elapsed * (1 - fraction) / fraction)} left" if 0.0 < fraction < 1.0 else ""
        tail = f" {detail}" if detail else ""
        if self.tty:
            if fraction < 1.0 and now - self._last_draw < self._min_interval:
                return
            filled = int(round(self.width * fraction))
            text = (f"\r{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {100 * fraction:5.1f}% "
                    f"{duration_text(elapsed)}{left}{tail}\x1b[K")
            if text == self._last_text:
                return
            self._last_text, self._last_draw = text, now
            self.stream.write(text + ("\n" if fraction >= 1.0 else ""))
        else:
            if fraction >= 1.0 or now - self._last_draw < self._log_period:
                return
            self._last_draw = now
            self.stream.write(f"{self.label}: {100 * fraction:.1f}% after {duration_text(elapsed)}{left}{tail}\n")
        self.stream.flush()

    def count(self, done: int, total: int, what: str = "") -> None:
        """Draw ``done`` of ``total`` (e.g. flights), the count as the detail."""
        self(done / total if total > 0 else 1.0, f"{done}/{total}{' ' + what if what else ''}")

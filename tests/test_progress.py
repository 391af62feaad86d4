"""The progress bar of long runs (drake_quad/viz/progress.py)."""

import io

from drake_quad.viz.progress import ProgressBar, duration_text


class Clock:
    now = 0.0

    def __call__(self):
        return self.now


def test_the_progress_line_moves_on_a_long_flight():
    clock = Clock()
    tty = io.StringIO()
    bar = ProgressBar("flying", stream=tty, force=True, clock=clock)
    for fraction in (0.0004, 0.0012):  # a long flight: a bar of whole percents showed 0 % for both
        clock.now += 10.0
        bar(fraction)
    assert "  0.0%" in tty.getvalue() and "  0.1%" in tty.getvalue() and "left" in tty.getvalue()
    log = io.StringIO()  # not a terminal: silent for a short flight, a plain line every 30 s otherwise
    bar = ProgressBar("flying", stream=log, clock=clock)
    clock.now += 5.0
    bar(0.5)
    assert log.getvalue() == ""
    clock.now += 31.0
    bar(0.6)
    assert log.getvalue() == "flying: 60.0% after 36.0 s, ~24.0 s left\n"


def test_a_count_is_drawn_as_its_fraction_with_the_count_after_it():
    clock = Clock()
    tty = io.StringIO()
    bar = ProgressBar("flights", stream=tty, force=True, width=10, clock=clock)
    clock.now = 2.0
    bar.count(1, 4, "done")
    assert tty.getvalue() == "\rflights [##........]  25.0% 2.0 s, ~6.0 s left 1/4 done\x1b[K"
    clock.now = 4.0
    bar.count(4, 4)
    assert tty.getvalue().endswith("\rflights [##########] 100.0% 4.0 s 4/4\x1b[K\n")
    empty = io.StringIO()
    ProgressBar("nothing", stream=empty, force=True, clock=clock).count(0, 0)  # no work: done
    assert "100.0%" in empty.getvalue()


def test_durations_read_in_the_largest_fitting_unit():
    assert [duration_text(s) for s in (12.34, 270.0, 4320.0)] == ["12.3 s", "4.5 min", "1.2 h"]

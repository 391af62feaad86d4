"""Figure checks for tests: texts that stick out of the figure, tick labels that overlap."""

import itertools

import matplotlib.text


def _in_view(ax, name, tick) -> bool:
    """The tick is drawn: its position, in pixels, lies within the axes (one pixel of slack)."""
    box = ax.get_window_extent()
    if name == "x":
        x = ax.transData.transform((tick.get_loc(), ax.get_ylim()[0]))[0]
        return box.x0 - 1 <= x <= box.x1 + 1
    y = ax.transData.transform((ax.get_xlim()[0], tick.get_loc()))[1]
    return box.y0 - 1 <= y <= box.y1 + 1


def layout_problems(fig) -> list[str]:
    """Texts that stick out of the figure, and tick labels of one axis that overlap."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    fb = fig.bbox
    problems, ticks = [], set()
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            boxes = []
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                ticks.add(id(tick.label1))
                ticks.add(id(tick.label2))
                label = tick.label1
                if label.get_visible() and label.get_text().strip() and _in_view(ax, name, tick):
                    boxes.append((label.get_text(), label.get_window_extent(renderer)))
            for text, box in boxes:
                if box.x0 < fb.x0 - 1 or box.x1 > fb.x1 + 1 or box.y0 < fb.y0 - 1 or box.y1 > fb.y1 + 1:
                    problems.append(f"{ax.get_title()!r} {name} tick label clipped: {text!r}")
            for (a, ba), (b, bb) in itertools.combinations(boxes, 2):
                if ba.overlaps(bb):
                    problems.append(f"{ax.get_title()!r} {name} tick labels overlap: {a!r} {b!r}")
    for t in fig.findobj(matplotlib.text.Text):
        if id(t) in ticks or not t.get_visible() or not t.get_text().strip():
            continue
        bb = t.get_window_extent(renderer)
        if bb.width and (bb.x0 < fb.x0 - 1 or bb.x1 > fb.x1 + 1 or bb.y0 < fb.y0 - 1 or bb.y1 > fb.y1 + 1):
            problems.append(f"clipped: {t.get_text()!r}")
    return problems

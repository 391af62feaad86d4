"""The replay's HTML page: Drake's ``Meshcat.StaticHtml()`` plus two small scripts.

* ``#t=`` seek: ``replay.html#t=12.5`` opens the animation paused at 12.5 s (the
  scripts call the Meshcat viewer's own ``viewer.animator.pause()`` and
  ``.seek(t)``); without a fragment the animation plays once from the start.
* a clock: the flight's time on screen, bottom left.

:func:`write_static_html` writes the page whole or not at all.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydrake.geometry import Meshcat

from drake_quad.io.result_files import atomic_write_bytes, writable_folder

__all__ = ["check_writable_folder", "write_static_html"]


def check_writable_folder(path: Path) -> None:
    """Raise OSError naming the folder unless a file can be created beside ``path``."""
    writable_folder(path.parent if str(path.parent) else Path("."), what="replay")


# Appended to Drake's StaticHtml page. The replay's commands arrive through
# promises (fetch of data: URLs); poll until the animation is loaded, then pause
# and seek with the viewer's own animator (meshcat's Animator.pause / .seek).
_SEEK_SCRIPT = """
<script id="drake-quad-seek">
(function () {
  var m = /(?:^#|[#&])t=([0-9.eE+-]+)/.exec(window.location.hash);
  if (!m) { return; }
  var t = parseFloat(m[1]);
  function trySeek() {
    var a = (typeof viewer !== "undefined") ? viewer.animator : null;
    if (!a || a.actions.length === 0) { setTimeout(trySeek, 20); return; }
    a.pause();
    a.seek(t);
    a.display_progress(t);
    document.title = "drake_quad replay t=" + t;
  }
  trySeek();
})();
</script>
"""


# The flight's time on screen: a small label, redrawn every animation frame from the
# viewer's animator (its ``time`` follows playback and the time slider). The viewer shows
# frame floor(time·fps), and tick k is recorded inside frame k (see _ReplayClock in
# drake_quad/viz/replay.py), so the tick on screen is at floor(time·fps)/fps after the start.
_CLOCK_SCRIPT = """
<div id="drake-quad-clock" style="position:fixed;left:12px;bottom:12px;z-index:1000;padding:2px 8px;
 font:600 16px/1.4 monospace;color:#1a1a1a;background:rgba(255,255,255,0.75);border-radius:4px;
 pointer-events:none">t = %(start).1f s</div>
<script id="drake-quad-clock-script">
(function () {
  var label = document.getElementById("drake-quad-clock");
  var fps = %(fps).9g, start = %(start).9g, digits = fps > 10 ? 2 : 1, last = null;
  function tick() {
    var a = (typeof viewer !== "undefined") ? viewer.animator : null;
    var t = start + (a ? Math.floor(Math.max(0, a.time || 0) * fps + 1e-6) / fps : 0);
    var text = "t = " + t.toFixed(digits) + " s";
    if (text !== last) { label.textContent = text; last = text; }
    window.requestAnimationFrame(tick);
  }
  tick();
})();
</script>
"""


def _inject_before_body_end(html: str, snippet: str) -> str:
    i = html.rfind("</body>")
    if i < 0:
        return html + snippet
    return html[:i] + snippet + html[i:]


def write_static_html(meshcat: Meshcat, path: str | os.PathLike, *, clock: tuple[float, float] | None = None) -> Path:
    """Write ``meshcat.StaticHtml()`` (plus the ``#t=`` seek script) to ``path``,
    whole or not at all. Publish a recording first (``PublishRecording``) to
    include its animation.

    Args:
        clock: (fps, start): show the flight's time on screen for a recording of
            ``fps`` frames per second whose first frame is at ``start`` s (None: no clock).

    Raises:
        OSError: naming the folder if it does not exist or is not writable.
    """
    path = Path(path)
    check_writable_folder(path)
    html = _inject_before_body_end(meshcat.StaticHtml(), _SEEK_SCRIPT)
    if clock is not None:
        html = _inject_before_body_end(html, _CLOCK_SCRIPT % {"fps": clock[0], "start": clock[1]})
    return atomic_write_bytes(path, html.encode("utf-8"))

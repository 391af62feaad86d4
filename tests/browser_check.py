"""Headless Chromium screenshots of replay files, and pixel comparisons.

Used by tests/test_visualization.py; also runnable by hand:

    python3 tests/browser_check.py replay.html 5.0 shot.png

Chromium runs offline on a file:// URL with a fresh profile, no network
services (background networking, component updates, sync, QUIC all off) and
software WebGL (``--disable-gpu`` makes it use SwiftShader).
``--virtual-time-budget`` lets the page's timers and promises run for that long
in virtual time before the screenshot, so the replay's data: URLs have been
decoded and the seek has happened, without sleeping in wall time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")
WINDOW_SIZE = (800, 600)
VIRTUAL_TIME_BUDGET_MS = 5000


def find_chromium() -> str | None:
    """Path of a Chromium executable, or None. ``$CHROMIUM`` wins if set."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env if Path(env).exists() else None
    for candidate in CHROMIUM_CANDIDATES:
        if Path(candidate).exists():
            return candidate
    return shutil.which("chromium")


def _chromium_args(chromium: str, user_data_dir: str, window_size) -> list[str]:
    return [
        chromium,
        "--headless",
        "--no-sandbox",  # running as root in a container
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--mute-audio",
        "--disable-dev-shm-usage",  # Docker's 64 MB /dev/shm is too small for some pages
        f"--user-data-dir={user_data_dir}",
        f"--window-size={window_size[0]},{window_size[1]}",
    ]


def file_url(path: str | os.PathLike, replay_time: float | None = None) -> str:
    """file:// URL of ``path``, with the ``#t=<seconds>`` fragment that the replay
    page reads to pause at that time."""
    url = Path(path).resolve().as_uri()
    return url if replay_time is None else f"{url}#t={replay_time:g}"


def screenshot(
    url: str,
    out_png: str | os.PathLike,
    *,
    window_size=WINDOW_SIZE,
    virtual_time_budget_ms: int = VIRTUAL_TIME_BUDGET_MS,
    timeout: float = 120.0,
    chromium: str | None = None,
) -> Path:
    """Save a PNG screenshot of ``url``. Raises RuntimeError with Chromium's
    stderr if no image was written."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise RuntimeError("no Chromium found (install Debian's 'chromium' or set $CHROMIUM)")
    out_png = Path(out_png)
    with tempfile.TemporaryDirectory(prefix="drake_quad_chromium_") as profile:
        args = _chromium_args(chromium, profile, window_size) + [
            f"--screenshot={out_png}",
            f"--virtual-time-budget={virtual_time_budget_ms}",
            url,
        ]
        proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout)
    if not out_png.exists() or out_png.stat().st_size == 0:
        raise RuntimeError(
            f"Chromium wrote no screenshot {out_png} (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
        )
    return out_png


def dump_dom(url: str, *, virtual_time_budget_ms: int = VIRTUAL_TIME_BUDGET_MS,
             timeout: float = 120.0, chromium: str | None = None) -> str:
    """The page's DOM (as HTML) after its scripts ran for the virtual time budget."""
    chromium = chromium or find_chromium()
    with tempfile.TemporaryDirectory(prefix="drake_quad_chromium_") as profile:
        args = _chromium_args(chromium, profile, WINDOW_SIZE) + [
            "--dump-dom", f"--virtual-time-budget={virtual_time_budget_ms}", url,
        ]
        proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout)
    return proc.stdout


def read_rgb(png: str | os.PathLike) -> np.ndarray:
    """H×W×3 float image in [0, 1]."""
    from matplotlib.image import imread

    image = imread(str(png))
    return image[..., :3].astype(float)


def pixel_difference(a: np.ndarray, b: np.ndarray, *, threshold: float = 0.1) -> float:
    """Fraction of pixels whose largest channel difference exceeds ``threshold``
    (in [0, 1] intensity); the images must have the same size."""
    if a.shape != b.shape:
        raise ValueError(f"images differ in size: {a.shape} vs {b.shape}")
    return float(np.mean(np.max(np.abs(a - b), axis=2) > threshold))


def color_mask(image: np.ndarray, *, lo, hi) -> np.ndarray:
    """Pixels whose (r, g, b) lie within [lo, hi] per channel."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return np.all((image >= lo) & (image <= hi), axis=2)


# Colour windows for the scene's objects (see drake_quad.viz.meshcat_scene's colours,
# after Meshcat's lighting): the red front rotor and heading bar, and the orange
# flown path.
RED_PARTS = dict(lo=(0.55, 0.0, 0.0), hi=(1.0, 0.3, 0.3))
FLOWN_PATH = dict(lo=(0.8, 0.35, 0.0), hi=(1.0, 0.65, 0.25))


def main(argv: list[str]) -> int:
    if len(argv) != 4:
        print(__doc__)
        return 2
    html, replay_time, out = argv[1], float(argv[2]), argv[3]
    print(screenshot(file_url(html, replay_time), out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

"""Reference paths: waypoint arrays M×3 (m) with no notion of time.

The paper's Lissajous curve, upward helix and zigzag coverage (numbers from
ERRATA.md), two tracking benchmarks beyond the paper (a figure-eight and a circle),
a waypoint file (.npy or .csv), and ``subsample`` to thin them before flying.
``trajectories`` turns a path into a time-parametrised reference.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from drake_quad.io import validation as v
from drake_quad.io import work_limits as limits

__all__ = [
    "PATH_SHAPES",
    "circle_path",
    "figure_eight_path",
    "helix_path",
    "lissajous_path",
    "load_path",
    "path_from_spec",
    "subsample",
    "zigzag_path",
]

PATH_SHAPES = ("lissajous", "helix", "zigzag", "figure_eight", "circle", "file")


def _as_path(field: str, value, *, min_points: int = 2) -> np.ndarray:
    """Return ``value`` as a finite float array M×3 with M ≥ min_points (a copy)."""
    return v.points(field, value, min_rows=min_points)


def _float_triple(field: str, value) -> np.ndarray:
    return np.array(v.finite_vector(field, value, 3))


def lissajous_path(
    *,
    num_samples: int = 375,
    tau_end: float = 3.74,
    amplitude=(-2.0, 2.0, 10.0),
    frequency=(3.0, 5.0, 1.0),
    phase=(0.644, 0.288, 1.0),
) -> np.ndarray:
    """The paper's 3-D Lissajous curve, num_samples×3 (m).

    p_i(τ) = amplitude_i · sin(frequency_i · τ + phase_i) for τ evenly spaced on
    [0, tau_end] (both ends included). The defaults are ERRATA.md's:
    x = −2 sin(3τ + 0.644), y = 2 sin(5τ + 0.288), z = 10 sin(τ + 1.0), τ ∈ [0, 3.74],
    375 samples; the first point is (−2 sin 0.644, 2 sin 0.288, 10 sin 1).
    """
    n = v.positive_int("num_samples", num_samples, minimum=2)
    tau_end = v.positive_finite("tau_end", tau_end)
    amp = _float_triple("amplitude", amplitude)
    freq = _float_triple("frequency", frequency)
    ph = _float_triple("phase", phase)
    tau = np.linspace(0.0, tau_end, n)
    return amp * np.sin(np.outer(tau, freq) + ph)


def helix_path(
    *,
    radius: float = 2.0,
    turns: float = 2.0,
    height: float = 4.0 * math.pi,
    num_samples: int = 1000,
    clockwise: bool = True,
) -> np.ndarray:
    """An upward helix about the z axis, num_samples×3 (m).

    Starts at (0, radius, 0) and climbs evenly to z = height over ``turns`` full
    turns; seen from above (looking down −z) it turns clockwise by default. With
    the angle φ ∈ [0, 2π·turns] travelled (sampled evenly, both ends included):
    x = ±radius·sin φ (+ for clockwise), y = radius·cos φ, z = height·φ/(2π·turns).
    The defaults are ERRATA.md's (radius 2 m, two turns, z from 0 to 4π m, 1000
    samples), so with them z = φ: one metre of climb per radian.
    """
    r = v.positive_finite("radius", radius)
    turns = v.positive_finite("turns", turns)
    h = v.nonnegative_finite("height", height)
    n = v.positive_int("num_samples", num_samples, minimum=2)
    if not isinstance(clockwise, (bool, np.bool_)):
        raise ValueError(f"clockwise: must be True or False, got {clockwise!r}")
    s = np.linspace(0.0, 1.0, n)
    phi = 2.0 * math.pi * turns * s
    sign = 1.0 if clockwise else -1.0
    return np.column_stack([sign * r * np.sin(phi), r * np.cos(phi), h * s])


def figure_eight_path(*, half_length: float = 6.0, half_width: float = 2.0, loops: float = 1.0,
                      height: float = 0.0, points_per_loop: int = 64) -> np.ndarray:
    """A horizontal figure-eight (a 1:2 Lissajous curve), (points_per_loop·loops + 1)×3 (m).

    x = half_length·sin s, y = half_width·sin 2s, z = height for s evenly spaced on
    [0, 2π·loops] (both ends included): centred at the origin, where it starts, crosses
    itself and ends, heading first towards +x, +y. The defaults give 12 m × 4 m, one loop
    (31.0 m of path) in 65 waypoints 0.35–0.71 m apart. Their ratio 3:1 is close to the
    one that minimises the largest curvature for a given length; it is 0.666 m⁻¹ (radius
    1.5 m), near the ends of the lobes, so 2 m/s there needs 2.7 m/s² of centripetal
    acceleration (a tilt of 0.27 rad).
    """
    a = v.positive_finite("half_length", half_length)
    b = v.positive_finite("half_width", half_width)
    loops = v.positive_finite("loops", loops)
    height = v.real_scalar("height", height)
    n = v.positive_int("points_per_loop", points_per_loop, minimum=8)
    s = np.linspace(0.0, 2.0 * math.pi * loops, int(round(n * loops)) + 1)
    return np.column_stack([a * np.sin(s), b * np.sin(2.0 * s), np.full(len(s), height)])


def circle_path(*, radius: float = 3.0, turns: float = 2.0, height: float = 0.0,
                points_per_turn: int = 64) -> np.ndarray:
    """A horizontal circle about the origin, counter-clockwise seen from above,
    (points_per_turn·turns + 1)×3 (m).

    x = radius·cos s, y = radius·sin s, z = height for s evenly spaced on [0, 2π·turns]
    (both ends included), starting and ending at (radius, 0, height). The defaults:
    radius 3 m, two turns (about 37.7 m), 129 waypoints about 0.29 m apart.
    """
    r = v.positive_finite("radius", radius)
    turns = v.positive_finite("turns", turns)
    height = v.real_scalar("height", height)
    n = v.positive_int("points_per_turn", points_per_turn, minimum=8)
    s = np.linspace(0.0, 2.0 * math.pi * turns, int(round(n * turns)) + 1)
    return np.column_stack([r * np.cos(s), r * np.sin(s), np.full(len(s), height)])


def _finite_values(field: str, value) -> np.ndarray:
    arr = np.array(v.finite_vector(field, value))
    if arr.size == 0:
        raise ValueError(f"{field}: needs at least one value")
    return arr


def zigzag_path(
    *,
    x_values=(1.0, 2.0, 3.0, 4.0),
    y_values=(1.0, 2.0, 3.0, 4.0, 5.0),
    heights=(0.0, 2.5, 5.0),
) -> np.ndarray:
    """Serpentine (boustrophedon) coverage of a grid, layer by layer, (X·Y·H)×3 (m).

    Visiting order (the defaults give ERRATA.md's 60 waypoints on x = 1…4,
    y = 1…5 m in 1 m steps, at heights 0, 2.5 and 5 m):

    * layer 0 (``heights[0]``) sweeps rows of constant y in the order of
      ``y_values``; the first row runs along ``x_values`` in their order, the next
      one back, and so on (a boustrophedon);
    * every following layer visits the same grid points in the *reverse* order of
      the layer below, so it starts right above where the previous one ended and
      the climb between layers is a single vertical segment;
    * hence consecutive waypoints differ by one grid step along x or y, or by one
      height step along z.

    With the defaults: (1,1,0) → (4,1,0), (4,2,0) → (1,2,0), …, (1,5,0) → (4,5,0),
    climb to (4,5,2.5), back to (1,1,2.5), climb to (1,1,5), … ending at (4,5,5).
    """
    xs = _finite_values("x_values", x_values)
    ys = _finite_values("y_values", y_values)
    hs = _finite_values("heights", heights)
    layer = []
    for row, y in enumerate(ys):
        for x in (xs if row % 2 == 0 else xs[::-1]):
            layer.append((x, y))
    layer = np.array(layer)
    points = []
    for k, z in enumerate(hs):
        xy = layer if k % 2 == 0 else layer[::-1]
        points.append(np.column_stack([xy, np.full(len(xy), z)]))
    return np.vstack(points)


def subsample(path, every: int = 4) -> np.ndarray:
    """Keep every ``every``-th waypoint of ``path`` (M×3), always keeping the last one.

    Returns path[0], path[every], path[2·every], …, and path[M−1] if it is not
    already among them. ``every = 1`` returns a copy.
    """
    p = _as_path("path", path, min_points=1)
    k = v.positive_int("every", every)
    idx = list(range(0, len(p), k))
    if idx[-1] != len(p) - 1:
        idx.append(len(p) - 1)
    return p[idx].copy()


_CSV_SPLIT = re.compile(r"[,\s]+")


def _read_csv(file: Path) -> np.ndarray:
    """Parse a comma- or whitespace-separated text file of numbers.

    Blank lines and lines starting with '#' are skipped; the first remaining line
    is taken as a header if it does not parse as numbers. Stops (LimitError) as soon
    as there are more rows than MAX_WAYPOINTS.
    """
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"path file '{file}': not a text file (byte {e.start} is not UTF-8)") from None
    max_rows = limits.MAX_WAYPOINTS.value()
    rows = []
    first = True
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tokens = [tok for tok in _CSV_SPLIT.split(s) if tok]
        try:
            values = [float(tok) for tok in tokens]
        except ValueError:
            if first:  # an optional header such as "x,y,z"
                first = False
                continue
            raise ValueError(
                f"path file '{file}': line {lineno} is not a list of numbers: {s[:60]!r}"
            ) from None
        first = False
        if rows and len(values) != len(rows[0]):
            raise ValueError(
                f"path file '{file}': line {lineno} has {len(values)} columns, "
                f"expected {len(rows[0])} like the lines before it"
            )
        rows.append(values)
        if len(rows) > max_rows and len(values) == 3:
            limits.check(limits.MAX_WAYPOINTS, len(rows), f"path file '{file}'",
                         what=f"more than {max_rows:,} waypoints (line {lineno})")
    if not rows:
        raise ValueError(f"path file '{file}': contains no numbers")
    return np.array(rows, dtype=float)


def _npy_header(f, file: Path) -> tuple[tuple, np.dtype]:
    """Read a .npy header (shape, dtype) without reading the data; check the claimed
    size against the file's, so that a header claiming 10¹²×3 allocates nothing."""
    try:
        version = np.lib.format.read_magic(f)
        reader = getattr(np.lib.format, "_read_array_header", None)
        if reader is not None:
            shape, _, dtype = reader(f, version)
        elif version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    except (ValueError, OSError, EOFError, SyntaxError) as e:
        raise ValueError(f"path file '{file}': not a valid .npy file ({v.cut(str(e), 120)})") from None
    if dtype.hasobject:
        raise ValueError(
            f"path file '{file}': holds pickled Python objects (an object array), which "
            "are not loaded for safety; save a plain float array with np.save"
        )
    if dtype.kind not in "iuf":  # no bools, complex, strings, structured records
        raise ValueError(f"path file '{file}': must hold real numbers, got dtype {dtype}")
    if len(shape) != 2 or 3 not in shape:
        raise ValueError(
            f"path file '{file}': must hold an M×3 or 3×M array of waypoints, got shape {shape}"
        )
    rows = shape[0] if shape[1] == 3 else shape[1]
    limits.check(limits.MAX_WAYPOINTS, rows, f"path file '{file}'", what=f"{rows:,} waypoints (shape {shape})")
    claimed = math.prod(shape) * dtype.itemsize
    held = os.fstat(f.fileno()).st_size - f.tell()
    if claimed != held:
        raise ValueError(
            f"path file '{file}': its header claims a {shape[0]}×{shape[1]} {dtype} array "
            f"({limits.format_bytes(claimed)}) but the file holds {limits.format_bytes(held)} of data (truncated?)"
        )
    return shape, dtype


def _read_npy(file: Path) -> np.ndarray:
    with open(file, "rb") as f:
        magic = f.read(6)
        if magic != b"\x93NUMPY":
            # np.load would take any other bytes for a pickle and refuse them as such.
            raise ValueError(
                f"path file '{file}': not a .npy file (no NumPy header; pickles and other "
                "formats are not loaded); save a float array with np.save"
            )
        f.seek(0)
        _npy_header(f, file)
    try:
        arr = np.load(file, allow_pickle=False)
    except ValueError as e:
        raise ValueError(f"path file '{file}': not a valid .npy file ({v.cut(str(e), 120)})") from None
    except (OSError, EOFError) as e:
        raise ValueError(f"path file '{file}': not a valid .npy file ({e})") from None
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"path file '{file}': does not hold a single array")
    return arr.astype(float)


def load_path(file: str | os.PathLike) -> np.ndarray:
    """Read waypoints from a ``.npy`` or ``.csv`` file; returns M×3 floats (m).

    * ``.npy``: one numeric array, read with ``np.load(allow_pickle=False)``;
      object arrays and pickles (whatever their extension) are refused.
    * ``.csv``: numbers separated by commas and/or whitespace, one point (or one
      coordinate, see below) per line; blank lines and '#' comments are skipped and
      an optional first header line (e.g. ``x,y,z``) is ignored.

    Shape: M×3 (one point per row) or 3×M (one coordinate per row, transposed on
    reading). A 3×3 array is ambiguous and is read as M×3: rows are points.

    Raises ``ValueError`` naming the file for: a missing or unreadable file, an
    extension other than .npy/.csv, a pickled .npy, text that is not numbers, a
    shape that is neither M×3 nor 3×M, a non-finite value, fewer than two points; a
    FIFO, folder or device is named as what it is. ``limits.LimitError`` (a ValueError)
    for a file beyond MAX_PATH_FILE_BYTES, more than MAX_WAYPOINTS waypoints, or a
    coordinate beyond MAX_COORDINATE; a .npy header is checked (claimed shape against
    the limits and the file's size) before any data is read.
    """
    path = Path(file)
    problem = v.file_kind_problem(path)  # first: a folder or a device is named as what it is
    if problem:
        raise ValueError(f"path file '{path}': {problem}")
    ext = path.suffix.lower()
    if ext not in (".npy", ".csv"):
        raise ValueError(
            f"path file '{path}': unsupported extension {path.suffix or '(none)'!r}; use .npy or .csv"
        )
    limits.check(limits.MAX_PATH_FILE_BYTES, path.stat().st_size, f"path file '{path}'")
    try:
        arr = _read_npy(path) if ext == ".npy" else _read_csv(path)
    except PermissionError as e:
        raise ValueError(f"path file '{path}': cannot be read ({e.strerror})") from None
    if arr.ndim != 2 or 3 not in arr.shape:
        raise ValueError(
            f"path file '{path}': must hold an M×3 or 3×M array of waypoints, got shape {arr.shape}"
        )
    if arr.shape[1] != 3:  # 3×M: one coordinate per row
        arr = arr.T
    if not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.all(np.isfinite(arr), axis=1)))
        raise ValueError(f"path file '{path}': waypoint {bad} has a non-finite value {arr[bad]}")
    if arr.shape[0] < 2:
        raise ValueError(f"path file '{path}': needs at least two waypoints, got {arr.shape[0]}")
    limits.check(limits.MAX_WAYPOINTS, arr.shape[0], f"path file '{path}'", what=f"{arr.shape[0]:,} waypoints")
    limits.check_coordinates(f"path file '{path}'", arr)
    return np.ascontiguousarray(arr)


def path_from_spec(shape: str, *, file: str | os.PathLike | None = None, every: int = 1) -> np.ndarray:
    """Waypoints (M×3, m) for a named shape, as a scenario's ``path`` entry names it.

    Args:
        shape: one of ``PATH_SHAPES``: "lissajous", "helix", "zigzag" (the paper's
            paths with ERRATA.md's numbers), "figure_eight", "circle" (the defaults of
            ``figure_eight_path`` and ``circle_path``) or "file" (read ``file`` with ``load_path``).
        file: the waypoint file; required for "file" and refused for the others
            (None or "" mean no file, as in a scenario's default).
        every: keep every ``every``-th waypoint (``subsample``; 1 keeps all).
    """
    v.one_of("shape", shape, PATH_SHAPES)
    no_file = file is None or (isinstance(file, str) and file == "")
    if shape == "file":
        if no_file:
            raise ValueError("file: required when shape is 'file'")
        points = load_path(file)
    else:
        if not no_file:
            raise ValueError(f"file: only used when shape is 'file' (shape is {shape!r})")
        points = {"lissajous": lissajous_path, "helix": helix_path, "zigzag": zigzag_path,
                  "figure_eight": figure_eight_path, "circle": circle_path}[shape]()
    return subsample(points, every)

"""Kinect skeletons exported as CSV → :class:`~streamer.io.clips.Clip` in our 16-joint skeleton.

Layout: a header row (or none: a time column, then the 20 joints in the SDK v1 order, x y z or
x y z and a state each — :func:`streamer.io.kinect_rows.add_header`), then one row per frame; one column per joint coordinate named
``<Joint>_X`` / ``<Joint> X`` / ``<Joint>.x`` (any case; Kinect SDK v1 joint names —
``HipCenter Spine ShoulderCenter Head ShoulderLeft ElbowLeft WristLeft HandLeft ShoulderRight
ElbowRight WristRight HandRight HipLeft KneeLeft AnkleLeft FootLeft HipRight KneeRight AnkleRight
FootRight`` — or their SDK v2 names ``SpineBase SpineMid SpineShoulder``) in the sensor's camera
space (metres, centimetres or millimetres, told apart by the performer's median trunk length,
``scale="auto"``; or given as metres per file unit), and a time column (``time``, ``timestamp``
or ``t``, optionally with a unit: ``time_s``, ``timestamp (ms)``, …; without a unit seconds,
milliseconds, microseconds or nanoseconds are told apart by the median frame step; times of day
``12:03:04.125`` and ISO date-times are read as such). Other columns are ignored, except an
optional ``label`` / ``action`` column: frame-wise action names (empty = none), whose runs
become the clip's ``segments``. A file of one row per joint and frame (columns ``joint``, ``x``,
``y``, ``z`` and a time or ``frame`` column; joints named, or numbered as the SDK's JointType)
is read the same way. Without a time column, a ``frame`` column (either layout) holds the
sensor's frame numbers at ``fps``: a number skipped is a dropped frame. With a body / skeleton
id column (either layout), the performer of the most rows is kept (:mod:`streamer.io.kinect_rows`).
Empty cells and all-zero joints (Kinect's "not tracked") are missing.

Joints map as for MSR/UTKinect (:data:`streamer.io.importers._KINECT_MAP`: wrists → ``*_hand``,
ankles → ``*_foot``; Kinect's Left/Right are the performer's own); Kinect's y-up camera frame
(x to the sensor's left, y up, z out of the sensor) becomes our z-up world (−x, z, y), the
sensor's pitch is undone (measured on the first second that shows the performer) and the floor
put under the ankles like the other Kinect importers.
Rows are resampled onto a uniform ``fps`` grid (default: the median rate, rounded) across gaps
up to ``max_gap_s`` (longer gaps → NaN).
"""
from __future__ import annotations

import re
from datetime import datetime
from pathlib import Path

import numpy as np

from streamer.errors import SchemaError
from streamer.io.clips import Clip
from streamer.io.importers import _KINECT_MAP, _KINECT_TO_WORLD, _finish, _select, level_pitch, uniform_grid
from streamer.io.kinect_rows import FRAME_COLUMNS, KINECT_V1, LABEL_COLUMNS, TIME, add_header, key, one_performer, split_rows, widen

_COORD = re.compile(r"^(?P<joint>.*?[a-z])[\s_.:-]*(?P<axis>[xyz])$", re.I)
_UNIT = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
#: metres per file unit → the range of the median HipCenter–ShoulderCenter distance (file units) that
#: tells it: a small child's trunk (~0.2 m) to a tall adult's (~0.6 m), with room for a jittery
#: tracker (the units are 10 × apart)
_SCALES = ((1.0, (0.12, 1.2)), (0.01, (12.0, 120.0)), (0.001, (120.0, 1200.0)))


def _columns(header: list[str], path: str) -> tuple[dict[tuple[int, int], int], int | None, float | None, int | None,
                                                    int | None]:
    """(joint index, axis) → column, time column, its unit (s per unit; None = guess), label column,
    frame number column (the sensor's frame numbers, at ``fps``)."""
    want = {key(n): i for i, n in enumerate(KINECT_V1)}
    coords: dict[tuple[int, int], int] = {}
    t_col = t_unit = lab_col = f_col = None
    for c, raw in enumerate(header):
        name = raw.strip()
        if key(name) in FRAME_COLUMNS and f_col is None:
            f_col = c
            continue
        m = TIME.match(name)
        if m and t_col is None:
            t_col, t_unit = c, _UNIT.get((m.group("unit") or "").lower())
            continue
        if name.lower() in LABEL_COLUMNS and lab_col is None:
            lab_col = c
            continue
        m = _COORD.match(name)
        if m and key(m.group("joint")) in want:
            coords[(want[key(m.group("joint"))], "xyz".index(m.group("axis").lower()))] = c
    need = sorted({KINECT_V1[i] for i in _KINECT_MAP.values()})
    missing = [n for n in need if any((KINECT_V1.index(n), a) not in coords for a in range(3))]
    if missing:
        raise SchemaError(f"Kinect CSV {path}: no X/Y/Z columns for {', '.join(missing)}",
                          "name them like HipCenter_X, HipCenter Y, … (Kinect v1 joint names)")
    return coords, t_col, t_unit, lab_col, f_col


_CLOCK = re.compile(r"^(?:(?P<h>\d+):)?(?P<m>\d{1,2}):(?P<s>\d{1,2}(?:[.,]\d+)?)$")


def _clock(cell: str) -> float | None:
    """A time of day or date-time cell (``[H:]MM:SS[.fff]``, ISO 8601) → seconds; None if neither."""
    cell = cell.strip()
    m = _CLOCK.match(cell)
    if m:
        return 3600.0 * int(m["h"] or 0) + 60.0 * int(m["m"]) + float(m["s"].replace(",", "."))
    if len(cell) >= 16 and cell[4] == "-" and ":" in cell:
        try:
            d = datetime.fromisoformat(cell.replace(" ", "T", 1).replace("Z", "+00:00"))
        except ValueError:
            return None
        return d.timestamp() if d.tzinfo else (d - datetime(1970, 1, 1)).total_seconds()
    return None


def _seconds(t: np.ndarray, unit: float | None, path: str) -> np.ndarray:
    if unit is None:
        step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        for u, (lo, hi) in ((1.0, (0.004, 0.25)), (1e-3, (4, 250)), (1e-6, (4e3, 2.5e5)), (1e-9, (4e6, 2.5e8))):
            if lo <= step <= hi:
                unit = u
                break
        else:
            raise SchemaError(f"Kinect CSV {path}: cannot tell the time unit from a median step of {step:g}",
                              "name the time column (a header row) time_s, time_ms, time_us or time_ns, or frame for frame "
                              "numbers (and pass --fps)")
    return (t - t[0]) * unit


def _scale(xyz: np.ndarray, scale: float | str, path: str) -> float:
    """Metres per file unit: ``scale`` itself, or told from the median trunk length (:data:`_SCALES`)."""
    if scale != "auto":
        try:
            s = float(scale)
        except (TypeError, ValueError):
            s = float("nan")
        if not np.isfinite(s) or s <= 0:
            raise SchemaError(f"Kinect CSV scale {scale!r}", "give metres per file unit (1, 0.01, 0.001) or auto")
        return s
    trunk = np.linalg.norm(xyz[:, KINECT_V1.index("ShoulderCenter")] - xyz[:, KINECT_V1.index("HipCenter")], axis=-1)
    trunk = trunk[np.isfinite(trunk)]
    if not len(trunk):
        raise SchemaError(f"Kinect CSV {path}: no frame has both HipCenter and ShoulderCenter",
                          "check the file holds tracked skeletons (all-zero joints are 'not tracked')")
    h = float(np.median(trunk))
    for s, (lo, hi) in _SCALES:
        if lo <= h <= hi:
            return s
    raise SchemaError(f"Kinect CSV {path}: cannot tell the distance unit from a median trunk length "
                      f"(HipCenter to ShoulderCenter) of {h:.3g}",
                      "pass --scale (metres per file unit: 1 for metres, 0.01 centimetres, 0.001 millimetres)")


def _increasing(t: np.ndarray, column: str, body: list[list[str]], path: str, row: str = "data row") -> None:
    """SchemaError naming the first row (``row``: "frame" for a file of one row per joint) whose
    time is missing, repeated or earlier than the one before."""
    bad = np.flatnonzero(~np.isfinite(t) | (np.diff(t, prepend=-np.inf) <= 0))
    if len(bad):
        k = int(bad[0])
        what = ("has no time" if not np.isfinite(t[k]) else "repeats the time of the row before"
                if t[k] == t[k - 1] else "goes back in time")
        raise SchemaError(f"Kinect CSV {path}: column {column!r} must increase from row to row; {row} {k + 1} "
                          f"({','.join(body[k][:2])}…) {what}",
                          "sort the rows by time and drop repeated frames; rows of several performers need a body / "
                          "skeleton id column")


def load_kinect_csv(path: str | Path, fps: float | None = None, label: str = "", subject: str = "",
                    max_gap_s: float = 0.3, level: bool = True, scale: float | str = "auto") -> Clip:
    """One Kinect skeleton CSV (module docstring). ``label``: the clip's action when the file
    has no label column (default: the file stem); ``fps``: output rate (default: the median
    rate of the rows, rounded); ``scale``: metres per file unit, or ``"auto"`` (metres,
    centimetres or millimetres by the trunk length)."""
    path = str(path)
    try:
        raw = Path(path).read_bytes()
        text = raw.decode("utf-16" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else "utf-8-sig")  # Excel's "Unicode text"
    except (OSError, UnicodeDecodeError) as e:
        raise SchemaError(f"Kinect CSV {path}: cannot read ({e})", "save it as UTF-8 (or UTF-16 with its byte "
                          "order mark) text") from None
    rows, sep = split_rows(text)
    comma = sep != ","                                  # a decimal comma: 0,807 in a ; / tab / space file
    rows = add_header(rows, path) if rows else rows
    if len(rows) < 2:
        raise SchemaError(f"Kinect CSV {path}: needs a header row and at least one frame")
    rows = widen(kept := one_performer(rows, path), path)
    row = "data row" if rows is kept else "frame"          # widened: a row per joint became one per frame
    coords, t_col, t_unit, lab_col, f_col = _columns(rows[0], path)
    body = [r for r in rows[1:] if any(x.strip() for x in r)]
    width = max(coords.values()) + 1

    def num(r: list[str], c: int) -> float:
        try:
            return float(r[c].replace(",", ".") if comma else r[c]) if c < len(r) and r[c].strip() else np.nan
        except ValueError:
            raise SchemaError(f"Kinect CSV {path}: {r[c]!r} in column {rows[0][c]!r} is not a number") from None

    short = next((k for k, r in enumerate(body) if len(r) < width), None)
    if short is not None:
        raise SchemaError(f"Kinect CSV {path}: row {short + 2} has {len(body[short])} cells, the header {len(rows[0])}")
    xyz = np.full((len(body), len(KINECT_V1), 3), np.nan)
    for (j, a), c in coords.items():
        xyz[:, j, a] = [num(r, c) for r in body]
    xyz[np.all(xyz == 0.0, axis=-1)] = np.nan
    unit = _scale(xyz, scale, path)
    xyz *= unit
    if t_col is None:
        if fps is None:
            raise SchemaError(f"Kinect CSV {path}: no time column" + (f", frame numbers ({rows[0][f_col]!r})"
                              if f_col is not None else ""), "add a time column (time_s) or pass --fps (the "
                              "sensor's frame rate)")
        frame = np.arange(len(body)) if f_col is None else np.array([num(r, f_col) for r in body])
        t_src = (frame - frame[0]) / float(fps)           # a frame number skipped is a frame the sensor dropped
        _increasing(t_src, "frame" if f_col is None else rows[0][f_col], body, path, row)
    else:
        clock = [_clock(r[t_col]) if t_col < len(r) else None for r in body]
        if all(c is not None for c in clock):              # 12:03:04.125 or 2014-03-01 12:03:04.125
            t_src = np.array(clock) - clock[0]
            t_src += 86400.0 * np.cumsum(np.diff(t_src, prepend=t_src[0]) < -43200.0)   # a time of day past midnight
        else:
            t_src = _seconds(np.array([num(r, t_col) for r in body]), t_unit, path)
        _increasing(t_src, rows[0][t_col], body, path, row)
    if fps is None:
        fps = float(max(1, round(1.0 / np.median(np.diff(t_src))))) if len(t_src) > 1 else 30.0
    res, near = uniform_grid(t_src, xyz.reshape(len(body), -1), fps, max_gap_s)
    j = _select(res.reshape(-1, len(KINECT_V1), 3) @ _KINECT_TO_WORLD.T, _KINECT_MAP)
    tilt = 0.0
    if level:
        j, tilt = level_pitch(j, fps, first_seen=True)
    clip = Clip(joints=_finish(j, "kinect").astype(np.float32), fps=float(fps), subject=subject, path=path,
                extra={"dataset": "kinect-csv", "tilt_deg": tilt, "scale": unit})
    names = [body[k][lab_col].strip() if lab_col is not None and lab_col < len(body[k]) else "" for k in near]
    if lab_col is None or not any(names):
        clip.label = label or Path(path).stem
        return clip
    segs, labs, start = [], [], 0
    for k in range(1, len(names) + 1):
        if k == len(names) or names[k] != names[start]:
            if names[start]:
                segs.append((start, k))
                labs.append(names[start])
            start = k
    clip.segments, clip.segment_labels = np.array(segs, np.int64), tuple(labs)
    return clip

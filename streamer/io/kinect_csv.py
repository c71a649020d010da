"""Kinect skeletons exported as CSV → :class:`~streamer.io.clips.Clip` in our 16-joint skeleton.

Layout: a header row, then one row per frame; one column per joint coordinate named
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
``y``, ``z`` and a time or ``frame`` column; with a body / skeleton id column, the performer of
the most rows; joints named, or numbered as the SDK's JointType) is read the same way. Empty
cells and all-zero joints (Kinect's "not tracked") are missing.

Joints map as for MSR/UTKinect (:data:`streamer.io.importers._KINECT_MAP`: wrists → ``*_hand``,
ankles → ``*_foot``; Kinect's Left/Right are the performer's own); Kinect's y-up camera frame
(x to the sensor's left, y up, z out of the sensor) becomes our z-up world (−x, z, y), the
sensor's pitch is undone and the floor put under the ankles like the other Kinect importers.
Rows are resampled onto a uniform ``fps`` grid (default: the median rate, rounded) across gaps
up to ``max_gap_s`` (longer gaps → NaN).
"""
from __future__ import annotations

import csv
import logging
import re
from datetime import datetime
from pathlib import Path

import numpy as np

from streamer.errors import SchemaError
from streamer.io.clips import Clip
from streamer.io.importers import _KINECT_MAP, _KINECT_TO_WORLD, _finish, _select, level_pitch, uniform_grid

log = logging.getLogger(__name__)

KINECT_V1 = ("HipCenter", "Spine", "ShoulderCenter", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft",
             "HandLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft",
             "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight")
_ALIASES = {"spinebase": "hipcenter", "spinemid": "spine", "spineshoulder": "shouldercenter",
            "hipcentre": "hipcenter", "shouldercentre": "shouldercenter"}
_COORD = re.compile(r"^(?P<joint>.*?[a-z])[\s_.:-]*(?P<axis>[xyz])$", re.I)
_TIME = re.compile(r"^(time|timestamp|t)[\s_.(\[-]*(?P<unit>s|sec|ms|us|µs|ns)?[)\]]?$", re.I)
_UNIT = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
_LABEL_COLUMNS = ("label", "action")
#: one row per joint and frame: the joint's name column, the frame column (when there is no time) and
#: the performer's id column (_key spellings)
_JOINT_COLUMNS = ("joint", "jointtype", "jointname", "name")
_FRAME_COLUMNS = ("frame", "frameno", "framenumber", "frameindex", "frameid")
_BODY_COLUMNS = ("body", "bodyid", "bodyindex", "skeleton", "skeletonid", "trackingid", "person", "personid")
#: metres per file unit → the range of the median HipCenter–ShoulderCenter distance (file units) that
#: tells it: a small child's trunk (~0.2 m) to a tall adult's (~0.6 m), with room for a jittery
#: tracker (the units are 10 × apart)
_SCALES = ((1.0, (0.12, 1.2)), (0.01, (12.0, 120.0)), (0.001, (120.0, 1200.0)))


def _key(name: str) -> str:
    k = re.sub(r"[^a-z0-9]", "", name.lower())
    return _ALIASES.get(k, k)


#: Kinect SDK v2 JointType numbers → names (0–19 as v1's, but 2 is the neck and 20 the v1 shoulder centre)
_V2_NUMBERS = {2: "Neck", 20: "SpineShoulder", 21: "HandTipLeft", 22: "ThumbLeft", 23: "HandTipRight", 24: "ThumbRight"}


def _joint_names(cells: list[str]) -> dict[str, str]:
    """Joint numbers (a JointType enum column) → names: the SDK v1 order, or v2's when a number
    above 19 occurs. Names map to themselves."""
    nums = {int(c) for c in cells if c.isdigit()}
    v2 = bool(nums) and max(nums) > 19

    def name(k: int) -> str:
        if v2 and k in _V2_NUMBERS:
            return _V2_NUMBERS[k]
        return KINECT_V1[k] if k < len(KINECT_V1) else f"joint{k}"
    return {str(k): name(k) for k in nums}


def _widen(rows: list[list[str]], path: str) -> list[list[str]]:
    """A file of one row per joint and frame (columns joint, x, y, z and a time or frame column)
    → one row per frame with ``<Joint>_X`` columns; any other layout is returned as it is. With a
    body / skeleton id column, the performer of the most rows is kept (the first of a tie; logged)."""
    head = [_key(h) for h in rows[0]]
    jc = next((head.index(k) for k in _JOINT_COLUMNS if k in head), None)
    if jc is None or not all(a in head for a in "xyz"):
        return rows
    tc = next((c for c, h in enumerate(rows[0]) if _TIME.match(h.strip())), None)
    fc = tc if tc is not None else next((head.index(k) for k in _FRAME_COLUMNS if k in head), None)
    if fc is None:
        raise SchemaError(f"Kinect CSV {path}: one row per joint, but no time or frame column",
                          "add a time column (time_s) or a frame column (and pass --fps)")
    lc = next((head.index(k) for k in _LABEL_COLUMNS if k in head), None)
    xyz = [head.index(a) for a in "xyz"]
    body = [r for r in rows[1:] if len(r) > max(jc, fc, *xyz) and r[jc].strip()]
    bc = next((head.index(k) for k in _BODY_COLUMNS if k in head), None)
    if bc is not None:
        ids = [r[bc].strip() if bc < len(r) else "" for r in body]
        seen = list(dict.fromkeys(ids))           # in file order: a tie keeps the first performer
        keep = max(seen, key=ids.count) if ids else ""
        if len(seen) > 1:
            log.warning("%s: %d performers (column %r); keeping %r, the one of the most rows (the first "
                        "of a tie)", path, len(seen), rows[0][bc], keep)
        body = [r for r, i in zip(body, ids) if i == keep]
    names = _joint_names([r[jc].strip() for r in body])
    frames: dict[str, dict[str, list[str]]] = {}
    labels: dict[str, str] = {}
    for r in body:
        f = frames.setdefault(r[fc].strip(), {})
        j = names.get(r[jc].strip(), r[jc].strip())
        if j in f:
            raise SchemaError(f"Kinect CSV {path}: joint {j!r} twice at {rows[0][fc]} {r[fc].strip()!r}",
                              "keep one performer's rows (or add a body / skeleton id column)")
        f[j] = [r[c] for c in xyz]
        if lc is not None and lc < len(r) and r[lc].strip():
            labels.setdefault(r[fc].strip(), r[lc].strip())
    joints = list(dict.fromkeys(j for f in frames.values() for j in f))
    out = [[rows[0][fc]] + [f"{j}_{a}" for j in joints for a in "XYZ"] + (["label"] if lc is not None else [])]
    for t, f in frames.items():
        out.append([t] + [v for j in joints for v in f.get(j, ["", "", ""])] + ([labels.get(t, "")] if lc is not None else []))
    return out


def _columns(header: list[str], path: str) -> tuple[dict[tuple[int, int], int], int | None, float | None, int | None]:
    """(joint index, axis) → column, time column, its unit (s per unit; None = guess), label column."""
    want = {_key(n): i for i, n in enumerate(KINECT_V1)}
    coords: dict[tuple[int, int], int] = {}
    t_col = t_unit = lab_col = None
    for c, raw in enumerate(header):
        name = raw.strip()
        m = _TIME.match(name)
        if m and t_col is None:
            t_col, t_unit = c, _UNIT.get((m.group("unit") or "").lower())
            continue
        if name.lower() in _LABEL_COLUMNS and lab_col is None:
            lab_col = c
            continue
        m = _COORD.match(name)
        if m and _key(m.group("joint")) in want:
            coords[(want[_key(m.group("joint"))], "xyz".index(m.group("axis").lower()))] = c
    need = sorted({KINECT_V1[i] for i in _KINECT_MAP.values()})
    missing = [n for n in need if any((KINECT_V1.index(n), a) not in coords for a in range(3))]
    if missing:
        raise SchemaError(f"Kinect CSV {path}: no X/Y/Z columns for {', '.join(missing)}",
                          "name them like HipCenter_X, HipCenter Y, … (Kinect v1 joint names)")
    return coords, t_col, t_unit, lab_col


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
                              "name the column time_s, time_ms, time_us or time_ns")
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


def load_kinect_csv(path: str | Path, fps: float | None = None, label: str = "", subject: str = "",
                    max_gap_s: float = 0.3, level: bool = True, scale: float | str = "auto") -> Clip:
    """One Kinect skeleton CSV (module docstring). ``label``: the clip's action when the file
    has no label column (default: the file stem); ``fps``: output rate (default: the median
    rate of the rows, rounded); ``scale``: metres per file unit, or ``"auto"`` (metres,
    centimetres or millimetres by the trunk length)."""
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise SchemaError(f"Kinect CSV {path}: cannot read ({e})") from None
    first = text.split("\n", 1)[0]
    sep = max(",;\t", key=first.count)          # the header's most frequent of , ; tab
    rows = list(csv.reader(text.splitlines(), delimiter=sep))
    if len(rows) < 2:
        raise SchemaError(f"Kinect CSV {path}: needs a header row and at least one frame")
    rows = _widen(rows, path)
    coords, t_col, t_unit, lab_col = _columns(rows[0], path)
    body = [r for r in rows[1:] if any(x.strip() for x in r)]
    width = max(coords.values()) + 1

    def num(r: list[str], c: int) -> float:
        try:
            return float(r[c]) if c < len(r) and r[c].strip() else np.nan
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
            raise SchemaError(f"Kinect CSV {path}: no time column", "add a time column (time_s) or pass --fps")
        t_src = np.arange(len(body)) / float(fps)
    else:
        clock = [_clock(r[t_col]) if t_col < len(r) else None for r in body]
        if all(c is not None for c in clock):              # 12:03:04.125 or 2014-03-01 12:03:04.125
            t_src = np.array(clock) - clock[0]
            t_src += 86400.0 * np.cumsum(np.diff(t_src, prepend=t_src[0]) < -43200.0)   # a time of day past midnight
        else:
            t_src = _seconds(np.array([num(r, t_col) for r in body]), t_unit, path)
        if not np.all(np.isfinite(t_src)) or np.any(np.diff(t_src) <= 0):
            raise SchemaError(f"Kinect CSV {path}: the time column must increase from row to row")
    if fps is None:
        fps = float(max(1, round(1.0 / np.median(np.diff(t_src))))) if len(t_src) > 1 else 30.0
    res, near = uniform_grid(t_src, xyz.reshape(len(body), -1), fps, max_gap_s)
    j = _select(res.reshape(-1, len(KINECT_V1), 3) @ _KINECT_TO_WORLD.T, _KINECT_MAP)
    tilt = 0.0
    if level:
        j, tilt = level_pitch(j, fps)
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

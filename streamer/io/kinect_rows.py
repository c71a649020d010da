"""Kinect CSV layouts → one header row and one row per frame with ``<Joint>_X`` columns, for
:func:`streamer.io.kinect_csv.load_kinect_csv`: the file split into cells, the header of a file
without one (time + 20 joints in the SDK v1 order: :func:`add_header`), one performer kept
when a body / skeleton id column names several, and a file of one row per joint and frame
widened (joints named, or numbered as the SDK's JointType)."""
from __future__ import annotations

import csv
import logging
import re

from streamer.errors import SchemaError

log = logging.getLogger(__name__)

KINECT_V1 = ("HipCenter", "Spine", "ShoulderCenter", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft",
             "HandLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft",
             "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight")
_ALIASES = {"spinebase": "hipcenter", "spinemid": "spine", "spineshoulder": "shouldercenter",
            "hipcentre": "hipcenter", "shouldercentre": "shouldercenter"}
TIME = re.compile(r"^(time|timestamp|t)[\s_.(\[-]*(?P<unit>s|sec|ms|us|µs|ns)?[)\]]?$", re.I)
LABEL_COLUMNS = ("label", "action")
#: one row per joint and frame: the joint's name column, the frame column (when there is no time) and
#: the performer's id column (key spellings)
_JOINT_COLUMNS = ("joint", "jointtype", "jointname", "name")
FRAME_COLUMNS = ("frame", "frameno", "framenumber", "frameindex", "frameid")
_BODY_COLUMNS = ("body", "bodyid", "bodyindex", "skeleton", "skeletonid", "trackingid", "person", "personid")
#: a file without a header row: cells a row → each joint's columns after the time
_HEADERLESS = {61: "XYZ", 81: "XYZW"}
#: Kinect SDK v2 JointType numbers → names (0–19 as v1's, but 2 is the neck and 20 the v1 shoulder centre)
_V2_NUMBERS = {2: "Neck", 20: "SpineShoulder", 21: "HandTipLeft", 22: "ThumbLeft", 23: "HandTipRight", 24: "ThumbRight"}


def key(name: str) -> str:
    """A column or joint name compared: lower case, letters and digits only, v2 names as v1's."""
    k = re.sub(r"[^a-z0-9]", "", name.lower())
    return _ALIASES.get(k, k)


def split_rows(text: str) -> tuple[list[list[str]], str]:
    """The file's rows of cells and its separator: the first line's most frequent of , ; tab — ;
    or tab also when it has up to twice as many commas (a row of decimal commas, ``0,807;-0,063``)
    — or runs of spaces (``" "``) when it has none of them or holds space separated numbers with
    decimal commas."""
    first = text.split("\n", 1)[0]
    sep = max(";\t", key=first.count)
    if not first.count(sep) or 2 * first.count(sep) < first.count(","):
        sep = ","
        words = first.split()
        if not first.count(",") or (len(words) > 1 and all(_number(w) for w in words)):
            return [ln.split() for ln in text.splitlines()], " "
    return list(csv.reader(text.splitlines(), delimiter=sep)), sep


def _number(cell: str) -> bool:
    try:
        float(cell.replace(",", "."))
    except ValueError:
        return False
    return True


def add_header(rows: list[list[str]], path: str) -> list[list[str]]:
    """A file without a header row (its first row all numbers): a time column, then the 20 joints
    in the SDK v1 order (:data:`KINECT_V1`), each x y z (61 cells a row) or x y z and a fourth
    value — a tracking state or w, ignored — (81, MSRC-12's layout) → those rows under the header
    such a file would have. Any other file is returned as it is."""
    first = list(rows[0])
    while first and not first[-1].strip():          # a separator closing each line
        first.pop()
    if not first or not all(_number(c.strip()) for c in first):
        return rows
    axes = _HEADERLESS.get(len(first))
    if axes is None:
        raise SchemaError(f"Kinect CSV {path}: no header row, and {len(first)} numbers in the first row (a file "
                          "without one holds a time and 20 joints in the SDK v1 order: 61 = 1 + 20 × x y z, or "
                          "81 = 1 + 20 × x y z and a state)",
                          "add a header row naming the columns (time_s, HipCenter_X, HipCenter_Y, …)")
    return [["time"] + [f"{j}_{a}" for j in KINECT_V1 for a in axes]] + rows


def one_performer(rows: list[list[str]], path: str) -> list[list[str]]:
    """With a body / skeleton id column (either layout), the rows of the performer of the most
    rows (of a tie, the first in the file), logged when there were several."""
    head = [key(h) for h in rows[0]]
    bc = next((head.index(k) for k in _BODY_COLUMNS if k in head), None)
    if bc is None:
        return rows
    body = [r for r in rows[1:] if any(x.strip() for x in r)]
    ids = [r[bc].strip() if bc < len(r) else "" for r in body]
    seen = list(dict.fromkeys(ids))           # in file order: a tie keeps the first performer
    keep = max(seen, key=ids.count) if ids else ""
    if len(seen) > 1:
        log.warning("%s: %d performers (column %r); keeping %r, the one of the most rows (the first "
                    "of a tie)", path, len(seen), rows[0][bc], keep)
    return rows[:1] + [r for r, i in zip(body, ids) if i == keep]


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


def widen(rows: list[list[str]], path: str) -> list[list[str]]:
    """A file of one row per joint and frame (columns joint, x, y, z and a time or frame column)
    → one row per frame with ``<Joint>_X`` columns; any other layout is returned as it is."""
    head = [key(h) for h in rows[0]]
    jc = next((head.index(k) for k in _JOINT_COLUMNS if k in head), None)
    if jc is None or not all(a in head for a in "xyz"):
        return rows
    tc = next((c for c, h in enumerate(rows[0]) if TIME.match(h.strip())), None)
    fc = tc if tc is not None else next((head.index(k) for k in FRAME_COLUMNS if k in head), None)
    if fc is None:
        raise SchemaError(f"Kinect CSV {path}: one row per joint, but no time or frame column",
                          "add a time column (time_s) or a frame column (and pass --fps)")
    lc = next((head.index(k) for k in LABEL_COLUMNS if k in head), None)
    xyz = [head.index(a) for a in "xyz"]
    body = [r for r in rows[1:] if len(r) > max(jc, fc, *xyz) and r[jc].strip()]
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

"""Clip files: skeleton-level data, one ``.npz`` per clip (DESIGN §5).

Keys: ``joints`` float32 (T, 16, 3) metres, world frame z-up, NaN = missing;
``joint_names`` (16,) str in :data:`streamer.skeleton.JOINT_NAMES` order; ``fps`` scalar;
either ``label`` (str, one action) or ``segments`` int (K, 2) [start, end) frames with
``segment_labels`` (K,) str; optional ``subject`` (str) and ``primitive_bounds`` — ground-truth
limb primitive boundaries (frames), int (M, 2) rows of (limb index, frame), for synthetic clips.
"""
from __future__ import annotations

import glob
import math
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from streamer.errors import SchemaError
from streamer.io.atomic import atomic_path
from streamer.skeleton import JOINT_NAMES, N_JOINTS


@dataclass
class Clip:
    joints: np.ndarray
    fps: float
    label: str | None = None
    segments: np.ndarray | None = None
    segment_labels: tuple[str, ...] | None = None
    subject: str = ""
    primitive_bounds: np.ndarray | None = None
    path: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def is_continuous(self) -> bool:
        return self.segments is not None


def save_clip(path: str | Path, clip: Clip) -> None:
    """Write ``clip`` as a ``.npz`` clip file (layout: DESIGN §5; joints float32 (T, 16, 3) m).

    A clip :func:`load_clip` would refuse (joints not (T, 16, 3), fps outside [1, 1000], no
    label, segments and labels that disagree) raises SchemaError and writes nothing."""
    d: dict = {"joints": np.asarray(clip.joints, np.float32), "joint_names": np.array(JOINT_NAMES),
               "fps": np.float64(clip.fps), "subject": np.array(clip.subject)}
    if clip.segments is not None:
        d["segments"] = np.asarray(clip.segments, np.int64).reshape(-1, 2)
        d["segment_labels"] = np.array(clip.segment_labels if clip.segment_labels else [], dtype=str)
    else:
        d["label"] = np.array(clip.label or "")
    if clip.primitive_bounds is not None:
        d["primitive_bounds"] = np.asarray(clip.primitive_bounds, np.int64).reshape(-1, 2)
    _clip(d, str(path))   # what load_clip would refuse is not written (SchemaError naming the key)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:   # open(): savez would append ".npz" to a name
        np.savez_compressed(f, **d)


#: what a damaged .npz can raise while read (a bad zip, a bad deflate stream, a bad .npy)
_ZIP_ERRORS = (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError)
#: largest array a clip may hold (bytes); a header declaring more is refused before any allocation
MAX_ARRAY_BYTES = 1 << 30


def _member(z: Any, key: str, path: str) -> np.ndarray:
    """Array ``key`` of the open npz ``z``, its .npy header checked against the bytes it holds
    (a header may declare any shape: numpy would allocate it before reading)."""
    name = key + ".npy"
    try:
        info = z.zip.getinfo(name)
        with z.zip.open(name) as f:
            version = np.lib.format.read_magic(f)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _fortran, dtype = read(f)
            head = f.tell()
    except Exception as e:   # numpy parses the header with tokenize/ast: a damaged one can raise anything
        if isinstance(e, MemoryError):
            raise
        raise SchemaError(f"clip {path}: {key!r} is not a readable array ({e})",
                          "clips are .npz files written by save_clip") from None
    if dtype.hasobject:
        raise SchemaError(f"clip {path}: {key!r} holds Python objects", "clips hold plain arrays only")
    nbytes = math.prod(shape) * dtype.itemsize
    if nbytes > MAX_ARRAY_BYTES or nbytes != info.file_size - head:
        raise SchemaError(f"clip {path}: {key!r} declares {shape} {dtype} ({nbytes} bytes) but holds "
                          f"{info.file_size - head} bytes", "the file is damaged or not a clip: write it again")
    try:
        return z[key]
    except _ZIP_ERRORS as e:
        raise SchemaError(f"clip {path}: cannot read {key!r} ({e})", "the file is damaged: write it again") from None


def _text(a: np.ndarray, key: str, path: str) -> str:
    if a.shape != () or a.dtype.kind not in "US":
        raise SchemaError(f"clip {path}: {key!r} must be one string, got {a.dtype} {a.shape}")
    return str(a)


def load_clip(path: str | Path) -> Clip:
    """Read and validate one clip; SchemaError names the file, the key and the fix."""
    path = str(path)
    if not Path(path).is_file():
        raise SchemaError(f"clip {path}: not a file", "pass .npz clip files (or a directory of them)")
    f = open(path, "rb")                    # ours to close, whatever np.load makes of it
    try:
        z = np.load(f, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise SchemaError(f"clip {path}: a single array, not a clip (.npz of named arrays)",
                              "clips are .npz files written by save_clip")
    except _ZIP_ERRORS as e:
        f.close()
        raise SchemaError(f"clip {path}: cannot read ({e})", "clips are .npz files written by save_clip") from None
    except BaseException:
        f.close()
        raise
    with f, z:
        arrays = {k: _member(z, k, path) for k in z.files if k in _KEYS}
    return _clip(arrays, path)


#: the arrays of a clip file (others are left unread)
_KEYS = ("joints", "joint_names", "fps", "subject", "segments", "segment_labels", "label", "primitive_bounds")


def _clip(a: dict[str, np.ndarray], path: str) -> Clip:
    """The clip of the arrays of a clip file, validated (SchemaError names the key and the fix)."""
    for k in ("joints", "fps"):
        if k not in a:
            raise SchemaError(f"clip {path}: missing key {k!r}", "see streamer/io/clips.py for the layout")
    joints = a["joints"]
    if joints.ndim != 3 or joints.shape[1:] != (N_JOINTS, 3) or joints.dtype.kind != "f":
        raise SchemaError(f"clip {path}: 'joints' must be float (T, {N_JOINTS}, 3), got "
                          f"{joints.dtype} {joints.shape}", "convert with an importer in streamer/io")
    if "joint_names" in a:
        names = a["joint_names"]
        if names.dtype.kind not in "US" or tuple(str(x) for x in names.ravel()) != JOINT_NAMES:
            raise SchemaError(f"clip {path}: 'joint_names' differ from the streamer skeleton order",
                              f"reorder joints to {', '.join(JOINT_NAMES)}")
    fps_a = a["fps"]
    if fps_a.shape != () or fps_a.dtype.kind not in "iuf":
        raise SchemaError(f"clip {path}: 'fps' must be one number, got {fps_a.dtype} {fps_a.shape}",
                          "store fps as a float scalar, e.g. np.float64(30.0)")
    fps = float(fps_a)
    if not np.isfinite(fps) or not 1.0 <= fps <= 1000.0:
        raise SchemaError(f"clip {path}: fps = {fps} must be in [1, 1000]", "store the clip's frame rate (Hz)")
    clip = Clip(joints=joints.astype(np.float32), fps=fps, path=path,
                subject=_text(a["subject"], "subject", path) if "subject" in a else "")
    if "segments" in a:
        seg = a["segments"]
        labels = a.get("segment_labels", np.array([], str))
        if labels.dtype.kind not in "US" or labels.ndim != 1:
            raise SchemaError(f"clip {path}: 'segment_labels' must be (K,) strings")
        labels = tuple(str(x) for x in labels)
        if seg.ndim != 2 or seg.shape[1] != 2 or seg.dtype.kind not in "iu" or len(labels) != len(seg):
            raise SchemaError(f"clip {path}: 'segments' must be int (K, 2) with K 'segment_labels', got "
                              f"{seg.dtype} {seg.shape} and {len(labels)} labels")
        if np.any(seg[:, 0] >= seg[:, 1]) or seg.min(initial=0) < 0 or seg.max(initial=0) > len(joints):
            raise SchemaError(f"clip {path}: 'segments' rows must be 0 <= start < end <= {len(joints)}")
        clip.segments, clip.segment_labels = seg.astype(np.int64), labels
    elif "label" in a and _text(a["label"], "label", path):
        clip.label = str(a["label"])
    else:
        raise SchemaError(f"clip {path}: neither 'label' nor 'segments'", "add the action label(s)")
    if "primitive_bounds" in a:
        pb = a["primitive_bounds"]
        if pb.dtype.kind not in "iu":
            raise SchemaError(f"clip {path}: 'primitive_bounds' must be integers")
        clip.primitive_bounds = pb.astype(np.int64)
    return clip


def resample(joints: np.ndarray, fps: float, target: float) -> np.ndarray:
    """Linear resampling of (T, J, 3) joints to ``target`` fps (NaN where a neighbour is NaN)."""
    if abs(fps - target) < 1e-9:
        return np.asarray(joints, np.float64)
    j = np.asarray(joints, np.float64)
    T = j.shape[0]
    if T == 0:
        return j
    n = max(1, int(np.floor((T - 1) * target / fps)) + 1)
    x = np.arange(n) * fps / target
    i0 = np.clip(np.floor(x).astype(int), 0, T - 1)
    i1 = np.clip(i0 + 1, 0, T - 1)
    w = (x - i0)[:, None, None]
    return (1 - w) * j[i0] + w * j[i1]


def clip_units(clip: Clip, fps: float, n_frames: int) -> list[tuple[int, int, str]]:
    """The clip's true units (start, end, label) in frames at ``fps`` (the clip resampled to
    ``n_frames``): its ``segments``, or one unit spanning a single-action clip."""
    if not clip.is_continuous:
        return [(0, int(n_frames), str(clip.label))]
    scale = fps / clip.fps
    return [(int(round(s * scale)), max(int(round(e * scale)), int(round(s * scale)) + 1), lab)
            for (s, e), lab in zip(clip.segments, clip.segment_labels)]


def cut_units(clip: Clip, context_s: float = 0.0) -> list[Clip]:
    """A continuous clip's labelled units as single-action clips, each with up to ``context_s``
    seconds of the unlabelled recording before and after it (whatever the performer did there;
    never into a neighbouring labelled unit or past the recording's ends). A single-action clip
    comes back as it is.

    Each unit clip keeps the subject and path; ``extra`` gains ``unit`` (its index), ``unit_start``
    / ``unit_end`` (the labelled frames in the source) and ``context_s``."""
    if not clip.is_continuous:
        return [clip]
    if not 0.0 <= context_s <= 3600.0:
        raise ValueError(f"context_s = {context_s!r}: use 0…3600 seconds")
    pad = int(round(context_s * clip.fps))
    segs = clip.segments.tolist()
    out = []
    for k, ((s, e), lab) in enumerate(zip(segs, clip.segment_labels)):
        before = [e2 for s2, e2 in segs if s2 < s] + [0]
        after = [s2 for s2, e2 in segs if s2 > s] + [clip.n_frames]
        a, b = max(min(max(before), s), s - pad), min(max(min(after), e), e + pad)
        out.append(Clip(joints=clip.joints[a:b], fps=clip.fps, label=lab, subject=clip.subject, path=clip.path,
                        extra={**clip.extra, "unit": k, "unit_start": int(s), "unit_end": int(e),
                               "context_s": float(context_s)}))
    return out


#: a clip needs joints in at least this many frames to be trained on or scored
MIN_FRAMES = 2


def clip_problem(clip: Clip) -> str | None:
    """Why a clip cannot be used for training or scoring (None = usable): no joint data at
    all (all NaN), all coordinates zero (a recorder's "not tracked"), or fewer than
    :data:`MIN_FRAMES` frames with any joint."""
    j = np.asarray(clip.joints)
    fin = np.isfinite(j)
    if not fin.any():
        return "no joint data (all NaN)"
    if not np.any(j[fin]):
        return "all joint coordinates are zero"
    frames = int(fin.all(axis=-1).any(axis=-1).sum())
    if frames < MIN_FRAMES:
        return f"{frames} frame{'s' if frames != 1 else ''} with joints (need >= {MIN_FRAMES})"
    return None


def expand_paths(paths: list[str], pattern: str, missing: Callable[[str], Exception]) -> set[str]:
    """Files named by ``paths``: directories (searched recursively for ``pattern``), globs and
    files; a path that does not exist raises ``missing(path)``."""
    out: set[str] = set()
    for p in paths:
        pp = Path(p)
        if pp.is_dir():
            out.update(str(x) for x in pp.rglob(pattern))
        elif any(c in p for c in "*?["):
            out.update(glob.glob(p, recursive=True))
        elif pp.is_file():
            out.add(str(pp))
        else:
            raise missing(p)
    return out


def expand_clip_paths(paths: list[str]) -> list[str]:
    """Directories (recursively, ``*.npz``), globs and files → sorted unique list of files."""
    out = expand_paths(paths, "*.npz", lambda p: SchemaError(f"clip path {p!r} does not exist",
                                                             "pass clip files, directories or globs"))
    if not out:
        from streamer.io.sources import import_remedy
        raise SchemaError(f"no clip files (.npz) found in {', '.join(map(str, paths))}",
                          import_remedy(paths, "generate some with `streamer synth-clips`, or convert a data set's "
                                               "files with `streamer import-clips`"))
    return sorted(out)

"""Exports of a session (:mod:`.session`) to the tools of the field.

=======  =====================================  ==========================================
format   file                                   module
=======  =====================================  ==========================================
bvh      ``STEM.bvh`` (Blender, MotionBuilder)  :mod:`.bvh`
trc      ``STEM.trc`` (OpenSim, Pose2Sim)       :mod:`.mocap`
c3d      ``STEM.c3d`` (biomechanics)            :mod:`.mocap`
json     ``STEM.annotations.json``              :mod:`.annotations`
csv      ``STEM.annotations.csv``               :mod:`.annotations`
eaf      ``STEM.eaf`` (ELAN)                    :mod:`.annotations`
png      ``STEM.timeline.png``                  :mod:`streamer.report.timeline`
=======  =====================================  ==========================================

Every file is written atomically (:mod:`streamer.io.atomic`).
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from streamer.errors import ConfigError, SchemaError
from streamer.export.session import Session, load_session
from streamer.io.atomic import atomic_write, ensure_dir, keep_previous

log = logging.getLogger(__name__)

JOINT_FORMATS = ("bvh", "trc", "c3d")
ANNOTATION_FORMATS = ("json", "csv", "eaf", "png")
FORMATS = JOINT_FORMATS + ANNOTATION_FORMATS
BVH_UNITS = {"m": 1.0, "cm": 100.0, "mm": 1000.0}
SUFFIX = {"bvh": ".bvh", "trc": ".trc", "c3d": ".c3d", "json": ".annotations.json", "csv": ".annotations.csv",
          "eaf": ".eaf", "png": ".timeline.png"}


@dataclass
class ExportResult:
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)       # one line each, for the user
    bvh_error_m: float | None = None                      # max |BVH FK − joints| over measured joints


def _has_joints(s: Session) -> bool:
    return s.joints is not None and bool(np.isfinite(s.joints).all(-1).any())


def plan_formats(s: Session, formats: list[str] | None) -> tuple[list[str], list[str]]:
    """Formats to write and notes on defaults left out; ConfigError when an asked one cannot be."""
    joints, annots = _has_joints(s), bool(s.intervals)
    if not joints and not annots:
        what = "holds no joints" if s.joints is None else "has no measured joints"
        raise ConfigError(f"{s.source} {what} and no final labels, segments or true units: nothing to export",
                          "pass a recording with pose/joints or truth/joints, a clip, or a `streamer label` output "
                          "with final labels (provisional ones are not exported: a session too short for a unit to "
                          "be decided has none)")
    if formats is None:
        out = [f for f in FORMATS if (f in JOINT_FORMATS and joints) or (f in ANNOTATION_FORMATS and annots)]
        notes = []
        if not joints:
            notes.append(f"no joints in {s.source}: skipped {', '.join(JOINT_FORMATS)}")
        if not annots:
            notes.append(f"no annotations in {s.source}: skipped {', '.join(ANNOTATION_FORMATS)}")
        return out, notes
    for f in formats:
        if f in JOINT_FORMATS and not joints:
            raise ConfigError(f"--formats {f}: {s.source} has no joints",
                              "export a recording with pose/joints (or truth/joints) or a clip, or leave out "
                              + ", ".join(JOINT_FORMATS))
        if f in ANNOTATION_FORMATS and not annots:
            raise ConfigError(f"--formats {f}: {s.source} has no labels, segments or true units",
                              "run `streamer label` on it and export that output too, or leave out "
                              + ", ".join(ANNOTATION_FORMATS))
    return list(formats), []


def timeline_of(s: Session, title: str = "") -> bytes:
    """The session's timeline PNG (behaviours, truth, labels, per-limb primitives)."""
    from streamer.report.timeline import timeline_png
    from streamer.skeleton import LIMB_NAMES
    prims = s.level("primitive")
    return timeline_png(
        truth=[(i.start_s, i.end_s, i.label) for i in s.level("truth_unit")],
        labels=[(i.start_s, i.end_s, i.label) for i in s.level("action_unit")],
        primitives={l: [(i.start_s, i.end_s, int(i.label)) for i in prims if i.tier == l] for l in LIMB_NAMES}
        if prims else None,
        duration=s.n_frames / s.fps if s.n_frames else None, title=title,
        behaviours=[(i.start_s, i.end_s, i.label) for i in s.level("behaviour_unit")])


_EAF_DATE = re.compile(rb' DATE="[^"]*"')


def _edited(path: Path, data: bytes | str) -> bool:
    """Whether an existing ``path`` holds other than ``data`` (an ELAN file's DATE aside)."""
    if not path.is_file():
        return False
    new = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    return _EAF_DATE.sub(b"", path.read_bytes(), 1) != _EAF_DATE.sub(b"", new, 1)


def export_session(s: Session, outdir: str | Path, formats: list[str] | None = None, stem: str | None = None,
                   bvh_units: str = "m", trc_units: str = "m", bvh_rigid: bool = False) -> ExportResult:
    """Write ``formats`` (default: all the session supports) of ``s`` into ``outdir``."""
    fmts, notes = plan_formats(s, formats)
    out = ensure_dir(outdir)
    stem = stem or Path(s.source).stem
    res = ExportResult(notes=notes)
    scale = BVH_UNITS.get(bvh_units)
    if scale is None:
        raise ConfigError(f"BVH units {bvh_units!r}", f"use one of {', '.join(BVH_UNITS)}")
    for f in fmts:
        path = out / (stem + SUFFIX[f])
        if f == "bvh":
            from streamer.export.bvh import bvh_joint_positions, format_bvh, solve_bvh
            try:
                m = solve_bvh(s.joints, s.fps, scale=scale, stretch=not bvh_rigid)
            except SchemaError as e:        # bones never seen: a format this source cannot fill
                if formats is not None:
                    raise
                res.notes.append(f"{e.problem}: skipped bvh")
                continue
            err = np.linalg.norm(bvh_joint_positions(m, scale) - s.joints, axis=-1)
            err = np.where(m.filled | ~np.isfinite(err), 0.0, err)
            res.bvh_error_m = float(err.max(initial=0.0))
            data: bytes | str = format_bvh(m)
            held = int(m.filled.any(1).sum())
            res.notes.append(f"BVH: joints reproduced within {1000 * res.bvh_error_m:.3f} mm "
                             + ("(rigid bones: the lengths' variation) " if bvh_rigid else "")
                             + f"on the frames measured; {held} of {len(m.motion)} frames fill missing joints")
        elif f == "trc":
            from streamer.export.mocap import trc_text
            data = trc_text(s.joints, s.fps, path.name, units=trc_units)
        elif f == "c3d":
            from streamer.export.mocap import c3d_bytes
            data = c3d_bytes(s.joints, s.fps)
        elif f == "json":
            from streamer.export.annotations import annotations_json
            data = annotations_json(s)
        elif f == "csv":
            from streamer.export.annotations import annotations_csv
            data = annotations_csv(s)
        elif f == "eaf":
            from streamer.export.annotations import annotations_eaf
            data = annotations_eaf(s)
        else:
            data = timeline_of(s, title=Path(s.source).name)
        if _edited(path, data) and (kept := keep_previous(path)):   # e.g. an .eaf corrected in ELAN since
            res.notes.append(f"{path.name} replaced: the file it replaces is kept as {kept.name}")
        res.files.append(atomic_write(path, data))
    return res


__all__ = ["FORMATS", "ExportResult", "Session", "export_session", "load_session", "plan_formats", "timeline_of"]

"""``streamer export SRC... --to DIR``: a session's joints and labels in the formats of the field.

SRC: an MCAP recording (joints from ``pose/joints``, else another ``Joints3D`` topic, else
``truth/joints``; labels, segments and true units if recorded), a ``streamer label`` output
(``.jsonl``/``.mcap``) or a clip (``.npz``). Several SRCs merge (a recording and its offline
labels). Formats and their conventions: docs/export.md and :mod:`streamer.export`.
"""
from __future__ import annotations

import argparse
import os
import sys

from streamer.errors import ConfigError

HELP = "export a recording / label output / clip to BVH, TRC, C3D, JSON, CSV, ELAN and a timeline PNG"


def _formats(text: str) -> list[str]:
    from streamer.export import FORMATS
    out = [f.strip().lower() for f in text.split(",") if f.strip()]
    bad = [f for f in out if f not in FORMATS]
    if bad or not out:
        raise argparse.ArgumentTypeError(f"--formats {text!r}: unknown {', '.join(bad) or '(empty)'}; "
                                         f"choose from {','.join(FORMATS)}")
    return list(dict.fromkeys(out))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("src", nargs="+", help="recording (.mcap), `streamer label` output (.jsonl/.mcap) or clip (.npz)")
    p.add_argument("--to", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--formats", type=_formats, default=None,
                   help="comma-separated subset of bvh,trc,c3d,json,csv,eaf,png (default: all the sources support)")
    p.add_argument("--joints", metavar="TOPIC", help="joints topic of a recording (default pose/joints, else "
                                                      "another Joints3D topic, else truth/joints)")
    p.add_argument("--labels", metavar="TOPIC", help="ActionLabel topic to export, when a source has several (e.g. "
                                                      "two recognisers'; default: its only one)")
    p.add_argument("--name", help="file name stem (default: the first source's)")
    p.add_argument("--bvh-units", choices=("m", "cm", "mm"), default="m",
                   help="BVH length unit (default m: Blender's default import scale; cm for MotionBuilder)")
    p.add_argument("--bvh-rigid", action="store_true",
                   help="BVH rotations only (bones rigid at the session's lengths; for readers without position "
                        "channels on joints): positions then deviate by the bone-length variation")
    p.add_argument("--trc-units", choices=("m", "mm"), default="m", help="TRC length unit (default m, as Pose2Sim)")


def _check_name(name: str | None) -> None:
    """ConfigError for a ``--name`` that is not a plain file name stem (``../evil`` wrote outside --to)."""
    if name is None:
        return
    seps = {"/", os.sep, os.altsep} - {None}
    if name in ("", ".", "..") or any(s in name for s in seps):
        raise ConfigError(f"--name {name!r} is not a file name (it must not hold a path separator or be '..')",
                          "give a plain name such as take1; choose the directory with --to")


def _check_one_clip(src: list[str]) -> None:
    """ConfigError for several clips (``export clips/*.npz``): sources merge into one session, so
    the files would hold the first clip's joints under the last one's true units."""
    clips = [s for s in src if s.lower().endswith(".npz")]
    if len(clips) > 1:
        raise ConfigError(f"{len(clips)} clips given ({', '.join(clips[:2])}{', …' if len(clips) > 2 else ''}): "
                          "an export is of one session (a clip or a recording, with its label outputs)",
                          'export each on its own, e.g. for f in clips/*.npz; do streamer export "$f" --to out/; done')


def run(args: argparse.Namespace) -> int:
    from streamer.export import export_session, load_session
    _check_name(args.name)
    _check_one_clip(args.src)
    s = load_session(args.src, joints_topic=args.joints, labels_topic=args.labels)
    if s.fps <= 0:
        raise ConfigError(f"{args.src[0]}: frame rate {s.fps}", "the recording's stamps must increase")
    res = export_session(s, args.to, args.formats, stem=args.name, bvh_units=args.bvh_units,
                         trc_units=args.trc_units, bvh_rigid=args.bvh_rigid)
    what = f"{s.n_frames} frames at {s.fps:.4g} fps" if s.n_frames else "no joints"
    levels = ", ".join(f"{len(s.level(lv))} {lv.replace('_', ' ')}s" for lv in s.levels()) or "no annotations"
    print(f"{s.source}: {what} ({s.joints_topic or '-'}); {levels}", file=sys.stderr)
    for n in res.notes:
        print(f"  {n}", file=sys.stderr)
    for f in res.files:
        print(f)
    return 0

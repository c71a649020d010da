r"""``streamer import-clips FORMAT SRC... OUTDIR``: convert public skeleton data to clip files.

FORMAT: ``msr`` (MSR Action3D ``aXX_sYY_eZZ_skeleton3D.txt``), ``utkinect`` (``joints_sNN_eMM.txt``
with ``actionLabel.txt`` beside them), ``amc`` (HDM05/CMU ASF/AMC; the ASF next to each AMC),
``bvh`` (Biovision hierarchy, :mod:`streamer.io.bvh`), ``kinect-csv`` (a CSV with one column per
Kinect joint coordinate and a time column, :mod:`streamer.io.kinect_csv`). SRC may be files,
directories (searched recursively) or globs. ``--label`` / ``--subject`` set a BVH or CSV clip's
action (default: the file name; a CSV's ``label`` column makes a continuous clip) and performer;
``--pattern REGEX`` reads them from each file's path instead, by the named groups ``label`` and
``subject`` (a data set laid out ``adult03/drink_2.csv``: ``--pattern
'(?P<subject>[^/]+)/(?P<label>[^/_]+)_\d+\.csv$'``). Files whose names repeat in different folders
are written as ``<folder>_<name>.npz`` (never one over another). A BVH or CSV file's distance unit
(metres, centimetres or millimetres) is told from the body's size; ``--scale`` gives it instead.
``--units`` writes each labelled unit of a continuous recording as its own single-action clip
(``<name>_uNN_<label>.npz``), with ``--context`` seconds of the recording on either side: the
isolated-action protocol of a continuous data set, trimmed or untrimmed.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from streamer.commands._common import Progress
from streamer.errors import ConfigError, SchemaError
from streamer.io.clips import expand_paths
from streamer.io.sources import PATTERNS as _PATTERNS
from streamer.io.sources import formats_in

HELP = "convert MSR Action3D / UTKinect / ASF-AMC / BVH / Kinect CSV skeleton files into streamer clips"


def add_arguments(p) -> None:
    p.add_argument("format", choices=sorted(_PATTERNS), help="source format")
    p.add_argument("src", nargs="+", help="source files, directories or globs")
    p.add_argument("outdir", help="output directory (created)")
    p.add_argument("--fps", type=float, default=None,
                   help="output rate: UTKinect resampling (default 15), AMC decimation (default 30), BVH "
                        "decimation (default: native), Kinect CSV resampling (default: its median rate)")
    p.add_argument("--no-level", action="store_true", help="Kinect sets: keep the sensor's pitch")
    p.add_argument("--label", default="", help="bvh / kinect-csv: the clips' action label (default: file name)")
    p.add_argument("--subject", default="", help="bvh / kinect-csv: the performer (for subject splits)")
    p.add_argument("--pattern", metavar="REGEX",
                   help="bvh / kinect-csv: read the label and/or subject from each file's path by the named "
                        "groups (?P<label>…) and (?P<subject>…), e.g. '(?P<subject>[^/]+)/(?P<label>[^/_]+)_\\d+\\.csv$'")
    p.add_argument("--up", choices=("y", "z"), default="y", help="bvh: the file's up axis (default y)")
    p.add_argument("--scale", default="auto", metavar="M_PER_UNIT",
                   help="bvh / kinect-csv: metres per file unit (1 metres, 0.01 centimetres, 0.001 millimetres; "
                        "default auto: told from the body's size)")
    p.add_argument("--units", action="store_true", help="continuous recordings: one single-action clip per "
                                                          "labelled unit (<name>_uNN_<label>.npz)")
    p.add_argument("--context", type=float, default=0.0, metavar="SECONDS",
                   help="with --units: seconds of the recording kept before and after each unit (default 0)")
    p.add_argument("--labels", metavar="FILE", help="utkinect: the action label file (default: actionLabel.txt "
                                                     "beside the recordings; e.g. actionLabel_modified.txt)")


def _sources(fmt: str, src: list[str]) -> list[Path]:
    out = {Path(f) for f in expand_paths(src, _PATTERNS[fmt], lambda s: ConfigError(
        f"source {s!r} does not exist", "pass files, directories or globs"))}
    if not out:
        other = [f for f in formats_in(src) if f != fmt]
        raise ConfigError(f"no {fmt} files ({_PATTERNS[fmt]}) found in {', '.join(src)}",
                          f"it holds {' and '.join(other)} files: pass that FORMAT" if other else
                          f"point SRC at the data set's skeleton files (named {_PATTERNS[fmt]})")
    return sorted(out)


def _pattern(args) -> re.Pattern | None:
    if not args.pattern:
        return None
    if args.format not in ("bvh", "kinect-csv"):
        raise ConfigError(f"--pattern with {args.format}", "the msr / utkinect / amc files name their own "
                          "actions and subjects: leave --pattern out")
    try:
        rx = re.compile(args.pattern)
    except re.error as e:
        raise ConfigError(f"--pattern {args.pattern!r}: {e}", "give a Python regular expression") from None
    groups = set(rx.groupindex) & {"label", "subject"}
    if not groups:
        raise ConfigError(f"--pattern {args.pattern!r} has no (?P<label>…) or (?P<subject>…) group",
                          "name the parts of the path to read, e.g. (?P<label>[^/_]+)")
    for g in groups:
        if getattr(args, g):
            raise ConfigError(f"--{g} {getattr(args, g)!r} and a (?P<{g}>…) group in --pattern",
                              f"give the {g} one way")
    return rx


def _scale(args) -> float | str:
    if args.scale == "auto":
        return "auto"
    try:
        s = float(args.scale)
    except ValueError:
        s = float("nan")
    if args.format not in ("bvh", "kinect-csv") or not 0 < s < float("inf"):
        raise ConfigError(f"--scale {args.scale!r} with {args.format}", "give metres per file unit (1, 0.01, "
                          "0.001) or auto, for bvh or kinect-csv files (the other formats have their own units)")
    return s


def _out_names(files: list[Path]) -> list[str]:
    """Output stems: the file's own, or, when two files share it, its path below the files' common
    folder joined by ``_`` (``drink/s01.csv`` → ``drink_s01``)."""
    stems = [f.stem.replace("_skeleton3D", "") for f in files]
    if len(set(stems)) == len(stems):
        return stems
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files]))
    names = ["_".join(f.resolve().relative_to(root).with_suffix("").parts) for f in files]
    if len(set(names)) < len(names):
        raise ConfigError("the source files' names collide even with their folders", "import them in batches "
                          "into separate output folders")
    return names


def _load(args, f: Path, rx: re.Pattern | None, scale: float | str):
    """The clip of source file ``f``, or one line saying why it could not be read."""
    from streamer.io.bvh import load_bvh
    from streamer.io.importers import load_asf_amc, load_msr_action3d, load_utkinect
    from streamer.io.kinect_csv import load_kinect_csv

    got = {}
    if rx is not None:
        m = rx.search(f.as_posix())
        if m is None:
            return f"{f.name}: its path {f.as_posix()!r} does not match --pattern"
        got = {k: v for k, v in m.groupdict().items() if k in ("label", "subject") and v}
    try:
        if args.format == "msr":
            return load_msr_action3d(f, level=not args.no_level)
        if args.format == "utkinect":
            return load_utkinect(f, labels=args.labels, fps=args.fps or 15.0, level=not args.no_level)
        if args.format == "amc":
            return load_asf_amc(f, fps=args.fps or 30.0)
        if args.format == "bvh":
            clip = load_bvh(f, up=args.up, label=got.get("label", args.label), fps=args.fps, scale=scale)
            clip.subject = got.get("subject", args.subject)
            return clip
        return load_kinect_csv(f, fps=args.fps, label=got.get("label", args.label),
                               subject=got.get("subject", args.subject), level=not args.no_level, scale=scale)
    except SchemaError as e:
        return f"{f.name}: {e}"


def _save(save_clip, path: Path, clip, src: Path, failed: list[str]) -> bool:
    """Write one imported clip; one that is no clip (save_clip's SchemaError) is a failed file."""
    try:
        save_clip(path, clip)
    except SchemaError as e:
        failed.append(f"{src.name}: {e}")
        return False
    return True


def run(args) -> int:
    from streamer.io.clips import cut_units, save_clip

    rx = _pattern(args)
    scale = _scale(args)
    files = _sources(args.format, args.src)
    names = _out_names(files)
    if args.labels and not Path(args.labels).is_file():
        raise ConfigError(f"--labels {args.labels!r} does not exist", "give the UTKinect actionLabel file")
    if not 0.0 <= args.context <= 3600.0 or (args.context and not args.units):
        raise ConfigError(f"--context {args.context}", "give seconds in 0…3600, together with --units")
    out = Path(args.outdir)
    out.mkdir(parents=True, exist_ok=True)
    before = {q.name for q in out.glob("*.npz")}
    whole, failed, written, stems = 0, [], set(), []
    by_stem = args.format in ("bvh", "kinect-csv") and not args.label and (rx is None or "label" not in rx.groupindex)
    with Progress(f"importing {args.format}", len(files), "files") as bar:
        for f, stem in zip(files, names):
            clip = _load(args, f, rx, scale)
            if isinstance(clip, str):
                failed.append(clip)
            elif args.units and clip.is_continuous:
                for u in cut_units(clip, args.context):
                    name = f"{stem}_u{u.extra['unit']:02d}_{u.label}.npz"
                    if _save(save_clip, out / name, u, f, failed):
                        written.add(name)
            elif _save(save_clip, out / (stem + ".npz"), clip, f, failed):
                written.add(stem + ".npz")
                whole += args.units
                stems += [clip.label] if by_stem and not clip.is_continuous else []
            bar.update()
    n = len(written)
    print(f"wrote {n} clips to {out}" + (f"; {len(failed)} failed:" if failed else ""))
    if whole:
        print(f"  {whole} single-action clips written whole (--units cuts continuous recordings only)")
    for line in failed:
        print(f"  {line}")
    if len(stems) >= 3 and len(set(stems)) == len(stems):
        print(f"  note: each clip is labelled with its file name ({len(stems)} clips, {len(stems)} labels): "
              "--pattern '…(?P<label>…)…' reads the action from the paths (e.g. drink_2.csv → drink), --label "
              "gives one to all")
    other = sorted(before - written)
    if other:
        print(f"  note: {out} also holds {len(other)} clips this import did not write ({', '.join(other[:3])}"
              f"{', …' if len(other) > 3 else ''}): train / evaluate on the folder read them too; import into an "
              "empty folder to keep data sets apart")
    return 0 if n else 2

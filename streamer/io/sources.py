"""The raw skeleton formats ``streamer import-clips`` converts to clips, and the files of each.

One table for the importer (which files of a folder to read) and for the commands that read
clips (a folder of raw files and no clips: the remedy names the ``import-clips`` command).
"""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

#: format name → the file names of that format (a glob)
PATTERNS = {"msr": "a*_s*_e*_skeleton3D.txt", "utkinect": "joints_s*_e*.txt", "amc": "*.amc", "bvh": "*.bvh",
            "kinect-csv": "*.csv"}


def formats_in(paths: Iterable[str | Path]) -> list[str]:
    """The formats of :data:`PATTERNS` with files in the directories among ``paths`` (recursively)."""
    dirs = [Path(p) for p in paths if Path(p).is_dir()]
    return [f for f in sorted(PATTERNS) if any(next(d.rglob(PATTERNS[f]), None) for d in dirs)]


def import_remedy(paths: Iterable[str | Path], otherwise: str) -> str:
    """The remedy for "no clips in ``paths``": the ``streamer import-clips`` command when they
    hold raw files of a format it reads, else ``otherwise``."""
    paths = [str(p) for p in paths]
    found = formats_in(paths)
    if not found:
        return otherwise
    folder = next(p for p in paths if Path(p).is_dir())
    fmt = found[0] if len(found) == 1 else "<format>"
    which = f"{found[0]} files ({PATTERNS[found[0]]})" if len(found) == 1 else \
        f"files of {' and '.join(found)} (<format> one of them)"
    return (f"it holds {which}, not clips: convert them first with `streamer import-clips {fmt} {folder} <out>`, "
            "then pass <out>")

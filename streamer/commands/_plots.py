"""Pictures written by ``streamer evaluate --plots`` and ``streamer label --timeline`` (glue
between the commands' results and :mod:`streamer.report`; not a command itself)."""
from __future__ import annotations

from pathlib import Path

from streamer.io.atomic import atomic_write, ensure_dir


def confusion(path: str | Path, counts, classes: list[str], title: str = "") -> Path:
    from streamer.report.confusion import confusion_png
    return atomic_write(path, confusion_png(counts, classes, title=title))


def clip_timeline(path: str | Path, sc, labels: list[tuple[int, int, str]], model, title: str = "") -> Path:
    """Timeline of one evaluated clip: ``sc`` a :class:`streamer.recognise.training.SegmentedClip`,
    ``labels`` its final labels (start, end, class) in frames, primitives from ``model``."""
    from streamer.recognise.training import labelled
    from streamer.report.timeline import timeline_png
    from streamer.skeleton import LIMB_NAMES
    fps = float(sc.fps)
    prims: dict[str, list] = {l: [] for l in LIMB_NAMES}
    for limb, s, e, p in (labelled(sc, model.primitives) if getattr(model, "primitives", None) else []):
        prims[LIMB_NAMES[limb]].append((s / fps, e / fps, p))
    png = timeline_png(truth=[(s / fps, e / fps, c) for s, e, c in sc.truth],
                       labels=[(s / fps, e / fps, c) for s, e, c in labels],
                       primitives=prims if any(prims.values()) else None,       # a frames model has none
                       duration=sc.n_frames / fps, title=title)
    return atomic_write(path, png)


def session_timeline(path: str | Path, session, title: str = "") -> Path:
    """Timeline of a :class:`streamer.export.session.Session`."""
    from streamer.export import timeline_of
    ensure_dir(Path(path).resolve().parent)
    return atomic_write(path, timeline_of(session, title=title))

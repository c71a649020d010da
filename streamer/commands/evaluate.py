"""``streamer evaluate``: run the online segment → recognise logic over labelled clips and score it."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from streamer.commands import _plots
from streamer.commands._common import Progress, warm_numba
from streamer.io.atomic import ensure_dir
from streamer.io.clips import expand_clip_paths, load_clip
from streamer.recognise.evaluation import UnitScore, format_confusion, match_units
from streamer.recognise.model import load_model
from streamer.recognise.params import DECODERS

HELP = "score a model on labelled clips: per-class results, confusion matrix, last line 'accuracy: X'"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="model file from `streamer train`")
    p.add_argument("--clips", nargs="+", required=True, metavar="PATH", help="clip files, directories or globs")
    p.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    p.add_argument("--decoder", choices=DECODERS, default=None, help="override the model's decoder")
    p.add_argument("--plots", metavar="DIR", help="write confusion.png and a timeline PNG per continuous clip here")


def run(args: argparse.Namespace) -> int:
    from streamer.recognise.training import recognise, segment
    model = load_model(args.model)
    paths = expand_clip_paths(args.clips)
    plots = ensure_dir(args.plots) if args.plots else None
    stems: set[str] = set()
    total = UnitScore()
    per_clip = []
    warm_numba(model.fps)
    bar = Progress("evaluating", len(paths), "clips")
    for p in paths:
        clip = load_clip(p)
        sc = segment(clip, model.fps)     # resampled to the model's fps; NaNs handled by the segmenter
        labels = recognise(model, sc.segments, decoder=args.decoder)
        if sc.continuous:
            s = match_units(sc.truth, labels)
        else:
            # single action: the clip's label is the final label covering most of the clip
            s = match_units(sc.truth, labels)
            s.insertions = 0
        total.extend(s)
        per_clip.append({"clip": p, "units": s.n, "correct": s.correct, "insertions": s.insertions,
                         "truth": s.truth, "pred": s.pred})
        if plots is not None and sc.continuous:
            stem, k = Path(p).stem, 1
            while stem in stems:                       # same-named clips from different folders
                stem, k = f"{Path(p).stem}-{k}", k + 1
            stems.add(stem)
            _plots.clip_timeline(plots / f"{stem}.timeline.png", sc, labels, model,
                                 title=f"{Path(p).name}: {s.correct}/{s.n} units correct")
        bar.update(note=f"{total.accuracy:.3f} of {total.n} units")
    bar.close()
    classes = list(model.classes) + sorted(set(total.truth) - set(model.classes))
    print(f"{'class':12s} {'units':>6s} {'correct':>8s} {'accuracy':>9s}")
    per_class = {}
    for c in classes:
        n = sum(t == c for t in total.truth)
        k = sum(t == c and q == c for t, q in zip(total.truth, total.pred))
        per_class[c] = {"units": n, "correct": k, "accuracy": k / n if n else None}
        if n:
            print(f"{c:12s} {n:6d} {k:8d} {k / n:9.3f}")
    conf = total.confusion(classes)
    print("\nconfusion (rows: true, columns: predicted; 'none' = no overlapping label)")
    print(format_confusion(conf, classes))
    print(f"\nunits: {total.n}  correct: {total.correct}  insertions: {total.insertions}")
    if plots is not None:
        _plots.confusion(plots / "confusion.png", conf, classes,
                         title=f"{len(paths)} clips, {total.n} units: accuracy {total.accuracy:.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"accuracy": total.accuracy, "units": total.n, "correct": total.correct,
                       "insertions": total.insertions, "classes": classes, "per_class": per_class,
                       "confusion": conf.tolist(), "clips": per_clip}, f, indent=1)
    print(f"accuracy: {total.accuracy:.4f}")
    return 0

"""``streamer evaluate``: run the online segment → recognise logic over labelled clips and score it.

Scoring (:mod:`streamer.recognise.evaluation`): true units and final labels matched one-to-one
by maximum overlap; a single-action clip is one unit (its label = the label covering most of
it); continuous clips also get segmental F1 at IoU 0.1 / 0.25 / 0.5, frame accuracy,
insertions per true unit and final-label latency (stream time: the frame whose segment decided
the label minus the unit's last frame). Last line: ``accuracy: X f1_50: Y`` (Y = NaN without
continuous clips).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
from collections import Counter
from pathlib import Path

from streamer.commands import _plots
from streamer.commands._common import Progress, add_split, warm_numba
from streamer.errors import ConfigError
from streamer.io.atomic import atomic_write, ensure_dir, refuse_overwrite, refuse_unwritable
from streamer.io.clips import expand_clip_paths
from streamer.io.splits import select_clips, split_from_args
from streamer.recognise.evaluation import UnitScore, format_confusion, format_summary, match_units
from streamer.recognise.model import load_model
from streamer.recognise.params import DECODERS

HELP = "score a model on labelled clips: per-class results, confusion matrix, last line 'accuracy: X f1_50: Y'"
log = logging.getLogger("streamer.evaluate")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="model file from `streamer train`")
    p.add_argument("--clips", nargs="+", required=True, metavar="PATH", help="clip files, directories or globs")
    p.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    p.add_argument("--decoder", choices=DECODERS, default=None, help="override the model's decoder")
    p.add_argument("--plots", metavar="DIR", help="write confusion.png and a timeline PNG per continuous clip here")
    p.add_argument("--partial-labels", action="store_true",
                   help="the continuous clips' labels mark some instances only: final labels that overlap no "
                        "labelled unit are not scored (reported as 'outside'), instead of counting as insertions")
    p.add_argument("--trim-still-ends", action=argparse.BooleanOptionalAction, default=None,
                   help="frames models: leave out an end of a single-action clip, or of a streamed unit's label, "
                        "where the performer stands still for 1 s or more (docs/frames.md#still-ends). Default: on "
                        "for single-action clips, the model's setting (on) for continuous ones; --no-trim-still-ends: "
                        "clips scored whole, labels keep the standing")
    add_split(p)


def score_clip(model, clip, decoder: str | None = None, partial: bool = False, trim: bool | None = None):
    """Segment and recognise one clip at the model's frame rate → (SegmentedClip, its score,
    final labels (start, end, class)); ``partial``: :func:`match_units`' partial annotation;
    ``trim``: a frames model scores a single-action clip without its still ends unless False, and
    streams a continuous one with ``trim_still_ends`` = ``trim`` (None: the model's); a
    segment-based model ignores it."""
    from streamer.recognise.training import recognise_labels, segment
    if getattr(model, "feature_set", "") == "frames":
        return _score_frames(model, clip, partial, trim)
    sc = segment(clip, model.fps)     # resampled to the model's fps; NaNs handled by the segmenter
    labs = recognise_labels(model, sc.segments, decoder=decoder)
    intervals = [(l.start_frame, l.end_frame, l.label) for l in labs]
    if not sc.continuous:             # single action: the label covering most of the clip
        return sc, match_units(sc.truth, intervals, segmental=False), intervals
    return sc, match_units(sc.truth, intervals, label_times=[l.stamp_ns / 1e9 for l in labs],
                           truth_times=[(e - 1) / model.fps for _, e, _ in sc.truth], partial=partial), intervals


def _score_frames(model, clip, partial: bool = False, trim: bool | None = None):
    """``score_clip`` of a frames model: an isolated clip is classified without its still ends
    (the default) or whole (``trim`` False; forward log-likelihoods, argmax); a continuous one
    streamed frame by frame through the online recogniser (the live node's code)."""
    from streamer.io.clips import clip_units, resample
    from streamer.recognise.frames.recognizer import classify, recognise_stream
    from streamer.recognise.training import SegmentedClip
    j = resample(clip.joints, clip.fps, model.fps)
    sc = SegmentedClip([], clip_units(clip, model.fps, len(j)), len(j), model.fps, clip.is_continuous, clip.path)
    if not clip.is_continuous:
        intervals = [(0, len(j), classify(model, j, trim=trim is not False)[0])]
        return sc, match_units(sc.truth, intervals, segmental=False), intervals
    labs = recognise_stream(model, j, None if trim is None else {"trim_still_ends": bool(trim)})
    intervals = [(l.start_frame, l.end_frame, l.label) for l in labs]
    return sc, match_units(sc.truth, intervals, label_times=[l.stamp_ns / 1e9 for l in labs],
                           truth_times=[(e - 1) / model.fps for _, e, _ in sc.truth], partial=partial), intervals


def _num(x: float) -> float | None:
    return None if isinstance(x, float) and math.isnan(x) else x


def run(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    paths = expand_clip_paths(args.clips)
    refuse_overwrite(args.json, [args.model, *paths], "--json")
    refuse_unwritable(args.json)               # before the evaluation, not after it
    sel = select_clips(paths, split_from_args(args, "test"))
    plots = ensure_dir(args.plots) if args.plots else None
    stems: set[str] = set()
    total = UnitScore()
    per_clip = []
    if getattr(model, "feature_set", "") == "frames":
        from streamer.recognise.frames.recognizer import warm_up
        warm_up(model)
        if args.decoder and args.decoder != "connected":
            raise ConfigError(f"--decoder {args.decoder}: a frames model has the connected decoder only",
                              "leave --decoder out, or evaluate a segment-based model")
    elif args.trim_still_ends:                      # asked for explicitly
        raise ConfigError("--trim-still-ends: for frames models only (this model recognises segments)",
                          "leave --trim-still-ends out, or evaluate a frames model (`streamer train`'s default feature set)")
    else:
        warm_numba(model.fps)
    with Progress("evaluating", len(sel.clips), "clips") as bar:
        for clip in sel.clips:
            sc, s, labels = score_clip(model, clip, args.decoder, args.partial_labels, args.trim_still_ends)
            total.extend(s)
            per_clip.append({"clip": clip.path, "units": s.n, "correct": s.correct, "insertions": s.insertions, "outside": s.outside,
                             "truth": s.truth, "pred": s.pred, "labels": [list(x) for x in labels]})
            if plots is not None and sc.continuous:
                p = clip.path
                stem, k = Path(p).stem, 1
                while stem in stems:                       # same-named clips from different folders
                    stem, k = f"{Path(p).stem}-{k}", k + 1
                stems.add(stem)
                _plots.clip_timeline(plots / f"{stem}.timeline.png", sc, labels, model,
                                     title=f"{Path(p).name}: {s.correct}/{s.n} units correct")
            bar.update(note=f"{total.accuracy:.3f} of {total.n} units")
    unknown = Counter(t for t in total.truth if t not in model.classes)
    if unknown:
        log.warning("%d test units have labels the model was not trained on (scored as errors): %s",
                    sum(unknown.values()), ", ".join(f"{c} ({n})" for c, n in sorted(unknown.items())))
    classes = list(model.classes) + sorted(unknown)
    print(f"{'class':12s} {'units':>6s} {'correct':>8s} {'accuracy':>9s}")
    per_class = {}
    for c in classes:
        n = sum(t == c for t in total.truth)
        k = sum(t == c and q == c for t, q in zip(total.truth, total.pred))
        per_class[c] = {"units": n, "correct": k, "accuracy": k / n if n else None}
        if n:
            print(f"{c:12s} {n:6d} {k:8d} {k / n:9.3f}")
    conf = total.confusion(classes)
    print("\nconfusion (rows: true, columns: predicted; 'none' = no label of its own)")
    print(format_confusion(conf, classes))
    print()
    print("\n".join(format_summary(total)))
    if plots is not None:
        _plots.confusion(plots / "confusion.png", conf, classes,
                         title=f"{len(sel.clips)} clips, {total.n} units: accuracy {total.accuracy:.3f}")
    if args.json:
        atomic_write(args.json, json.dumps({**{k: _num(v) for k, v in total.summary().items()}, "classes": classes,
                                            "per_class": per_class, "confusion": conf.tolist(), "clips": per_clip,
                                            "skipped": sel.skipped, "score": total.to_dict()}, indent=1))
    print(f"accuracy: {total.accuracy:.4f} f1_50: {total.f1_score(0.5):.4f}")
    return 0

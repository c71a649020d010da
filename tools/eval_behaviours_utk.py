"""Behaviour mining on real data: UTKinect-Action3D's recordings perform their ten actions in
nearly one order (16 of 20 exactly walk, sitDown, standUp, pickUp, carry, throw, push, pull,
waveHands, clapHands). Mining the recogniser's own final labels of held-out recordings (not the
truth) should recover that order's sub-sequences.

Protocol (two folds by subject, so every labelled recording is held out from its model):
``streamer import-clips utkinect`` → clips (labels: the author's corrected
``actionLabel_modified.txt``, as ``tools/eval_real.py``; ``--labels original`` for the first file,
whose s03_e01 push runs from frame 2556 to 3622 over a throw and the walking around it);
``streamer train`` on the odd subjects' clips → model A, on the even subjects' → model B (the
frames recogniser with UTKinect's validated settings); each fold's recordings are segmented and
recognised offline by the *other* fold's model (as ``streamer evaluate`` does) and their final
labels written as ``streamer label``-style JSON lines (``WORK/<labels>/labels_odd/``, ``…/labels_even/``).
The **validation** fold (odd subjects, labelled by model B) is where mining parameters may be
chosen (``--fold validation`` runs only it; ``--fold loso``, each odd subject labelled by a model
trained on the other odd subjects, validates what model A depends on); the **test** fold (even
subjects, labelled by model A) is reported. Mined: every frequent sequence of 2–4 units (the ``[[pattern]]`` list of ``streamer
behaviours mine``) at the given support; reference: the true order's contiguous sub-sequences of
2–4 units (24; without ``--adjacent-steps``, those whose consecutive elements are at most
``--max-skip`` + 1 apart). Printed per fold: unit accuracy of the labels, the mined patterns,
precision and recall, and the same mining on the true units for reference; the command that
mines the test fold.

Defaults (chosen on validation: the odd-subject fold and, for the label file's model A, leave-
one-subject-out over the odd subjects): runs of one label fused (walk, waveHands and clapHands
come per cycle), up to 60 s of still time between units (the true units need it: subjects walk
back and wait between the actions), one inserted unit tolerated inside an occurrence
(``--max-skip 1``: most wrong units are real motion between the labelled actions) with every
step also adjacent at the support (``--adjacent-steps``), support 50 % of the recordings, no
confidence filter (the posteriors are nearly one-hot; with the skip, a fragment is an inserted
unit rather than a break; ``--min-confidence 0.99`` left out one throw of eleven in the
leave-one-subject-out labels and gave the same or lower scores).

Last line: ``utk_precision: P utk_recall: R`` (test fold).

    python tools/eval_behaviours_utk.py --dir /tmp/utk-beh                      # ~1 min (2 trainings), reuses WORK
    python tools/eval_behaviours_utk.py --dir /tmp/utk-beh --fold validation    # tune on this
    python tools/eval_behaviours_utk.py --dir /tmp/utk-beh --fold loso          # and this (5 trainings)
"""
from __future__ import annotations

import argparse
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

from streamer.behaviours.mine import MineParams, mine
from streamer.behaviours.score import pattern_scores, true_order_patterns
from streamer.behaviours.timeline import load_timelines
from streamer.codec import to_jsonable
from streamer.io.clips import clip_units, load_clip, resample
from streamer.recognise.evaluation import match_units
from streamer.recognise.model import load_model
from streamer.recognise.training import recording_labels

ORDER = ["walk", "sitDown", "standUp", "pickUp", "carry", "throw", "push", "pull", "waveHands", "clapHands"]
#: the frames recogniser's settings for UTKinect (docs/real-data.md: chosen on its validation folds)
UTK_TRAIN_ARGS = "--states 12 --lda-dims 8 --mmi-iters 0 --proportions as-seen"
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "utkinect-action3d" / "joints"


def cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "streamer.cli", *args], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)


def subject(p: Path) -> int:
    return int(re.search(r"_s(\d+)_", p.name).group(1))


def label_fold(model_path: Path, clips: list[Path], out: Path) -> tuple[int, int]:
    """Recognise each clip offline, write its final labels as JSON lines; (correct, units)."""
    model = load_model(model_path)
    out.mkdir(parents=True, exist_ok=True)
    correct = total = 0
    for c in clips:
        clip = load_clip(c)
        j = resample(clip.joints, clip.fps, model.fps)
        truth, finals = clip_units(clip, model.fps, len(j)), recording_labels(model, j, model.fps)
        with open(out / (c.stem + ".jsonl"), "w") as f:
            for lab in finals:
                f.write(json.dumps({"topic": "recognise/labels", **to_jsonable(lab)}) + "\n")
        s = match_units(truth, [(lab.start_frame, lab.end_frame, lab.label) for lab in finals])
        correct, total = correct + s.correct, total + s.n
    return correct, total


def train(model: Path, clips: list[Path], train_args: str) -> Path:
    """``streamer train`` on ``clips`` → ``model`` (reused when present)."""
    if not model.is_file():
        print(f"training {model.name} on {len(clips)} recordings ...", flush=True)
        cli("train", "--clips", *map(str, clips), "--out", str(model), *shlex.split(train_args))
    return model


def loso(work: Path, odd: list[Path], train_args: str, p: MineParams, ref: set) -> int:
    """Validation for model A's choices (e.g. the label file): each odd subject labelled by a model
    trained on the other odd subjects; the pooled labels mined. The even subjects are not read."""
    lab_dir, c, n = work / "labels_loso", 0, 0
    for s in sorted({subject(x) for x in odd}):
        model = train(work / f"model_odd_wo{s:02d}.npz", [x for x in odd if subject(x) != s], train_args)
        dc, dn = label_fold(model, [x for x in odd if subject(x) == s], lab_dir)
        c, n = c + dc, n + dn
    print(f"leave-one-subject-out over the odd subjects: unit accuracy {c}/{n} = {c / n:.3f}", flush=True)
    prec, rec = report("recognised final labels", [str(lab_dir)], p, ref)
    print(f"utk_loso_precision: {prec:.3f} utk_loso_recall: {rec:.3f}")
    return 0


def report(tag: str, srcs: list[str], p: MineParams, ref: set) -> tuple[float, float]:
    bs = mine(load_timelines(srcs), p)
    got = {tuple(r["sequence"]) for r in bs.patterns if 2 <= len(r["sequence"]) <= 4}
    prec, rec = pattern_scores(got, ref)
    print(f"  {tag}: {bs.mining['timelines']} timelines, {bs.mining['units']} units, support ≥ {bs.mining['support']}: "
          f"{len(got)} patterns of 2-4 units; precision {prec:.3f} recall {rec:.3f}")
    print(f"    missed: {sorted('+'.join(x) for x in ref - got)[:12]}")
    print(f"    extra:  {sorted('+'.join(x) for x in got - ref)[:12]}")
    print(f"    behaviours (description-length cover): {[b.name for b in bs.behaviours]}")
    return prec, rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(DATA), help="UTKinect joints folder (joints_sNN_eMM.txt, actionLabel.txt)")
    ap.add_argument("--dir", required=True, help="work folder (clips, models, labels; reused when present)")
    ap.add_argument("--support", type=float, default=0.5, help="mining support (default: 50 %% of the recordings)")
    ap.add_argument("--max-gap", type=float, default=60.0,
                    help="still time allowed between units, s (default 60: the true order needs ~50 s on validation)")
    ap.add_argument("--max-skip", type=int, default=1, help="inserted units tolerated between two of a pattern (default 1)")
    ap.add_argument("--no-adjacent-steps", dest="adjacent_steps", action="store_false",
                    help="let skips make steps (and score against the sub-sequences with skips)")
    ap.add_argument("--labels", choices=("modified", "original"), default="modified",
                    help="label file: actionLabel_modified.txt (the author's corrections, default) or actionLabel.txt")
    ap.add_argument("--fold", choices=("both", "validation", "loso"), default="both",
                    help="validation: the odd-subject fold only; loso: leave-one-subject-out over the odd subjects "
                         "(both for choosing parameters: the test fold is not read)")
    ap.add_argument("--min-duration", type=float, default=0.0)
    ap.add_argument("--min-confidence", type=float, default=0.0, help="drop units less sure of their label (default 0)")
    ap.add_argument("--train-args", default=UTK_TRAIN_ARGS,
                    help=f"options for streamer train (default: {UTK_TRAIN_ARGS!r}, chosen on UTKinect's validation folds)")
    ap.add_argument("--no-merge-repeats", dest="merge_repeats", action="store_false")
    a = ap.parse_args(argv)
    if not Path(a.data).is_dir():
        print(f"error: UTKinect data not found at {a.data}", file=sys.stderr)
        return 2
    work = Path(a.dir) / a.labels
    clips_dir = work / "clips"
    if not clips_dir.is_dir():
        lab_file = Path(a.data) / ("actionLabel_modified.txt" if a.labels == "modified" else "actionLabel.txt")
        cli("import-clips", "utkinect", a.data, str(clips_dir), "--labels", str(lab_file))
    clips = sorted(clips_dir.glob("joints_s*_e*.npz"))
    folds = {"odd": [c for c in clips if subject(c) % 2], "even": [c for c in clips if not subject(c) % 2]}
    p = MineParams(min_support=a.support, max_gap_s=a.max_gap, max_skip=a.max_skip, min_length=2, max_length=4,
                   min_duration_s=a.min_duration, min_confidence=a.min_confidence, merge_repeats=a.merge_repeats,
                   adjacent_steps=a.adjacent_steps)
    ref_skip = 0 if a.adjacent_steps else a.max_skip
    ref = true_order_patterns(ORDER, 2, 4, ref_skip)
    print(f"reference: {len(ref)} sub-sequences of 2-4 units of {' '.join(ORDER)} (max skip {ref_skip}); "
          f"labels: {a.labels}")
    if a.fold == "loso":
        return loso(work, folds["odd"], a.train_args, p, ref)
    out = {}
    runs = (("odd", "even", "validation"), ("even", "odd", "test"))
    for fold, other, role in runs[:1] if a.fold == "validation" else runs:
        model = train(work / f"model_{other}.npz", folds[other], a.train_args)
        lab_dir = work / f"labels_{fold}"
        c, n = label_fold(model, folds[fold], lab_dir)
        print(f"{role} fold: {fold} subjects labelled by model_{other}: unit accuracy {c}/{n} = {c / n:.3f}", flush=True)
        report("true units (reference)", [str(x) for x in folds[fold]], p, ref)
        out[role] = report("recognised final labels (the check)", [str(lab_dir)], p, ref)
        if role == "test":
            print(f"  command: streamer behaviours mine {lab_dir} --out behaviours.toml --support {a.support:g} "
                  f"--max-gap {a.max_gap:g} --max-skip {a.max_skip} --min-length 2 --max-length 4"
                  + (f" --min-duration {a.min_duration:g}" if a.min_duration else "")
                  + (f" --min-confidence {a.min_confidence:g}" if a.min_confidence else "")
                  + (" --merge-repeats" if a.merge_repeats else "")
                  + (" --adjacent-steps" if a.adjacent_steps else "") + "   (the [[pattern]] rows)")
    if a.fold == "validation":
        prec, rec = out["validation"]
        print(f"utk_val_precision: {prec:.3f} utk_val_recall: {rec:.3f}")
        return 0
    prec, rec = out["test"]
    print(f"utk_precision: {prec:.3f} utk_recall: {rec:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

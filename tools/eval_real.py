"""Real performers: a standard protocol end to end, ours beside plain baselines measured in the
same run and the published numbers.

For each data set in ``../shared/data``: import (``streamer import-clips``, cached in
``~/.cache/streamer/real/``), then per split file of ``configs/splits/`` ``streamer train
--split F`` on the training subjects and ``streamer evaluate --split F`` on the test subjects
(the real commands, in-process), and the two baselines of ``tools/baselines.py`` (logistic
regression on 20 normalised frames + velocities; per-class Gaussian HMMs from hmmlearn on
per-frame features) trained and tested on the same clips.

* ``msr``: MSR Action3D AS1 / AS2 / AS3 (``--all20``: also all 20 actions), cross-subject
  (subjects 1 3 5 7 9 train, 2 4 6 8 10 test), the 557-sequence list.
* ``hdm05``: HDM05, 11 classes, the data set's actor split (bd bk dg train, mm tr test).
* ``utkinect``: UTKinect continuous recordings, odd subjects train, even test; scored one-to-one
  over whole recordings (unit accuracy, F1@0.5, insertions): ``streamer evaluate`` per recording
  and the recordings streamed end to end (the ``clips`` node's timeline replayed in-process,
  equal to the live processes; ``--live`` runs ``tools/eval_live.py --clips`` for real). The
  decoder's class grammar is uniform (any class may follow any other with equal weight): nothing
  about the recordings' order is learned. Labels: ``actionLabel_modified.txt`` (the author's
  corrections; ``--labels original`` for the first file). The baselines get the true units cut out;
  the logistic regression also runs streamed over the whole recordings (a sliding window with a
  background class, ``LR_STREAMED``), scored one-to-one as ours. Both streamed scores are
  printed again with the labels taken as partial (``match_units(partial=True)``: final labels
  that overlap no labelled unit are not scored), as UTKinect labels one instance of each action.
* ``utkinect-units``: the same recordings as isolated actions (``streamer import-clips --units``):
  train on the training subjects' labelled units, test on the held-out subjects' units cut with
  ``--context`` seconds of the recording on either side (0 = trimmed; > 0 = untrimmed: whatever
  the performer did around the unit), each clip classified as MSR's (still ends left out,
  ``streamer evaluate``'s default; ``--eval-args=--no-trim-still-ends``: whole).

**Tune with --validation, never on the test split.** ``--validation`` runs leave-one-subject-out
folds over the *training* subjects only (``streamer train/evaluate --split F --fold K``) and pools
them; the test subjects are not read. Without it the script reports the test split (and says so).

    python tools/eval_real.py --dataset msr --validation        # tune on this
    python tools/eval_real.py --dataset msr                     # report this (test split)
    python tools/eval_real.py --dataset utkinect --live --speed 4
    python tools/eval_real.py --dataset hdm05 --train-args "--states 6"

Prints a markdown table (ours, baselines, published) and last ``<dataset>: ours X lr Y hmm Z``
(means over the splits).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SPLITS = ROOT / "configs" / "splits"
#: the streamed logistic regression's settings, chosen on the UTKinect validation folds for the
#: most units (docs/real-data.md): 2 s windows every 0.2 s, no smoothing, runs of ≥ 2 windows
LR_STREAMED = {"window_s": 2.0, "hop_s": 0.2, "smooth": 1, "min_windows": 2}
SETS = {
    "msr": {"title": "MSR Action3D, cross-subject (s1 3 5 7 9 train, s2 4 6 8 10 test), 557-sequence list",
            "import": ["msr", "msr-action3d/real_world_coordinates"],
            "splits": {"AS1": "msr-as1.toml", "AS2": "msr-as2.toml", "AS3": "msr-as3.toml"},
            "published": "means of AS1-3: HOJ3D + discrete HMM 78.97 % (Xia et al. 2012), Lie group 89.48 % "
                         "(Vemulapalli et al. 2014), hierarchical RNN 94.49 % (Du et al. 2015); all 20 "
                         "actions: Actionlet ensemble 88.2 % (Wang et al. 2012), Moving Pose 91.7 % (Zanfir et al. 2013)"},
    "hdm05": {"title": "HDM05, 11 classes, actor split (bd bk dg train, mm tr test)",
              "import": ["amc", "hdm05-subset11"], "splits": {"11 classes": "hdm05-11.toml"},
              "published": "none for this 11-class subset and split"},
    "utkinect": {"title": "UTKinect-Action3D, continuous recordings, odd subjects train, even test, online",
                 "import": ["utkinect", "utkinect-action3d/joints"], "splits": {"continuous": "utkinect.toml"},
                 # chosen on the validation folds (docs/real-data.md); the MSR/HDM05 defaults give 78 % there
                 "train_args": "--states 12 --lda-dims 12 --mmi-iters 0 --repeats-one-unit --merge-gap 30 --proportions as-seen "
                               "--either-hand",
                 "published": "HOJ3D 90.92 % (Xia et al. 2012; offline, leave-one-sequence-out over the 199 "
                              "action instances, boundaries given: not comparable)"},
    "utkinect-units": {"title": "UTKinect-Action3D, the labelled units as isolated clips, odd subjects train, even test",
                       "import": ["utkinect", "utkinect-action3d/joints"], "splits": {"units": "utkinect.toml"},
                       "units": True,
                       "published": "HOJ3D 90.92 % (Xia et al. 2012; leave-one-sequence-out over the 199 "
                                    "action instances: easier, the held-out performer's other units train)"}}


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def streamer(argv: list[str], log) -> int:
    """A ``streamer`` command in this process, its output to ``log``."""
    from streamer.cli import main
    with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        return main(argv)


def import_data(name: str, data: Path, cache: Path, labels: str, log, context: float | None = None) -> Path:
    """Import once into ``cache`` (re-imported when the arguments change); ``context``: as
    isolated units (``--units --context``)."""
    fmt, src = SETS[name]["import"]
    extra = ["--labels", str(data / src / "actionLabel_modified.txt")] if fmt == "utkinect" and labels == "modified" else []
    if context is not None:
        extra += ["--units"] + (["--context", str(context)] if context else [])
    argv = ["import-clips", fmt, str(data / src), str(cache), *extra]
    stamp = cache / ".import-args"
    if not (stamp.is_file() and stamp.read_text() == " ".join(argv)):
        print(f"importing {name} from {data / src} into {cache} ...", flush=True)
        if streamer(argv, log) != 0:
            raise SystemExit(f"import failed: see {log.name}")
        stamp.write_text(" ".join(argv))
    return cache


def units_of(clips, fps: float) -> list[tuple[np.ndarray, str]]:
    """(joints, label) of every true unit: a single-action clip, or a unit cut out of a recording."""
    from streamer.io.clips import clip_units
    out = []
    for c in clips:
        for s, e, lab in clip_units(c, c.fps, c.n_frames):
            out.append((np.asarray(c.joints[s:e], np.float64), lab))
    return out


def run_fold(clips_dir: Path, split: Path, fold: int | None, work: Path, args, log,
             test_dir: Path | None = None) -> dict:
    """Train + evaluate ours and the baselines on one (split, fold); the test clips from
    ``test_dir`` (default: ``clips_dir``)."""
    test_dir = test_dir or clips_dir
    from streamer.io.clips import expand_clip_paths
    from streamer.io.splits import load_split, select_clips
    from streamer.recognise.evaluation import UnitScore
    B = _tool("baselines")
    sel = ["--split", str(split)] + (["--fold", str(fold)] if fold else [])
    model, out = work / "model.npz", work / "eval.json"
    t = time.monotonic()
    if streamer(["train", "--clips", str(clips_dir), *sel, "--out", str(model), *shlex.split(args.train_args)], log):
        raise SystemExit(f"streamer train failed: see {log.name}")
    t_train = time.monotonic() - t
    if streamer(["evaluate", "--clips", str(test_dir), *sel, "--model", str(model), "--json", str(out),
                 *shlex.split(args.eval_args)], log):
        raise SystemExit(f"streamer evaluate failed: see {log.name}")
    ours = UnitScore.from_dict(json.loads(out.read_text())["score"])
    with contextlib.redirect_stderr(log):
        train = select_clips(expand_clip_paths([str(clips_dir)]), load_split(split, "train", fold)).clips
        test = select_clips(expand_clip_paths([str(test_dir)]), load_split(split, "test", fold)).clips
    r = {"ours": ours, "train_s": t_train, "n_train": len(train), "n_test": len(test), "model": model}
    tr, te = units_of(train, train[0].fps), units_of(test, test[0].fps)
    truth = [y for _, y in te]
    r["lr"] = (sum(p == y for p, y in zip(B.lr_baseline(tr, te), truth)), len(te))
    r["hmm"] = (sum(p == y for p, y in zip(B.hmm_baseline(tr, te, train[0].fps), truth)), len(te))
    if test[0].is_continuous:
        r["streamed"], r["streamed_partial"] = streamed(test, model)
        r["lr_streamed"], r["lr_streamed_partial"] = lr_streamed(B, train, test)
    return r


def both(truth, labels, label_times, truth_times):
    """(every label scored, labels overlapping no true unit left out: partial annotation)."""
    from streamer.recognise.evaluation import match_units
    return tuple(match_units(truth, labels, label_times=label_times, truth_times=truth_times, partial=p)
                 for p in (False, True))


def lr_streamed(B, train, test):
    """The logistic regression over the test recordings as a streaming recogniser (sliding
    window, ``LR_STREAMED``), scored as ours: one-to-one, F1, insertions, latency; (strict,
    partial) as :func:`both`."""
    from streamer.io.clips import clip_units
    from streamer.recognise.evaluation import UnitScore
    fps = train[0].fps
    rec = [(c.joints, clip_units(c, c.fps, c.n_frames)) for c in train]
    out = (UnitScore(), UnitScore())
    for c, units in zip(test, B.lr_streamed(rec, [c.joints for c in test], fps, **LR_STREAMED)):
        truth = clip_units(c, c.fps, c.n_frames)
        for sc, s in zip(out, both(truth, [u[:3] for u in units], [u[3] / fps for u in units],
                                   [(e - 1) / fps for _, e, _ in truth])):
            sc.extend(s)
    return out


def streamed(test, model_path: Path):
    """The test recordings end to end through the segmenter and recogniser, as the live
    ``clips`` → segment → recognise processes see them (tools/live_clips.py)."""
    from streamer.recognise.model import load_model
    lc = _tool("live_clips")
    model = load_model(model_path)
    stream, labels = lc.offline([c.path for c in test], model, 1.0)
    return both(stream.truth(), [(r.start_frame, r.end_frame, r.label) for r in labels],
                [r.stamp_ns / 1e9 for r in labels], [(e - 1) / stream.fps for _, e, _ in stream.truth()])


def pooled(results: list[dict]) -> dict:
    from streamer.recognise.evaluation import UnitScore
    ours, st, lrs, stp, lrp = (UnitScore() for _ in range(5))
    for r in results:
        ours.extend(r["ours"])
        if "streamed" in r:
            for pool, k in ((st, "streamed"), (lrs, "lr_streamed"), (stp, "streamed_partial"),
                            (lrp, "lr_streamed_partial")):
                pool.extend(r[k])
    lr = [sum(r["lr"][i] for r in results) for i in (0, 1)]
    hm = [sum(r["hmm"][i] for r in results) for i in (0, 1)]
    return {"ours": ours, "streamed": st if st.n else None, "lr_streamed": lrs if lrs.n else None,
            "streamed_partial": stp if stp.n else None, "lr_streamed_partial": lrp if lrp.n else None,
            "lr": lr[0] / lr[1], "hmm": hm[0] / hm[1],
            "train_s": max(r["train_s"] for r in results), "n_train": results[0]["n_train"],
            "n_test": sum(r["n_test"] for r in results), "folds": len(results)}


def live(model: Path, clips_dir: Path, speed: float, log) -> str:
    """``tools/eval_live.py --clips`` on the even subjects: its last line."""
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "eval_live.py"), "--clips", str(clips_dir),
                        "--subjects", "even", "--model", str(model), "--speed", str(speed)],
                       capture_output=True, text=True, env={**os.environ, "DEPTHAI_TELEMETRY": "0"})
    log.write(r.stdout + r.stderr)
    lines = [x for x in r.stdout.splitlines() if x.strip()]
    return "\n".join(lines[-9:]) if lines else f"(eval_live failed: exit {r.returncode}, see {log.name})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--dataset", required=True, choices=sorted(SETS))
    ap.add_argument("--validation", action="store_true",
                    help="leave-one-subject-out over the TRAINING subjects only (tune with this)")
    ap.add_argument("--all20", action="store_true", help="msr: also all 20 actions")
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"), help="the shared data folder")
    ap.add_argument("--cache", default=None, help="imported clips (default ~/.cache/streamer/real/<dataset>)")
    ap.add_argument("--labels", choices=("modified", "original"), default="modified", help="utkinect label file")
    ap.add_argument("--train-args", default=None, help="extra `streamer train` arguments, e.g. \"--states 6\" "
                                                       "(default: none; utkinect: its validated settings)")
    ap.add_argument("--eval-args", default="", help="extra `streamer evaluate` arguments")
    ap.add_argument("--live", action="store_true", help="utkinect: also stream the test recordings through "
                                                        "real processes (tools/eval_live.py --clips)")
    ap.add_argument("--speed", type=float, default=1.0, help="with --live: replay speed (1 = real time)")
    ap.add_argument("--context", type=float, default=0.0, metavar="SECONDS",
                    help="utkinect-units: seconds of the recording around each test unit (0 = trimmed)")
    ap.add_argument("--keep", action="store_true",
                    help="keep the work folder /tmp/eval-real-<dataset>-XXXX (models, evaluation JSON) after a "
                         "successful run (without it: removed; a failed run keeps it). The log, "
                         "/tmp/eval-real-<dataset>-XXXX.log beside it, is always kept")
    a = ap.parse_args(argv)
    spec = SETS[a.dataset]
    if a.context and not spec.get("units", False):
        print("error: --context is for --dataset utkinect-units — drop it or use that data set", file=sys.stderr)
        return 2
    if a.train_args is None:
        a.train_args = spec.get("train_args", "")
    data = Path(a.data)
    if not data.is_dir():
        print(f"error: {data} not found — pass --data (the shared data folder)", file=sys.stderr)
        return 2
    cache_root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "streamer" / "real"
    cache = Path(a.cache) if a.cache else cache_root / (a.dataset + ("-original" if a.labels == "original" else ""))
    cache.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"eval-real-{a.dataset}-"))
    log = open(f"{work}.log", "w")           # beside the work folder: kept when the folder is removed
    mode = "VALIDATION: leave-one-subject-out over the training subjects" if a.validation else \
        "TEST split (report only; tune with --validation)"
    print(f"{spec['title']}\n{mode}; log {log.name}; work folder {work} "
          f"({'kept' if a.keep else 'removed at the end unless the run fails; --keep keeps it'})", flush=True)
    with log:
        _evaluate(a, spec, data, cache, work, log)
    if not a.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def _evaluate(a, spec: dict, data: Path, cache: Path, work: Path, log) -> None:
    """Import, every split (and fold), the table and the last line."""
    units = spec.get("units", False)
    clips = import_data(a.dataset, data, cache, a.labels, log, 0.0 if units else None)
    test_clips = None
    if units and a.context:
        test_clips = cache.with_name(f"{cache.name}-context{a.context:g}")
        test_clips.mkdir(exist_ok=True)
        import_data(a.dataset, data, test_clips, a.labels, log, a.context)
        print(f"test units with {a.context:g} s of the recording on either side", flush=True)
    splits = dict(spec["splits"])
    if a.all20:
        splits["all 20"] = "msr-all20.toml"
    rows = {}
    for name, f in splits.items():
        split = SPLITS / f
        folds = [None]
        if a.validation:
            from streamer.io.splits import load_split
            folds = list(range(1, len(load_split(split, "train").subjects) + 1))
        results = []
        for k in folds:
            t = time.monotonic()
            results.append(run_fold(clips, split, k, work, a, log, test_clips))
            print(f"  {name}{f' fold {k}' if k else ''}: ours {results[-1]['ours'].accuracy:.3f} lr "
                  f"{results[-1]['lr'][0] / results[-1]['lr'][1]:.3f} hmm {results[-1]['hmm'][0] / results[-1]['hmm'][1]:.3f}"
                  f" ({time.monotonic() - t:.0f} s)", flush=True)
        rows[name] = pooled(results)
        if a.live and not a.validation and a.dataset == "utkinect":
            rows[name]["live"] = live(results[0]["model"], clips, a.speed, log)
    print()
    print("\n".join(table(rows, a)))
    main_rows = [rows[k] for k in spec["splits"]]          # the protocol's own splits (not --all20)
    ours = np.mean([(r["streamed"] or r["ours"]).accuracy for r in main_rows])
    lr, hm = (np.mean([r[k] for r in main_rows]) for k in ("lr", "hmm"))
    print(f"\n{a.dataset}{' validation' if a.validation else ''}: ours {ours:.3f} lr {lr:.3f} hmm {hm:.3f}")


def _streamed_cell(s) -> str:
    return (f"{s.accuracy:.1%} ({s.correct}/{s.n}), F1 {s.f1_score(0.5):.3f}, {s.insertions_per_unit:.2f}, "
            f"{s.latency_quantile(0.5):.2f} s")


def _partial_cell(s) -> str:
    return f"{s.accuracy:.1%}, F1 {s.f1_score(0.5):.3f}, {s.insertions_per_unit:.2f}, {s.outside} left out"


def table(rows: dict, a) -> list[str]:
    cont = any(r["streamed"] is not None for r in rows.values())
    head = "| split | train / test clips | ours | logistic regression | Gaussian HMM | train time |"
    if cont:
        head = ("| split | train / test recordings | ours streamed: units, F1@0.5, insertions/unit, latency p50 | "
                "ours per recording (streamer evaluate) | LR streamed (sliding window), the same | "
                "LR (true units) | Gaussian HMM (true units) | train time |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, r in rows.items():
        o = r["ours"]
        cells = [name, f"{r['n_train']} / {r['n_test']}" + (f" ({r['folds']} folds)" if r["folds"] > 1 else "")]
        if cont:
            cells += [_streamed_cell(r["streamed"]), f"{o.accuracy:.1%}, F1 {o.f1_score(0.5):.3f}, "
                      f"{o.insertions_per_unit:.2f}", _streamed_cell(r["lr_streamed"])]
        else:
            cells.append(f"{o.accuracy:.1%} ({o.correct}/{o.n})")
        cells += [f"{r['lr']:.1%}", f"{r['hmm']:.1%}", f"{r['train_s']:.0f} s"]
        out.append("| " + " | ".join(cells) + " |")
    own = [rows[k] for k in SETS[a.dataset]["splits"]]
    if len(own) > 1:
        m = [np.mean([r[k] if k != "ours" else r["ours"].accuracy for r in own]) for k in ("ours", "lr", "hmm")]
        out.append(f"| mean of {', '.join(SETS[a.dataset]['splits'])} | | {m[0]:.1%} | {m[1]:.1%} | {m[2]:.1%} | |")
    if cont:
        out += ["", "the same with the labels taken as partial (final labels that overlap no labelled unit "
                "not scored, `streamer evaluate --partial-labels`): units, F1@0.5, insertions/unit, labels left out",
                "", "| split | ours streamed | LR streamed |", "|---|---|---|"]
        out += [f"| {name} | {_partial_cell(r['streamed_partial'])} | {_partial_cell(r['lr_streamed_partial'])} |"
                for name, r in rows.items()]
    if not a.validation:
        out.append(f"\npublished: {SETS[a.dataset]['published']} (as listed in ../shared/data/README.md and the issue)")
    if any("live" in r for r in rows.values()):
        out += ["", "live processes (tools/eval_live.py --clips, even subjects):"]
        out += [r["live"] for r in rows.values() if "live" in r]
    return out


if __name__ == "__main__":
    sys.exit(main())

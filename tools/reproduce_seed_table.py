"""Reproduce the seed's table (section 4, DESIGN §4.7) on synthetic skeleton data.

Protocol
--------
* 8 classes × ``--per-class`` (40) samples, ``--performers`` (6) synthetic performers with
  different body proportions, tempo and vigour; every repetition has its own speed
  (×0.7–1.4) and amplitude (×0.8–1.15), a random heading and 0–0.3 s rest around it.
* Per class, half of the samples form the training pool, the other half is held out.
* Every sample is segmented ONCE by the online segmenter (joint noise σ = ``--train-noise``
  mm on training samples, ``--test-noise`` mm on held-out ones) and the segments are reused
  by all 12 cells.
* Test set: 20 continuous sequences of 15 units, each unit a random held-out sample of a
  random class. Like the seed (which concatenated held-out observation sequences), the
  sequences are formed by concatenating the held-out samples' *segment streams* in time; the
  recogniser then runs online over the stream and must find the unit boundaries itself.
  Noise = the joint noise before segmentation plus symbol noise: each segment's primitive
  label is replaced by a uniformly random label with probability ``--symbol-noise``.
* The HMMs are trained through the same, stated substitution channel (``TrainParams.symbol_noise``
  = ``--train-symbol-noise``, default = ``--symbol-noise``; noise-aware EM, see
  streamer/recognise/hmm_train.py): the training units themselves get no substitutions, the model
  knows that 5 % of the test symbols are random. ``--train-symbol-noise 0`` = without.
* Cell (clusters, n): primitives (k-means) are fitted on the n training samples per class
  only, one HMM/MFS per class is trained on them; score = correctly labelled true units /
  all units (matching of DESIGN §4.7 / ``streamer evaluate``).
Both decoders are reported: ``units`` (the seed's literal unit rule) and ``connected``.

Usage: ``python tools/reproduce_seed_table.py [--quick]`` → writes tools/reports/seed_table.md.
"""
from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

from streamer.io.clips import Clip
from streamer.recognise.evaluation import match_units
from streamer.recognise.hmm_train import TrainParams
from streamer.recognise.training import concat_segments, recognise, segment, train_model
from streamer.recognise.units import UnitParams
from streamer.synth.motion import ACTIONS, generate_action, random_performer, random_variation

SEED_TABLE = {(5, 5, 3, 3): (79.41, 84.33, 87.33), (7, 7, 5, 5): (80.61, 87.39, 90.475),
              (10, 10, 7, 7): (79.22, 85.36, 93.08), (15, 15, 10, 10): (76.89, 83.79, 90.71)}
SIZES = (5, 10, 20)


class NoisyPrimitives:
    """Wraps a PrimitiveModel: with probability p a label is replaced by a random one."""

    def __init__(self, prims, p: float, seed: int):
        self.prims, self.p, self.rng = prims, p, np.random.default_rng(seed)

    def assign(self, limb, plane, features, descriptor=None):
        lab = self.prims.assign(limb, plane, features, descriptor)
        if self.p > 0 and self.rng.random() < self.p:
            return int(self.rng.integers(self.prims.limbs[limb].n_labels))
        return lab

    def n_labels(self):
        return self.prims.n_labels()


def oracle_segments(clip: Clip, joints: np.ndarray, fps: float, direction: bool = False, cuts=None):
    """Reference segmentation for diagnosis: cuts at the synthetic ground-truth primitive
    bounds, TLS plane of the upper-limb vectors in the limb frame, AR(2) features of
    [θ_root, θ_hinge] (same feature definitions as DESIGN §4.3, offline). With ``direction``,
    the features are instead [mean upper-limb direction (3), RMS angular excursion (rad)] —
    a what-if for a richer LimbSegment."""
    from streamer.messages import LimbSegment
    from streamer.segment.descriptor import describe
    from streamer.segment.features import ar_features, fit_ar2
    from streamer.skeleton import LIMBS, torso_frame
    T = len(joints)
    R = np.array([torso_frame(j) for j in joints])
    out = []
    for li, limb in enumerate(LIMBS):
        if cuts is None:
            b = sorted({0, T} | {int(f) for l, f in clip.primitive_bounds if l == li and 0 < f < T})
        else:   # the given segments' bounds (e.g. the online segmenter's)
            b = sorted({0, T} | {int(x) for sg in cuts if sg.limb == limb.name and not sg.provisional
                                 for x in (sg.start_frame, sg.end_frame)})
        up = np.einsum("tij,tj->ti", R, joints[:, limb.hinge] - joints[:, limb.root])
        lo = np.einsum("tij,tj->ti", R, joints[:, limb.end] - joints[:, limb.hinge])
        for a, e in itertools.pairwise(b):
            if e - a < 4:
                continue
            p = up[a:e]
            c = p.mean(0)
            _, _, vt = np.linalg.svd(p - c)
            n = vt[2] * np.sign(vt[2][np.argmax(np.abs(vt[2]))])
            u, v = vt[0], vt[1]
            th_r = np.unwrap(np.arctan2(p @ v, p @ u))
            cosh = np.sum(up[a:e] * lo[a:e], 1) / (np.linalg.norm(up[a:e], axis=1) * np.linalg.norm(lo[a:e], axis=1))
            x = np.stack([th_r, np.arccos(np.clip(cosh, -1, 1))], 1)
            a1, a2, res = fit_ar2(x - x.mean(0))
            feats = ar_features(a1, a2, fps)
            if direction:
                feats = np.append(c / max(np.linalg.norm(c), 1e-9), np.sqrt(np.mean((x - x.mean(0)) ** 2)))
            un = p / np.linalg.norm(p, axis=1, keepdims=True)
            ln = lo[a:e] / np.linalg.norm(lo[a:e], axis=1, keepdims=True)
            desc = describe(un, ln, p, fps)
            per = 1e9 / fps
            out.append(LimbSegment(stamp_ns=int(e * per), limb=limb.name, seg_index=len(out), start_frame=a,
                                   end_frame=e, start_ns=int(a * per), end_ns=int(e * per), primitive=-1,
                                   residual=res, plane=np.append(n, -n @ c).astype(np.float32),
                                   features=feats.astype(np.float32), descriptor=desc.astype(np.float32)))
    return sorted(out, key=lambda s: (s.end_frame, s.limb))


def make_samples(args, rng):
    perfs = [random_performer(rng) for _ in range(args.performers)]
    out = []
    for a in ACTIONS:
        for i in range(args.per_class):
            perf = perfs[i % len(perfs)]
            sp, amp = random_variation(rng)
            m = generate_action(a, perf, rng, fps=args.fps, speed=sp, amplitude=amp,
                                rest_before_s=float(rng.uniform(0, 0.3)), rest_after_s=float(rng.uniform(0, 0.3)),
                                facing_deg=float(rng.uniform(-180, 180)))
            out.append((a, i, m.to_clip()))
    return out


def classify_units(model, stream, truth, prims) -> tuple[int, int]:
    """Protocol (a): units given; each unit's O (T × 4) → argmax_c log P(O | λ_c)."""
    from streamer.recognise.units import sample_observations
    from streamer.skeleton import LIMB_INDEX
    segs = [(LIMB_INDEX[sg.limb], sg.start_frame, sg.end_frame,
             prims.assign(sg.limb, sg.plane, sg.features, sg.descriptor)) for sg in stream]
    bank = model.bank()
    correct = 0
    for a, e, lab in truth:
        o = sample_observations(segs, a, e, model.lam)
        if len(o) and model.classes[int(np.argmax(bank.score(o)))] == lab:
            correct += 1
    return correct, len(truth)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-class", type=int, default=40)
    ap.add_argument("--performers", type=int, default=6)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--train-noise", type=float, default=2.0, help="joint noise σ, mm")
    ap.add_argument("--test-noise", type=float, default=3.0, help="joint noise σ, mm")
    ap.add_argument("--symbol-noise", type=float, default=0.05)
    ap.add_argument("--train-symbol-noise", type=float, default=None,
                    help="ε of the HMMs' symbol-substitution channel (default: = --symbol-noise)")
    ap.add_argument("--noise-posthoc", action="store_true",
                    help="mix the channel into the emissions after EM instead of inside it")
    ap.add_argument("--sequences", type=int, default=20)
    ap.add_argument("--units", type=int, default=15)
    ap.add_argument("--states", type=int, default=5)
    ap.add_argument("--lam", type=int, default=3)
    ap.add_argument("--plane-fraction", type=float, default=None, help="primitive split (default: library's)")
    ap.add_argument("--feature-set", default="descriptor", choices=("seed", "descriptor"),
                    help="primitive features: the seed's (plane, βf) or + the kinematic descriptor")
    ap.add_argument("--weights", default="", help="level-2 group weights, e.g. 'ar=0.5,duration=1'")
    ap.add_argument("--seed", type=int, default=0,
                    help="data seed (0 = the reported test run; use 1000 for validation runs)")
    ap.add_argument("--lag", type=int, default=None, help="connected decoder's Viterbi lag (default: model's)")
    ap.add_argument("--early-final", type=int, default=None, choices=(0, 1),
                    help="connected decoder: final label on entering a class's last state (default: model's)")
    ap.add_argument("--quick", action="store_true", help="one cluster setting, n = 20 only")
    ap.add_argument("--no-online", action="store_true", help="skip protocol (b) (faster)")
    ap.add_argument("--oracle-segments", action="store_true",
                    help="diagnosis: cut limbs at the synthetic ground-truth primitive bounds instead of "
                         "running the segmenter")
    ap.add_argument("--recompute-features", action="store_true",
                    help="diagnosis: keep the segmenter's cuts, recompute planes and AR features offline")
    ap.add_argument("--oracle-direction", action="store_true",
                    help="what-if: segment features = mean limb direction + excursion (with the "
                         "segmenter's cuts, or the ground-truth ones with --oracle-segments)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "reports" / "seed_table.md"))
    args = ap.parse_args(argv)
    weights = {k: float(v) for k, v in (kv.split("=") for kv in args.weights.split(",") if kv)}
    tsn = args.symbol_noise if args.train_symbol_noise is None else args.train_symbol_noise
    t0 = time.time()
    rng = np.random.default_rng(args.seed)
    samples = make_samples(args, rng)
    half = args.per_class // 2
    seg = {}
    for a, i, clip in samples:
        noise = args.train_noise if i < half else args.test_noise
        seg[(a, i)] = segment(clip, args.fps, noise_m=noise * 1e-3, rng=rng)
        if args.oracle_segments or args.oracle_direction or args.recompute_features:
            j = clip.joints + rng.normal(0, noise * 1e-3, clip.joints.shape)
            cuts = None if args.oracle_segments else seg[(a, i)].segments
            seg[(a, i)].segments = oracle_segments(clip, j, args.fps, args.oracle_direction, cuts)
    print(f"segmented {len(samples)} samples in {time.time() - t0:.1f} s", file=sys.stderr)
    # fixed test sequences (class, held-out index)
    srng = np.random.default_rng(args.seed + 1)
    seqs = [[(ACTIONS[int(srng.integers(len(ACTIONS)))], int(srng.integers(half, args.per_class)))
             for _ in range(args.units)] for _ in range(args.sequences)]
    streams = []
    for seq in seqs:
        parts = [(seg[k].segments, seg[k].n_frames) for k in seq]
        truth, off = [], 0
        for k in seq:
            truth.append((off, off + seg[k].n_frames, k[0]))
            off += seg[k].n_frames
        streams.append((concat_segments(parts, args.fps), truth))
    settings = [(10, 10, 7, 7)] if args.quick else list(SEED_TABLE)
    sizes = (20,) if args.quick else SIZES
    units = UnitParams(lam=args.lam)
    decoders = () if args.no_online else ("units", "connected")
    res: dict = {}
    for cl in settings:
        for n in sizes:
            trng = np.random.default_rng(args.seed + 100 * n)
            train = [seg[(a, int(i))] for a in ACTIONS for i in trng.permutation(half)[:n]]
            model = train_model(train, cl, args.fps, units=units, plane_fraction=args.plane_fraction,
                                params=TrainParams(n_states=args.states, seed=args.seed, symbol_noise=tsn,
                                                  noise_aware=not args.noise_posthoc),
                                feature_set=args.feature_set, weights=weights)
            correct = total = 0
            for j, (stream, truth) in enumerate(streams):
                noisy = NoisyPrimitives(model.primitives, args.symbol_noise, seed=1000 * j + 7)
                c, t = classify_units(model, stream, truth, noisy)
                correct += c
                total += t
            res[(cl, n, "given")] = (100.0 * correct / total, 0)
            print(f"clusters {'/'.join(map(str, cl))} n={n} given units: {res[(cl, n, 'given')][0]:.2f} % "
                  f"[{time.time() - t0:.0f} s]", file=sys.stderr)
            for dec in decoders:
                correct = total = ins = 0
                for j, (stream, truth) in enumerate(streams):
                    noisy = NoisyPrimitives(model.primitives, args.symbol_noise, seed=1000 * j + 7)
                    kw = {k: v for k, v in (("lag", args.lag), ("early_final", args.early_final)) if v is not None}
                    sc = match_units(truth, recognise(model, stream, decoder=dec, primitives=noisy, **kw))
                    correct += sc.correct
                    total += sc.n
                    ins += sc.insertions
                res[(cl, n, dec)] = (100.0 * correct / total, ins)
                print(f"clusters {'/'.join(map(str, cl))} n={n} {dec}: {res[(cl, n, dec)][0]:.2f} % "
                      f"({ins} insertions) [{time.time() - t0:.0f} s]", file=sys.stderr)
    write_report(args, res, settings, sizes, time.time() - t0, decoders)
    return 0


def _table(res, settings, sizes, dec, insertions):
    lines = ["| clusters LH/RH/LL/RL | " + " | ".join(f"n = {n}" for n in sizes) + " |",
             "|---|" + "---|" * len(sizes)]
    for cl in settings:
        cells = []
        for n in sizes:
            ours, ins = res[(cl, n, dec)]
            cells.append(f"{ours:.2f} ({SEED_TABLE[cl][SIZES.index(n)]:.2f})" + (f" [{ins} ins]" if insertions else ""))
        lines.append(f"| {'/'.join(map(str, cl))} | " + " | ".join(cells) + " |")
    return lines + [""]


def write_report(args, res, settings, sizes, elapsed, decoders):
    tsn = args.symbol_noise if args.train_symbol_noise is None else args.train_symbol_noise
    flags = "".join(f" {f}" for f, on in (("--quick", args.quick), ("--no-online", args.no_online),
                                         (f"--feature-set {args.feature_set}", args.feature_set != "descriptor"),
                                         (f"--weights {args.weights}", bool(args.weights)),
                                         (f"--train-symbol-noise {tsn:g}",
                                          args.train_symbol_noise is not None),
                                         ("--noise-posthoc", args.noise_posthoc),
                                         (f"--seed {args.seed}", args.seed != 0)) if on)
    lines = ["# The seed's table, reproduced on synthetic data", "",
             f"Command: `python tools/reproduce_seed_table.py{flags}` ({elapsed:.0f} s on this machine).", "",
             "Data: 8 classes × "
             f"{args.per_class} samples from {args.performers} synthetic performers (proportions, tempo, "
             "speed ×0.7–1.4, amplitude ×0.8–1.15, random heading); per class half is the training pool, "
             f"half is held out. Every sample is segmented once by the online segmenter with joint "
             f"noise σ = {args.train_noise:g} mm (training) / {args.test_noise:g} mm (held out), i.e. "
             "state noise before segmentation. Test: "
             f"{args.sequences} sequences × {args.units} units, each unit a random held-out sample of a "
             "random class; the sequences are the held-out samples' segment streams concatenated in "
             "time, plus symbol noise: each segment's primitive label replaced by a random one with "
             f"probability {args.symbol_noise:g}. HMM/MFS: {args.states} states, left-right, λ = "
             f"{args.lam} frames at {args.fps:g} fps, trained through the stated symbol-noise channel "
             f"(ε = {tsn:g}, noise-aware EM, streamer/recognise/hmm_train.py; the default model below has none). "
             f"Primitives (feature set `{args.feature_set}`, "
             "see streamer/recognise/primitives.py) and HMMs are fitted on the n training samples per class only. "
             f"Data seed {args.seed}; every design choice (descriptor, weights, λ, states, split) was "
             "made on validation runs with `--seed 1000` (and 2000, 3000 for the symbol-noise channel and the "
             "`disp` weight; different performers and samples), none on "
             "this run.", "",
             ("Segments: **ground-truth cuts** (`--oracle-segments`, a diagnosis of the back half: "
              "limbs cut at the synthetic primitive bounds, TLS planes and AR(2) features computed "
              "offline) — not the online segmenter." if args.oracle_segments else
              "Segments: the online segmenter (`streamer.segment.segmenter`, default parameters)."), "",
             *(["Diagnosis (`--recompute-features`): the segmenter's cuts are kept, but each segment's "
                "plane (TLS of its own frames) and AR(2) features are recomputed offline from the noisy "
                "joints.", ""] if args.recompute_features and not args.oracle_direction else []),
             *(["What-if features (`--oracle-direction`): each segment's [β1 f1 β2 f2] replaced by "
                "its mean upper-limb direction in the limb frame (3) and RMS angular excursion, "
                "computed offline from the noisy joints.", ""] if args.oracle_direction else []),
             "Accuracy = correctly labelled units / all units (%). Cells: ours (seed's).", "",
             "## (a) The seed's protocol: units given", "",
             "The seed assembled its test sequences from known units and scored each unit; here too "
             "the unit bounds are given and each unit's observation sequence O is labelled "
             "argmax_c log P(O | λ_c) over the class HMM/MFS models.", ""]
    lines += _table(res, settings, sizes, "given", False)
    titles = {"units": "Seed's unit rule (`--decoder units`)",
              "connected": "Connected class-HMM decoder (`--decoder connected`, default)"}
    if decoders:
        lines += ["## (b) Online: the recogniser must also find the unit boundaries", "",
                  "Same streams, replayed online through `streamer.recognise.recognizer.Recognizer`; true "
                  "units and final labels are matched one-to-one by maximum overlap and a unit is correct "
                  "when its label has its class (a label is credited once: a merge leaves a unit unlabelled; "
                  "`streamer.recognise.evaluation.match_units`, docs/scoring.md); [ins] = labels matched to "
                  "no unit.", ""]
        for dec in decoders:
            lines += [f"### {titles[dec]}", ""] + _table(res, settings, sizes, dec, True)
    best = max(res[(c, n, "given")][0] for c in settings for n in sizes)
    margin = min(res[(c, n, "given")][0] - SEED_TABLE[c][SIZES.index(n)] for c in settings for n in sizes)
    lines += ["## The shipped segment-based model", "",
              "`configs/model-descriptor.npz` (the same method, all 40 training clips per class, 8 performers; "
              "the default model until a frames model replaced it) is "
              "made with:", "", "```",
              "streamer synth-clips /tmp/sd/train --per-class 40 --performers 8 --noise-mm 2 --seed 0",
              "streamer train --clips /tmp/sd/train --feature-set descriptor --out configs/model-descriptor.npz",
              "streamer synth-clips /tmp/sd/test --per-class 10 --performers 4 --continuous 10 --units 15 "
              "--noise-mm 2 --seed 1",
              "streamer evaluate --model configs/model-descriptor.npz --clips /tmp/sd/test   # held-out seed",
              "```", "",
              "Summary line: protocol (a).", "", f"best: {best:.2f} worst_margin: {margin:.2f}"]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines[-3:]))


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: per-skeleton-frame cost of segment + recognise, and the incremental forward.

1. A synthetic continuous session (the seed's eight actions) is fed frame by frame to the
   online BodySegmenter (four limbs) and its segments to the Recognizer (eight classes);
   numba is warmed first. Reported: median and 99th percentile µs per frame (one core).
2. Incremental forward (ForwardState.update, one class, one stream) per observation versus
   re-scoring the growing prefix with hmmlearn ``CategoricalHMM.score`` (what a recogniser
   without incremental state would do), same run, same model, prefixes 1..T.

3. Final-label latency: ``--latency-sessions`` sessions (joint noise 2 mm) streamed frame by
   frame; for every true unit, the final label that overlaps it most; latency = frame at which
   that label was emitted − the unit's true end frame (median / p90, frames and seconds), and
   the share of units whose matched final label is correct.

A ``frames`` model (``streamer train``'s default) is benchmarked on what it does live: per frame
the features, every λ frames the projection, the emissions of every class and background state,
a Viterbi step of the grammar HMM and the forward step of the open unit
(:class:`streamer.recognise.frames.recognizer.FramesRecognizer`); the forward comparison is
against hmmlearn ``GaussianHMM.score`` of the prefix (one class, diagonal covariances).

Last line: ``us_per_frame: A forward_speedup_vs_hmmlearn: B``.
Usage: ``python tools/bench_recognise.py [--model MODEL] [--units 15] [--either-hand]``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def bench_pipeline(model, units: int, seed: int) -> np.ndarray:
    from streamer.recognise.recognizer import Recognizer, warm_up
    from streamer.segment.segmenter import BodySegmenter
    from streamer.synth.motion import generate_session, random_performer, random_script
    rng = np.random.default_rng(seed)
    m = generate_session(random_script(rng, units), random_performer(rng), rng)
    warm_up(model)
    per = 1e9 / model.fps
    for _rep in range(2):   # pass 0 warms every code path (lazy numba compiles), pass 1 is timed
        bs, rec = BodySegmenter(model.fps), Recognizer(model)
        cost, rcost = np.empty(m.n_frames), np.zeros(m.n_frames)
        for t in range(m.n_frames):
            t0 = time.perf_counter_ns()
            segs = bs.update(t, int(t * per), m.joints[t])
            t1 = time.perf_counter_ns()
            for s in segs:
                rec.update(s)
            t2 = time.perf_counter_ns()
            cost[t], rcost[t] = t2 - t0, t2 - t1
    return cost / 1e3, rcost / 1e3


def bench_forward(model, T: int, reps: int) -> tuple[float, float]:
    from hmmlearn.hmm import CategoricalHMM

    from streamer.recognise.hmm import MFSHMM, ForwardState
    h = model.hmms[0]
    k = int(h.n_symbols[0])
    one = MFSHMM(h.startprob, h.transmat, h.emis[:1, :, :k].copy(), h.n_symbols[:1])
    rng = np.random.default_rng(1)
    obs = rng.integers(0, k, (T, 1))
    ref = CategoricalHMM(n_components=one.n_states, init_params="", params="")
    ref.n_features = k
    ref.startprob_, ref.transmat_ = one.startprob, one.transmat
    ref.emissionprob_ = np.maximum(one.emis[0], 1e-4) / np.maximum(one.emis[0], 1e-4).sum(1, keepdims=True)
    fs = ForwardState([one])
    fs.update(obs[0])
    ref.score(obs[:2])
    ours, theirs = [], []
    for _ in range(reps):
        fs.reset()
        t0 = time.perf_counter_ns()
        for t in range(T):
            fs.update(obs[t])
        ours.append((time.perf_counter_ns() - t0) / T)
        t0 = time.perf_counter_ns()
        for t in range(T):
            ref.score(obs[:t + 1])
        theirs.append((time.perf_counter_ns() - t0) / T)
    return float(np.median(ours)) / 1e3, float(np.median(theirs)) / 1e3


def bench_latency(model, sessions: int, units: int, seed: int) -> tuple[np.ndarray, float]:
    from streamer.recognise.labels import settled_with
    from streamer.recognise.recognizer import Recognizer
    from streamer.segment.segmenter import BodySegmenter
    from streamer.synth.motion import generate_session, random_performer, random_script
    rng = np.random.default_rng(seed)
    per = 1e9 / model.fps
    lat, ok = [], []
    for _ in range(sessions):
        m = generate_session(random_script(rng, units), random_performer(rng), rng)
        J = m.joints + rng.normal(0, 0.002, m.joints.shape)
        bs, rec = BodySegmenter(model.fps, model.segment_params or None), Recognizer(model, provisional=False)
        finals = []
        for t in range(m.n_frames):
            for sg in bs.update(t, int(t * per), J[t]):
                finals += [(t, lab) for lab in rec.update(sg)]
        end = m.n_frames
        finals += [(end, lab) for sg in bs.flush() for lab in rec.update(sg)]
        finals += [(end, lab) for lab in rec.flush()]
        finals = [(lab, t) for t, lab in settled_with(finals)]
        for a, e, name in m.units:
            ov = [(min(e, lab.end_frame) - max(a, lab.start_frame), lab, t) for lab, t in finals]
            best = max(ov, key=lambda x: x[0], default=None)
            if best is None or best[0] <= 0:
                continue
            lat.append(best[2] - e)
            ok.append(best[1].label == name)
    return np.array(lat, float), float(np.mean(ok)) if ok else 0.0


def bench_frames(model, units: int, seed: int) -> np.ndarray:
    from streamer.recognise.frames.recognizer import FramesRecognizer, warm_up
    from streamer.synth.motion import generate_session, random_performer, random_script
    rng = np.random.default_rng(seed)
    m = generate_session(random_script(rng, units), random_performer(rng), rng)
    J = m.joints + rng.normal(0, 0.002, m.joints.shape)
    warm_up(model)
    per = 1e9 / model.fps
    for _rep in range(2):   # pass 0 warms every code path, pass 1 is timed
        rec = FramesRecognizer(model, provisional=True)
        cost = np.empty(m.n_frames)
        for t in range(m.n_frames):
            t0 = time.perf_counter_ns()
            rec.update(J[t], t, int(t * per))
            cost[t] = time.perf_counter_ns() - t0
    return cost / 1e3


def bench_frames_forward(model, T: int, reps: int) -> tuple[float, float]:
    from hmmlearn.hmm import GaussianHMM

    from streamer.recognise.frames.decoder import FramesForward
    from streamer.recognise.frames.model import FramesModel
    one = FramesModel(classes=model.classes[:1], fps=model.fps, proj=model.proj, stream_of=model.stream_of,
                      weights=np.ones_like(model.weights), means=model.means[:1], var=model.var,
                      startprob=model.startprob[:1], transmat=model.transmat[:1], exitprob=model.exitprob[:1],
                      bg_means=model.bg_means[:0], bg_logw=model.bg_logw[:0], features=model.features)
    N = one.n_states
    Z = np.random.default_rng(1).normal(size=(T, one.means.shape[2])) * np.sqrt(one.var) + one.means[0, 0]
    A = one.transmat[0] / one.transmat[0].sum(1, keepdims=True)   # hmmlearn has no exit state
    ref = GaussianHMM(n_components=N, covariance_type="diag", init_params="", params="")
    ref.startprob_, ref.transmat_, ref.means_, ref.covars_ = one.startprob[0], A, one.means[0], np.tile(one.var, (N, 1))
    fs = FramesForward(one)
    fs.update(Z[0])
    ref.score(Z[:2])
    ours, theirs = [], []
    for _ in range(reps):
        fs.reset()
        t0 = time.perf_counter_ns()
        for t in range(T):
            fs.update(Z[t])
        ours.append((time.perf_counter_ns() - t0) / T)
        t0 = time.perf_counter_ns()
        for t in range(T):
            ref.score(Z[:t + 1])
        theirs.append((time.perf_counter_ns() - t0) / T)
    return float(np.median(ours)) / 1e3, float(np.median(theirs)) / 1e3


def main_frames(model, args) -> int:
    cost = bench_frames(model, args.units, args.seed)
    lam = model.lam
    print(f"frames recogniser: {len(cost)} frames at {model.fps:g} fps (observation every {lam}), median "
          f"{np.median(cost):.1f} µs/frame, p99 {np.percentile(cost, 99):.1f} µs, mean {cost.mean():.1f} µs, "
          f"observation frames median {np.median(cost[lam - 1::lam]):.1f} µs ({len(model.classes)} classes × "
          f"{model.n_states} states{' + background' if model.has_background else ''}, {model.means.shape[2]} dims)")
    ours, theirs = bench_frames_forward(model, args.prefix, 20)
    print(f"forward per observation: incremental {ours:.2f} µs, hmmlearn GaussianHMM score(prefix) {theirs:.2f} µs "
          f"(mean over prefixes 1..{args.prefix}, one class)")
    print(f"us_per_frame: {np.median(cost):.1f} forward_speedup_vs_hmmlearn: {theirs / ours:.1f}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="configs/model-default.npz")
    ap.add_argument("--units", type=int, default=15)
    ap.add_argument("--prefix", type=int, default=30, help="observations per unit for the forward benchmark")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--latency-sessions", type=int, default=4, help="sessions for the latency measurement (0 = skip)")
    ap.add_argument("--either-hand", action="store_true",
                    help="frames model: decode as trained --either-hand (mirrored chain copies, 2 feature passes)")
    args = ap.parse_args(argv)
    from streamer.recognise.model import load_model
    model = load_model(args.model)
    if args.either_hand:
        if getattr(model, "feature_set", "") != "frames":
            print("error: --either-hand needs a frames model — pass one with --model", file=sys.stderr)
            return 2
        model.either_hand = True
    if getattr(model, "feature_set", "") == "frames":
        return main_frames(model, args)
    cost, rcost = bench_pipeline(model, args.units, args.seed)
    print(f"segment+recognise: {len(cost)} frames, median {np.median(cost):.1f} µs/frame, "
          f"p99 {np.percentile(cost, 99):.1f} µs, mean {cost.mean():.1f} µs "
          f"({len(model.classes)} classes, 4 limbs); recognise alone: mean {rcost.mean():.1f} µs/frame, "
          f"max {rcost.max():.0f} µs")
    if args.latency_sessions > 0:
        lat, acc = bench_latency(model, args.latency_sessions, args.units, args.seed + 1)
        print(f"final-label latency after the true unit end: median {np.median(lat):.0f} frames "
              f"({np.median(lat) / model.fps:.2f} s), p90 {np.percentile(lat, 90):.0f} frames "
              f"({np.percentile(lat, 90) / model.fps:.2f} s) over {len(lat)} units; matched label correct "
              f"{100 * acc:.1f} %")
    ours, theirs = bench_forward(model, args.prefix, 20)
    print(f"forward per observation: incremental {ours:.2f} µs, hmmlearn score(prefix) {theirs:.2f} µs "
          f"(mean over prefixes 1..{args.prefix}, one stream, one class)")
    print(f"us_per_frame: {np.median(cost):.1f} forward_speedup_vs_hmmlearn: {theirs / ours:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Limb-primitive boundary F1 of the online segmenter on held-out synthetic sessions.

    python tools/eval_segmentation.py                       # held-out seeds 1000..1019
    python tools/eval_segmentation.py --seeds 0:10 --noise-mm 3 --param lam=0.9

Protocol: each seed draws a performer and a 15-unit script (``streamer.synth.motion``), the
session is corrupted with Gaussian joint noise (``--noise-mm``), segmented online
(:func:`streamer.segment.segmenter.segment_clip`) and every limb's predicted boundaries (segment
starts/ends except the clip's first and last frame) are matched one-to-one to the ground-truth
primitive boundaries within ±``--tol`` frames. Truth boundaries closer together than ``tol``
(a move ending 1–2 frames before the next starts) are one boundary (their median), since no
detector at ±tol can tell them apart. Plane counts: predicted = number of distinct
planes of the online segmenter (confirmed plane boundaries + 1); truth = the seed's offline
greedy + merge (:func:`streamer.segment.planes.greedy_planes`, :func:`~streamer.segment.planes.merge_planes`)
on the noise-free (tremor 0, no joint noise) session with the same parameters.
Tuning seeds (0..) and report seeds (1000..) never overlap. Last line: ``f1: X``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from streamer.segment.kinematics import limb_frame_point
from streamer.segment.planes import greedy_planes, merge_planes, scatter_of
from streamer.segment.segmenter import BodySegmenter, SegmentParams
from streamer.skeleton import LIMB_NAMES, LIMBS


def merge_close(b: np.ndarray, tol: int) -> np.ndarray:
    """Cluster sorted frames whose gaps are < tol; one (median) frame per cluster."""
    b = np.sort(np.asarray(b, np.int64))
    if len(b) == 0:
        return b
    out, cur = [], [b[0]]
    for x in b[1:]:
        if x - cur[-1] < tol:
            cur.append(x)
        else:
            out.append(int(np.median(cur)))
            cur = [x]
    out.append(int(np.median(cur)))
    return np.array(out, np.int64)


def match(pred: np.ndarray, truth: np.ndarray, tol: int) -> int:
    """Number of one-to-one matches |p − t| ≤ tol (greedy by distance)."""
    pairs = sorted((abs(int(p) - int(t)), i, j) for i, p in enumerate(pred)
                   for j, t in enumerate(truth) if abs(int(p) - int(t)) <= tol)
    up, ut, n = set(), set(), 0
    for _, i, j in pairs:
        if i not in up and j not in ut:
            up.add(i)
            ut.add(j)
            n += 1
    return n


def make_session(seed: int, noise_mm: float, tremor: float = 1.0, dropout: float = 0.0):
    from streamer.synth.motion import corrupt, generate_session, random_performer, random_script
    rng = np.random.default_rng(seed)
    perf = random_performer(rng)
    script = random_script(rng, 15)
    state = rng.bit_generator.state
    s = generate_session(script, perf, rng, tremor=tremor)
    rng2 = np.random.default_rng(seed + 7919)
    if noise_mm > 0 or dropout > 0:
        s.joints = corrupt(s.joints, rng2, noise_mm=noise_mm, dropout=dropout)
    return s, (script, perf, state)


def truth_planes(seed: int, p: SegmentParams) -> dict[str, int]:
    s, _ = make_session(seed, 0.0, tremor=0.0)
    out = {}
    for lb in LIMBS:
        pts = np.zeros((s.n_frames, 3))
        o = np.zeros((3, 4))
        for t, j in enumerate(np.ascontiguousarray(s.joints, dtype=np.float64)):
            limb_frame_point(j, lb.root, lb.hinge, lb.end, o)  # the segmenter's limb frame
            pts[t] = o[0, :3]
        pl = greedy_planes(pts, p.d_th, p.m, p.k, p.min_spread)
        sc = [scatter_of(pts[a:b]) for a, b, _ in pl]
        out[lb.name] = len(merge_planes(sc, p.e_th))
    return out


def evaluate(params: SegmentParams, seeds, noise_mm: float = 3.0, tol: int = 5,
             planes: bool = False, tremor: float = 1.0, dropout: float = 0.0) -> dict:
    tp = dict.fromkeys(LIMB_NAMES, 0)
    npred = dict(tp)
    ntruth = dict(tp)
    pc = {n: [0, 0] for n in LIMB_NAMES}
    lat: list[float] = []
    for seed in seeds:
        s, _ = make_session(seed, noise_mm, tremor, dropout)
        bs = BodySegmenter(s.fps, params)
        segs = []
        for t, j in enumerate(s.joints):
            segs += bs.update(t, int(round(t * 1e9 / s.fps)), j)
        segs += bs.flush()
        segs = [x for x in segs if not x.provisional]   # provisional = a resting limb's open segment
        plane_cuts = {ls.limb.name: ls.stats["plane_cuts"] for ls in bs.limbs}
        T = s.n_frames
        lat += [x.stamp_ns * s.fps / 1e9 - (x.end_frame - 1) for x in segs if x.end_frame < T]
        T = s.n_frames
        tplanes = truth_planes(seed, params) if planes else {}
        for name in LIMB_NAMES:
            mine = [x for x in segs if x.limb == name]
            b = set()
            for x in mine:
                b.update((x.start_frame, x.end_frame))
            pred = np.array(sorted(f for f in b if 0 < f < T), np.int64)
            truth = merge_close(s.primitive_bounds.get(name, np.zeros(0, np.int64)), tol)
            tp[name] += match(pred, truth, tol)
            npred[name] += len(pred)
            ntruth[name] += len(truth)
            if planes:
                pc[name][0] += plane_cuts[name] + 1
                pc[name][1] += tplanes[name]
    res = {}
    for n in LIMB_NAMES:
        prec = tp[n] / max(npred[n], 1)
        rec = tp[n] / max(ntruth[n], 1)
        f1 = 2 * prec * rec / max(prec + rec, 1e-12)
        res[n] = {"precision": prec, "recall": rec, "f1": f1, "n_pred": npred[n], "n_truth": ntruth[n],
                      "planes": pc[n][0], "truth_planes": pc[n][1]}
    res["f1"] = float(np.mean([res[n]["f1"] for n in LIMB_NAMES]))
    res["latency_frames"] = (float(np.median(lat)), float(np.percentile(lat, 95))) if lat else (0.0, 0.0)
    return res


def parse_seeds(s: str) -> list[int]:
    a, b = s.split(":")
    return list(range(int(a), int(b)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1000:1020", help="a:b range of session seeds (held-out: 1000:1020)")
    ap.add_argument("--noise-mm", type=float, default=3.0, help="joint noise σ per coordinate (mm)")
    ap.add_argument("--tremor", type=float, default=1.0, help="physiological noise scale (0 = none)")
    ap.add_argument("--dropout", type=float, default=0.0, help="fraction of NaN joint observations")
    ap.add_argument("--tol", type=int, default=5, help="boundary tolerance (frames)")
    ap.add_argument("--param", action="append", default=[], help="override a SegmentParams field: name=value")
    ap.add_argument("--no-planes", action="store_true", help="skip the plane-count comparison")
    a = ap.parse_args()
    over = {}
    for kv in a.param:
        k, v = kv.split("=", 1)
        over[k] = int(v) if v.lstrip("-").isdigit() else float(v)
    params = SegmentParams(**over)
    res = evaluate(params, parse_seeds(a.seeds), a.noise_mm, a.tol, planes=not a.no_planes,
                   tremor=a.tremor, dropout=a.dropout)
    for n in LIMB_NAMES:
        r = res[n]
        extra = "" if a.no_planes else f"  planes {r['planes']} (truth {r['truth_planes']})"
        print(f"{n:10s} f1 {r['f1']:.3f}  precision {r['precision']:.3f}  recall {r['recall']:.3f}  "
              f"pred {r['n_pred']}  truth {r['n_truth']}{extra}")
    print(f"emission latency (frames after a segment's last frame): median {res['latency_frames'][0]:.0f}, "
          f"95% {res['latency_frames'][1]:.0f}")
    print(f"f1: {res['f1']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

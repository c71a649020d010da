"""Per-frame cost of the online segmentation (all four limbs, one core, numba warm).

    python tools/bench_segment.py [--frames 6000]

Prints CPU µs (process time, robust to other load) per skeleton frame for BodySegmenter.update (everything: kernels + events + segment
fits), for the numba kernels alone (4 × limb_step), and, as a same-run baseline, for one call of
``streamer.skeleton.torso_frame`` (a few small numpy ops) — with ratios against it.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from streamer.segment.params import SegmentParams
from streamer.segment.segmenter import BodySegmenter, warm_joints
from streamer.skeleton import torso_frame


def clip(frames: int) -> np.ndarray:
    try:
        from streamer.synth.motion import corrupt, generate_session, random_performer, random_script
        rng = np.random.default_rng(7)
        perf = random_performer(rng)
        out = []
        while sum(len(x) for x in out) < frames:
            s = generate_session(random_script(rng, 15), perf, rng)
            out.append(corrupt(s.joints, rng, noise_mm=3.0))
        return np.concatenate(out)[:frames]
    except ImportError:
        w = warm_joints(300)
        return np.concatenate([w] * (frames // len(w) + 1))[:frames]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=6000)
    a = ap.parse_args()
    J = np.ascontiguousarray(clip(a.frames), dtype=np.float64)
    fps = 30.0
    warm = BodySegmenter(fps)
    for t, j in enumerate(warm_joints()):
        warm.update(t, t, j)
    warm.flush()

    t0 = time.process_time()
    for j in J[:2000]:
        torso_frame(j)
    base = (time.process_time() - t0) / min(len(J), 2000) * 1e6

    bs = BodySegmenter(fps, SegmentParams())
    nseg = 0
    t0 = time.process_time()
    for t, j in enumerate(J):
        nseg += len(bs.update(t, t, j))
    nseg += len(bs.flush())
    full = (time.process_time() - t0) / len(J) * 1e6

    from streamer.segment.step import limb_step
    k = BodySegmenter(fps, SegmentParams())
    args = [(ls, ls.limb) for ls in k.limbs]
    t0 = time.process_time()
    for j in J:
        for ls, lb in args:
            limb_step(j, lb.root, lb.hinge, lb.end, ls.state.ib, ls.state.fb, ls.state.hist)
    kern = (time.process_time() - t0) / len(J) * 1e6

    print(f"frames {len(J)}  segments {nseg}")
    print(f"baseline torso_frame        {base:8.2f} us/frame")
    print(f"kernels only (4 x limb_step) {kern:8.2f} us/frame  ({kern / base:.1f}x baseline)")
    print(f"BodySegmenter.update (all)   {full:8.2f} us/frame  ({full / base:.1f}x baseline)")
    print(f"us_per_frame: {full:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

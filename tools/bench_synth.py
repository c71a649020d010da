"""Speed of the skeleton-level motion generator (streamer.synth.motion).

    python tools/bench_synth.py [--clips 365] [--sessions 20]

Prints CPU seconds for the seed-sized data set (``--clips`` single-unit clips, 8 classes, random
speed/amplitude, 0.1–0.4 s rest around each) and for ``--sessions`` 15-unit sessions, and the
ratio to a baseline measured in the same run: forward kinematics alone on the same number of
frames (the irreducible part). Last line: ``ratio: X``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from streamer.synth.kinematics import body_fk, place
from streamer.synth.motion import (
    ACTIONS,
    generate_action,
    generate_session,
    random_performer,
    random_script,
    random_variation,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=365)
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    perfs = [random_performer(rng) for _ in range(8)]
    t0 = time.process_time()
    frames, lengths = 0, []
    for i in range(args.clips):
        sp, amp = random_variation(rng)
        m = generate_action(ACTIONS[i % len(ACTIONS)], perfs[i % len(perfs)], rng, fps=args.fps, speed=sp,
                            amplitude=amp, rest_before_s=rng.uniform(0.1, 0.4), rest_after_s=rng.uniform(0.1, 0.4))
        frames += m.n_frames
        lengths.append(m.n_frames)
    t_clips = time.process_time() - t0
    t0 = time.process_time()
    s_frames = 0
    for k in range(args.sessions):
        s = generate_session(random_script(rng, 15), perfs[k % len(perfs)], rng, fps=args.fps)
        s_frames += s.n_frames
    t_sess = time.process_time() - t0
    # baseline: FK + placement only, on the same clip lengths
    q = [np.zeros((n, 20)) + rng.normal(0, 5, (n, 20)) for n in lengths]
    t0 = time.process_time()
    for i, qi in enumerate(q):
        place(body_fk(perfs[i % len(perfs)], qi), perfs[i % len(perfs)])
    t_fk = time.process_time() - t0
    print(f"{args.clips} clips, {frames} frames ({frames / args.fps:.0f} s of motion): {t_clips:.2f} s CPU "
          f"({1e3 * t_clips / args.clips:.2f} ms/clip)")
    print(f"{args.sessions} sessions × 15 units, {s_frames} frames: {t_sess:.2f} s CPU")
    print(f"baseline FK only on the clips: {t_fk:.2f} s CPU")
    print(f"ratio: {t_clips / max(t_fk, 1e-9):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Coordinate-descent tuning of SegmentParams on TUNING seeds only (0..N), never the held-out
report seeds of tools/eval_segmentation.py (1000..).

    python tools/tune_segmentation.py --seeds 0:8 --rounds 2
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eval_segmentation import evaluate, parse_seeds

from streamer.segment.segmenter import SegmentParams

GRID = {
    "speed_half_window": [2, 3, 4, 5, 6],
    "v_margin": [0.1, 0.2, 0.3, 0.4, 0.5],
    "rise": [1.2, 1.5, 2.0, 3.0],
    "fall": [0.6, 0.7, 0.8, 0.9],
    "dip": [0.4, 0.5, 0.6, 0.7, 0.8],
    "edge_frac": [0.03, 0.05, 0.1, 0.15, 0.2, 0.3],
    "v_floor": [0.1, 0.2, 0.3, 0.4, 0.6],
    "edge_offset": [-2, -1, 0, 1, 2],
    "speed_offset": [-1, 0, 1],
    "run_split": [2, 3, 4, 6, 8],
    "min_len": [3, 4, 5, 6, 8],
    "resid_tol": [0.005, 0.01, 0.02, 0.05, 1e9],
    "cues": [4, 5, 6, 7],
}


SEED_GRID = {  # the seed's cut sources only (cues = 3: plane boundaries + AR-change peaks)
    "lam": [0.8, 0.9, 0.95, 0.98],
    "lam_d": [0.3, 0.5, 0.7, 0.85],
    "cutoff_hz": [3.0, 5.0, 8.0, 14.0],
    "demean_s": [0.5, 1.0, 2.0, 5.0],
    "peak_lag": [2, 3, 4, 6],
    "peak_rel": [0.5, 1.0, 1.5, 2.0, 3.0],
    "ar_offset": [-2, 0, 2, 4, 6],
    "d_th": [0.02, 0.03, 0.05],
    "k": [1, 3, 5],
    "min_len": [3, 5, 8],
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0:8")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--noise-mm", type=float, default=3.0)
    ap.add_argument("--only", default="", help="comma list of params to tune")
    ap.add_argument("--seed-mode", action="store_true", help="tune the seed's cues (3) instead")
    a = ap.parse_args()
    seeds = parse_seeds(a.seeds)
    grid = SEED_GRID if a.seed_mode else GRID
    p = SegmentParams(cues=3) if a.seed_mode else SegmentParams()
    best = evaluate(p, seeds, a.noise_mm)["f1"]
    print(f"start f1 {best:.4f}", flush=True)
    names = [n for n in grid if not a.only or n in a.only.split(",")]
    for _ in range(a.rounds):
        for name in names:
            for v in grid[name]:
                if v == getattr(p, name):
                    continue
                try:
                    q = dataclasses.replace(p, **{name: v})
                except Exception:
                    continue
                f = evaluate(q, seeds, a.noise_mm)["f1"]
                if f > best + 1e-4:
                    best, p = f, q
                    print(f"  {name} = {v}: f1 {f:.4f}", flush=True)
    print("best", {f.name: getattr(p, f.name) for f in dataclasses.fields(p)
                   if getattr(p, f.name) != getattr(SegmentParams(), f.name)})
    print(f"f1: {best:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

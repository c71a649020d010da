"""Benchmark the synthetic camera renderer: ms per frame pair (two cameras), with and without JPEG.

Times are CPU time of this process (``time.process_time``: robust on a shared machine; the
renderer is single-threaded apart from OpenCV's blur). Prints absolute times and the ratio
against a baseline measured in the same run (one
640×480 background copy + Gaussian blur + noise add per image — the unavoidable per-pixel work),
so numbers from a busy machine stay comparable.

    /work/venv/bin/python tools/bench_render.py [--frames 120] [--resolution 640x480] [--detect]
        [--marker-m 0.14] [--layout uniform|compact]

``--detect`` also runs ``cv2.aruco.ArucoDetector`` on every rendered image and reports the
detection rate of unobstructed (VISIBLE) and partly covered (PARTIAL) markers, per-joint rates
and the marker-centre error against the true joint projections.
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from streamer.skeleton import JOINT_NAMES, N_JOINTS
from streamer.synth.motion import generate_session, random_performer, random_script
from streamer.synth.render import CameraRenderer, marker_sizes
from streamer.synth.rig import make_rig, performer_target
from streamer.synth.session import smooth_orientations
from streamer.synth.visibility import PARTIAL, VISIBLE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--detect", action="store_true", help="also measure ArUco detection on the renders")
    ap.add_argument("--marker-m", type=float, default=0.14)
    ap.add_argument("--layout", default="uniform", help="marker layout (uniform, compact)")
    ap.add_argument("--distance", type=float, default=3.0)
    a = ap.parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    rng = np.random.default_rng(a.seed)
    m = generate_session(random_script(rng, 4), random_performer(rng), rng)
    J = m.joints[: a.frames]
    n = len(J)
    cams = make_rig(rng, 2, distance_m=a.distance, separation_deg=60, resolution=(w, h), target=performer_target(J))
    rends = [CameraRenderer(c, rng, marker_m=marker_sizes(a.marker_m, a.layout)) for c in cams]
    orient = [smooth_orientations(rng, n, m.fps, 30.0) for _ in cams]
    for r in rends:  # warm-up
        r.render(J[0], rng)

    t0 = time.process_time()
    for _ in range(n):
        for r in rends:
            img = cv2.GaussianBlur(r.background.copy(), (0, 0), 0.8)
            cv2.subtract(cv2.add(img, r._pos[0, :h, :w]), r._neg[1, :h, :w])
    base = (time.process_time() - t0) / n * 1e3

    t0 = time.process_time()
    vis = 0
    for k in range(n):
        for i, r in enumerate(rends):
            vis += int(r.render(J[k], rng, tilt=orient[i][0][k], roll=orient[i][1][k]).visible.sum())
    render = (time.process_time() - t0) / n * 1e3

    enc = [int(cv2.IMWRITE_JPEG_QUALITY), 90]
    t0 = time.process_time()
    size = 0
    for k in range(n):
        for i, r in enumerate(rends):
            img = r.render(J[k], rng, tilt=orient[i][0][k], roll=orient[i][1][k]).image
            size += len(cv2.imencode(".jpg", img, enc)[1])
    full = (time.process_time() - t0) / n * 1e3

    print(f"{n} frame pairs at {w}x{h}: baseline (copy+blur+noise) {base:.2f} ms/pair")
    print(f"  render      {render:.2f} ms/pair  ({render / base:.1f}× baseline), "
          f"{vis / (2 * n):.1f} visible markers/image")
    print(f"  render+JPEG {full:.2f} ms/pair  ({full / base:.1f}× baseline), "
          f"{size / (2 * n) / 1e3:.0f} KB/image at q90")
    if a.detect:
        detect(rends, J, orient, rng)


def detect(rends: list[CameraRenderer], J: np.ndarray, orient: list, rng: np.random.Generator) -> None:
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                  cv2.aruco.DetectorParameters())
    n_state = np.zeros((2, N_JOINTS))  # VISIBLE, PARTIAL occurrences per joint
    n_found = np.zeros((2, N_JOINTS))
    worn = found_any = 0
    err = []
    t_det = 0.0
    for k in range(len(J)):
        for i, r in enumerate(rends):
            res = r.render(J[k], rng, tilt=orient[i][0][k], roll=orient[i][1][k])
            t0 = time.process_time()
            corners, ids, _ = det.detectMarkers(res.image)
            t_det += time.process_time() - t0
            got = {} if ids is None else {int(j): c.reshape(4, 2) for j, c in zip(ids.ravel(), corners)}
            worn += int((r.marker_m > 0).sum())
            found_any += sum(1 for j in got if j < N_JOINTS)
            for s_i, st in enumerate((VISIBLE, PARTIAL)):
                m = res.state == st
                n_state[s_i] += m
                n_found[s_i] += m & np.isin(np.arange(N_JOINTS), list(got))
            for j, c in got.items():
                if j < N_JOINTS and res.state[j] == VISIBLE:
                    err.append(np.linalg.norm(c.mean(0) - res.uv[j]))
    e = np.array(err)
    print(f"detection ({len(J)} frame pairs, ArucoDetector {1e3 * t_det / (2 * len(J)):.1f} ms CPU/image):")
    print(f"  markers found / worn: {100 * found_any / worn:.1f} %")
    print(f"  VISIBLE found: {100 * n_found[0].sum() / max(1, n_state[0].sum()):.1f} % of {int(n_state[0].sum())}; "
          f"PARTIAL found: {100 * n_found[1].sum() / max(1, n_state[1].sum()):.1f} % of {int(n_state[1].sum())}")
    print(f"  centre error (VISIBLE, mean of corners): median {np.median(e):.2f} px, p99 "
          f"{np.percentile(e, 99):.2f} px, max {e.max():.2f} px")
    rate = (n_found.sum(0)) / (2 * len(J))
    print("  per joint found (both cameras): " + ", ".join(f"{JOINT_NAMES[j]} {100 * rate[j]:.0f}%"
                                                      for j in range(N_JOINTS)))


if __name__ == "__main__":
    main()

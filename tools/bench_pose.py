"""Benchmark and accuracy of the pose stage over synthetic sessions.

Renders sessions with :mod:`streamer.synth` (two 640×480 cameras — ``--resolution`` to change —
≈ 3 m away, 30 fps, image noise, JPEG), runs them through the pose stage frame by frame on one
core and reports:

* per frame pair median cost of JPEG decode, marker detection, undistort + triangulation,
  IK, and the total; the cost of triangulation + IK as a ratio to ``cv2.triangulatePoints``
  alone on the same points (measured in the same run);
* MPJPE after IK over all valid joints, raw DLT vs IK over the triangulated joints, bone-length
  std after the lengths froze, hinge angles within limits, valid joints — without and with 20 %
  random marker dropouts per camera;
* raw DLT against ``cv2.triangulatePoints`` and (with ``--aniposelib PYTHON``, a venv where
  aniposelib is installed) aniposelib's ``triangulate_simple`` on the same points;
* the same IK on skeleton-level data (true joints projected + σ px noise, no occlusion), which
  separates the IK from the renderer's marker visibility.

    python tools/bench_pose.py [--seconds 10] [--sessions 2] [--aniposelib /tmp/anipose_venv/bin/python]

Last line: ``mpjpe_mm: A mpjpe_dropout_mm: B ms_per_pair: C tri_ik_vs_cv2_ratio: D``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from streamer.io.recording import RecordingReader
from streamer.pose.bones import hinge_angles
from streamer.pose.estimator import PoseEstimator, warm_up
from streamer.pose.ik import IKParams
from streamer.pose.markers import ArucoJointDetector
from streamer.pose.triangulate import camera_arrays, triangulate, undistort_views
from streamer.skeleton import BONES, JOINT_INDEX, JOINT_NAMES
from streamer.synth.motion import generate_session, random_performer, random_script
from streamer.synth.render import marker_sizes
from streamer.synth.rig import make_rig
from streamer.synth.session import write_session

ANIPOSE_SNIPPET = r"""
import sys, numpy as np, jax
jax.config.update("jax_enable_x64", True)
from aniposelib.cameras import triangulate_simple
d = np.load(sys.argv[1])
x, mats = d["xn"], d["mats"]
out = np.full((x.shape[1], 3), np.nan)
for j in range(x.shape[1]):
    valid = np.isfinite(x[:, j, 0])
    if valid.sum() >= 2:
        out[j] = np.asarray(triangulate_simple(np.nan_to_num(x[:, j]), mats, valid))
np.save(sys.argv[2], out)
"""


def make_session(path: Path, seed: int, seconds: float, dropout: float, layout: str = "compact",
                 resolution: tuple[int, int] = (640, 480)):
    rng = np.random.default_rng(seed)
    perf = random_performer(rng)
    m = generate_session(random_script(rng, 6), perf, rng)
    T = min(len(m.joints), int(seconds * 30))
    pel = m.joints[:T, JOINT_INDEX["pelvis"]]
    target = (float(np.nanmean(pel[:, 0])), float(np.nanmean(pel[:, 1])), 0.55 * perf.height)
    cams = make_rig(rng, 2, distance_m=3.0, separation_deg=60.0, target=target, resolution=resolution)
    write_session(path, m.joints[:T], 30.0, cams, rng, dropout=dropout, seed=seed,
                  marker_m=marker_sizes(layout=layout))
    frames, truth = [], {}
    for msg in RecordingReader(path):
        if msg.topic == "camera/frames":
            frames.append(msg.record)
        elif msg.topic == "truth/joints":
            truth[msg.record.frame_index] = msg.record.joints.astype(np.float64)
    return cams, frames, truth


def run_session(cams, frames, truth, params: IKParams, detector=None):
    est = PoseEstimator(cams, params=params, detector=detector)
    Rt, f = camera_arrays(cams)
    t = {k: [] for k in ("decode", "detect", "triangulate", "ik", "total", "cv2")}
    res = {k: [] for k in ("err", "valid", "raw_err", "ik_err_tri", "joints", "hinge", "xn")}
    for fs in frames:
        t0 = time.perf_counter()
        imgs = [cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE) if b else None for b in fs.images]
        t1 = time.perf_counter()
        uv = est.detect(imgs)
        t2 = time.perf_counter()
        xn = np.ascontiguousarray(undistort_views(cams, uv))
        X, reproj, n_views = triangulate(xn, Rt, f)
        t3 = time.perf_counter()
        out = est.correct(X, reproj, n_views, xn, fs.stamp_ns, fs.frame_index)
        t4 = time.perf_counter()
        both = n_views == 2
        a, b = xn[0, both].T.copy(), xn[1, both].T.copy()
        t5 = time.perf_counter()
        if both.any():
            cv2.triangulatePoints(Rt[0], Rt[1], a, b)
        t6 = time.perf_counter()
        for k, v in zip(t, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0, t6 - t5)):
            t[k].append(v)
        gt = truth[fs.frame_index]
        J = out.joints.astype(np.float64)
        e = np.linalg.norm(J - gt, axis=1)
        res["err"].append(np.where(out.valid, e, np.nan))
        res["valid"].append(out.valid)
        tri = out.flags == 0
        res["raw_err"].append(np.where(tri, np.linalg.norm(X - gt, axis=1), np.nan))
        res["ik_err_tri"].append(np.where(tri, e, np.nan))
        res["joints"].append(J)
        res["xn"].append(xn)
    res = {k: np.array(v) for k, v in res.items()}
    res["frozen_at"] = est.params.length_max_frames
    return t, res


def summarise(res) -> dict:
    J = res["joints"]
    start = res["frozen_at"]  # bone lengths are estimated over the first frames, then held
    bone = np.stack([np.linalg.norm(J[start:, c] - J[start:, p], axis=1) for p, c in BONES], 1)
    ang = hinge_angles(J)
    fin = np.isfinite(ang)
    names = [f"{JOINT_NAMES[p]}-{JOINT_NAMES[c]}" for p, c in BONES]
    return {"mpjpe_mm": 1e3 * np.nanmean(res["err"]), "valid": float(res["valid"].mean()),
            "bone_std_mm": {n: round(1e3 * float(v), 2) for n, v in zip(names, np.nanstd(bone, axis=0))},
            "raw_dlt_tri_mm": 1e3 * np.nanmean(res["raw_err"]), "ik_tri_mm": 1e3 * np.nanmean(res["ik_err_tri"]),
            "bone_std_max_mm": 1e3 * float(np.nanmax(np.nanstd(bone, axis=0))),
            "hinge_in_range": float(((ang[fin] >= 0) & (ang[fin] <= 160 + 1e-3)).mean()),
            "per_joint_mm": {n: round(1e3 * float(np.nanmean(res["err"][:, i])), 1) for i, n in enumerate(JOINT_NAMES)},
            "per_joint_valid": {n: round(float(res["valid"][:, i].mean()), 3) for i, n in enumerate(JOINT_NAMES)}}


def skeleton_level(seed: int, seconds: float, sigma: float, dropout: float, params: IKParams) -> dict:
    """True joints projected through the rig + σ px noise + random dropouts (no rendering)."""
    rng = np.random.default_rng(seed)
    perf = random_performer(rng)
    X = generate_session(random_script(rng, 6), perf, rng).joints[:int(seconds * 30)]
    cams = make_rig(rng, 2, distance_m=3.0, separation_deg=60.0, target=(0, 0, 0.55 * perf.height))
    uv = np.stack([c.project(X.reshape(-1, 3)).reshape(len(X), -1, 2) for c in cams], 1)
    uv += rng.normal(0, sigma, uv.shape)
    uv[rng.random(uv.shape[:3]) < dropout] = np.nan
    est = PoseEstimator(cams, params=params)
    Rt, f = camera_arrays(cams)
    res = {k: [] for k in ("err", "valid", "raw_err", "ik_err_tri", "joints")}
    for k in range(len(X)):
        xn = np.ascontiguousarray(undistort_views(cams, uv[k]))
        P, reproj, nv = triangulate(xn, Rt, f)
        out = est.correct(P, reproj, nv, xn, k, k)
        e = np.linalg.norm(out.joints - X[k], axis=1)
        res["err"].append(np.where(out.valid, e, np.nan))
        res["valid"].append(out.valid)
        res["raw_err"].append(np.where(out.flags == 0, np.linalg.norm(P - X[k], axis=1), np.nan))
        res["ik_err_tri"].append(np.where(out.flags == 0, e, np.nan))
        res["joints"].append(out.joints.astype(np.float64))
    res = {k: np.array(v) for k, v in res.items()}
    res["frozen_at"] = params.length_max_frames
    s = summarise(res)
    s.pop("per_joint_mm"), s.pop("per_joint_valid"), s.pop("bone_std_mm")
    return s


def oracle_diffs(cams, xn_all: np.ndarray, aniposelib: str | None) -> dict:
    """Max |DLT − cv2.triangulatePoints| and |DLT − aniposelib| (mm) over all frames."""
    Rt, f = camera_arrays(cams)
    xn = xn_all.transpose(1, 0, 2, 3).reshape(len(cams), -1, 2)       # (V, T·J, 2)
    X, _, n = triangulate(np.ascontiguousarray(xn), Rt, f)
    both = n == 2
    C = cv2.triangulatePoints(Rt[0], Rt[1], xn[0, both].T.copy(), xn[1, both].T.copy())
    out = {"n_points": int(both.sum()), "vs_cv2_max_mm": 1e3 * float(np.abs(X[both] - (C[:3] / C[3]).T).max())}
    if aniposelib:
        mats = np.concatenate([Rt, np.tile([0, 0, 0, 1.0], (len(cams), 1, 1))], axis=1)
        with tempfile.TemporaryDirectory() as d:
            np.savez(f"{d}/in.npz", xn=xn, mats=mats)
            subprocess.run([aniposelib, "-c", ANIPOSE_SNIPPET, f"{d}/in.npz", f"{d}/out.npy"], check=True,
                           env={**os.environ, "JAX_PLATFORMS": "cpu"}, capture_output=True)
            A = np.load(f"{d}/out.npy")
        ok = n >= 2
        out["vs_aniposelib_max_mm"] = 1e3 * float(np.abs(X[ok] - A[ok]).max())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each session")
    ap.add_argument("--sessions", type=int, default=2, help="sessions per condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--marker-layout", default="compact",
                    help="compact (streamer synth's default: smaller torso markers, none on the pelvis) | uniform")
    ap.add_argument("--resolution", default="640x480", help="WIDTHxHEIGHT of both cameras (640x480, 1280x720)")
    ap.add_argument("--aniposelib", help="python of a venv with aniposelib (oracle comparison)")
    ap.add_argument("--json", help="also write all numbers to this file")
    ap.add_argument("--thresh-win", default=None, help="detector adaptive-threshold windows MIN,MAX,STEP")
    ap.add_argument("--ik", action="append", default=[], help="IK parameter override NAME=VALUE (repeatable)")
    a = ap.parse_args(argv)
    cv2.setNumThreads(1)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    warm_up()
    d = IKParams()
    def conv(k: str, v: str):
        t = type(getattr(d, k))
        return v.lower() in ("1", "true", "yes") if t is bool else t(v)
    params = IKParams(**{k: conv(k, v) for k, v in (o.split("=", 1) for o in a.ik)})
    det = ArucoJointDetector(thresh_win=tuple(int(x) for x in a.thresh_win.split(","))) if a.thresh_win else None
    report: dict = {"ik": params.__dict__, "thresh_win": a.thresh_win}
    try:
        resolution = tuple(int(v) for v in a.resolution.lower().split("x"))
        assert len(resolution) == 2 and min(resolution) > 0
    except (ValueError, AssertionError):
        ap.error(f"--resolution must be WIDTHxHEIGHT, e.g. 1280x720, got {a.resolution!r}")
    times = {k: [] for k in ("decode", "detect", "triangulate", "ik", "total", "cv2")}
    with tempfile.TemporaryDirectory() as tmp:
        for cond, dropout in (("clean", 0.0), ("dropout20", 0.2)):
            summaries = []
            for s in range(a.sessions):
                cams, frames, truth = make_session(Path(tmp) / f"{cond}{s}.mcap", a.seed + s, a.seconds, dropout,
                                                   a.marker_layout, resolution)
                t, res = run_session(cams, frames, truth, params, det)
                if cond == "clean":
                    for k in times:
                        times[k] += t[k]
                    if s == 0:
                        report["oracles"] = oracle_diffs(cams, res["xn"], a.aniposelib)
                summaries.append(summarise(res))
            report[cond] = summaries
            for k in ("mpjpe_mm", "valid", "raw_dlt_tri_mm", "ik_tri_mm", "bone_std_max_mm", "hinge_in_range"):
                print(f"[{cond}] {k}: " + "  ".join(f"{sm[k]:.4g}" for sm in summaries))
            print(f"[{cond}] per-joint valid (session 0): {summaries[0]['per_joint_valid']}")
            print(f"[{cond}] per-joint MPJPE mm (session 0): {summaries[0]['per_joint_mm']}")
            print(f"[{cond}] bone-length std mm after the lengths froze (frame {params.length_max_frames}, "
                  f"session 0): {summaries[0]['bone_std_mm']}")
    for cond, dropout in (("skeleton_clean", 0.0), ("skeleton_dropout20", 0.2)):
        report[cond] = [skeleton_level(a.seed + 100 + s, a.seconds, 0.4, dropout, params) for s in range(a.sessions)]
        print(f"[{cond}] (σ = 0.4 px, no occlusion) " + "; ".join(
            f"mpjpe {sm['mpjpe_mm']:.2f} mm, raw/ik tri {sm['raw_dlt_tri_mm']:.2f}/{sm['ik_tri_mm']:.2f} mm, valid "
            f"{sm['valid']:.4f}, bone std {sm['bone_std_max_mm']:.2f} mm, hinge ok {sm['hinge_in_range']:.3f}"
            for sm in report[cond]))
    med = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
    report["ms"] = med
    print("[timing] median ms per pair: " + ", ".join(f"{k} {v:.3f}" for k, v in med.items()))
    print(f"[oracles] {report['oracles']}")
    ratio = (med["triangulate"] + med["ik"]) / med["cv2"]
    mp = float(np.mean([s["mpjpe_mm"] for s in report["clean"]]))
    mpd = float(np.mean([s["mpjpe_mm"] for s in report["dropout20"]]))
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1, default=float))
    print(f"mpjpe_mm: {mp:.2f} mpjpe_dropout_mm: {mpd:.2f} ms_per_pair: {med['total']:.2f} "
          f"tri_ik_vs_cv2_ratio: {ratio:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluate calibration: a synthetic ChArUco session against the virtual rig's truth, and the two
real data sets against their reference solutions.

    /work/venv/bin/python tools/eval_calibration.py [--quick] [--variants] [--cv]

1. Synthetic: two 640×480 cameras (f = 600 px, mild distortion) 3 m apart converging at 60°;
   the board (5 × 7 squares of 16 cm) is rendered in poses all cameras see plus poses close
   to each camera (the views intrinsics need), detected, calibrated. Reported: reprojection
   RMS, focal error, baseline error, for refine = extrinsics (intrinsics from calibrateCamera,
   fixed) and refine = all (final bundle adjustment of intrinsics too: the headline, since
   with this many views it is the statistically best estimate). As a floor, the same poses are calibrated from the *true*
   corner projections plus i.i.d. Gaussian noise of the detector's measured RMS: what any
   estimator gets from this much data.
2. caliscope 4-camera ChArUco clip (48 synchronised frames per camera, 4 × 5 squares of 5.4 cm:
   at most 12 corners, and our detector finds as many as caliscope's, xy.csv). Intrinsics: ours
   from the clip through the library defaults of ``streamer calibrate`` (``calibrate_rig``:
   per-camera calibrateCamera, pairwise stereo, then one bundle adjustment of all 4 cameras'
   intrinsics and poses, refine = all) vs the reference. Extrinsics: relative poses of all 6
   pairs (w2c convention, x_c = R x_w + t) from (a) the reference intrinsics held fixed — the
   like-for-like comparison of the extrinsic solve — and (b) our own intrinsics.

   What these frames can and cannot give (numbers of this tool; ``--variants``, ``--cv``):

   - Focal length: per-camera calibrateCamera alone is 4.94 % off on camera 2; the joint
     bundle adjustment takes the worst camera to 2.15 % (k2; k3, the CLI default: 2.16 %).
     Eight model/aspect/loss variants (``--variants``) give 1.88 … 2.63 %: the 2 % bar lies
     inside the spread of reasonable estimators, i.e. at the resolution of these data. The
     formal 1σ of the joint solve is 0.4 … 1.3 % per camera, and the reference is itself an
     estimate (caliscope: plain ``cv2.calibrateCamera``, k1 k2 p1 p2 k3, 24 … 34 views of the
     same small board from intrinsic videos that are not in the data set).
   - The reference intrinsics fit these frames no better than ours: per-view PnP RMS with
     the reference intrinsics 0.375 / 0.188 / 0.333 / 0.213 px vs ours 0.302 / 0.184 / 0.326 /
     0.204 px (camera 2's 4.9 % focal difference costs 0.007 px); held out (``--cv``, 4 folds of
     3-frame blocks, each frame's board pose fitted to all its views with the rig fixed), our
     rig predicts new multi-view frames as well as the reference intrinsics with re-solved
     extrinsics (RMS 0.495 vs 0.487 px, median |e| 0.219 vs 0.241 px) and better than the
     reference file as shipped (0.582 px): the data do not prefer the reference intrinsics.
   - Poses with our own intrinsics are 9 … 13 cm / 4 … 5° off, and the principal point is
     the cause: the board's corners cover only 3 … 8 % of each image, so (cx, cy) trade
     against camera rotation (formal 1σ 5 … 12 px; ours differ from the reference by up to
     48 px, so the formal σ also misses systematic errors — the four videos' frame times
     differ by up to 46 ms while the board moves ≈ 0.1 m/s). With only the principal point set to the reference's (our focal, distortion and
     poses re-solved: the ``diagnosis`` line) the poses come within 2.2 cm / 1.2°, with the
     reference intrinsics within 0.7 cm / 0.5°. No estimator can recover 1 cm / 1° with its
     own intrinsics from these frames; views filling the image (or caliscope's separate
     intrinsic videos) are needed for that.
3. XIMEA stereo chessboard (25 pairs, 6 × 9 inner corners, 24 mm): baseline vs extrinsics.yml.

The last line is machine-readable:
``synthetic_rms_px: A caliscope_max_focal_err_pct: B caliscope_max_t_err_cm: C caliscope_max_r_err_deg: D
ximea_baseline_err_mm: E caliscope_own_max_t_err_cm: F caliscope_own_max_r_err_deg: G``
(B from our own intrinsics; C, D from 2(a), the reference intrinsics; F, G from 2(b), ours.)
"""
from __future__ import annotations

import argparse
import csv
import glob
import sys
import time
import tomllib
from pathlib import Path

import cv2
import numpy as np

from streamer.calib import BoardDetector, BoardSpec, Intrinsics, calibrate_rig, load_board
from streamer.calib.detect import Detection
from streamer.calib.rig import board_pose
from streamer.calib.solve import usable
from streamer.geometry.camera import Camera
from streamer.synth.charuco import DEFAULT_BOARD, camera_board_poses, random_board_poses, render_charuco_views
from streamer.synth.rig import look_at as rig_look_at

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def look_at(name, centre, target, f=600.0, size=(640, 480), dist=(-0.12, 0.05, 0.001, -0.0005, 0.0)):
    centre = np.asarray(centre, float)
    R = rig_look_at(centre, target)
    K = np.array([[f, 0, (size[0] - 1) / 2 + 3], [0, f * 1.002, (size[1] - 1) / 2 - 2], [0, 0, 1]])
    return Camera(name, size, K, np.array(dist), R, -R @ centre)


def relative(Ra, ta, Rb, tb):
    R = Rb @ Ra.T
    return R, tb - R @ ta


def pose_errors(cams_a, cams_b):
    """Max translation (m) and rotation (deg) difference of all pairwise relative poses."""
    et, er = [], []
    for i in range(len(cams_a)):
        for j in range(i + 1, len(cams_a)):
            R0, T0 = relative(cams_a[i].R, cams_a[i].t, cams_a[j].R, cams_a[j].t)
            R1, T1 = relative(cams_b[i].R, cams_b[i].t, cams_b[j].R, cams_b[j].t)
            et.append(np.linalg.norm(T1 - T0))
            er.append(np.degrees(np.linalg.norm(cv2.Rodrigues(R1 @ R0.T)[0])))
    return et, er


def synthetic(n_shared: int, n_each: int, seed: int = 0) -> float:
    tgt = [0, 0, 1.0]
    cams = [look_at("a", [-1.5, -2.6, 1.5], tgt), look_at("b", [1.5, -2.6, 1.5], tgt)]
    rng = np.random.default_rng(seed)
    poses = random_board_poses(cams, n_shared, rng)
    for c in cams:
        poses += camera_board_poses(c, n_each, rng)
    t0 = time.monotonic()
    views = render_charuco_views(cams, DEFAULT_BOARD, poses, rng, noise=2.0, blur=0.5)
    det = BoardDetector(DEFAULT_BOARD)
    dets = [[det.detect(v[c]) for v in views] for c in range(2)]
    t_render = time.monotonic() - t0
    errs = [cams[c].project(DEFAULT_BOARD.corners_m()[d.ids] @ R.T + t) - d.uv
            for c in range(2) for (R, t), d in zip(poses, dets[c]) if len(d)]
    e = np.vstack(errs)
    det_rms = float(np.sqrt(np.mean(e ** 2)))               # per coordinate
    _, T_true = relative(cams[0].R, cams[0].t, cams[1].R, cams[1].t)

    def baseline_err(res):
        _, T = relative(res.cameras[0].R, res.cameras[0].t, res.cameras[1].R, res.cameras[1].t)
        return 1000 * (np.linalg.norm(T) - np.linalg.norm(T_true)), 1000 * np.linalg.norm(T - T_true)

    print(f"synthetic: {len(poses)} poses, board seen in {[sum(len(d) > 0 for d in dc) for dc in dets]} views "
          f"(render+detect {t_render:.1f} s); corner error vs truth {det_rms:.3f} px per coordinate, "
          f"mean {np.round(e.mean(0), 4).tolist()}")
    for refine in ("extrinsics", "all"):
        res = calibrate_rig(dets, DEFAULT_BOARD, [c.size for c in cams], ["a", "b"], refine=refine)
        le, ve = baseline_err(res)
        print(f"  refine={refine}: " + "; ".join(
            f"{c.name} rms {c.rms_px:.3f} px, f err {100 * (c.K[0, 0] / t.K[0, 0] - 1):+.3f} %, "
            f"c err {np.round(c.K[:2, 2] - t.K[:2, 2], 2).tolist()} px" for c, t in zip(res.cameras, cams))
            + f"; baseline length error {le:+.2f} mm, vector error {ve:.2f} mm")
    rms = float(max(res.rms_px))
    base_err = abs(le)
    # floor: true projections + i.i.d. noise of the measured size, same views, same solver
    floor = []
    for s in range(2):
        r2 = np.random.default_rng(100 + s)
        nd = [[Detection(d.ids, cams[c].project(DEFAULT_BOARD.corners_m()[d.ids] @ R.T + t)
                         + r2.normal(0, det_rms, (len(d), 2))) if len(d) else d
               for (R, t), d in zip(poses, dets[c])] for c in range(2)]
        floor.append(baseline_err(calibrate_rig(nd, DEFAULT_BOARD, [c.size for c in cams], refine="all")))
    print(f"  floor (true corners + {det_rms:.3f} px i.i.d. noise, refine=all, 2 draws): baseline "
          f"(length, vector) errors {np.round(floor, 2).tolist()} mm")
    print(f"synthetic_baseline_err_mm: {base_err:.2f}")
    return rms


def pnp_rms(dets: list[Detection], spec: BoardSpec, K: np.ndarray, dist: np.ndarray) -> float:
    """RMS (px per corner) of every usable view after its own board pose fit (solvePnP) under
    fixed intrinsics: how well these intrinsics explain one camera's views."""
    e = []
    for d in dets:
        if usable(d, spec, 6):
            R, t = board_pose(d, spec, K, dist)
            p = cv2.projectPoints(spec.corners_m()[d.ids], cv2.Rodrigues(R)[0], t, K, dist)[0].reshape(-1, 2)
            e.append(np.sum((p - d.uv) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(e))))


def held_out_rms(cams: list[Camera], dets: list[list[Detection]], spec: BoardSpec, frames: list[int]) -> np.ndarray:
    """Residuals (px, per coordinate) of held-out frames seen by ≥ 2 cameras: one board pose per
    frame fitted to all its views with the cameras fixed — how well a rig predicts new views."""
    from scipy.optimize import least_squares
    out = []
    for f in frames:
        seen = [c for c in range(len(cams)) if usable(dets[c][f], spec, 6)]
        if len(seen) < 2:
            continue
        Rb, tb = board_pose(dets[seen[0]][f], spec, cams[seen[0]].K, cams[seen[0]].dist)
        R0, t0 = cams[seen[0]].R.T @ Rb, cams[seen[0]].R.T @ (tb - cams[seen[0]].t)     # board → world

        def res(x, seen=seen, f=f):
            R = cv2.Rodrigues(x[:3])[0]
            return np.concatenate([(cams[c].project(spec.corners_m()[dets[c][f].ids] @ R.T + x[3:])
                                    - dets[c][f].uv).ravel() for c in seen])
        out.append(least_squares(res, np.concatenate([cv2.Rodrigues(R0)[0].ravel(), t0]), method="lm").fun)
    return np.concatenate(out)


def caliscope(variants: bool = False, cv: bool = False) -> tuple[float, float, float, float, float]:
    d = DATA / "charuco-4cam-caliscope"
    spec = load_board(d / "charuco.toml")
    det = BoardDetector(spec)
    ref = tomllib.loads((d / "camera_array.toml").read_text())["cameras"]
    with open(d / "calibration/extrinsic/timestamps.csv") as fh:
        rows = list(csv.DictReader(fh))
    per_cam = {c: sorted(int(r["sync_index"]) for r in rows if int(r["cam_id"]) == c) for c in range(4)}
    assert all(per_cam[c] == per_cam[0] for c in range(4)), "videos are not frame-aligned"
    dets = []
    for c in range(4):
        cap = cv2.VideoCapture(str(d / f"calibration/extrinsic/cam_{c}.mp4"))
        frames = []
        while True:
            ok, f = cap.read()
            if not ok:
                break
            frames.append(det.detect(f))
        dets.append(frames)
    print(f"caliscope: {len(dets[0])} frames per camera aligned by sync_index; corners found "
          f"{[sum(len(x) for x in dc) for dc in dets]}, mirrored views {[sum(x.mirrored for x in dc) for dc in dets]}")
    refcams = [Camera(str(c), (1280, 720), ref[str(c)]["matrix"], ref[str(c)]["distortions"],
                      np.array(ref[str(c)]["rotation"]), ref[str(c)]["translation"]) for c in range(4)]
    sizes = [(1280, 720)] * 4
    for c in range(4):
        uv = np.vstack([x.uv for x in dets[c] if len(x)]).astype(np.float32)
        print(f"  cam {c}: the board's corners cover {100 * cv2.contourArea(cv2.convexHull(uv)) / (1280 * 720):.1f} % "
              f"of the image (convex hull of all {len(uv)} corners)")
    single = calibrate_rig(dets, spec, sizes, model="k2", refine="extrinsics")
    pnp_pairs = [f"{pnp_rms(dets[c], spec, a.K, a.dist):.3f}/{pnp_rms(dets[c], spec, b.K, b.dist):.3f}"
                 for c, (a, b) in enumerate(zip(single.cameras, refcams))]
    print("  per-camera calibrateCamera only (refine=extrinsics): f err "
          f"{[np.round(100 * (np.diag(a.K)[:2] / np.diag(b.K)[:2] - 1), 2).tolist() for a, b in zip(single.cameras, refcams)]} %"
          "; per-view PnP RMS (own per-camera intrinsics / reference intrinsics) "
          f"{pnp_pairs} px")
    own = calibrate_rig(dets, spec, sizes, model="k2")        # the defaults of `streamer calibrate` but k2
    f_err = []
    for c, (a, b) in enumerate(zip(own.cameras, refcams)):
        fe = 100 * (np.diag(a.K)[:2] / np.diag(b.K)[:2] - 1)
        f_err.append(float(np.abs(fe).max()))
        sd = np.array(own.info["intrinsic_std"][c])
        print(f"  cam {c}: own intrinsics (joint) rms {own.rms_px[c]:.3f} px, "
              f"f err {np.round(fe, 2).tolist()} % (±1σ {np.round(100 * sd[:2] / np.diag(b.K)[:2], 2).tolist()} %), "
              f"c err {np.round(a.K[:2, 2] - b.K[:2, 2], 1).tolist()} px (±1σ {np.round(sd[2:], 1).tolist()} px) "
              f"(reference rms {ref[str(c)]['error']})")
    et_own, er_own = pose_errors(refcams, own.cameras)
    bl = [1000 * (np.linalg.norm(own.cameras[i].center - own.cameras[j].center)
                  - np.linalg.norm(refcams[i].center - refcams[j].center)) for i in range(4) for j in range(i + 1, 4)]
    print(f"  own intrinsics → pairwise pose errors: t {np.round(np.array(et_own) * 100, 2).tolist()} cm, "
          f"R {np.round(er_own, 2).tolist()} deg; camera-distance errors {np.round(bl, 0).tolist()} mm; "
          f"{len(own.info['bundle_dropped_views'])} views dropped")
    k3 = calibrate_rig(dets, spec, sizes)                      # exactly `streamer calibrate`'s defaults
    et3, er3 = pose_errors(refcams, k3.cameras)
    print(f"  model k3 (the CLI default): f err "
          f"{[np.round(100 * (np.diag(a.K)[:2] / np.diag(b.K)[:2] - 1), 2).tolist() for a, b in zip(k3.cameras, refcams)]} %, "
          f"pose errors t {np.round(np.array(et3) * 100, 1).tolist()} cm, R {np.round(er3, 2).tolist()} deg")
    # diagnosis: our intrinsics with only the principal point replaced by the reference's
    pp = []
    for i, b in zip(single.intrinsics, refcams):
        K = i.K.copy()
        K[:2, 2] = b.K[:2, 2]
        pp.append(Intrinsics(K, i.dist, i.rms, i.views, i.rvecs, i.tvecs, i.view_rms, i.rejected, i.std))
    diag = calibrate_rig(dets, spec, sizes, model="k2", intrinsics=pp, fix_principal_point=True)
    et, er = pose_errors(refcams, diag.cameras)
    print(f"  diagnosis — own focal + distortion + poses, principal point := reference: f err "
          f"{[np.round(100 * (np.diag(a.K)[:2] / np.diag(b.K)[:2] - 1), 2).tolist() for a, b in zip(diag.cameras, refcams)]} %, "
          f"pose errors t {np.round(np.array(et) * 100, 1).tolist()} cm, R {np.round(er, 2).tolist()} deg")
    if variants:
        for model in ("k2", "k3"):
            for aspect in ("free", "square"):
                for loss in ("linear", "soft_l1"):
                    v = calibrate_rig(dets, spec, sizes, model=model, aspect=aspect, loss=loss)
                    fe = [100 * (np.diag(a.K)[:2] / np.diag(b.K)[:2] - 1) for a, b in zip(v.cameras, refcams)]
                    et, er = pose_errors(refcams, v.cameras)
                    print(f"  variant model={model} aspect={aspect} loss={loss}: worst focal error "
                          f"{np.abs(fe).max():.2f} % (per camera {np.round(np.abs(fe).max(axis=1), 2).tolist()}), "
                          f"rms {np.round(v.rms_px, 3).tolist()} px, pose errors ≤ {100 * max(et):.1f} cm / {max(er):.2f}°")
    intr = [Intrinsics(c.K, c.dist, 0.0, [], [], [], np.zeros(0)) for c in refcams]
    if cv:
        # 4-fold cross-validation over blocks of 3 consecutive frames (neighbours are alike)
        folds = [[f for f in range(len(dets[0])) if (f // 3) % 4 == k] for k in range(4)]
        err: dict[str, list[np.ndarray]] = {"reference file": [], "reference intrinsics + our extrinsics": [],
                                            "ours (k2)": [], "ours (k3)": []}
        for test in folds:
            train = [[Detection(x.ids[:0], x.uv[:0]) if f in test else x for f, x in enumerate(dc)] for dc in dets]
            err["reference file"].append(held_out_rms(refcams, dets, spec, test))
            rigs = {"reference intrinsics + our extrinsics": calibrate_rig(train, spec, sizes, intrinsics=intr,
                                                                          refine="extrinsics"),
                    "ours (k2)": calibrate_rig(train, spec, sizes, model="k2"), "ours (k3)": calibrate_rig(train, spec, sizes)}
            for k, r in rigs.items():
                err[k].append(held_out_rms(r.cameras, dets, spec, test))
        for k, e in err.items():
            e = np.concatenate(e)
            print(f"  held-out (4 folds) multi-view residuals, {k}: RMS {np.sqrt(np.mean(e ** 2)):.3f} px, "
                  f"median |e| {np.median(np.abs(e)):.3f} px, 90th percentile {np.percentile(np.abs(e), 90):.3f} px "
                  f"({len(e) // 2} corners)")
    fixed = calibrate_rig(dets, spec, sizes, intrinsics=intr, refine="extrinsics")
    et, er = pose_errors(refcams, fixed.cameras)
    print(f"  reference intrinsics → pairwise pose errors (pairs 01 02 03 12 13 23): "
          f"t {np.round(np.array(et) * 100, 2).tolist()} cm, R {np.round(er, 2).tolist()} deg; "
          f"bundle rms {np.round(fixed.rms_px, 3).tolist()} px, tree {fixed.info['tree']}")
    return max(f_err), 100 * max(et), max(er), 100 * max(et_own), max(er_own)


def ximea() -> float:
    d = DATA / "stereo-chessboard-ximea-barryliang"
    spec = BoardSpec(kind="chessboard", columns=6, rows=9, square_m=0.024)
    det = BoardDetector(spec)
    dets = [[det.detect(cv2.imread(f, cv2.IMREAD_GRAYSCALE)) for f in sorted(glob.glob(str(d / f"{s}*.jpg")))]
            for s in ("left", "right")]
    res = calibrate_rig(dets, spec, [(640, 512)] * 2, ["left", "right"])
    fs = cv2.FileStorage(str(d / "extrinsics.yml"), cv2.FILE_STORAGE_READ)
    T_ref = fs.getNode("T").mat().ravel()
    fs.release()
    T = res.cameras[1].t * 1000
    err = float(abs(np.linalg.norm(T) - np.linalg.norm(T_ref)))
    print(f"ximea: boards in {[sum(len(x) > 0 for x in dc) for dc in dets]} of 25 pairs, rms "
          f"{np.round(res.rms_px, 3).tolist()} px, stereo {res.info['pairs']}; T {np.round(T, 2).tolist()} mm vs "
          f"reference {np.round(T_ref, 2).tolist()} mm: baseline {np.linalg.norm(T):.2f} vs {np.linalg.norm(T_ref):.2f} mm")
    return err


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer synthetic views")
    ap.add_argument("--variants", action="store_true",
                    help="also the caliscope clip under 8 model/aspect/loss variants (≈ 3 min)")
    ap.add_argument("--cv", action="store_true",
                    help="also 4-fold held-out prediction error of our rig vs the reference on the caliscope clip (≈ 3 min)")
    a = ap.parse_args()
    rms = synthetic(20, 10) if a.quick else synthetic(60, 40)
    B = C = D = E = F = G = float("nan")
    if DATA.is_dir():
        B, C, D, F, G = caliscope(a.variants, a.cv)
        E = ximea()
    else:
        print(f"{DATA} is absent: real-data comparisons skipped")
    print(f"synthetic_rms_px: {rms:.3f} caliscope_max_focal_err_pct: {B:.2f} caliscope_max_t_err_cm: {C:.2f} "
          f"caliscope_max_r_err_deg: {D:.2f} ximea_baseline_err_mm: {E:.2f} caliscope_own_max_t_err_cm: {F:.2f} "
          f"caliscope_own_max_r_err_deg: {G:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Calibrate a rig of N cameras from board detections: intrinsics per camera, pairwise
stereo, chaining from camera 0, joint refinement, and the choice of world frame.

World frame options (``world``):

- ``"camera0"`` — camera 0's optical frame is the world (x right, y down, z forward). Not
  z-up: pose estimation expects z-up, so use one of the others for a capture rig.
- ``"camera0-level"`` — camera 0's centre is the origin and the world is camera 0's frame
  turned so z points up (−y of the camera), y forward (the camera's z), x right. Correct
  only if camera 0 is mounted level (no roll, no pitch).
- ``"board:F"`` — the board as seen in frame F (by any camera) lies on the floor, face up:
  origin at the board's top-left corner, x along its columns, y = −(its rows direction),
  z up (out of the board's face). Record one frame with the board flat on the floor.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from streamer.calib.board import BoardSpec
from streamer.calib.bundle import bundle_adjust, chain, distort_project, spanning_tree
from streamer.calib.detect import Detection
from streamer.calib.solve import (
    CalibrationError,
    Intrinsics,
    PairResult,
    calibrate_intrinsics,
    shared_views,
    stereo_pair,
    usable,
)
from streamer.geometry.camera import Camera

log = logging.getLogger(__name__)
#: a camera pair whose stereo RMS exceeds both this and POOR_PAIR_FACTOR × its cameras' own is refused
POOR_PAIR_PX, POOR_PAIR_FACTOR = 3.0, 10.0

#: board frame → z-up world frame for a board lying face-up on the floor (180° about x)
FLOOR = np.diag([1.0, -1.0, -1.0])
REFINE = ("all", "extrinsics", "none")
ASPECT = ("free", "square")


@dataclass
class RigResult:
    cameras: list[Camera]
    intrinsics: list[Intrinsics]
    pairs: list[PairResult]
    rms_px: np.ndarray          # per camera: reprojection RMS of the final model (px)
    info: dict[str, Any] = field(default_factory=dict)


def board_pose(det: Detection, spec: BoardSpec, K: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Board → camera (R, t) from one detection (``cv2.solvePnP``, iterative)."""
    obj = spec.corners_m()[det.ids]
    ok, rvec, tvec = cv2.solvePnP(obj, det.uv.reshape(-1, 1, 2), K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("solvePnP failed on a board view")
    return cv2.Rodrigues(rvec)[0], tvec.ravel()


def _world_transform(world: str, poses: list[tuple[np.ndarray, np.ndarray]], dets: list[list[Detection]],
                     spec: BoardSpec, Ks: list[np.ndarray], dists: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(Rw, tw): camera-0 frame point = Rw x_world + tw."""
    if world == "camera0":
        return np.eye(3), np.zeros(3)
    if world == "camera0-level":
        # x_w = x_c, y_w = z_c, z_w = −y_c  ⇒  x_c = Rᵀ x_w
        R = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
        return R.T, np.zeros(3)
    if world.startswith("board:"):
        try:
            f = int(world.split(":", 1)[1])
        except ValueError:
            raise CalibrationError(f"world {world!r}: frame index must be an integer") from None
        for c in range(len(dets)):
            if f < len(dets[c]) and usable(dets[c][f], spec, 6):
                Rb, tb = board_pose(dets[c][f], spec, Ks[c], dists[c])        # board → camera c
                Rc, tc = poses[c]                                              # cam0 → camera c
                R0b, t0b = Rc.T @ Rb, Rc.T @ (tb - tc)                         # board → camera 0
                return R0b @ FLOOR, t0b                                        # world → board = FLOOR
        raise CalibrationError(f"world {world!r}: no camera sees the board well in frame {f}",
                               "pick a frame where the board lies on the floor in full view")
    raise CalibrationError(f"world frame {world!r} is unknown", "use camera0, camera0-level or board:FRAME")


def initial_board_poses(dets: list[list[Detection]], spec: BoardSpec, Ks: list[np.ndarray], dists: list[np.ndarray],
                        poses: list[tuple[np.ndarray, np.ndarray]], min_cams: int = 1, reject_factor: float = 5.0,
                        reject_floor_px: float = 3.0
                        ) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], list[list[Detection]], list[tuple[int, int]]]:
    """Board poses (board → camera-0 frame) for the bundle adjustment, and the views that
    contradict the initial rig.

    For each frame seen by ≥ ``min_cams`` cameras, every camera's own ``solvePnP`` pose is
    tried and the one whose median view RMS over the frame's cameras is lowest is kept. Views
    whose RMS under it exceeds max(``reject_factor`` × median of all views, ``reject_floor_px``)
    are emptied (a mis-ordered corner set, a frame not really synchronised, a bad detection):
    a least-squares start that far off can drag the free intrinsics anywhere.

    Returns
    -------
    (board poses by frame, the detections with rejected views emptied, rejected (camera, frame)).
    """
    n = len(dets)
    corners = spec.corners_m()
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    view_rms: dict[tuple[int, int], float] = {}
    for f in range(len(dets[0])):
        seen = [c for c in range(n) if len(dets[c][f])]
        if len(seen) < min_cams:
            continue
        best = None
        for c in seen:
            Rb, tb = board_pose(dets[c][f], spec, Ks[c], dists[c])
            Rc, tc = poses[c]
            R0, t0 = Rc.T @ Rb, Rc.T @ (tb - tc)                  # board → camera 0
            errs = {}
            for k in seen:
                Rk, tk = poses[k]
                X = (corners[dets[k][f].ids] @ R0.T + t0) @ Rk.T + tk
                e = distort_project(X, Ks[k], dists[k]) - dets[k][f].uv if np.all(X[:, 2] > 0) else np.full((1, 2), 1e6)
                errs[k] = float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))
            score = float(np.median(list(errs.values())))
            if best is None or score < best[0]:
                best = (score, (R0, t0), errs)
        out[f] = best[1]
        view_rms.update({(k, f): e for k, e in best[2].items()})
    if not view_rms:
        return out, dets, []
    thr = max(reject_factor * float(np.median(list(view_rms.values()))), reject_floor_px)
    bad = sorted(k for k, e in view_rms.items() if e > thr)
    clean = [list(dc) for dc in dets]
    for c, f in bad:
        clean[c][f] = Detection(dets[c][f].ids[:0], dets[c][f].uv[:0])
    if bad:
        log.info("bundle adjustment: %d of %d views dropped (RMS > %.2f px under the initial rig)",
                 len(bad), len(view_rms), thr)
    return out, clean, bad


def calibrate_rig(dets: list[list[Detection]], spec: BoardSpec, sizes: list[tuple[int, int]],
                  names: list[str] | None = None, model: str = "k3", min_corners: int = 6,
                  min_views: int = 4, max_views: int = 80, world: str = "camera0", refine: str = "all",
                  intrinsics: list[Intrinsics] | None = None, aspect: str = "free",
                  fix_principal_point: bool = False, loss: str = "linear") -> RigResult:
    """Calibrate N cameras. ``dets[c][f]``: camera c's detection in frame f (frames aligned in
    time across cameras). ``intrinsics``: skip per-camera solves and start from these.

    ``aspect``: ``"free"`` fx and fy; ``"square"`` fy = fx (given ``intrinsics`` keep their
    fy/fx) — for weak data from a camera known to have square pixels. ``fix_principal_point``: (cx, cy) stay at the image centre (or the
    given intrinsics'). ``loss``: the bundle adjustment's loss (:func:`bundle_adjust`).

    ``refine``: ``"all"`` (default) — a final bundle adjustment of every camera's intrinsics and
    pose and every board pose over all views (the statistically best estimate: the views one
    camera shares with others constrain its focal length far better than its own
    ``calibrateCamera`` — caliscope clip: worst focal error 4.9 → 2.2 %); ``"extrinsics"`` — only
    poses, intrinsics fixed (skipped for 2 cameras: ``stereoCalibrate`` already is that
    optimum); ``"none"`` — the chained pairwise poses.
    """
    n = len(dets)
    names = names or [f"cam_{i}" for i in range(n)]
    if len({len(d) for d in dets}) != 1:
        raise CalibrationError("cameras have different numbers of frames", "align the frames in time first")
    if aspect not in ASPECT:
        raise CalibrationError(f"aspect = {aspect!r} is unknown", f"use one of {', '.join(ASPECT)}")
    intr = intrinsics or [calibrate_intrinsics(dets[c], spec, sizes[c], model, min_corners, min_views, max_views,
                                               name=names[c], fix_aspect=aspect == "square",
                                               fix_principal_point=fix_principal_point) for c in range(n)]
    fixed_aspect = [aspect == "square"] * n
    Ks, dists = [i.K for i in intr], [i.dist for i in intr]
    pairs: dict[tuple[int, int], PairResult] = {}
    for a in range(n):
        for b in range(a + 1, n):
            if len(shared_views(dets[a], dets[b], spec, min_corners)) >= 3:
                pairs[a, b] = stereo_pair(dets[a], dets[b], intr[a], intr[b], sizes[a], spec, a, b, min_corners,
                                          max_views=max_views)
    poor = {}
    for (a, b), pr in list(pairs.items()):
        worst = max(intr[a].rms, intr[b].rms)
        if pr.rms > max(POOR_PAIR_PX, POOR_PAIR_FACTOR * worst):       # not a rig edge: its pose is wrong
            poor[a, b] = (f"the stereo fit of {names[a]} and {names[b]} is poor: rms {pr.rms:.2f} px over "
                          f"{len(pr.views)} views, each camera alone {worst:.2f} px at most")
            log.warning("%s; the pair is left out of the rig", poor[a, b])
            del pairs[a, b]
    edges = spanning_tree(n, pairs)
    poses = chain(n, edges)
    missing = [names[c] for c in range(n) if poses[c] is None]
    if missing and poor:
        raise CalibrationError(f"{'; '.join(poor.values())}, and without it {', '.join(missing)} is not "
                               "connected to the rig",
                               "check that the cameras' images were taken at the same instants (pairs in the same "
                               "order; unsynchronised webcams: hold the board still in each view) and the board's "
                               "size; or try another --model")
    if missing:
        raise CalibrationError(f"camera(s) {', '.join(missing)} never saw the board together with the others "
                               "(≥ 3 shared views needed)", "record views that overlap between cameras")
    rms = np.array([i.rms for i in intr])
    info: dict[str, Any] = {"pairs": {f"{p.a}-{p.b}": {"rms_px": p.rms, "views": len(p.views)} for p in pairs.values()},
                            "tree": [f"{e.a}-{e.b}" for e in edges],
                            "intrinsic_std": [i.std.tolist() for i in intr]}
    if refine not in REFINE:
        raise CalibrationError(f"refine = {refine!r} is unknown", f"use one of {', '.join(REFINE)}")
    if refine == "all" or (refine == "extrinsics" and n > 2):
        free = refine == "all"
        clean = [[d if usable(d, spec, min_corners) else Detection(d.ids[:0], d.uv[:0]) for d in dc] for dc in dets]
        board_poses, clean, dropped = initial_board_poses(clean, spec, Ks, dists, poses, 1 if free else 2)
        info["bundle_dropped_views"] = dropped
        poses, Ks, dists, ba_rms, info["bundle"] = bundle_adjust(
            Ks, dists, poses, clean, spec.corners_m(), board_poses, free_intrinsics=free, fix_aspect=fixed_aspect,
            fix_principal_point=fix_principal_point, loss=loss)
        if not info["bundle"]["skipped"]:
            rms = ba_rms
        info["bundle_rms_px"] = ba_rms.tolist()
        if "intrinsic_std" in info["bundle"]:
            info["intrinsic_std"] = [s.tolist() for s in info["bundle"].pop("intrinsic_std")]
    Rw, tw = _world_transform(world, poses, dets, spec, Ks, dists)
    cams = []
    for c in range(n):
        Rc, tc = poses[c]
        # x_c = Rc x_0 + tc, x_0 = Rw x_w + tw
        cams.append(Camera(name=names[c], size=sizes[c], K=Ks[c], dist=dists[c], R=Rc @ Rw, t=Rc @ tw + tc,
                           rms_px=float(rms[c])))
    info["world"] = world
    return RigResult(cams, intr, list(pairs.values()), rms, info)

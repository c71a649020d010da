"""Per-camera intrinsics (``cv2.calibrateCameraExtended``) and pairwise extrinsics
(``cv2.stereoCalibrateExtended`` with fixed intrinsics), with rejection of bad views.

Views are rejected iteratively: after each solve, views whose RMS exceeds
``max(reject_factor × median, reject_floor_px)`` are dropped and the solve is repeated.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from streamer.calib.board import BoardSpec
from streamer.calib.detect import Detection
from streamer.errors import CaptureError

log = logging.getLogger(__name__)

_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)

#: distortion models → calibrateCamera flags
MODELS = {
    "k2": cv2.CALIB_FIX_K3,                                     # k1 k2 p1 p2 (k3 = 0)
    "k3": 0,                                                    # k1 k2 p1 p2 k3
    "rational": cv2.CALIB_RATIONAL_MODEL,                       # + k4 k5 k6
}


class CalibrationError(CaptureError):
    """The calibration input cannot give a calibration (too few views/corners, degenerate)."""


@dataclass
class Intrinsics:
    """Result of one camera's calibration.

    ``views`` are the frame indices used (after rejection); ``rvecs``/``tvecs`` the board
    pose (board → camera) in each of them; ``view_rms`` their RMS (px); ``rejected`` the
    frame indices dropped as outliers; ``std`` the estimated standard deviations of
    (fx, fy, cx, cy) in px (from ``calibrateCameraExtended``; NaN when not computed).
    """

    K: np.ndarray
    dist: np.ndarray
    rms: float
    views: list[int]
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]
    view_rms: np.ndarray
    rejected: list[int] = field(default_factory=list)
    std: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))


def usable(det: Detection, spec: BoardSpec, min_corners: int) -> bool:
    """Enough corners, and not all on one line (a line gives no homography)."""
    if len(det) < min_corners:
        return False
    obj = spec.corners_m()[det.ids][:, :2]
    s = np.linalg.svd(obj - obj.mean(0), compute_uv=False)
    return bool(s[-1] > 0.25 * spec.square_m)


def _subsample(idx: list[int], n: int) -> list[int]:
    if len(idx) <= n:
        return idx
    pick = np.unique(np.linspace(0, len(idx) - 1, n).round().astype(int))
    return [idx[i] for i in pick]


def calibrate_intrinsics(dets: list[Detection], spec: BoardSpec, size: tuple[int, int], model: str = "k3",
                         min_corners: int = 6, min_views: int = 4, max_views: int = 80,
                         reject_factor: float = 3.0, reject_floor_px: float = 1.0, name: str = "camera",
                         K_guess: np.ndarray | None = None, fix_aspect: bool = False,
                         fix_principal_point: bool = False) -> Intrinsics:
    """Calibrate one camera from its detections (one per frame; empty = not seen).

    Parameters
    ----------
    dets : per frame, the board corners found.
    size : (width, height) px.
    model : distortion model, one of :data:`MODELS`.
    max_views : at most this many views (evenly spaced) enter the solve (cost grows ~ n³).
    fix_aspect : square pixels, fy = fx (``CALIB_FIX_ASPECT_RATIO``; with ``K_guess``: its fy/fx).
    fix_principal_point : (cx, cy) stays at the image centre (or ``K_guess``'s).

    Raises
    ------
    CalibrationError if fewer than ``min_views`` views have ≥ ``min_corners`` corners.
    """
    if model not in MODELS:
        raise CalibrationError(f"distortion model {model!r} is unknown", f"use one of {', '.join(MODELS)}")
    good = [i for i, d in enumerate(dets) if usable(d, spec, min_corners)]
    if len(good) < min_views:
        raise CalibrationError(
            f"camera {name!r}: only {len(good)} of {len(dets)} views show the board with ≥ {min_corners} "
            f"non-collinear corners; {min_views} are needed",
            "record more views of the whole board at varied tilts (or check --board/--columns/--rows)")
    views = _subsample(good, max_views)
    corners = spec.corners_m()
    flags = MODELS[model]
    if K_guess is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    if fix_aspect:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if fix_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    rejected: list[int] = []
    for _ in range(4):
        obj = [corners[dets[i].ids].astype(np.float32) for i in views]
        img = [dets[i].uv.astype(np.float32).reshape(-1, 1, 2) for i in views]
        # without a guess OpenCV reads only fy/fx (FIX_ASPECT_RATIO) from the input matrix
        K0 = K_guess.copy() if K_guess is not None else (np.eye(3) if fix_aspect else None)
        rms, K, dist, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(
            obj, img, tuple(size), K0, None, flags=flags, criteria=_CRIT)
        per_view = per_view.ravel()
        thr = max(reject_factor * float(np.median(per_view)), reject_floor_px)
        bad = per_view > thr
        if not bad.any() or len(views) - bad.sum() < min_views:
            break
        rejected += [v for v, b in zip(views, bad) if b]
        views = [v for v, b in zip(views, bad) if not b]
    log.info("camera %s: rms %.3f px from %d views (%d rejected)", name, rms, len(views), len(rejected))
    return Intrinsics(K, dist.ravel(), float(rms), views, list(rvecs), list(tvecs), per_view, rejected,
                      std_in.ravel()[:4].copy())


def common(a: Detection, b: Detection) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corner ids seen in both detections and their pixels in each: (ids, uv_a, uv_b)."""
    ids, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    return ids, a.uv[ia], b.uv[ib]


@dataclass
class PairResult:
    """Pose of camera b relative to camera a: x_b = R x_a + T (metres)."""

    a: int
    b: int
    R: np.ndarray
    T: np.ndarray
    rms: float
    views: list[int]


def shared_views(da: list[Detection], db: list[Detection], spec: BoardSpec, min_corners: int) -> list[int]:
    """Frame indices where cameras a and b (detections ``da``, ``db``, one per frame) both saw
    enough common corners for a pose (:func:`usable`)."""
    out = []
    for f, (a, b) in enumerate(zip(da, db)):
        if len(a) and len(b):
            ids, _, _ = common(a, b)
            if usable(Detection(ids, np.zeros((len(ids), 2))), spec, min_corners):
                out.append(f)
    return out


def dist_flags(*dists: np.ndarray) -> int:
    """The OpenCV flags under which fixed distortion vectors of these lengths are applied in full
    (without them ``stereoCalibrate`` projects with k1 k2 p1 p2 k3 only: a rational model's k4–k6
    ignored gave a 13 px stereo fit of 0.2 px cameras)."""
    n = max(np.asarray(d).size for d in dists)
    return ((cv2.CALIB_RATIONAL_MODEL if n > 5 else 0) | (cv2.CALIB_THIN_PRISM_MODEL if n > 8 else 0)
            | (cv2.CALIB_TILTED_MODEL if n > 12 else 0))


def stereo_pair(da: list[Detection], db: list[Detection], ia: Intrinsics, ib: Intrinsics, size_a: tuple[int, int],
                spec: BoardSpec, a: int = 0, b: int = 1, min_corners: int = 6, min_views: int = 3,
                max_views: int = 80, reject_factor: float = 3.0, reject_floor_px: float = 1.0) -> PairResult:
    """Relative pose of camera b w.r.t. camera a from views where both saw the board
    (``cv2.stereoCalibrate`` with ``CALIB_FIX_INTRINSIC``)."""
    views = _subsample(shared_views(da, db, spec, min_corners), max_views)
    if len(views) < min_views:
        raise CalibrationError(f"cameras {a} and {b} saw the board together in {len(views)} views; "
                               f"{min_views} are needed", "record views the two cameras see at once")
    corners = spec.corners_m()
    for _ in range(4):
        obj, pa, pb = [], [], []
        for f in views:
            ids, ua, ub = common(da[f], db[f])
            obj.append(corners[ids].astype(np.float32))
            pa.append(ua.astype(np.float32).reshape(-1, 1, 2))
            pb.append(ub.astype(np.float32).reshape(-1, 1, 2))
        rms, _, _, _, _, R, T, _, _, _, _, per_view = cv2.stereoCalibrateExtended(
            obj, pa, pb, ia.K, ia.dist, ib.K, ib.dist, tuple(size_a), None, None,
            flags=cv2.CALIB_FIX_INTRINSIC | dist_flags(ia.dist, ib.dist), criteria=_CRIT)
        err = np.sqrt(np.mean(np.asarray(per_view).reshape(len(views), 2) ** 2, axis=1))
        thr = max(reject_factor * float(np.median(err)), reject_floor_px)
        bad = err > thr
        if not bad.any() or len(views) - bad.sum() < min_views:
            break
        views = [v for v, x in zip(views, bad) if not x]
    return PairResult(a, b, R, T.ravel(), float(rms), views)

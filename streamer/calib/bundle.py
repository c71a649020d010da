"""Multi-camera extrinsics: chain pairwise poses along a spanning tree, then refine all camera
poses and board poses jointly (and, with ``free_intrinsics``, every camera's K and distortion)
by least squares on the reprojection error with one outlier-rejection pass — a small bundle
adjustment (scipy ``least_squares``, sparse Jacobian).

Poses here are world → camera (x_c = R x_w + t) with camera 0 as the world until the caller
re-expresses them (:mod:`streamer.calib.rig`).
"""
from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from streamer.calib.detect import Detection
from streamer.calib.solve import PairResult
from streamer.geometry.rotation import rodrigues as rodrigues_batch

log = logging.getLogger(__name__)


def spanning_tree(n_cams: int, pairs: dict[tuple[int, int], PairResult]) -> list[PairResult]:
    """Maximum-shared-views spanning tree from camera 0 (Prim). Returns edges in the order
    they attach a new camera (``edge.a`` already attached)."""
    attached = {0}
    edges: list[PairResult] = []
    while len(attached) < n_cams:
        best = None
        for (a, b), p in pairs.items():
            for u, v in ((a, b), (b, a)):
                if u in attached and v not in attached:
                    score = (len(p.views), -p.rms)
                    if best is None or score > best[0]:
                        best = (score, p, u, v)
        if best is None:
            return edges
        _, p, u, v = best
        if (p.a, p.b) != (u, v):  # invert: x_a = Rᵀ (x_b − T)
            p = PairResult(u, v, p.R.T, -p.R.T @ p.T, p.rms, p.views)
        edges.append(p)
        attached.add(v)
    return edges


def chain(n_cams: int, edges: list[PairResult]) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Camera poses w.r.t. camera 0 by composing tree edges: (R, t) per camera, None if unreached."""
    poses: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n_cams
    poses[0] = (np.eye(3), np.zeros(3))
    for e in edges:
        Ra, ta = poses[e.a]
        # x_b = R x_a + T,  x_a = Ra x_w + ta  ⇒  x_b = R Ra x_w + (R ta + T)
        poses[e.b] = (e.R @ Ra, e.R @ ta + e.T)
    return poses


def distort_project(Xc: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) → distorted pixels (M, 2), OpenCV model up to 8 coefficients."""
    d = np.zeros(8)
    d[:min(8, dist.size)] = dist[:8]
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)


def intrinsic_std(jac, fun: np.ndarray, keep: np.ndarray, cols: list[np.ndarray]) -> list[np.ndarray]:
    """Formal standard deviations of parameter groups from a least-squares solution:
    σ² (JᵀJ)⁻¹ with σ² = Σ r² / (m − n) over the kept residuals (pseudo-inverse: gauge-free
    directions get the minimum-norm value). ``cols``: per group, its column indices."""
    rows = np.repeat(keep, 2)
    J = jac[np.flatnonzero(rows)]
    J = J.toarray() if hasattr(J, "toarray") else np.asarray(J)
    dof = max(1, J.shape[0] - J.shape[1])
    s2 = float(np.sum(fun[rows] ** 2)) / dof
    cov = np.linalg.pinv(J.T @ J) * s2
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return [sd[c] for c in cols]


def bundle_adjust(Ks: list[np.ndarray], dists: list[np.ndarray], poses: list[tuple[np.ndarray, np.ndarray]],
                  dets: list[list[Detection]], corners: np.ndarray, board_poses: dict[int, tuple[np.ndarray, np.ndarray]],
                  outlier_px: float = 3.0, max_nfev: int = 200, free_intrinsics: bool = False,
                  fix_aspect: bool | list[bool] = False, fix_principal_point: bool | list[bool] = False,
                  loss: str = "linear", f_scale_px: float = 1.0
                  ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list, list, np.ndarray, dict]:
    """Refine camera poses (camera 0 fixed) and board poses (frames in ``board_poses``,
    board → camera-0 frame) jointly; intrinsics fixed unless ``free_intrinsics``.

    Parameters
    ----------
    dets : dets[c][f] the detection of camera c in frame f.
    corners : (n, 3) board-frame corner positions (m).
    outlier_px : after a first least-squares solve, observations whose residual exceeds
        max(outlier_px, 5 × median) are dropped and the solve is repeated once.
    free_intrinsics : also refine fx, fy, cx, cy and the distortion coefficients (the
        non-zero ones; a zero coefficient stays fixed, e.g. k3 of the ``k2`` model). ``Ks`` and
        ``dists`` are not modified; the refined ones are returned.
    fix_aspect : (per camera, or for all) keep fy / fx at its initial value (one focal
        parameter, like ``CALIB_FIX_ASPECT_RATIO``).
    fix_principal_point : (per camera, or for all) keep (cx, cy) at their initial values.
    loss : ``scipy.optimize.least_squares`` loss (``linear``, ``soft_l1``, ``huber``, …) with
        scale ``f_scale_px`` (px).

    Returns
    -------
    (refined poses, Ks, dists, per-camera RMS px (n_cams,), info dict). With free intrinsics
    ``info["intrinsic_std"]`` holds per camera the formal σ of (fx, fy, cx, cy) in px
    (:func:`intrinsic_std`; fy's σ scales with fx's when the aspect is fixed, 0 for fixed ones;
    with a robust loss, from least_squares' loss-weighted Jacobian: approximate).
    """
    dists = [np.asarray(d, np.float64).copy() for d in dists]
    n_cams = len(Ks)
    if any(d.size > 8 for d in dists):
        log.info("bundle adjustment skipped: distortion models beyond 8 coefficients")
        return poses, list(Ks), list(dists), np.full(n_cams, np.nan), {"skipped": True}
    fix_aspect = [bool(fix_aspect)] * n_cams if isinstance(fix_aspect, bool) else list(fix_aspect)
    fix_pp = [bool(fix_principal_point)] * n_cams if isinstance(fix_principal_point, bool) else list(fix_principal_point)
    frames = sorted(board_poses)
    fidx = {f: i for i, f in enumerate(frames)}
    cam_i, frame_i, pt_i, uv = [], [], [], []
    for c in range(n_cams):
        for f in frames:
            d = dets[c][f] if f < len(dets[c]) else None
            if d is not None and len(d):
                cam_i.append(np.full(len(d), c))
                frame_i.append(np.full(len(d), fidx[f]))
                pt_i.append(d.ids)
                uv.append(d.uv)
    cam_i, frame_i, pt_i, uv = (np.concatenate(a) for a in (cam_i, frame_i, pt_i, uv))
    n_c = 6 * (n_cams - 1)
    # intrinsic parameters per camera: fx [fy] [cx cy] + the free distortion coefficients
    dmask = [np.abs(d) > 0 for d in dists] if free_intrinsics else [np.zeros(d.size, bool) for d in dists]
    n_k = [(1 + (not fa) + 2 * (not fp)) if free_intrinsics else 0 for fa, fp in zip(fix_aspect, fix_pp)]
    n_in = [k + int(m.sum()) for k, m in zip(n_k, dmask)]
    in_off = np.concatenate([[0], np.cumsum(n_in)]).astype(int)
    n_i = int(in_off[-1])
    aspect = [K[1, 1] / K[0, 0] for K in Ks]

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cr = np.vstack([np.zeros(3), x[:n_c].reshape(-1, 6)[:, :3]])
        ct = np.vstack([np.zeros(3), x[:n_c].reshape(-1, 6)[:, 3:]])
        b = x[n_c + n_i:].reshape(-1, 6)
        return rodrigues_batch(cr), ct, rodrigues_batch(b[:, :3]), b[:, 3:]

    def intrinsics(x: np.ndarray, c: int) -> tuple[np.ndarray, np.ndarray]:
        if not free_intrinsics:
            return Ks[c], dists[c]
        q = list(x[n_c + in_off[c]:n_c + in_off[c + 1]])
        fx = q.pop(0)
        fy = fx * aspect[c] if fix_aspect[c] else q.pop(0)
        cx, cy = (Ks[c][0, 2], Ks[c][1, 2]) if fix_pp[c] else (q.pop(0), q.pop(0))
        K = np.array([[fx, Ks[c][0, 1], cx], [0, fy, cy], [0, 0, 1.0]])
        d = dists[c].copy()
        d[dmask[c]] = q
        return K, d

    def residuals(x: np.ndarray) -> np.ndarray:
        Rc, tc, Rb, tb = unpack(x)
        Xw = np.einsum("mij,mj->mi", Rb[frame_i], corners[pt_i]) + tb[frame_i]
        Xc = np.einsum("mij,mj->mi", Rc[cam_i], Xw) + tc[cam_i]
        out = np.empty((len(uv), 2))
        for c in range(n_cams):
            m = cam_i == c
            out[m] = distort_project(Xc[m], *intrinsics(x, c)) - uv[m]
        out[~keep] = 0.0
        return out.ravel()

    x0 = [np.concatenate([cv2.Rodrigues(poses[c][0])[0].ravel(), poses[c][1]]) for c in range(1, n_cams)]
    if free_intrinsics:
        for c in range(n_cams):
            K = Ks[c]
            q = [K[0, 0]] + ([] if fix_aspect[c] else [K[1, 1]]) + ([] if fix_pp[c] else [K[0, 2], K[1, 2]])
            x0.append(np.concatenate([q, dists[c][dmask[c]]]))
    x0 += [np.concatenate([cv2.Rodrigues(board_poses[f][0])[0].ravel(), board_poses[f][1]]) for f in frames]
    x0 = np.concatenate(x0)
    sp = lil_matrix((2 * len(uv), len(x0)), dtype=np.int8)
    rows = np.arange(len(uv))
    for r in (2 * rows, 2 * rows + 1):
        m = cam_i > 0
        for k in range(6):
            sp[r[m], 6 * (cam_i[m] - 1) + k] = 1
            sp[r, n_c + n_i + 6 * frame_i + k] = 1
        for c in range(n_cams):
            mc = cam_i == c
            for k in range(n_in[c]):
                sp[r[mc], n_c + in_off[c] + k] = 1
    keep = np.ones(len(uv), bool)
    opts = {"jac_sparsity": sp, "x_scale": "jac", "max_nfev": max_nfev, "method": "trf", "loss": loss, "f_scale": f_scale_px}
    res = least_squares(residuals, x0, **opts)
    err = np.linalg.norm(res.fun.reshape(-1, 2), axis=1)
    keep = err <= max(outlier_px, 5.0 * float(np.median(err)))
    if not keep.all():
        res = least_squares(residuals, res.x, **opts)
    new_K, new_d = zip(*(intrinsics(res.x, c) for c in range(n_cams)))
    Rc, tc, _, _ = unpack(res.x)
    r = res.fun.reshape(-1, 2)
    rms = np.array([np.sqrt(np.mean(np.sum(r[keep & (cam_i == c)] ** 2, axis=1))) if np.any(cam_i == c) else np.nan
                    for c in range(n_cams)])
    info = {"skipped": False, "nfev": int(res.nfev), "cost": float(res.cost), "n_obs": int(len(uv)),
            "n_outliers": int((~keep).sum()),
            "n_frames": len(frames), "status": int(res.status)}
    if free_intrinsics:
        cols = [n_c + in_off[c] + np.arange(n_k[c]) for c in range(n_cams)]
        sds = intrinsic_std(res.jac, res.fun, keep, cols)
        std = []
        for c, sd in enumerate(sds):
            q = list(sd)
            sfx = q.pop(0)
            sfy = sfx * aspect[c] if fix_aspect[c] else q.pop(0)
            scx, scy = (0.0, 0.0) if fix_pp[c] else (q.pop(0), q.pop(0))
            std.append(np.array([sfx, sfy, scx, scy]))
        info["intrinsic_std"] = std
    return [(Rc[c], tc[c]) for c in range(n_cams)], list(new_K), list(new_d), rms, info

"""Linear (DLT) triangulation of joints over the views that saw them (DESIGN §4.2).

Pixels are undistorted first (:meth:`streamer.geometry.camera.Camera.undistort` → normalised image
coordinates), then each joint is the homogeneous least-squares solution of the stacked
projection constraints of ``[R | t]`` of every view that saw it. NaN = unseen: such a view
contributes no rows (masked), so a NaN view gives exactly the result of removing that view.

Two implementations of the same algorithm:

* :func:`triangulate_dlt` — numpy reference, batched SVD of the (2V × 4) systems (the
  algorithm of aniposelib's ``triangulate_simple`` and of ``cv2.triangulatePoints``);
* :func:`triangulate` — the hot path, ``@njit``: accumulates the 4 × 4 normal matrix
  AᵀA per joint and takes its smallest eigenvector by cyclic Jacobi rotations (no LAPACK
  call per joint), and the RMS reprojection error in pixels on the way.

Reprojection errors are measured in *undistorted* pixels: the normalised residual scaled
by the focal lengths (fx, fy) — equal to the distorted-pixel error up to the local scale of
the distortion model (< 1 % for ordinary lenses).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.geometry.camera import Camera
from streamer.geometry.jacobi import jacobi_sym


def undistort_views(cams: list[Camera], uv: np.ndarray) -> np.ndarray:
    """Distorted pixels → normalised image coordinates, per view.

    Parameters
    ----------
    cams : V cameras.
    uv : (V, J, 2) float, pixels, NaN = unseen.

    Returns
    -------
    (V, J, 2) float64 normalised coordinates (NaN preserved).
    """
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([c.undistort(uv[v]) for v, c in enumerate(cams)])


def camera_arrays(cams: list[Camera]) -> tuple[np.ndarray, np.ndarray]:
    """``Rt`` (V, 3, 4) extrinsics [R | t] (m) and ``f`` (V, 2) focal lengths (px)."""
    Rt = np.ascontiguousarray(np.stack([c.Rt for c in cams]), dtype=np.float64)
    f = np.ascontiguousarray(np.array([[c.K[0, 0], c.K[1, 1]] for c in cams]), dtype=np.float64)
    return Rt, f


def triangulate_dlt(xn: np.ndarray, Rt: np.ndarray) -> np.ndarray:
    """Reference DLT: per joint, smallest right singular vector of A (2V × 4).

    Parameters
    ----------
    xn : (V, J, 2) normalised image coordinates, NaN = unseen.
    Rt : (V, 3, 4) extrinsic matrices [R | t] (world → camera, metres).

    Returns
    -------
    (J, 3) float64 points (m); NaN where fewer than 2 views saw the joint.
    """
    xn = np.asarray(xn, dtype=np.float64)
    Rt = np.asarray(Rt, dtype=np.float64)
    seen = np.isfinite(xn).all(axis=2)                      # (V, J)
    x = np.where(seen[..., None], xn, 0.0)
    # rows of A: x P₃ − P₁ and y P₃ − P₂ for every view (zeroed when unseen: masked, not sliced)
    r1 = x[:, :, 0, None] * Rt[:, None, 2] - Rt[:, None, 0]  # (V, J, 4)
    r2 = x[:, :, 1, None] * Rt[:, None, 2] - Rt[:, None, 1]
    A = np.concatenate([r1, r2], axis=0) * np.concatenate([seen, seen], axis=0)[..., None]
    A = A.transpose(1, 0, 2)                                 # (J, 2V, 4)
    _, _, vh = np.linalg.svd(A)
    X = vh[:, -1, :3] / vh[:, -1, 3:4]
    X[seen.sum(axis=0) < 2] = np.nan
    return X


def reprojection_rms(X: np.ndarray, xn: np.ndarray, Rt: np.ndarray, f: np.ndarray) -> np.ndarray:
    """RMS reprojection error (J,) in undistorted px over the views that saw each joint."""
    Xh = np.concatenate([X, np.ones((len(X), 1))], axis=1)
    p = np.einsum("vik,jk->vji", Rt, Xh)
    res = (p[..., :2] / p[..., 2:3] - xn) * f[:, None, :]
    sq = np.where(np.isfinite(xn).all(axis=2), (res ** 2).sum(axis=2), np.nan)
    with np.errstate(invalid="ignore"):
        n = np.isfinite(sq).sum(axis=0)
        out = np.sqrt(np.nansum(sq, axis=0) / np.maximum(n, 1))
    out[(n < 2) | ~np.isfinite(X).all(axis=1)] = np.nan
    return out


@njit(cache=True)
def smallest_eigvec_sym4(M: np.ndarray) -> np.ndarray:
    """Unit eigenvector of the smallest eigenvalue of a symmetric 4 × 4 matrix (cyclic Jacobi)."""
    a = M.copy()
    V = np.empty((4, 4))
    jacobi_sym(a, V, 1e-36)
    best = 0
    for i in range(1, 4):
        if a[i, i] < a[best, best]:
            best = i
    return V[:, best].copy()


@njit(cache=True)
def triangulate(xn: np.ndarray, Rt: np.ndarray, f: np.ndarray):
    """Hot-path DLT with reprojection error.

    Parameters
    ----------
    xn : (V, J, 2) float64 normalised coordinates, NaN = unseen.
    Rt : (V, 3, 4) float64 extrinsics [R | t].
    f : (V, 2) float64 focal lengths (fx, fy) px, to express residuals in pixels.

    Returns
    -------
    X : (J, 3) float64 metres, NaN where < 2 views.
    reproj : (J,) float64 RMS reprojection error (undistorted px), NaN where < 2 views.
    n_views : (J,) int64 number of views that saw each joint.
    """
    V, J = xn.shape[0], xn.shape[1]
    X = np.full((J, 3), np.nan)
    reproj = np.full(J, np.nan)
    n_views = np.zeros(J, np.int64)
    M = np.zeros((4, 4))
    r = np.zeros(4)
    for j in range(J):
        M[:, :] = 0.0
        n = 0
        for v in range(V):
            x, y = xn[v, j, 0], xn[v, j, 1]
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            n += 1
            # AᵀA += rᵀr for r = x P₃ − P₁ and r = y P₃ − P₂ (homogeneous DLT)
            for w in range(2):
                c = x if w == 0 else y
                for k in range(4):
                    r[k] = c * Rt[v, 2, k] - Rt[v, w, k]
                for a in range(4):
                    for b in range(4):
                        M[a, b] += r[a] * r[b]
        n_views[j] = n
        if n < 2:
            continue
        h = smallest_eigvec_sym4(M)
        if abs(h[3]) < 1e-300:
            continue
        for k in range(3):
            X[j, k] = h[k] / h[3]
        ss = 0.0
        for v in range(V):
            x, y = xn[v, j, 0], xn[v, j, 1]
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            p0 = Rt[v, 0, 0] * X[j, 0] + Rt[v, 0, 1] * X[j, 1] + Rt[v, 0, 2] * X[j, 2] + Rt[v, 0, 3]
            p1 = Rt[v, 1, 0] * X[j, 0] + Rt[v, 1, 1] * X[j, 1] + Rt[v, 1, 2] * X[j, 2] + Rt[v, 1, 3]
            p2 = Rt[v, 2, 0] * X[j, 0] + Rt[v, 2, 1] * X[j, 1] + Rt[v, 2, 2] * X[j, 2] + Rt[v, 2, 3]
            du = (p0 / p2 - x) * f[v, 0]
            dv = (p1 / p2 - y) * f[v, 1]
            ss += du * du + dv * dv
        reproj[j] = np.sqrt(ss / n)
    return X, reproj, n_views


def triangulate_pixels(cams: list[Camera], uv: np.ndarray):
    """Convenience: undistort (V, J, 2) distorted pixels and :func:`triangulate`."""
    Rt, f = camera_arrays(cams)
    return triangulate(np.ascontiguousarray(undistort_views(cams, uv)), Rt, f)


def view_rays(cams: list[Camera], xn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rays of normalised observations.

    Parameters
    ----------
    xn : (V, J, 2) normalised coordinates (NaN = unseen).

    Returns
    -------
    origins : (V, 3) camera centres (m); dirs : (V, J, 3) unit directions (NaN where unseen).
    """
    origins = np.stack([c.center for c in cams])
    h = np.concatenate([xn, np.ones(xn.shape[:2] + (1,))], axis=2)
    d = np.einsum("vki,vjk->vji", np.stack([c.R for c in cams]), h)  # Rᵀ [x, y, 1]
    return origins, d / np.linalg.norm(d, axis=2, keepdims=True)


def warm_up() -> None:
    """Compile/load the numba kernels (call from a node's ``open()``)."""
    xn = np.zeros((2, 1, 2))
    Rt = np.zeros((2, 3, 4))
    Rt[:, :, :3] = np.eye(3)
    Rt[1, 0, 3] = -1.0
    Rt[:, 2, 3] = 3.0
    triangulate(xn, Rt, np.ones((2, 2)))

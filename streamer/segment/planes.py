"""Motion planes of a limb (seed §3.2.1): running scatter, TLS plane fit, greedy plane
segmentation with transition-frame removal and outlier refinement, plane merge.

A plane is ``a x + b y + c z + d = 0`` with unit normal ``n = (a, b, c)``. It is fitted by
total least squares: ``n`` is the eigenvector of the smallest eigenvalue of the 3×3 covariance
of the points, ``d = -n · mean``. Points are accumulated in a *scatter* vector of 10 sums
``[N, Σx, Σy, Σz, Σxx, Σxy, Σxz, Σyy, Σyz, Σzz]`` so points can be added and removed in O(1).

Sign convention (``n`` and ``-n`` are one plane): the component of ``n`` with the largest
magnitude is made positive (ties broken towards the first axis); ``d`` follows the sign of ``n``.
Axis-aligned planes (sagittal, frontal, transverse in the limb frame) are far from the
ambiguous set, which is the set of normals whose two largest components tie in magnitude
with opposite signs.

All kernels are numba ``@njit(cache=True)`` free functions on float64 arrays (units: metres).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.geometry.jacobi import jacobi_sym

N_SUMS = 10


@njit(cache=True)
def scatter_add(s, p, w):
    """Add point ``p`` (3,) with weight ``w`` (±1 adds/removes) to scatter ``s`` (10,) in place."""
    x, y, z = p[0], p[1], p[2]
    s[0] += w
    s[1] += w * x
    s[2] += w * y
    s[3] += w * z
    s[4] += w * x * x
    s[5] += w * x * y
    s[6] += w * x * z
    s[7] += w * y * y
    s[8] += w * y * z
    s[9] += w * z * z


@njit(cache=True)
def scatter_cov(s, c, mu):
    """Covariance ``c`` (3, 3) and mean ``mu`` (3,) of scatter ``s`` (written in place)."""
    n = max(s[0], 1.0)
    mu[0] = s[1] / n
    mu[1] = s[2] / n
    mu[2] = s[3] / n
    c[0, 0] = s[4] / n - mu[0] * mu[0]
    c[0, 1] = s[5] / n - mu[0] * mu[1]
    c[0, 2] = s[6] / n - mu[0] * mu[2]
    c[1, 1] = s[7] / n - mu[1] * mu[1]
    c[1, 2] = s[8] / n - mu[1] * mu[2]
    c[2, 2] = s[9] / n - mu[2] * mu[2]
    c[1, 0] = c[0, 1]
    c[2, 0] = c[0, 2]
    c[2, 1] = c[1, 2]


@njit(cache=True)
def eig3(c, w, v):
    """Eigen-decomposition of a symmetric 3×3 ``c`` by cyclic Jacobi rotations.

    Writes eigenvalues ``w`` (3,) sorted descending (λ1 ≥ λ2 ≥ λ3) and eigenvectors as the
    columns of ``v`` (3, 3). ``c`` is not modified.
    """
    a = c.copy()
    jacobi_sym(a, v, 1e-30)
    for i in range(3):
        w[i] = a[i, i]
    for i in range(2):  # selection sort, descending
        best = i
        for j in range(i + 1, 3):
            if w[j] > w[best]:
                best = j
        if best != i:
            w[i], w[best] = w[best], w[i]
            for r in range(3):
                v[r, i], v[r, best] = v[r, best], v[r, i]


@njit(cache=True)
def sign_normalise(plane):
    """Make the largest-magnitude component of the normal positive (in place on (4,))."""
    k = 0
    for i in range(1, 3):
        if abs(plane[i]) > abs(plane[k]) + 1e-12:
            k = i
    if plane[k] < 0.0:
        for i in range(4):
            plane[i] = -plane[i]


@njit(cache=True)
def plane_from_scatter(s, plane, w):
    """TLS plane of scatter ``s``: writes ``plane`` (4,) = (a, b, c, d), sign-normalised, and
    the covariance eigenvalues ``w`` (3,) descending (m², variance along each principal axis)."""
    c = np.empty((3, 3))
    mu = np.empty(3)
    v = np.empty((3, 3))
    scatter_cov(s, c, mu)
    eig3(c, w, v)
    plane[0] = v[0, 2]
    plane[1] = v[1, 2]
    plane[2] = v[2, 2]
    plane[3] = -(plane[0] * mu[0] + plane[1] * mu[1] + plane[2] * mu[2])
    sign_normalise(plane)


@njit(cache=True)
def point_plane_distance(plane, p):
    """Unsigned distance (m) of point ``p`` (3,) to ``plane`` (4,) with a unit normal."""
    return abs(plane[0] * p[0] + plane[1] * p[1] + plane[2] * p[2] + plane[3])


@njit(cache=True)
def _scatter_of(points):
    s = np.zeros(N_SUMS)
    for i in range(points.shape[0]):
        scatter_add(s, points[i], 1.0)
    return s


def scatter_of(points: np.ndarray) -> np.ndarray:
    """Scatter sums (10,) of ``points`` (N, 3)."""
    return _scatter_of(np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3))


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TLS plane (4,) and eigenvalues (3,) (descending) of ``points`` (N, 3)."""
    plane, w = np.empty(4), np.empty(3)
    plane_from_scatter(scatter_of(points), plane, w)
    return plane, w


def is_planar(scatter: np.ndarray, e_th: float) -> bool:
    """Plane-merge test (seed §3.2.1.2): the set is 2-D iff λ3/λ1 < ``e_th``."""
    plane, w = np.empty(4), np.empty(3)
    plane_from_scatter(np.asarray(scatter, np.float64), plane, w)
    return bool(w[0] > 0.0 and w[2] / w[0] < e_th)


def refine_plane(points: np.ndarray, d_th: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outlier refinement (seed §3.2.1.1 step 2): drop points farther than ``d_th`` from the
    plane of ``points`` (N, 3) and refit. Returns (plane (4,), eigenvalues (3,), inlier mask)."""
    plane, _ = fit_plane(points)
    dist = np.abs(points @ plane[:3] + plane[3])
    keep = dist <= d_th
    if keep.sum() < 3:
        keep[:] = True
    plane, w = fit_plane(points[keep])
    return plane, w, keep


def greedy_planes(points: np.ndarray, d_th: float, m: int, k: int,
                  min_spread: float = 0.0) -> list[tuple[int, int, int]]:
    """Plane Segmentation Algorithm (seed §3.2.1.1, step 1), offline reference.

    Parameters
    ----------
    points : (T, 3) float, metres — upper-limb vectors p(t).
    d_th : distance threshold (m). m : points forming the initial plane. k : transition
        points removed from a plane when it closes.
    min_spread : while the plane's second principal standard deviation is below this (m) the
        normal is undetermined (points near a line or a point) and every point is accepted.

    Returns
    -------
    list of (start, fit_end, next_start): plane j is fitted on points[start:fit_end]
    (= S_j, after removing the k transition points); the next plane starts at next_start
    (= i_j, the first point beyond ``d_th``). The last plane has next_start = T.
    """
    pts = np.asarray(points, np.float64)
    T = len(pts)
    out: list[tuple[int, int, int]] = []
    start = 0
    s = np.zeros(N_SUMS)
    plane, w = np.empty(4), np.empty(3)
    i = 0
    while i < T:
        if s[0] >= m:
            plane_from_scatter(s, plane, w)
            determined = np.sqrt(max(w[1], 0.0)) >= min_spread
            if determined and point_plane_distance(plane, pts[i]) > d_th:
                fit_end = max(start + 1, i - k)
                out.append((start, fit_end, i))
                start, s = i, np.zeros(N_SUMS)
        scatter_add(s, pts[i], 1.0)
        i += 1
    if start < T:
        out.append((start, T, T))
    return out


def merge_planes(scatters: list[np.ndarray], e_th: float) -> list[list[int]]:
    """Plane Merge Algorithm (seed §3.2.1.2): group consecutive planes while the cumulative
    merged set stays 2-D (λ3/λ1 < ``e_th``). Returns groups of plane indices."""
    groups: list[list[int]] = []
    if not scatters:
        return groups
    cur, acc = [0], np.array(scatters[0], np.float64)
    for j in range(1, len(scatters)):
        cand = acc + scatters[j]
        if is_planar(cand, e_th):
            cur.append(j)
            acc = cand
        else:
            groups.append(cur)
            cur, acc = [j], np.array(scatters[j], np.float64)
    groups.append(cur)
    return groups

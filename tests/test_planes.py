"""Planes (streamer.segment.planes): TLS fit vs SVD, merge test, greedy plane segmentation (seed §3.2.1)."""
import itertools

import numpy as np

from streamer.segment.planes import (
    eig3,
    fit_plane,
    greedy_planes,
    is_planar,
    merge_planes,
    point_plane_distance,
    refine_plane,
    scatter_add,
    scatter_of,
    sign_normalise,
)


def _svd_plane(pts):
    mu = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - mu)
    n = vt[-1]
    return n, -n @ mu, sv ** 2 / len(pts)


def test_plane_fit_equals_svd():
    rng = np.random.default_rng(0)
    for _ in range(20):
        pts = rng.normal(size=(50, 3)) * [0.3, 0.2, 0.01] @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
        pts += rng.normal(size=3)
        plane, w = fit_plane(pts)
        n, d, ev = _svd_plane(pts)
        s = 1.0 if n @ plane[:3] > 0 else -1.0
        np.testing.assert_allclose(plane[:3], s * n, atol=1e-7)
        np.testing.assert_allclose(plane[3], s * d, atol=1e-7)
        np.testing.assert_allclose(w, ev, rtol=1e-6, atol=1e-12)


def test_eig3_matches_numpy_on_degenerate_and_random():
    rng = np.random.default_rng(1)
    mats = [np.diag([2.0, 2.0, 1.0]), np.eye(3), np.zeros((3, 3))]
    for _ in range(30):
        a = rng.normal(size=(3, 3))
        mats.append(a @ a.T)
    for c in mats:
        w, v = np.empty(3), np.empty((3, 3))
        eig3(c, w, v)
        np.testing.assert_allclose(w, np.sort(np.linalg.eigvalsh(c))[::-1], atol=1e-10)
        np.testing.assert_allclose(c @ v, v * w, atol=1e-9)
        np.testing.assert_allclose(v.T @ v, np.eye(3), atol=1e-10)


def test_scatter_add_remove_and_distance():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(10, 3))
    s = scatter_of(pts)
    scatter_add(s, pts[-1], -1.0)
    np.testing.assert_allclose(s, scatter_of(pts[:-1]), atol=1e-12)
    plane = np.array([0.0, 0.0, 1.0, -0.5])
    assert abs(point_plane_distance(plane, np.array([3.0, -2.0, 0.2])) - 0.3) < 1e-12


def test_sign_normalisation_identifies_n_and_minus_n():
    rng = np.random.default_rng(3)
    for _ in range(50):
        p = rng.normal(size=4)
        p[:3] /= np.linalg.norm(p[:3])
        a, b = p.copy(), -p
        sign_normalise(a)
        sign_normalise(b)
        np.testing.assert_allclose(a, b)
        assert a[np.argmax(np.abs(a[:3]))] > 0


def _arc(axis, start, angle, n, r=0.3, cone=np.pi / 2):
    """n points of a vector of length r at angle ``cone`` from ``axis`` rotating about it."""
    axis = axis / np.linalg.norm(axis)
    e1 = start - axis * (start @ axis)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    t = np.linspace(0, angle, n)
    return r * (np.cos(cone) * axis + np.sin(cone) * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2))


def test_merge_coplanar_vs_not():
    a = _arc(np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), 1.0, 30)
    b = _arc(np.array([1.0, 0, 0]), a[-1], 0.8, 30)  # same plane, continues
    c = _arc(np.array([0, 1.0, 0]), a[-1], 1.2, 30)  # another plane
    assert is_planar(scatter_of(a) + scatter_of(b), 0.01)
    assert not is_planar(scatter_of(a) + scatter_of(c), 0.01)
    # co-conical pieces (not through the origin) merge as well
    k1 = _arc(np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), 1.0, 30, cone=0.6)
    k2 = _arc(np.array([0, 0, 1.0]), k1[-1], 1.0, 30, cone=0.6)
    assert is_planar(scatter_of(k1) + scatter_of(k2), 0.01)
    groups = merge_planes([scatter_of(x) for x in (a, b, c)], 0.01)
    assert groups == [[0, 1], [2]]


def test_greedy_finds_three_planes_on_a_polyline():
    rng = np.random.default_rng(4)
    p0 = np.array([0, 0, -1.0])
    s1 = _arc(np.array([1.0, 0, 0]), p0, 1.2, 40)
    s2 = _arc(np.array([0, 1.0, 0]), s1[-1], 1.2, 40)[1:]
    s3 = _arc(np.array([1.0, 1.0, 1.0]), s2[-1], 1.2, 40)[1:]
    pts = np.vstack([s1, s2, s3]) + rng.normal(scale=0.002, size=(118, 3))
    planes = greedy_planes(pts, d_th=0.02, m=6, k=2, min_spread=0.01)
    assert len(planes) == 3
    starts = [a for a, _, _ in planes]
    assert abs(starts[1] - 40) <= 6 and abs(starts[2] - 79) <= 6
    for (a, b, _), true_axis in zip(planes, ([1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 1.0])):
        plane, _ = fit_plane(pts[a:b])
        assert abs(plane[:3] @ true_axis) / np.linalg.norm(true_axis) > np.cos(np.radians(5))
    for (_a, b, nxt), (a2, _, _) in itertools.pairwise(planes):
        assert b <= nxt - 2 and nxt == a2  # k = 2 transition points removed


def test_refine_drops_outliers():
    rng = np.random.default_rng(5)
    pts = np.c_[rng.normal(size=(100, 2)) * 0.2, rng.normal(size=100) * 0.001]
    pts[::10, 2] += 0.1
    plane, _, keep = refine_plane(pts, 0.03)
    assert (~keep).sum() == 10 and not keep[::10].any()
    np.testing.assert_allclose(np.abs(plane[:3]), [0, 0, 1], atol=1e-3)

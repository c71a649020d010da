"""DLT triangulation against oracles: cv2.triangulatePoints, aniposelib's algorithm, numpy SVD."""
import cv2
import numpy as np
import pytest
from _kit import make_cams, motion, observe

from streamer.pose.triangulate import (
    camera_arrays,
    reprojection_rms,
    smallest_eigvec_sym4,
    triangulate,
    triangulate_dlt,
    triangulate_pixels,
    undistort_views,
    view_rays,
)


def aniposelib_triangulate_simple(points, camera_mats, valid):
    """aniposelib 0.8 ``cameras.triangulate_simple`` (jax) transcribed to numpy: rows x·P₃ − P₁,
    y·P₃ − P₂ per camera, zeroed where invalid, full SVD, last right singular vector."""
    eqs = points[:, :, None] * camera_mats[:, 2][:, None, :] - camera_mats[:, 0:2]   # (C, 2, 4)
    A = np.where(valid[:, None, None], eqs, 0).reshape(-1, 4)
    _, _, vh = np.linalg.svd(A, full_matrices=True)
    p3d = vh[-1]
    return p3d[:3] / p3d[3]


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(0)
    cams = make_cams(3, spread_deg=90)
    X = motion(rng, T=8).reshape(-1, 16, 3)
    uv = observe(cams, X, rng, sigma=0.5, dropout=0.15)       # (T, V, J, 2)
    return cams, X, uv


def test_noise_free_points_are_recovered_through_distortion():
    rng = np.random.default_rng(1)
    cams = make_cams(2)
    X = motion(rng, T=3)[1]
    uv = observe(cams, X, rng, sigma=0.0)
    P, err, n = triangulate_pixels(cams, uv)
    assert np.abs(P - X).max() < 1e-8
    assert np.all(n == 2) and np.nanmax(err) < 1e-6


def test_numba_matches_numpy_svd_reference(scene):
    cams, _X, uv = scene
    Rt, f = camera_arrays(cams)
    for k in range(len(uv)):
        xn = undistort_views(cams, uv[k])
        A, err, n = triangulate(xn, Rt, f)
        B = triangulate_dlt(xn, Rt)
        assert np.array_equal(np.isnan(A), np.isnan(B))
        assert np.nanmax(np.abs(A - B)) < 1e-9
        assert np.array_equal(n, np.isfinite(xn[..., 0]).sum(0))
        np.testing.assert_allclose(err, reprojection_rms(A, xn, Rt, f), atol=1e-9, equal_nan=True)


def test_matches_cv2_triangulate_points_within_0_1_mm(scene):
    cams, _X, uv = scene
    Rt, f = camera_arrays(cams)
    for k in range(len(uv)):
        xn = undistort_views(cams, uv[k])[:2]
        A, _, n = triangulate(np.ascontiguousarray(xn), Rt[:2].copy(), f[:2].copy())
        both = n == 2
        C = cv2.triangulatePoints(Rt[0], Rt[1], xn[0, both].T.copy(), xn[1, both].T.copy())
        C = (C[:3] / C[3]).T
        assert both.sum() > 5
        assert np.abs(A[both] - C).max() < 1e-4


def test_matches_aniposelib_algorithm_within_0_1_mm(scene):
    cams, _X, uv = scene
    Rt, f = camera_arrays(cams)
    mats = np.concatenate([Rt, np.tile([0, 0, 0, 1.0], (len(cams), 1, 1))], axis=1)  # get_extrinsics_mat
    for k in range(len(uv)):
        xn = undistort_views(cams, uv[k])
        A, _, n = triangulate(xn, Rt, f)
        for j in np.flatnonzero(n >= 2):
            valid = np.isfinite(xn[:, j, 0])
            ref = aniposelib_triangulate_simple(np.nan_to_num(xn[:, j]), mats, valid)
            assert np.abs(A[j] - ref).max() < 1e-4


def test_nan_view_equals_removed_view(scene):
    cams, _X, uv = scene
    Rt, f = camera_arrays(cams)
    xn = undistort_views(cams, uv[0])
    xn[np.isnan(xn)] = 0.0                   # make all seen ...
    xn_nan = xn.copy()
    xn_nan[2] = np.nan                       # ... then hide view 2 entirely
    A, e1, n1 = triangulate(xn_nan, Rt, f)
    B, e2, n2 = triangulate(np.ascontiguousarray(xn[:2]), Rt[:2].copy(), f[:2].copy())
    assert np.abs(A - B).max() < 1e-12 and np.abs(e1 - e2).max() < 1e-9 and np.array_equal(n1, n2)


def test_unseen_and_single_view_joints_are_nan(scene):
    cams, X, _ = scene
    u = observe(cams, X[0], np.random.default_rng(5), sigma=0.3)
    u[:, 3] = np.nan
    u[1:, 4] = np.nan
    P, err, n = triangulate_pixels(cams, u)
    assert n[3] == 0 and n[4] == 1
    assert np.isnan(P[[3, 4]]).all() and np.isnan(err[[3, 4]]).all()


def test_reprojection_error_grows_with_a_shifted_view():
    rng = np.random.default_rng(2)
    cams = make_cams(2)
    X = motion(rng, T=2)[0]
    uv = observe(cams, X, rng, sigma=0.0)
    uv[0, :, 1] += 2.0                       # 2 px vertical shift in view 0 (across the epipolar lines)
    _, err, _ = triangulate_pixels(cams, uv)
    # the DLT splits the 2 px disagreement between the views: RMS of two ≈1 px residuals
    assert np.all((err > 0.6) & (err < 1.5))


def test_smallest_eigenvector_matches_eigh():
    rng = np.random.default_rng(3)
    for _ in range(50):
        A = rng.normal(size=(6, 4))
        M = A.T @ A
        v = smallest_eigvec_sym4(M)
        _w, V = np.linalg.eigh(M)
        assert min(np.abs(v - V[:, 0]).max(), np.abs(v + V[:, 0]).max()) < 1e-9


def test_view_rays_pass_through_the_point():
    rng = np.random.default_rng(4)
    cams = make_cams(2)
    X = motion(rng, T=2)[0]
    xn = undistort_views(cams, observe(cams, X, rng, sigma=0.0))
    o, d = view_rays(cams, xn)
    for v in range(2):
        q = X - o[v]
        perp = q - (q * d[v]).sum(1, keepdims=True) * d[v]
        assert np.abs(perp).max() < 1e-9

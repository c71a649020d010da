"""ArUco joint detection on images rendered here with cv2.aruco.generateImageMarker."""
import cv2
import numpy as np
import pytest
from _kit import render_markers

from streamer.errors import ConfigError
from streamer.pose.markers import (
    ArucoJointDetector,
    aruco_dictionary,
    joints_from_detections,
    marker_centres,
    marker_lookup,
)


def grid(rng, n=16):
    g = np.stack(np.meshgrid(np.linspace(80, 560, 4), np.linspace(70, 410, 4)), -1).reshape(-1, 2)
    return (g + rng.uniform(-15, 15, g.shape))[:n]


def test_diagonal_intersection_is_the_projected_centre_under_perspective():
    H = np.array([[1.2, 0.3, 100], [-0.1, 0.9, 50], [0.002, 0.001, 1.0]])
    sq = np.array([[0, 0], [40, 0], [40, 40], [0, 40]], float)

    def apply(p):
        q = np.c_[p, np.ones(len(p))] @ H.T
        return q[:, :2] / q[:, 2:]
    corners = apply(sq)
    true = apply(np.array([[20.0, 20.0]]))[0]
    assert np.abs(marker_centres(corners[None])[0] - true).max() < 1e-9
    assert np.abs(corners.mean(0) - true).max() > 0.1          # the corner mean is biased


@pytest.mark.parametrize("side,tilt", [(28, 0), (28, 50), (40, 60)])
def test_finds_markers_with_subpixel_centres(side, tilt):
    rng = np.random.default_rng(side + tilt)
    det = ArucoJointDetector()
    errs, found = [], 0
    for _ in range(3):
        img, true = render_markers(grid(rng), range(16), side_px=side, rng=rng, tilt_deg=tilt)
        ids, c, corners = det.detect(img)
        assert c.shape == (len(ids), 2) and corners.shape == (len(ids), 4, 2)
        found += len(set(ids.tolist()) & set(range(16)))
        errs += [np.linalg.norm(cc - true[i]) for i, cc in zip(ids, c)]
    assert found >= 0.95 * 48
    assert np.mean(errs) < 0.3 and np.max(errs) < 1.0


def test_empty_image_gives_empty_arrays():
    ids, c, corners = ArucoJointDetector().detect(np.full((480, 640), 128, np.uint8))
    assert ids.shape == (0,) and c.shape == (0, 2) and corners.shape == (0, 4, 2)


def test_unknown_and_duplicate_ids():
    lookup = marker_lookup(range(16), 16)
    ids = np.array([0, 3, 42, 3, 7])
    centres = np.arange(10.0).reshape(5, 2)
    uv, n_unknown, n_dup = joints_from_detections(ids, centres, lookup, 16)
    assert n_unknown == 1 and n_dup == 1
    assert np.array_equal(uv[0], [0, 1]) and np.array_equal(uv[7], [8, 9])
    assert np.isnan(uv[3]).all() and np.isnan(uv[1]).all()
    # a custom id table maps marker 42 to joint 0
    uv, n_unknown, _ = joints_from_detections(ids, centres, marker_lookup([42] + list(range(1, 16)), 16), 16)
    assert n_unknown == 1 and np.array_equal(uv[0], [4, 5])


def test_unknown_marker_in_image_is_ignored():
    rng = np.random.default_rng(7)
    img, _ = render_markers(grid(rng, 3), [1, 2, 33], side_px=36, rng=rng)
    ids, c, _ = ArucoJointDetector().detect(img)
    uv, n_unknown, _ = joints_from_detections(ids, c, marker_lookup(range(16), 16), 16)
    assert sorted(ids.tolist()) == [1, 2, 33] and n_unknown == 1 and np.isfinite(uv).all(1).sum() == 2


def test_config_errors():
    with pytest.raises(ConfigError, match="DICT_4X4_50"):
        aruco_dictionary("DICT_9X9_1")
    assert aruco_dictionary("4X4_50").bytesList.shape[0] == 50
    with pytest.raises(ConfigError, match="duplicates"):
        marker_lookup([0, 0] + list(range(2, 16)), 16)
    with pytest.raises(ConfigError, match="16 joints"):
        marker_lookup(range(5), 16)
    with pytest.raises(ConfigError, match="refinement"):
        ArucoJointDetector(refine="magic")
    assert isinstance(ArucoJointDetector("DICT_5X5_100").detector, cv2.aruco.ArucoDetector)

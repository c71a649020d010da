"""2D joint detection: one marker per joint, marker centre = joint (DESIGN §4.2).

A detector is anything with ``detect(image_gray) -> (ids, centres, corners)``
(:class:`JointDetector`), so a colour-blob or neural keypoint detector can stand in for the
default :class:`ArucoJointDetector` (``cv2.aruco.ArucoDetector``, OpenCV ≥ 4.7 object API).
:func:`joints_from_detections` maps marker ids to joints through the skeleton's marker-id
table; unknown ids are counted and ignored.

Marker size: a 4×4 marker must be ≥ ~28 px across in the image to be found reliably when
tilted by 60° (≈ 14 cm at 3 m with f ≈ 600 px; DESIGN §8).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import cv2
import numpy as np

from streamer.errors import ConfigError


class JointDetector(Protocol):
    """Finds markers in a grey image."""

    def detect(self, image_gray: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``ids`` (K,) int, ``centres`` (K, 2) float64 px, ``corners`` (K, 4, 2) float32 px."""
        ...


def marker_centres(corners: np.ndarray) -> np.ndarray:
    """Centre of each quadrilateral as the intersection of its diagonals.

    Under perspective the diagonal intersection is the projection of the square's centre
    (projective maps keep incidence), the mean of the corners is not.

    Parameters
    ----------
    corners : (K, 4, 2) px, in the marker's corner order (clockwise from top-left).

    Returns
    -------
    (K, 2) float64 px (corner mean where the diagonals are degenerate).
    """
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    d1 = c[:, 2] - c[:, 0]
    d2 = c[:, 3] - c[:, 1]
    w = c[:, 1] - c[:, 0]
    # solve c0 + s d1 = c1 + u d2 for s (2-D cross products)
    den = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    num = w[:, 0] * d2[:, 1] - w[:, 1] * d2[:, 0]
    ok = np.abs(den) > 1e-9
    s = np.where(ok, num / np.where(ok, den, 1.0), 0.5)
    out = c[:, 0] + s[:, None] * d1
    out[~ok] = c[~ok].mean(axis=1)
    return out


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """``"DICT_4X4_50"`` → the predefined dictionary; ConfigError naming the valid ones."""
    key = name if name.startswith("DICT_") else f"DICT_{name}"
    if not hasattr(cv2.aruco, key):
        valid = sorted(a for a in dir(cv2.aruco) if a.startswith("DICT_"))
        raise ConfigError(f"unknown ArUco dictionary {name!r}", f"use one of {', '.join(valid)}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


class ArucoJointDetector:
    """ArUco markers → centres, with parameters tuned for 640×480 joint markers.

    Parameters
    ----------
    dictionary : predefined dictionary name.
    min_perimeter_rate : smallest marker perimeter / largest image side considered
        (0.05 ≈ 8 px squares at 640 px; higher is faster).
    thresh_win : (min, max, step) adaptive-threshold window sizes (px). Fewer windows are
        faster; the default two windows cover markers of ~16-60 px.
    refine : corner refinement of the found markers only: ``"contour"`` (default: fits lines
        to the marker's border; centre error ≈ 0.1 px on blurred, noisy 28 px markers against
        ≈ 0.35 px unrefined and ≈ 0.36 px with ``"subpix"``, whose saddle-point model suits the
        L-shaped outer corners badly), ``"subpix"`` or ``"none"``.
    aruco3 : use the ArUco-3 pyramid search (faster on large images, slightly less recall).
    """

    def __init__(self, dictionary: str = "DICT_4X4_50", min_perimeter_rate: float = 0.05,
                 thresh_win: tuple[int, int, int] = (5, 15, 10), refine: str = "contour",
                 aruco3: bool = False):
        p = cv2.aruco.DetectorParameters()
        p.minMarkerPerimeterRate = float(min_perimeter_rate)
        p.adaptiveThreshWinSizeMin, p.adaptiveThreshWinSizeMax, p.adaptiveThreshWinSizeStep = (
            int(v) for v in thresh_win)
        methods = {"none": cv2.aruco.CORNER_REFINE_NONE, "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
                   "contour": cv2.aruco.CORNER_REFINE_CONTOUR}
        if refine not in methods:
            raise ConfigError(f"unknown corner refinement {refine!r}", f"use one of {', '.join(methods)}")
        p.cornerRefinementMethod = methods[refine]
        p.cornerRefinementMaxIterations = 30
        p.cornerRefinementMinAccuracy = 0.01
        p.useAruco3Detection = bool(aruco3)
        self.dictionary_name = dictionary
        self.detector = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), p)

    def detect(self, image_gray: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        corners, ids, _ = self.detector.detectMarkers(image_gray)
        if ids is None or len(ids) == 0:
            return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 4, 2), np.float32)
        c = np.asarray(corners, dtype=np.float32).reshape(-1, 4, 2)
        return ids.ravel().astype(np.int64), marker_centres(c), c


def marker_lookup(marker_ids: Sequence[int], n_joints: int | None = None) -> dict[int, int]:
    """Marker id → joint index; ConfigError on duplicates or a wrong count."""
    ids = [int(i) for i in marker_ids]
    if n_joints is not None and len(ids) != n_joints:
        raise ConfigError(f"marker_ids has {len(ids)} entries, the skeleton has {n_joints} joints",
                          "give one marker id per joint, in joint order")
    if len(set(ids)) != len(ids) or min(ids, default=0) < 0:
        raise ConfigError(f"marker_ids {ids} has duplicates or negative ids", "give distinct ids ≥ 0")
    return {m: j for j, m in enumerate(ids)}


def joints_from_detections(ids: np.ndarray, centres: np.ndarray, lookup: dict[int, int],
                           n_joints: int) -> tuple[np.ndarray, int, int]:
    """Scatter detections into a per-joint array.

    Returns
    -------
    uv : (n_joints, 2) float64 px, NaN = not seen.
    n_unknown : detections whose id is no joint's marker (ignored).
    n_duplicate : joints seen more than once in one image (all copies dropped: ambiguous).
    """
    uv = np.full((n_joints, 2), np.nan)
    hits = np.zeros(n_joints, np.int64)
    n_unknown = 0
    for i, c in zip(ids, centres):
        j = lookup.get(int(i))
        if j is None:
            n_unknown += 1
            continue
        hits[j] += 1
        uv[j] = c
    dup = hits > 1
    uv[dup] = np.nan
    return uv, n_unknown, int(dup.sum())

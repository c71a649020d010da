"""Rotation matrices shared by the motion importers (BVH, ASF/AMC), the synthetic performer's
forward kinematics and marker orientations (:mod:`streamer.synth`) and the calibration bundle adjustment."""
from __future__ import annotations

import numpy as np

_AXES = {"x": 0, "y": 1, "z": 2}


def axis_rotation(axis: int | str, angle: np.ndarray) -> np.ndarray:
    """Right-handed rotations by ``angle`` about one coordinate axis.

    Parameters
    ----------
    axis : 0, 1, 2 or ``"x"``, ``"y"``, ``"z"`` (either case).
    angle : (...) float, radians.

    Returns
    -------
    (..., 3, 3) float64; e.g. about z: [[c, −s, 0], [s, c, 0], [0, 0, 1]].
    """
    i = _AXES[axis.lower()] if isinstance(axis, str) else int(axis)
    a = np.asarray(angle, np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    j, k = [(1, 2), (2, 0), (0, 1)][i]
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def rodrigues(rvecs: np.ndarray) -> np.ndarray:
    """Rotation vectors → rotation matrices (vectorised ``cv2.Rodrigues``).

    Parameters
    ----------
    rvecs : (N, 3) float (or anything that reshapes to it), axis × angle in radians.

    Returns
    -------
    (N, 3, 3) float64.
    """
    r = np.asarray(rvecs, np.float64).reshape(-1, 3)
    th = np.linalg.norm(r, axis=1)
    k = r / np.where(th > 1e-12, th, 1.0)[:, None]
    Kx = np.zeros((len(k), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    # R = I + sin θ [k]× + (1 − cos θ) [k]×²
    return np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)

"""The two pictures of the live view: the stick figure seen from the front and from the side.

The views turn with the performer: "front" looks at the performer's front (their left on the
screen's right), "side" from the performer's right (their forward on the screen's right). The
heading is the torso's across axis (:func:`streamer.skeleton.torso_frame`) in the floor plane,
smoothed over ~1 s so that a twist of the torso turns the figure, not the camera; the picture is
centred on the pelvis, smoothed the same way, so a step shows as motion. Vertical is world z
(metres above the floor).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from streamer.skeleton import JOINT_INDEX, N_JOINTS, torso_frame

#: the world box a standing adult fits in: half-width (m) around the centre, floor to top (m)
DEFAULT_HALF_WIDTH_M, DEFAULT_BOTTOM_M, DEFAULT_TOP_M = 1.0, -0.05, 2.1
_PELVIS = JOINT_INDEX["pelvis"]


def facing(joints: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
    """The performer's left in the floor plane.

    Parameters
    ----------
    joints : (16, 3) float, metres, world frame (z up).
    valid : (16,) bool; invalid joints are ignored.

    Returns
    -------
    (2,) float64 unit vector (x, y), or None when the torso is not known well enough.
    """
    j = np.where(np.asarray(valid, bool)[:, None], np.asarray(joints, np.float64), np.nan)
    left = torso_frame(j)[0, :2]
    n = float(np.hypot(left[0], left[1]))
    if not np.isfinite(n) or n < 0.3:   # torso lying flat or unknown: the floor direction is ill-defined
        return None
    return left / n


def project(joints: np.ndarray, left: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Front and side coordinates of every joint.

    Parameters
    ----------
    joints : (N, 3) float, metres, world frame (z up).
    left : (2,) unit vector, the performer's left in the floor plane.
    centre : (2,) metres, the floor point the pictures are centred on.

    Returns
    -------
    front, side : (N, 2) float64 metres, (screen right, up). front = (left, z) as seen from
    the front; side = (forward, z) as seen from the performer's right, forward = left × z.
    """
    p = np.asarray(joints, np.float64)
    d = p[:, :2] - np.asarray(centre, np.float64)[None]
    fwd = np.array([left[1], -left[0]])          # left × z, in the floor plane
    z = p[:, 2]
    front = np.stack([d @ left, z], axis=1)
    side = np.stack([d @ fwd, z], axis=1)
    return front, side


@dataclass(frozen=True)
class Pictures:
    """One frame's projections (metres) and the box both pictures show: (u_min, u_max, v_min, v_max)."""

    front: np.ndarray
    side: np.ndarray
    box: tuple[float, float, float, float]


class Scene:
    """Smoothed heading and centre; :meth:`update` projects one frame of joints.

    Parameters
    ----------
    alpha : float
        Exponential smoothing weight per frame of heading and centre (0.05 ≈ 20 frames).
    """

    def __init__(self, alpha: float = 0.05):
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha = {alpha} must be in (0, 1]")
        self.alpha = alpha
        self.reset()

    def reset(self) -> None:
        self.left: np.ndarray | None = None
        self.centre: np.ndarray | None = None
        self.top = DEFAULT_TOP_M
        self.half = DEFAULT_HALF_WIDTH_M

    def update(self, joints: np.ndarray, valid: np.ndarray) -> Pictures:
        """Project ``joints`` (16, 3) m with validity ``valid`` (16,); unknown joints become NaN."""
        j = np.asarray(joints, np.float64).reshape(N_JOINTS, 3)
        ok = np.asarray(valid, bool) & np.isfinite(j).all(1)
        left = facing(j, ok)
        a = self.alpha
        if left is not None:
            if self.left is None:
                self.left = left
            else:                           # smooth the direction, not the angle (no wrap-around)
                m = (1 - a) * self.left + a * left
                n = float(np.hypot(*m))
                self.left = m / n if n > 1e-9 else left
        if ok[_PELVIS]:
            c = j[_PELVIS, :2]
            self.centre = c.copy() if self.centre is None else (1 - a) * self.centre + a * c
        left_now = self.left if self.left is not None else np.array([1.0, 0.0])
        centre_now = self.centre if self.centre is not None else np.zeros(2)
        front, side = project(np.where(ok[:, None], j, np.nan), left_now, centre_now)
        if ok.any():   # a raised hand or a kick grows the box at once; it shrinks back slowly
            hi = float(np.max(j[ok, 2])) + 0.1
            wide = float(max(np.max(np.abs(front[ok, 0])), np.max(np.abs(side[ok, 0])))) + 0.1
            self.top = max(hi, (1 - a) * self.top + a * DEFAULT_TOP_M, DEFAULT_TOP_M)
            self.half = max(wide, (1 - a) * self.half + a * DEFAULT_HALF_WIDTH_M, DEFAULT_HALF_WIDTH_M)
        return Pictures(front, side, (-self.half, self.half, DEFAULT_BOTTOM_M, self.top))

"""Bridging short joint dropouts for the segmenter: constant-velocity extrapolation."""
from __future__ import annotations

import numpy as np


class GapFiller:
    """Replace NaN joints by constant-velocity extrapolation from their last two valid
    observations, for at most ``max_gap`` consecutive frames (then they stay NaN).

    ``update(j)`` takes (16, 3) float64 metres and returns an array with the filled joints
    (``j`` itself when nothing was missing).
    """

    def __init__(self, n_joints: int, max_gap: int):
        self.max_gap = int(max_gap)
        self.n = n_joints
        self.reset()

    def reset(self) -> None:
        self.last = np.full((self.n, 3), np.nan)
        self.vel = np.zeros((self.n, 3))
        self.age = np.full(self.n, 1 << 30)

    def update(self, j: np.ndarray) -> np.ndarray:
        ok = np.isfinite(j).all(axis=1)
        if ok.all():
            fresh = self.age == 0
            self.vel = np.where(fresh[:, None], j - self.last, 0.0)
            self.last = j.copy()
            self.age[:] = 0
            return j
        out = j.copy()
        seen = ok & (self.age == 0)
        self.vel[ok] = np.where(seen[ok][:, None], j[ok] - self.last[ok], 0.0)
        self.last[ok] = j[ok]
        self.age[ok] = 0
        miss = ~ok
        self.age[miss] += 1
        fill = miss & (self.age <= self.max_gap)
        out[fill] = self.last[fill] + self.vel[fill] * self.age[fill][:, None]
        return out


def _yaw_frame(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """(3, 3) rows x, y, z: x along a − b orthogonalised against world up z; None if degenerate."""
    x = a - b
    x = np.array([x[0], x[1], 0.0])
    n = np.linalg.norm(x)
    if not np.isfinite(n) or n < 1e-6:
        return None
    x /= n
    return np.array([x, [-x[1], x[0], 0.0], [0.0, 0.0, 1.0]])


class AnchoredFill:
    """Fill a joint that stays unknown longer than the gap filler bridges from a rigid anchor:
    ``target = anchor + Rᵀ o``, R the yaw frame of (``a`` − ``b``) (:func:`_yaw_frame`), o the
    target's offset from the anchor in that frame, from the last frame all four were observed.
    Used for the chest (anchor neck, frame from the shoulders): the arms' limb frame needs it and
    it is the marker most often hidden by the arms."""

    def __init__(self, target: int, anchor: int, a: int, b: int):
        self.idx = (target, anchor, a, b)
        self.reset()

    def reset(self) -> None:
        self.offset: np.ndarray | None = None

    def observe(self, j: np.ndarray) -> None:
        """Learn from a raw frame (16, 3) (before any gap filling)."""
        t, c, a, b = self.idx
        if np.isfinite(j[[t, c, a, b]]).all():
            R = _yaw_frame(j[a], j[b])
            if R is not None:
                self.offset = R @ (j[t] - j[c])

    def fill(self, j: np.ndarray) -> np.ndarray:
        """``j`` with the target filled if it is NaN and the anchor joints are known."""
        t, c, a, b = self.idx
        if self.offset is None or np.isfinite(j[t]).all() or not np.isfinite(j[[c, a, b]]).all():
            return j
        R = _yaw_frame(j[a], j[b])
        if R is None:
            return j
        out = j.copy()
        out[t] = j[c] + R.T @ self.offset
        return out

"""Skeleton length constraints and their robust estimate (DESIGN §4.2).

The IK (:mod:`streamer.pose.ik`) holds every bone parent(j) → j and a few extra rigid pairs
(shoulder and hip girdles) at lengths estimated as the median of the first good samples,
then fixed. Joints never seen at all fall back to anchors (pelvis between the hips, neck
between the shoulders).
"""
from __future__ import annotations

import numpy as np

from streamer.skeleton import JOINT_INDEX, LIMBS, PARENTS

#: extra fixed-distance constraints beyond the bones (rigid shoulder and hip girdles)
EXTRA_PAIRS: tuple[tuple[int, int], ...] = ((JOINT_INDEX["l_shoulder"], JOINT_INDEX["r_shoulder"]),
                                            (JOINT_INDEX["l_hip"], JOINT_INDEX["r_hip"]))
#: (joint, a, b, c, d, override): an unseen joint falls back to m + α (x_c − x_d), m = midpoint
#: of a and b, d = −1 meaning m: the pelvis on the line from the hip centres to the chest, the
#: neck on the line from the shoulder centres to the head (these also replace a prediction when
#: their anchors are measured, ``override`` = 1); a hip beside the other hip along the shoulder
#: line (only once it is missing: it ignores the pelvis twisting against the shoulders)
ANCHORS: tuple[tuple[int, int, int, int, int, int], ...] = (
    (JOINT_INDEX["pelvis"], JOINT_INDEX["l_hip"], JOINT_INDEX["r_hip"], JOINT_INDEX["chest"], -1, 1),
    (JOINT_INDEX["neck"], JOINT_INDEX["l_shoulder"], JOINT_INDEX["r_shoulder"], JOINT_INDEX["head"], -1, 1),
    (JOINT_INDEX["r_hip"], JOINT_INDEX["l_hip"], JOINT_INDEX["l_hip"], JOINT_INDEX["r_shoulder"],
     JOINT_INDEX["l_shoulder"], 0),
    (JOINT_INDEX["l_hip"], JOINT_INDEX["r_hip"], JOINT_INDEX["r_hip"], JOINT_INDEX["l_shoulder"],
     JOINT_INDEX["r_shoulder"], 0))
#: default α of each anchor until it is measured (typical proportions: the pelvis joint 0.03 H above
#: the hip centres, the chest 0.15 H above the pelvis — streamer.synth.performer's body, so
#: α = 0.03 / 0.18; the neck ≈ 2 cm above the shoulder line, hips ≈ 0.55 shoulder width). The
#: pelvis wears no marker in the compact layout, so its α (and with it the pelvis–hip lengths of
#: the rigid pelvis, streamer.pose.ikfill) stays this default.
ANCHOR_ALPHA: tuple[float, ...] = (0.165, 0.1, 0.55, 0.55)


class AnchorRatios:
    """α of each anchor: median of the first ``n`` frames with all its joints measured, then fixed."""

    def __init__(self, anchors=ANCHORS, default=ANCHOR_ALPHA, n: int = 30):
        self.anchors = np.asarray(anchors, np.int64).reshape(-1, 6)
        self.default = np.asarray(default, np.float64)
        self.n = int(n)
        self.reset()

    def reset(self) -> None:
        self.samples: list[list[float]] = [[] for _ in self.anchors]
        self.alpha = self.default.copy()

    def update(self, X: np.ndarray, good: np.ndarray) -> np.ndarray:
        for i, (j, a, b, c, d, _) in enumerate(self.anchors):
            if len(self.samples[i]) >= self.n or not good[[j, a, b, c, max(d, 0)]].all():
                continue
            m = 0.5 * (X[a] + X[b])
            v = X[c] - (m if d < 0 else X[d])
            vv = float(v @ v)
            if vv > 1e-6:
                self.samples[i].append(float((X[j] - m) @ v) / vv)
                self.alpha[i] = float(np.median(self.samples[i]))
        return self.alpha


#: typical length of each constraint pair as a fraction of body height (anthropometric tables,
#: Drillis & Contini 1966 / Winter): the weakest prior, for pairs nothing else has measured
NOMINAL_RATIO: dict[tuple[str, str], float] = {
    ("pelvis", "chest"): 0.15, ("chest", "neck"): 0.115, ("neck", "head"): 0.10,
    ("chest", "l_shoulder"): 0.14, ("chest", "r_shoulder"): 0.14,
    ("l_shoulder", "l_elbow"): 0.186, ("r_shoulder", "r_elbow"): 0.186,
    ("l_elbow", "l_hand"): 0.17, ("r_elbow", "r_hand"): 0.17,
    ("pelvis", "l_hip"): 0.065, ("pelvis", "r_hip"): 0.065,
    ("l_hip", "l_knee"): 0.245, ("r_hip", "r_knee"): 0.245, ("l_knee", "l_foot"): 0.246, ("r_knee", "r_foot"): 0.246,
    ("l_shoulder", "r_shoulder"): 0.21, ("l_hip", "r_hip"): 0.11}


def nominal_ratios(pairs: np.ndarray) -> np.ndarray:
    """(C,) nominal length / height of each pair (NaN for unknown pairs and the root)."""
    from streamer.skeleton import JOINT_NAMES
    return np.array([NOMINAL_RATIO.get((JOINT_NAMES[a], JOINT_NAMES[b]), np.nan) if a >= 0 else np.nan
                     for a, b in pairs])


def constraint_pairs(parents=PARENTS, extra=EXTRA_PAIRS) -> np.ndarray:
    """(J + E, 2) int64: ``(parent(j), j)`` per joint (``(-1, 0)`` for the root), then ``extra``."""
    return np.array([(p, j) for j, p in enumerate(parents)] + [tuple(e) for e in extra], np.int64)


class BoneLengths:
    """Robust constraint lengths: median of the first ``n`` good samples per pair, then fixed.

    ``lengths[c]`` is the distance of ``pairs[c]`` (for c < J: the bone parent(c) → c; NaN for
    the root and pairs not yet estimated). A pair that is rarely measured stops collecting
    after ``max_frames`` frames (:meth:`update` calls) once it has an estimate, so every length
    is held fixed from then on.
    """

    def __init__(self, pairs: np.ndarray | None = None, n: int = 30, min_samples: int = 3,
                 max_frames: int = 90, proportions: bool = False):
        self.pairs = constraint_pairs() if pairs is None else np.asarray(pairs, np.int64)
        self.n, self.min_samples, self.max_frames = int(n), int(min_samples), int(max_frames)
        self.proportions = bool(proportions)
        self.nominal = nominal_ratios(self.pairs)
        self.reset()

    def reset(self) -> None:
        self.samples = np.full((len(self.pairs), self.n), np.nan)
        self.count = np.zeros(len(self.pairs), np.int64)
        self.weak = np.full((len(self.pairs), self.n), np.nan)
        self.weak_count = np.zeros(len(self.pairs), np.int64)
        self.lengths = np.full(len(self.pairs), np.nan)
        self.closed = np.zeros(len(self.pairs), bool)
        self.frames = 0

    @property
    def frozen(self) -> bool:
        """Every pair's length is final."""
        return bool(self.closed[self.pairs[:, 0] >= 0].all())

    def update(self, X: np.ndarray, good: np.ndarray) -> np.ndarray:
        """Add the lengths of pairs whose both ends are ``good`` (J,) in ``X`` (J, 3); → lengths."""
        self.frames += 1
        for c, (a, b) in enumerate(self.pairs):
            if a < 0 or self.closed[c]:
                continue
            if good[a] and good[b]:
                self.samples[c, self.count[c]] = np.linalg.norm(X[b] - X[a])
                self.count[c] += 1
                if self.count[c] >= self.min_samples:
                    self.lengths[c] = np.median(self.samples[c, :self.count[c]])
            self.closed[c] = self.count[c] >= self.n or (self.frames >= self.max_frames and
                                                           np.isfinite(self.lengths[c]))
        if self.proportions:
            self._fill_from_proportions()
        return self.lengths

    def _fill_from_proportions(self) -> None:
        """Pairs without any estimate get s × nominal ratio, s = median body height implied by the
        measured pairs (a shoulder seen by one camera only still gets an upper-arm length)."""
        known = (self.count >= self.min_samples) & np.isfinite(self.nominal)
        todo = ~np.isfinite(self.lengths) & np.isfinite(self.nominal)
        if known.sum() >= 3 and todo.any():
            height = float(np.median(self.lengths[known] / self.nominal[known]))
            self.lengths[todo] = height * self.nominal[todo]

    @property
    def weak_only(self) -> np.ndarray:
        """(C,) bool: the length comes from weak samples only (never measured often enough)."""
        return (self.count < self.min_samples) & np.isfinite(self.lengths)

    def update_weak(self, X: np.ndarray, ok: np.ndarray) -> None:
        """Fallback samples from corrected joints (anchored, one-view) for pairs never measured.

        A pair with fewer than ``min_samples`` measured samples takes the median of up to ``n``
        weak ones, so a joint that is (almost) never triangulated (a pelvis hidden behind other
        markers) still gets fixed bone lengths; ``min_samples`` measured samples replace them.
        """
        for c, (a, b) in enumerate(self.pairs):
            if (a < 0 or self.closed[c] or self.count[c] >= self.min_samples or self.weak_count[c] >= self.n
                    or not (ok[a] and ok[b])):
                continue
            self.weak[c, self.weak_count[c]] = np.linalg.norm(X[b] - X[a])
            self.weak_count[c] += 1
            if self.weak_count[c] >= self.min_samples:
                self.lengths[c] = np.median(self.weak[c, :self.weak_count[c]])


def hinge_angles(joints: np.ndarray) -> np.ndarray:
    """Hinge flexion (…, 4) degrees per limb (0 = straight) of joints (…, 16, 3)."""
    out = []
    for l in LIMBS:
        a = joints[..., l.hinge, :] - joints[..., l.root, :]
        b = joints[..., l.end, :] - joints[..., l.hinge, :]
        c = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
        out.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    return np.stack(out, -1)

"""Causal per-frame features of the ``frames`` recogniser (one code path live and in training).

Per frame, in a **body frame**: joints relative to the pelvis, rotated about z so that the
smoothed across-the-body vector (hips + shoulders, right minus left) is the x axis, divided by
the running median of the pelvis–neck length (so a child and an adult, or a performer facing
anywhere, give the same features); optionally each bone first scaled to the training performers'
proportions (:mod:`.proportions`). The pelvis height is measured from the floor estimate, the
running median of the lower foot's height (so the camera's height does not matter).
Streams (one feature block each, the streams of the HMM):

=========  ====================================================================================
``larm``   elbow and hand, and both relative to the shoulder (12)
``rarm``   the same, right (12)
``lleg``   knee and foot, and both relative to the hip (12)
``rleg``   the same, right (12)
``torso``  chest, neck, head, pelvis height (10) + pelvis velocity in the body frame (3)
``hands``  hand − hand, left hand − head, right hand − head (9)
=========  ====================================================================================

Each block is followed by its velocity and acceleration: causal least-squares slopes over the
last ``vel_s`` seconds (the first frame held before the stream starts), in body units per second
× ``VEL_SCALE``. A joint that is missing (NaN) keeps its last value; one never seen sits at the
pelvis. :class:`FrameFeatures` is the stateful ``update(joints) -> features``; :meth:`batch` runs
the very same numba step over a clip.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from streamer.config import dataclass_from_dict
from streamer.errors import SchemaError
from streamer.recognise.frames.kernels import ring_push, ring_slope
from streamer.recognise.frames.proportions import PARENT_ARRAY, canonical_pose, hold_joints
from streamer.skeleton import JOINT_INDEX, N_JOINTS

J = JOINT_INDEX
#: stream name → (root joint, its two child joints) of the limb streams
LIMB_STREAMS = {"larm": ("l_shoulder", ("l_elbow", "l_hand")), "rarm": ("r_shoulder", ("r_elbow", "r_hand")),
                "lleg": ("l_hip", ("l_knee", "l_foot")), "rleg": ("r_hip", ("r_knee", "r_foot"))}
STREAMS = ("larm", "rarm", "lleg", "rleg", "torso", "hands")
#: positional block width of each stream (the torso's pelvis velocity comes on top)
BLOCK = {"larm": 12, "rarm": 12, "lleg": 12, "rleg": 12, "torso": 10, "hands": 9}
N_RAW = sum(BLOCK.values()) + 3           # + accumulated body-frame pelvis displacement
VEL_SCALE = 0.3
MIN_SIZE_M = 0.05                         # a pelvis–neck length below this is no body
MEDIAN_EVERY_S = 0.25                     # the running medians (size, floor, bones) are updated this often


@dataclass(frozen=True)
class FeatureParams:
    """Settings of the per-frame features (stored in the model).

    vel_s [s]: window of the least-squares velocity / acceleration slopes.
    yaw_tau_s [s]: time constant of the facing (yaw) smoothing.
    size_window_s [s]: window of the running medians (pelvis–neck and bone lengths, floor height).
    obs_hz [Hz]: observation rate of the HMMs (every round(fps / obs_hz)-th frame).
    bones: reference proportions (16 bone / pelvis–neck ratios, :mod:`.proportions`) every frame is
    mapped onto; () = the proportions as seen (models from before they existed).
    bone_tolerance: a bone is scaled only to the nearest length within ± this fraction of the
    reference (0 … < 1; 0: to the reference exactly, as models from before it existed).
    """

    vel_s: float = 0.2
    yaw_tau_s: float = 0.633
    size_window_s: float = 4.0
    obs_hz: float = 15.0
    bones: tuple[float, ...] = ()
    bone_tolerance: float = 0.0

    def __post_init__(self) -> None:
        from streamer.errors import ConfigError
        for k, v in asdict(self).items():
            if k not in ("bones", "bone_tolerance") and not (isinstance(v, int | float) and 0 < v <= 1000):
                raise ConfigError(f"feature param {k} = {v!r}", "use a positive number ≤ 1000")
        b = self.bones
        if b and not (len(b) == N_JOINTS and all(isinstance(x, int | float) and 0 <= x <= 10 for x in b)):
            raise ConfigError(f"feature param bones = {b!r}", f"give {N_JOINTS} bone/torso ratios in 0 … 10, or none")
        t = self.bone_tolerance
        if not (isinstance(t, int | float) and 0 <= t < 1):
            raise ConfigError(f"feature param bone_tolerance = {t!r}", "use a fraction in 0 … < 1")

    @classmethod
    def from_dict(cls, d: dict) -> FeatureParams:
        d = {**d, "bones": tuple(d["bones"])} if isinstance(d, dict) and isinstance(d.get("bones"), list) else d
        ranges = {**dict.fromkeys(("vel_s", "yaw_tau_s", "size_window_s", "obs_hz"), (1e-06, 1000.0)),
                  "bone_tolerance": (0.0, 0.999)}
        return dataclass_from_dict(cls, d, "feature param", ranges)

    def to_dict(self) -> dict:
        return {**asdict(self), "bones": list(self.bones)}

    def windows(self, fps: float) -> tuple[int, float, int, int]:
        """(slope window [frames], yaw smoothing factor per frame, size window [frames],
        observation interval λ [frames]) at ``fps``."""
        w = max(2, int(round(self.vel_s * fps)) + 1)
        alpha = 1.0 - np.exp(-1.0 / (self.yaw_tau_s * fps))
        return w, float(alpha), max(1, int(round(self.size_window_s * fps))), max(1, int(round(fps / self.obs_hz)))


def stream_columns() -> list[np.ndarray]:
    """Column indices of each stream in a feature vector (order of :data:`STREAMS`)."""
    out, col = [], 0
    for s in STREAMS:
        n = 3 * BLOCK[s] + (3 if s == "torso" else 0)
        out.append(np.arange(col, col + n))
        col += n
    return out


N_FEATURES = sum(len(c) for c in stream_columns())
_IDX = np.array([J[n] for n in ("pelvis", "chest", "neck", "head", "l_hip", "r_hip", "l_shoulder", "r_shoulder",
                                "l_hand", "r_hand", "l_foot", "r_foot")], np.int64)
_LIMBS = np.array([[J[r], J[a], J[b]] for r, (a, b) in LIMB_STREAMS.values()], np.int64)


@njit(cache=True)
def feature_step(j, fps, alpha, idx, limbs, held, seen, yaw, sizes, st, pel0, ring_r, ring_v, ref, tol, blen, canon,
                 med, out):
    """One frame → ``out`` (N_FEATURES,). ``j`` (16, 3) metres, NaN = missing; the state arrays
    (held (16, 3), seen (16,), yaw (2,), sizes (2, W) pelvis–neck lengths and lower-foot heights of
    the last W frames, st int64 [frames, sizes filled, median interval], med (18,) their medians,
    pel0 (6,) last pelvis + accumulated displacement, rings (w, N_RAW), blen (16, W) bone lengths,
    canon (16, 3) the pose in the reference proportions ``ref`` (16,; all 0: as seen) within the
    relative tolerance ``tol``) are updated in place."""
    P, CH, NE, HE, LHIP, RHIP, LSH, RSH, LHA, RHA = (idx[0], idx[1], idx[2], idx[3], idx[4], idx[5], idx[6],
                                                     idx[7], idx[8], idx[9])
    hold_joints(j, PARENT_ARRAY, held, seen)
    first = st[0] == 0
    # size: running median of the pelvis–neck length; the pose in the reference proportions
    # (with reference proportions the medians are recomputed every st[2] frames, and every frame
    # for the first st[2]; as seen, every frame)
    W = sizes.shape[1]
    slot, filled = st[1] % W, min(st[1] + 1, W)
    canonical = ref[1] > 0.0
    again = not canonical or st[1] < st[2] or st[1] % st[2] == 0
    d = held[NE] - held[P]
    sizes[0, slot] = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    if again:
        med[0] = max(np.median(sizes[0, :filled]), MIN_SIZE_M)
    size = med[0]
    if canonical:
        canonical_pose(held, PARENT_ARRAY, ref, tol, size, blen, slot, filled, again, med[2:], canon)
        h = canon
    else:
        h = held
    sizes[1, slot] = min(h[idx[10], 2], h[idx[11], 2])    # the lower foot
    st[1] += 1
    if again:
        med[1] = np.median(sizes[1, :filled])
    floor = med[1]
    # facing: smoothed (hips + shoulders) across-vector in the ground plane
    ax = h[RHIP, 0] - h[LHIP, 0] + h[RSH, 0] - h[LSH, 0]
    ay = h[RHIP, 1] - h[LHIP, 1] + h[RSH, 1] - h[LSH, 1]
    n = np.sqrt(ax * ax + ay * ay)
    if n > 1e-9:
        ax, ay = ax / n, ay / n
    else:
        ax, ay = 1.0, 0.0
    if first:
        yaw[0], yaw[1] = ax, ay
    else:
        yaw[0] += alpha * (ax - yaw[0])
        yaw[1] += alpha * (ay - yaw[1])
    ang = np.arctan2(yaw[1], yaw[0])
    c, s = np.cos(-ang), np.sin(-ang)
    x = np.empty((j.shape[0], 3))
    for k in range(j.shape[0]):
        dx, dy = h[k, 0] - h[P, 0], h[k, 1] - h[P, 1]
        x[k, 0] = (c * dx - s * dy) / size
        x[k, 1] = (s * dx + c * dy) / size
        x[k, 2] = (h[k, 2] - h[P, 2]) / size
    if not first:   # pelvis displacement in the body frame, accumulated
        dx, dy, dz = held[P, 0] - pel0[0], held[P, 1] - pel0[1], held[P, 2] - pel0[2]
        pel0[3] += (c * dx - s * dy) / size
        pel0[4] += (s * dx + c * dy) / size
        pel0[5] += dz / size
    pel0[:3] = held[P]
    raw = np.empty(ring_r.shape[1])
    col = 0
    for li in range(limbs.shape[0]):
        r, a, b = limbs[li, 0], limbs[li, 1], limbs[li, 2]
        for q in (a, b):
            raw[col:col + 3] = x[q]
            col += 3
        for q in (a, b):
            raw[col:col + 3] = x[q] - x[r]
            col += 3
    for q in (CH, NE, HE):
        raw[col:col + 3] = x[q]
        col += 3
    raw[col] = (held[P, 2] - floor) / size    # pelvis height above the floor estimate
    col += 1
    raw[col:col + 3] = x[LHA] - x[RHA]
    raw[col + 3:col + 6] = x[LHA] - x[HE]
    raw[col + 6:col + 9] = x[RHA] - x[HE]
    col += 9
    raw[col:col + 3] = pel0[3:]
    ring_push(ring_r, raw, first)
    v = np.empty(raw.shape[0])
    ring_slope(ring_r, v)
    v *= fps * 0.3
    ring_push(ring_v, v, first)
    acc = np.empty(raw.shape[0])
    ring_slope(ring_v, acc)
    acc *= fps * 0.3
    # out: per stream [block, velocity, acceleration] (+ pelvis velocity after the torso's)
    o, c0 = 0, 0
    for w in (12, 12, 12, 12, 10, 9):
        for arr in (raw, v, acc):
            out[o:o + w] = arr[c0:c0 + w]
            o += w
        if w == 10:
            out[o:o + 3] = v[col:col + 3]
            o += 3
        c0 += w
    st[0] += 1


@njit(cache=True)
def feature_batch(joints, fps, alpha, idx, limbs, held, seen, yaw, sizes, st, pel0, ring_r, ring_v, ref, tol, blen,
                  canon, med, out):
    """:func:`feature_step` over every frame of ``joints`` (T, 16, 3) → ``out`` (T, N_FEATURES)."""
    for t in range(joints.shape[0]):
        feature_step(joints[t], fps, alpha, idx, limbs, held, seen, yaw, sizes, st, pel0, ring_r, ring_v, ref, tol,
                     blen, canon, med, out[t])


def joints_array(joints, shape: tuple, where: str) -> np.ndarray:
    """``joints`` as float64 of ``shape`` (None: any length), or SchemaError naming ``where``
    (never a reshape: a transposed (3, 16) frame used to become wrong joints without a word)."""
    try:
        j = np.ascontiguousarray(joints, np.float64)
    except (TypeError, ValueError):
        j = None
    if j is None or j.ndim != len(shape) or any(w is not None and w != n for w, n in zip(shape, j.shape)):
        want = "(T, 16, 3)" if len(shape) == 3 else "(16, 3)"
        raise SchemaError(f"{where}: joints must be {want} metres, got {'not numbers' if j is None else f'shape {j.shape}'}",
                          "joints in JOINT_NAMES order, NaN = missing (one frame is joints[t] of a (T, 16, 3) clip)")
    return j


class FrameFeatures:
    """``update(joints (16, 3) m) -> (N_FEATURES,)``, ``reset()``; :meth:`batch` for clips.

    ``fps``: the frame rate of the stream (the model's). ``batch`` continues from the current
    state exactly as successive ``update`` calls would (it is the same numba step)."""

    def __init__(self, fps: float, params: FeatureParams | None = None):
        self.fps = float(fps)
        self.params = params or FeatureParams()
        self.w, self.alpha, self.size_w, self.lam = self.params.windows(self.fps)
        self.ref = np.asarray(self.params.bones or np.zeros(N_JOINTS), np.float64)
        self.reset()

    def reset(self) -> None:
        self.held = np.zeros((N_JOINTS, 3))
        self.seen = np.zeros(N_JOINTS, np.bool_)
        self.yaw = np.zeros(2)
        self.sizes = np.zeros((2, self.size_w))
        self.st = np.array([0, 0, max(1, int(round(MEDIAN_EVERY_S * self.fps)))], np.int64)
        self.pel0 = np.zeros(6)
        self.ring_r = np.zeros((self.w, N_RAW))
        self.ring_v = np.zeros((self.w, N_RAW))
        self.blen = np.zeros((N_JOINTS, self.size_w))
        self.canon = np.zeros((N_JOINTS, 3))
        self.med = np.zeros(2 + N_JOINTS)

    @property
    def n_frames(self) -> int:
        return int(self.st[0])

    def _state(self):
        return (self.fps, self.alpha, _IDX, _LIMBS, self.held, self.seen, self.yaw, self.sizes, self.st,
                self.pel0, self.ring_r, self.ring_v, self.ref, float(self.params.bone_tolerance), self.blen,
                self.canon, self.med)

    def update(self, joints: np.ndarray) -> np.ndarray:
        out = np.empty(N_FEATURES)
        feature_step(joints_array(joints, (N_JOINTS, 3), "FrameFeatures.update"), *self._state(), out)
        return out

    def batch(self, joints: np.ndarray) -> np.ndarray:
        """(T, 16, 3) → (T, N_FEATURES), continuing the stream."""
        j = joints_array(joints, (None, N_JOINTS, 3), "FrameFeatures.batch")
        out = np.empty((len(j), N_FEATURES))
        feature_batch(j, *self._state(), out)
        return out


def clip_features(joints: np.ndarray, fps: float, params: FeatureParams | None = None) -> np.ndarray:
    """Per-frame features of one clip from a fresh stream, (T, N_FEATURES)."""
    return FrameFeatures(fps, params).batch(joints)


def observation_frames(n: int, lam: int) -> np.ndarray:
    """Frames (of a stream starting at frame 0) that are HMM observations: λ−1, 2λ−1, …"""
    return np.arange(lam - 1, n, lam)

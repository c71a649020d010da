"""Body proportions of the ``frames`` features: every performer mapped onto the training performers'.

A child's legs are shorter for its torso than an adult's, its head larger; two data sets also
place the Kinect/mocap joints differently (a hip joint 0.26 or 0.49 pelvis–neck lengths from the
pelvis). Dividing by the torso length alone leaves those differences in every position feature.
With reference proportions (``FeatureParams.bones``: per joint, the length of the bone to its
parent over the pelvis–neck length, the median of the training clips), each frame is rebuilt
from the pelvis outwards with every bone kept in its direction and scaled from its running median
length to the reference length (:func:`canonical_pose`, inside the per-frame feature step). A
performer's features then no longer depend on their proportions, only on how they move.

With a tolerance (``FeatureParams.bone_tolerance``, 0.1 for new models) a bone is scaled only as
far as the nearest length within ± that fraction of the reference: most bones of most adults
(per-subject medians of MSR, UTKinect and HDM05 lie within 0.81–1.19 of their set's, most within
± 10 %) are left as seen, and a child's thighs are lengthened to 0.9 of the reference.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.skeleton import JOINT_INDEX, N_JOINTS, PARENTS

#: parent of each joint (−1: the pelvis), as an array for the kernels; parents come before children
PARENT_ARRAY = np.array(PARENTS, np.int64)
_NECK = JOINT_INDEX["neck"]
MIN_BONE_M = 1e-3            # a bone whose median length is below this is left as it is


def bone_ratios(joints: np.ndarray) -> np.ndarray:
    """(16,) median length of each joint's bone to its parent over the median pelvis–neck length of
    one clip (joints (T, 16, 3) m, NaN = missing); NaN where unknown, 0 for the pelvis."""
    j = np.asarray(joints, np.float64)
    out = np.full(N_JOINTS, np.nan)
    torso = _median_length(j[:, _NECK] - j[:, 0])
    if not torso > MIN_BONE_M:
        return out
    out[0] = 0.0
    for c, p in enumerate(PARENTS):
        if p >= 0:
            out[c] = _median_length(j[:, c] - j[:, p]) / torso
    return out


def _median_length(d: np.ndarray) -> float:
    n = np.linalg.norm(d, axis=-1)
    n = n[np.isfinite(n)]
    return float(np.median(n)) if len(n) else float("nan")


def reference_bones(clips) -> tuple[float, ...]:
    """Reference proportions of the training ``clips`` (each has ``.joints``): the median of their
    :func:`bone_ratios`, as the 16-tuple ``FeatureParams.bones`` takes; () when no clip has a torso."""
    r = np.array([bone_ratios(c.joints) for c in clips]) if clips else np.zeros((0, N_JOINTS))
    ok = np.isfinite(r).all(1)
    if not ok.any():
        return ()
    return tuple(round(float(x), 4) for x in np.median(r[ok], axis=0))


@njit(cache=True)
def canonical_pose(held, parents, ref, tol, size, blen, slot, filled, again, bmed, out):
    """``held`` (16, 3) m → ``out`` (16, 3): from the pelvis outwards, each bone in its direction,
    scaled from its running median length to the nearest length within ``ref[c] × size × (1 ± tol)``
    (``size``: the running median pelvis–neck length; ``tol`` 0: to the reference exactly).
    ``blen`` (16, W): the ring of bone lengths; this frame's go into column ``slot``; ``bmed`` (16,)
    their medians over the first ``filled`` columns, recomputed when ``again``."""
    out[0] = held[0]
    for c in range(1, held.shape[0]):
        p = parents[c]
        d0, d1, d2 = held[c, 0] - held[p, 0], held[c, 1] - held[p, 1], held[c, 2] - held[p, 2]
        blen[c, slot] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if again:
            bmed[c] = np.median(blen[c, :filled])
        k = 1.0
        if bmed[c] > MIN_BONE_M:
            t = ref[c] * size
            k = min(max(bmed[c], t * (1.0 - tol)), t * (1.0 + tol)) / bmed[c]
        out[c, 0] = out[p, 0] + k * d0
        out[c, 1] = out[p, 1] + k * d1
        out[c, 2] = out[p, 2] + k * d2


@njit(cache=True)
def hold_joints(j, parents, held, seen):
    """This frame's joints ``j`` (16, 3) m (NaN = missing) into ``held`` (16, 3): a seen joint at its
    position; a missing one moved with its parent, so it keeps its last offset from it (a hand the
    sensor lost goes on following the arm; a missing pelvis stays where it was, and with it a
    wholly missing frame: every joint at its last position); a joint never seen yet at the pelvis
    (the origin while that is unseen too); ``seen`` (16,) bool, set once a joint has been seen."""
    moved = np.zeros((j.shape[0], 3))
    for k in range(j.shape[0]):
        p = parents[k]
        if np.isfinite(j[k, 0]) and np.isfinite(j[k, 1]) and np.isfinite(j[k, 2]):
            for m in range(3):
                moved[k, m] = j[k, m] - held[k, m] if seen[k] else 0.0
                held[k, m] = j[k, m]
            seen[k] = True
        elif p >= 0:
            for m in range(3):
                moved[k, m] = moved[p, m]
                held[k, m] += moved[p, m]
    for k in range(j.shape[0]):
        if not seen[k]:
            for m in range(3):
                held[k, m] = held[0, m] if seen[0] else 0.0


"""Per-frame limb kinematics of the online segmentation (numba kernels): the limb-local
upper/lower-limb vectors (seed §3.3.1), the limb speed and its online extrema.

Called by :func:`streamer.segment.step.limb_step`; :func:`limb_frame_point` also by the
evaluation tools (the seed's offline plane segmentation of the ground truth).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.segment.state import (
    FP_FALL,
    FP_RISE,
    FP_V_MARGIN,
    FS_EXT_V,
    FS_MAX_V,
    FS_MIN_V,
    FS_SEEK_MAX,
    IS_EXT_KIND,
    IS_EXT_T,
    IS_MAX_T,
    IS_MIN_T,
)
from streamer.skeleton import CHEST, L_HIP, L_SHOULDER, NECK, R_HIP, R_SHOULDER


@njit(cache=True)
def _finite(joints, j):
    return np.isfinite(joints[j, 0]) and np.isfinite(joints[j, 1]) and np.isfinite(joints[j, 2])


@njit(cache=True)
def limb_frame_point(joints, root, hinge, end, out):
    """Limb-local vectors in the limb's parent frame (seed §3.3.1: the root joint's local
    coordinate system). Writes ``out[0]`` = p = hinge − root, ``out[1]`` = end − hinge (m).

    Arms (root = a shoulder): x across the shoulders (r → l), z up the thoracic spine
    (chest → neck), y = z × x. Legs (root = a hip): x across the hips (r → l), z = world up
    orthogonalised (the pelvis does not tilt with the spine), y = z × x. Both equal
    :func:`streamer.skeleton.torso_frame` for an upright pose. Returns False if a needed
    joint (arms: both shoulders, chest, neck; legs: both hips; the limb's three) is not
    finite or the frame is degenerate. ``joints`` (16, 3) float64 m, ``out`` (≥ 2, ≥ 3).
    """
    arm = root in (L_SHOULDER, R_SHOULDER)
    ja, jb = (L_SHOULDER, R_SHOULDER) if arm else (L_HIP, R_HIP)
    if not (_finite(joints, ja) and _finite(joints, jb) and _finite(joints, root)
            and _finite(joints, hinge) and _finite(joints, end)):
        return False
    if arm:
        if not (_finite(joints, NECK) and _finite(joints, CHEST)):
            return False
        z0 = joints[NECK, 0] - joints[CHEST, 0]
        z1 = joints[NECK, 1] - joints[CHEST, 1]
        z2 = joints[NECK, 2] - joints[CHEST, 2]
    else:
        z0, z1, z2 = 0.0, 0.0, 1.0
    nz = np.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    if nz < 1e-9:
        return False
    z0, z1, z2 = z0 / nz, z1 / nz, z2 / nz
    a0 = joints[ja, 0] - joints[jb, 0]
    a1 = joints[ja, 1] - joints[jb, 1]
    a2 = joints[ja, 2] - joints[jb, 2]
    dz = a0 * z0 + a1 * z1 + a2 * z2
    x0, x1, x2 = a0 - dz * z0, a1 - dz * z1, a2 - dz * z2
    nx = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if nx < 1e-6 * max(np.sqrt(a0 * a0 + a1 * a1 + a2 * a2), 1e-9):
        return False
    x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    for r in range(2):
        i, j = (hinge, root) if r == 0 else (end, hinge)
        v0 = joints[i, 0] - joints[j, 0]
        v1 = joints[i, 1] - joints[j, 1]
        v2 = joints[i, 2] - joints[j, 2]
        out[r, 0] = x0 * v0 + x1 * v1 + x2 * v2
        out[r, 1] = y0 * v0 + y1 * v1 + y2 * v2
        out[r, 2] = z0 * v0 + z1 * v1 + z2 * v2
    return True


@njit(cache=True)
def norm3(v):
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit(cache=True)
def store_units(p, low, hist_u, r):
    """Unit upper- and lower-limb vectors into ``hist_u[r]`` (H, 6) (zeros for a null vector)."""
    nu = norm3(p)
    nl = norm3(low)
    for c in range(3):
        hist_u[r, c] = p[c] / nu if nu > 1e-9 else 0.0
        hist_u[r, 3 + c] = low[c] / nl if nl > 1e-9 else 0.0


@njit(cache=True)
def limb_speed(p, low, n, h, hist_u):
    """Speed (rad per frame) of the unit upper- and lower-limb vectors at frame count n − h:
    the sum of the two vectors' central Savitzky–Golay derivative magnitudes over the window
    [n − 2h, n] (weights j / Σj², j = −h..h). Stores this frame's unit vectors in ``hist_u``
    (H, 6) at row n % H. Returns −1 until 2h + 1 frames exist."""
    H = hist_u.shape[0]
    store_units(p, low, hist_u, n % H)
    if n < 2 * h:
        return -1.0
    den = 0.0
    for j in range(1, h + 1):
        den += 2.0 * j * j
    v = 0.0
    for g in range(2):
        su = 0.0
        for c in range(3):
            acc = 0.0
            for j in range(1, h + 1):
                acc += j * (hist_u[(n - h + j) % H, 3 * g + c] - hist_u[(n - h - j) % H, 3 * g + c])
            acc /= den
            su += acc * acc
        v += np.sqrt(su)
    return v


@njit(cache=True)
def speed_track(v, t, ib, fb, hist_v):
    """Online extrema of the limb speed ``v`` (rad/s) at frame count ``t`` with hysteresis.

    A minimum is confirmed once the speed rises above min + max(margin, (rise − 1)·min), a
    maximum once it falls below max − max(margin, (1 − fall)·max); extrema alternate.
    Returns True on a confirmation: ``ib[IS_EXT_KIND]`` = 0 (min) / 1 (max),
    ``ib[IS_EXT_T]`` its frame count, ``fb[FS_EXT_V]`` its speed. Writes hist_v[t % H] = v.
    ``ib``, ``fb``: the limb's buffers (:mod:`streamer.segment.state`).
    """
    hist_v[t % hist_v.shape[0]] = v
    if fb[FS_SEEK_MAX] == 0.0:
        if v < fb[FS_MIN_V]:
            fb[FS_MIN_V] = v
            ib[IS_MIN_T] = t
        mn = fb[FS_MIN_V]
        if v > mn + max(fb[FP_V_MARGIN], (fb[FP_RISE] - 1.0) * mn):
            ib[IS_EXT_KIND] = 0
            ib[IS_EXT_T] = ib[IS_MIN_T]
            fb[FS_EXT_V] = mn
            fb[FS_SEEK_MAX] = 1.0
            fb[FS_MAX_V] = v
            ib[IS_MAX_T] = t
            return True
    else:
        if v > fb[FS_MAX_V]:
            fb[FS_MAX_V] = v
            ib[IS_MAX_T] = t
        mx = fb[FS_MAX_V]
        if v < mx - max(fb[FP_V_MARGIN], (1.0 - fb[FP_FALL]) * mx):
            ib[IS_EXT_KIND] = 1
            ib[IS_EXT_T] = ib[IS_MAX_T]
            fb[FS_EXT_V] = mx
            fb[FS_SEEK_MAX] = 0.0
            fb[FS_MIN_V] = v
            ib[IS_MIN_T] = t
            return True
    return False

"""The per-frame hot path of one limb's online segmentation: one numba kernel per frame.

:func:`limb_step` does, for one skeleton frame (seed §3.2, DESIGN §4.3 steps 1–4):
limb-local frame (the root's parent: upper torso for arms, pelvis for legs) → upper-limb
vector p(t) → greedy plane test against the open plane (close it on exit, minus its k last
points) → θ_root (rotation of the upper-limb vector about the plane normal, accumulated frame
to frame) and θ_hinge → causal low-pass (2nd-order Butterworth) and causal de-mean (EMA) →
RLS AR(2) with forgetting (eq. 3.2–3.3) → d(t) = mean((A(t) − A(t−1))²) → 1-D RLS smoothing
s(t) → peak confirmed ``peak_lag`` frames after it; and the limb speed and its extrema
(:mod:`streamer.segment.kinematics`). Rare work (plane refinement/merge, segment fits)
happens in Python on the events it returns. All state lives in the preallocated buffers of
:class:`streamer.segment.state.LimbState` (no allocation per frame); the slot names are
that module's.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.segment.kinematics import limb_frame_point, limb_speed, norm3, speed_track, store_units
from streamer.segment.planes import N_SUMS, plane_from_scatter, point_plane_distance, scatter_add
from streamer.segment.rls import rls1_update, rls_update
from streamer.segment.state import (
    F_CLOSED_S,
    F_P,
    F_PHI,
    F_PLANE_S,
    F_RING,
    F_THETA,
    F_TMP3,
    F_VEC,
    F_WORK,
    F_Y,
    FP_A_MEAN,
    FP_A_SMEAN,
    FP_BIQUAD,
    FP_D_TH,
    FP_FPS,
    FP_LAM,
    FP_LAM_D,
    FP_MIN_SPREAD,
    FP_PEAK_FLOOR,
    FP_PEAK_REL,
    FP_TRACE_MAX,
    FS_BIQUAD_Z,
    FS_CROSS_EMA,
    FS_D,
    FS_EIG,
    FS_MEAN,
    FS_MIN_V,
    FS_NORMAL,
    FS_PLANE,
    FS_RLS1,
    FS_S_MEAN,
    FS_SEEK_MAX,
    FS_THETA_PREV,
    FS_THETA_ROOT,
    FS_U_PREV,
    FS_Y1,
    FS_Y2,
    H_P,
    H_S,
    H_U,
    H_V,
    H_X,
    IP_HISTORY,
    IP_K,
    IP_M,
    IP_N_MERGE,
    IP_PEAK_LAG,
    IP_SG_HALF,
    IS_EXIT_A,
    IS_EXIT_B,
    IS_HAVE_NORMAL,
    IS_MERGE_PENDING,
    IS_N,
    IS_OWN,
    IS_PEAK_T,
    IS_PLANE_START,
    IS_RING_POS,
)

#: event bits returned by limb_step: joints missing (nothing else happened), the open plane
#: closed, a plane merge test is due, a peak of s(t) confirmed, a speed extremum confirmed
EV_MISSING, EV_EXIT, EV_MERGE_DUE, EV_PEAK, EV_VEXT = 1, 2, 4, 8, 16


@njit(cache=True)
def limb_step(joints, root, hinge, end, ib, fb, hist):
    """Process one frame of one limb. Returns an event bit mask (EV_*).

    ``joints`` (16, 3) float64 metres (world); ``root``, ``hinge``, ``end`` its joint indices;
    ``ib``, ``fb``, ``hist``: the limb's buffers (:class:`streamer.segment.state.LimbState`).
    On EV_EXIT the closed plane's scatter (its k last points removed) is in the ``F_CLOSED_S``
    slots, ``ib[IS_EXIT_A]`` is its first point and ``ib[IS_EXIT_B]`` the boundary (frame
    counts); on EV_PEAK, ``ib[IS_PEAK_T]`` is the peak's frame count. The frame's count is
    ``ib[IS_N]`` before the call; ``hist`` rows are indexed count % H.
    """
    vec = fb[F_VEC:F_VEC + 6].reshape((2, 3))
    if not limb_frame_point(joints, root, hinge, end, vec):
        return EV_MISSING
    ev = 0
    n = ib[IS_N]
    H = ib[IP_HISTORY]
    m, k = ib[IP_M], ib[IP_K]
    p = vec[0]
    low = vec[1]
    plane_s = fb[F_PLANE_S:F_PLANE_S + N_SUMS]
    ring = fb[F_RING:].reshape(((fb.shape[0] - F_RING) // 3, 3))
    plane = fb[FS_PLANE:FS_PLANE + 4]
    eig = fb[FS_EIG:FS_EIG + 3]
    # ---- 1. greedy plane segmentation (seed §3.2.1.1, step 1) ----
    determined = False
    if plane_s[0] >= 3:
        plane_from_scatter(plane_s, plane, eig)
        determined = np.sqrt(max(eig[1], 0.0)) >= fb[FP_MIN_SPREAD]
    if ib[IS_OWN] >= m and determined and point_plane_distance(plane, p) > fb[FP_D_TH]:
        # close S'_j without its last k points (transition frames), start S_{j+1} at p_i
        closed_s = fb[F_CLOSED_S:F_CLOSED_S + N_SUMS]
        closed_s[:] = plane_s
        kk = min(k, ib[IS_OWN] - 1)
        for j in range(kk):
            r = (ib[IS_RING_POS] - 1 - j) % ring.shape[0]
            scatter_add(closed_s, ring[r], -1.0)
        if ib[IS_MERGE_PENDING] == 1:
            ev |= EV_MERGE_DUE  # merge test of the previous plane with this short one first
        ib[IS_EXIT_B] = n - kk
        ib[IS_EXIT_A] = ib[IS_PLANE_START]
        plane_s[:] = 0.0
        ib[IS_OWN] = 0
        ib[IS_PLANE_START] = n
        ib[IS_MERGE_PENDING] = 1
        ev |= EV_EXIT
        determined = False
    scatter_add(plane_s, p, 1.0)
    ib[IS_OWN] += 1
    ring[ib[IS_RING_POS] % ring.shape[0]] = p
    ib[IS_RING_POS] = (ib[IS_RING_POS] + 1) % ring.shape[0]
    if ib[IS_MERGE_PENDING] == 1 and ib[IS_OWN] == ib[IP_N_MERGE] and (ev & EV_EXIT) == 0:
        ev |= EV_MERGE_DUE
        ib[IS_MERGE_PENDING] = 0
    hr = n % H
    hist[hr, H_P:H_P + 3] = p
    hist_u = hist[:, H_U:H_U + 6]
    if fb[FP_FPS] > 0.0:
        if n == 0:
            fb[FS_SEEK_MAX] = 0.0
            fb[FS_MIN_V] = np.inf
        hw = ib[IP_SG_HALF]
        v = limb_speed(p, low, n, hw, hist_u)
        if v >= 0.0 and speed_track(v * fb[FP_FPS], n - hw, ib, fb, hist[:, H_V]):
            ev |= EV_VEXT
    else:  # unit vectors are still kept for the segment descriptor
        store_units(p, low, hist_u, hr)
    # ---- 3. angles: θ_hinge = ∠(upper, lower); θ_root about the plane normal ----
    nu = norm3(p)
    nl = norm3(low)
    cr = fb[F_TMP3:F_TMP3 + 3]
    th_h = 0.0
    if nu > 1e-9 and nl > 1e-9:
        cr[0] = p[1] * low[2] - p[2] * low[1]
        cr[1] = p[2] * low[0] - p[0] * low[2]
        cr[2] = p[0] * low[1] - p[1] * low[0]
        th_h = np.arctan2(norm3(cr), p[0] * low[0] + p[1] * low[1] + p[2] * low[2])
    up = fb[FS_U_PREV:FS_U_PREV + 3]
    nm = fb[FS_NORMAL:FS_NORMAL + 3]
    xc = fb[FS_CROSS_EMA:FS_CROSS_EMA + 3]
    if n > 0 and nu > 1e-9:
        u0, u1, u2 = p[0] / nu, p[1] / nu, p[2] / nu
        c0 = up[1] * u2 - up[2] * u1
        c1 = up[2] * u0 - up[0] * u2
        c2 = up[0] * u1 - up[1] * u0
        sg = 1.0 if c0 * xc[0] + c1 * xc[1] + c2 * xc[2] >= 0.0 else -1.0
        xc[0] = 0.9 * xc[0] + sg * c0
        xc[1] = 0.9 * xc[1] + sg * c1
        xc[2] = 0.9 * xc[2] + sg * c2
        if determined:
            a0, a1, a2 = plane[0], plane[1], plane[2]
        else:
            a0, a1, a2 = xc[0], xc[1], xc[2]
        na = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if na > 1e-12:
            a0, a1, a2 = a0 / na, a1 / na, a2 / na
            if ib[IS_HAVE_NORMAL] == 1 and a0 * nm[0] + a1 * nm[1] + a2 * nm[2] < 0.0:
                a0, a1, a2 = -a0, -a1, -a2
            nm[0], nm[1], nm[2] = a0, a1, a2
            ib[IS_HAVE_NORMAL] = 1
        if ib[IS_HAVE_NORMAL] == 1:
            # rotation about n taking the projection of u(t−1) to that of u(t)
            d0 = up[0] * nm[0] + up[1] * nm[1] + up[2] * nm[2]
            d1 = u0 * nm[0] + u1 * nm[1] + u2 * nm[2]
            b00, b01, b02 = up[0] - d0 * nm[0], up[1] - d0 * nm[1], up[2] - d0 * nm[2]
            b10, b11, b12 = u0 - d1 * nm[0], u1 - d1 * nm[1], u2 - d1 * nm[2]
            x0 = b01 * b12 - b02 * b11
            x1 = b02 * b10 - b00 * b12
            x2 = b00 * b11 - b01 * b10
            fb[FS_THETA_ROOT] += np.arctan2(x0 * nm[0] + x1 * nm[1] + x2 * nm[2],
                                            b00 * b10 + b01 * b11 + b02 * b12)
    if nu > 1e-9:
        up[0], up[1], up[2] = p[0] / nu, p[1] / nu, p[2] / nu
    # ---- 4. low-pass (biquad, DF2T), causal de-mean, RLS AR(2) ----
    b0, b1, b2 = fb[FP_BIQUAD], fb[FP_BIQUAD + 1], fb[FP_BIQUAD + 2]
    a1_, a2_ = fb[FP_BIQUAD + 3], fb[FP_BIQUAD + 4]
    y = fb[F_Y:F_Y + 2]
    for c in range(2):
        xv = fb[FS_THETA_ROOT] if c == 0 else th_h
        o = FS_BIQUAD_Z + 2 * c
        if n == 0:  # steady state for a constant input xv
            fb[o + 1] = (b2 - a2_) * xv
            fb[o] = (b1 - a1_) * xv + fb[o + 1]
            fb[FS_MEAN + c] = xv
        yv = b0 * xv + fb[o]
        fb[o] = b1 * xv - a1_ * yv + fb[o + 1]
        fb[o + 1] = b2 * xv - a2_ * yv
        fb[FS_MEAN + c] += fb[FP_A_MEAN] * (yv - fb[FS_MEAN + c])
        y[c] = yv - fb[FS_MEAN + c]
    hist[hr, H_X] = y[0]
    hist[hr, H_X + 1] = y[1]
    dval = 0.0
    if n >= 2:
        theta = fb[F_THETA:F_THETA + 8].reshape((4, 2))
        phi = fb[F_PHI:F_PHI + 4]
        phi[0], phi[1] = fb[FS_Y1], fb[FS_Y1 + 1]
        phi[2], phi[3] = fb[FS_Y2], fb[FS_Y2 + 1]
        rls_update(theta, fb[F_P:F_P + 16].reshape((4, 4)), phi, y, fb[FP_LAM], fb[FP_TRACE_MAX],
                   fb[F_WORK:F_WORK + 4])
        # d(t) = (1/mn) Σ |A(t) − A(t−1)|²  (seed step 3, MSE matrix norm)
        for i in range(4):
            for c in range(2):
                dd = theta[i, c] - fb[FS_THETA_PREV + 2 * i + c]
                dval += dd * dd
                fb[FS_THETA_PREV + 2 * i + c] = theta[i, c]
        dval /= 8.0
    fb[FS_Y2], fb[FS_Y2 + 1] = fb[FS_Y1], fb[FS_Y1 + 1]
    fb[FS_Y1], fb[FS_Y1 + 1] = y[0], y[1]
    fb[FS_D] = dval
    s = rls1_update(fb[FS_RLS1:FS_RLS1 + 2], dval, fb[FP_LAM_D]) if n >= 4 else 0.0
    hist[hr, H_S] = s
    fb[FS_S_MEAN] += fb[FP_A_SMEAN] * (s - fb[FS_S_MEAN])
    # ---- peak of s confirmed L frames later (online local maximum) ----
    L = ib[IP_PEAK_LAG]
    t0 = n - L
    if t0 >= 4 + L:
        v = hist[t0 % H, H_S]
        ok = v > fb[FP_PEAK_FLOOR] and v > fb[FP_PEAK_REL] * fb[FS_S_MEAN]
        j = 1
        while ok and j <= L:
            if hist[(t0 - j) % H, H_S] >= v or hist[(t0 + j) % H, H_S] > v:
                ok = False
            j += 1
        if ok:
            ib[IS_PEAK_T] = t0
            ev |= EV_PEAK
    ib[IS_N] = n + 1
    return ev

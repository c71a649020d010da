"""The per-frame hot path of one limb's online segmentation: one numba kernel per frame.

:func:`limb_step` does, for one skeleton frame (seed §3.2, DESIGN §4.3 steps 1–4):
limb-local frame (the root's parent: upper torso for arms, pelvis for legs) → upper-limb vector p(t) → greedy plane test against the
open plane (close it on exit, minus its k last points) → θ_root (rotation of the upper-limb
vector about the plane normal, accumulated frame to frame) and θ_hinge → causal low-pass
(2nd-order Butterworth) and causal de-mean (EMA) → RLS AR(2) with forgetting (eq. 3.2–3.3) →
d(t) = mean((A(t) − A(t−1))²) → 1-D RLS smoothing s(t) → peak confirmed ``peak_lag`` frames
after it. Rare work (plane refinement/merge, segment fits) happens in Python on the events
it returns. All state lives in preallocated arrays (no allocation per frame).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.segment.planes import N_SUMS, plane_from_scatter, point_plane_distance, scatter_add
from streamer.segment.rls import rls1_update, rls_update

# event bits returned by limb_step
EV_MISSING, EV_EXIT, EV_MERGE_DUE, EV_PEAK, EV_VEXT = 1, 2, 4, 8, 16

# float params (fp)
FP_DTH, FP_SPREAD, FP_LAM, FP_LAMD, FP_TRMAX, FP_FLOOR, FP_REL, FP_AMEAN, FP_ASMEAN, FP_BQ, FP_DELTA = (
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 14)
FP_VMARGIN, FP_RISE, FP_FALL, FP_FPS = 21, 22, 24, 25
N_FP = 26
# int params (ip)
IP_M, IP_K, IP_NMERGE, IP_LAG, IP_H, IP_SGH = 0, 1, 2, 3, 4, 5
N_IP = 6
# int state (ist)
IS_N, IS_OWN, IS_PENDING, IS_RING, IS_PEAK, IS_PSTART, IS_HAVE_N, IS_EXIT_B, IS_EXIT_A = (
    0, 1, 2, 3, 4, 5, 6, 7, 8)
IS_MNT, IS_MXT, IS_EXT_K, IS_EXT_T = 9, 10, 11, 12
N_IS = 15
# float state (fst)
FS_TH, FS_UP, FS_NM, FS_BQ, FS_MEAN, FS_Z1, FS_Z2, FS_SD, FS_SMEAN, FS_PREV, FS_D, FS_S = (
    0, 1, 4, 7, 11, 13, 15, 17, 19, 20, 28, 29)
FS_CROSS, FS_PLANE, FS_EIG = 30, 33, 37
FS_MODE, FS_EXT_V, FS_MN, FS_MX = 58, 59, 60, 61
N_FS = 62

# packed layout (one float64, one int64 buffer and one (H, 13) history per limb; the kernel is
# called with 7 arguments instead of 21 — numba's per-argument dispatch cost dominates otherwise)
F_FP, F_FS, F_PS, F_CS, F_TH, F_P, F_WORK, F_SCR, F_RING = 0, 26, 88, 98, 108, 116, 132, 136, 156
I_IP, I_IS = 0, 6
H_P, H_X, H_S, H_U, H_V, H_COLS = 0, 3, 5, 6, 12, 13


def fbuf_size(k: int) -> int:
    return F_RING + 3 * (max(k, 1) + 1)


@njit(cache=True)
def limb_frame_point(joints, root, hinge, end, out):
    """Limb-local vectors in the limb's parent frame (seed §3.3.1: the root joint's local
    coordinate system). Writes ``out[0]`` = p = hinge − root, ``out[1]`` = end − hinge.

    Arms (root = a shoulder): x across the shoulders (r → l), z up the thoracic spine
    (chest → neck), y = z × x. Legs (root = a hip): x across the hips (r → l), z = world up
    orthogonalised (the pelvis does not tilt with the spine), y = z × x. Both equal
    :func:`streamer.skeleton.torso_frame` for an upright pose. Returns False if a needed
    joint is not finite or the frame is degenerate.
    """
    arm = root == 4 or root == 7
    if arm:
        ja, jb, zt, zb = 4, 7, 2, 1  # l_shoulder, r_shoulder, neck, chest
    else:
        ja, jb, zt, zb = 10, 13, 2, 0  # l_hip, r_hip (z from world up; spine as fallback)
    for j in (ja, jb, zt, zb, root, hinge, end):
        for c in range(3):
            if not np.isfinite(joints[j, c]):
                return False
    if arm:
        z0 = joints[zt, 0] - joints[zb, 0]
        z1 = joints[zt, 1] - joints[zb, 1]
        z2 = joints[zt, 2] - joints[zb, 2]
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
def _norm3(v):
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit(cache=True)
def limb_speed(p, low, n, h, hist_u):
    """Speed (rad/s · τ, i.e. per frame) of the unit upper- and lower-limb vectors at frame
    n − h: the sum of the two vectors' central Savitzky–Golay derivative magnitudes over the
    window [n − 2h, n] (weights j / Σj², j = −h..h). Stores this frame's unit vectors in
    ``hist_u`` (H, 6) at row n % H. Returns −1 until 2h + 1 frames exist."""
    H = hist_u.shape[0]
    r = n % H
    nu = _norm3(p)
    nl = _norm3(low)
    for c in range(3):
        hist_u[r, c] = p[c] / nu if nu > 1e-9 else 0.0
        hist_u[r, 3 + c] = low[c] / nl if nl > 1e-9 else 0.0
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
def speed_track(v, t, fp, ist, fst, hist_v):
    """Online extrema of the limb speed ``v`` (rad/s) at frame count ``t`` with hysteresis.

    A minimum is confirmed once the speed rises above min + max(margin, (rise − 1)·min), a
    maximum once it falls below max − max(margin, (1 − fall)·max); extrema alternate.
    Returns True on a confirmation: ist[IS_EXT_K] = 0 (min) / 1 (max), ist[IS_EXT_T] its
    frame count, fst[FS_EXT_V] its speed. Writes hist_v[t % H] = v.
    """
    hist_v[t % hist_v.shape[0]] = v
    if fst[FS_MODE] == 0.0:  # seeking a minimum
        if v < fst[FS_MN]:
            fst[FS_MN] = v
            ist[IS_MNT] = t
        mn = fst[FS_MN]
        if v > mn + max(fp[FP_VMARGIN], (fp[FP_RISE] - 1.0) * mn):
            ist[IS_EXT_K] = 0
            ist[IS_EXT_T] = ist[IS_MNT]
            fst[FS_EXT_V] = mn
            fst[FS_MODE] = 1.0
            fst[FS_MX] = v
            ist[IS_MXT] = t
            return True
    else:  # seeking a maximum
        if v > fst[FS_MX]:
            fst[FS_MX] = v
            ist[IS_MXT] = t
        mx = fst[FS_MX]
        if v < mx - max(fp[FP_VMARGIN], (1.0 - fp[FP_FALL]) * mx):
            ist[IS_EXT_K] = 1
            ist[IS_EXT_T] = ist[IS_MXT]
            fst[FS_EXT_V] = mx
            fst[FS_MODE] = 0.0
            fst[FS_MN] = v
            ist[IS_MNT] = t
            return True
    return False


@njit(cache=True)
def limb_step(joints, root, hinge, end, fp, ip, ist, fst, plane_s, closed_s, ring,
              theta, P, work, hist_p, hist_x, hist_s, hist_u, hist_v, scratch):
    """Process one frame of one limb. Returns an event bit mask (EV_*).

    ``joints`` (16, 3) float64 metres (world). State arrays are created by
    :func:`streamer.segment.segmenter.LimbSegmenter` (see there for shapes). On EV_EXIT, ``closed_s``
    holds the closed plane's scatter (its k last points removed), ``ist[IS_EXIT_A]`` its own
    first point and ``ist[IS_EXIT_B]`` the boundary (frame counts); on EV_PEAK, ``ist[IS_PEAK]`` is the peak's frame count.
    The frame's count is ``ist[IS_N]`` before the call; hist_* rows are indexed count % H.
    """
    vec = scratch[0:3]
    if not limb_frame_point(joints, root, hinge, end, vec):
        return EV_MISSING
    ev = 0
    n = ist[IS_N]
    H = ip[IP_H]
    m, k = ip[IP_M], ip[IP_K]
    p = scratch[0, :3]
    low = scratch[1, :3]
    plane = fst[FS_PLANE:FS_PLANE + 4]
    eig = fst[FS_EIG:FS_EIG + 3]
    # ---- 1. greedy plane segmentation (seed §3.2.1.1, step 1) ----
    determined = False
    if plane_s[0] >= 3:
        plane_from_scatter(plane_s, plane, eig)
        determined = np.sqrt(max(eig[1], 0.0)) >= fp[FP_SPREAD]
    if ist[IS_OWN] >= m and determined and point_plane_distance(plane, p) > fp[FP_DTH]:
        # close S'_j without its last k points (transition frames), start S_{j+1} at p_i
        for i in range(N_SUMS):
            closed_s[i] = plane_s[i]
        kk = min(k, ist[IS_OWN] - 1)
        for j in range(kk):
            r = (ist[IS_RING] - 1 - j) % ring.shape[0]
            scatter_add(closed_s, ring[r], -1.0)
        if ist[IS_PENDING] == 1:
            ev |= EV_MERGE_DUE  # merge test of the previous plane with this short one first
        ist[IS_EXIT_B] = n - kk
        ist[IS_EXIT_A] = ist[IS_PSTART]
        for i in range(N_SUMS):
            plane_s[i] = 0.0
        ist[IS_OWN] = 0
        ist[IS_PSTART] = n
        ist[IS_PENDING] = 1
        ev |= EV_EXIT
        determined = False
    scatter_add(plane_s, p, 1.0)
    ist[IS_OWN] += 1
    ring[ist[IS_RING] % ring.shape[0]] = p
    ist[IS_RING] = (ist[IS_RING] + 1) % ring.shape[0]
    if ist[IS_PENDING] == 1 and ist[IS_OWN] == ip[IP_NMERGE] and (ev & EV_EXIT) == 0:
        ev |= EV_MERGE_DUE
        ist[IS_PENDING] = 0
    hr = n % H
    hist_p[hr] = p
    if fp[FP_FPS] > 0.0:
        if n == 0:
            fst[FS_MODE] = 0.0
            fst[FS_MN] = np.inf
        hw = ip[IP_SGH]
        v = limb_speed(p, low, n, hw, hist_u)
        if v >= 0.0 and speed_track(v * fp[FP_FPS], n - hw, fp, ist, fst, hist_v):
            ev |= EV_VEXT
    else:  # unit vectors are still kept for the segment descriptor
        nu0 = _norm3(p)
        nl0 = _norm3(low)
        for c in range(3):
            hist_u[hr, c] = p[c] / nu0 if nu0 > 1e-9 else 0.0
            hist_u[hr, 3 + c] = low[c] / nl0 if nl0 > 1e-9 else 0.0
    # ---- 3. angles: θ_hinge = ∠(upper, lower); θ_root about the plane normal ----
    nu = _norm3(p)
    nl = _norm3(low)
    cr = scratch[2, :3]
    th_h = 0.0
    if nu > 1e-9 and nl > 1e-9:
        cr[0] = p[1] * low[2] - p[2] * low[1]
        cr[1] = p[2] * low[0] - p[0] * low[2]
        cr[2] = p[0] * low[1] - p[1] * low[0]
        th_h = np.arctan2(_norm3(cr), p[0] * low[0] + p[1] * low[1] + p[2] * low[2])
    up = fst[FS_UP:FS_UP + 3]
    nm = fst[FS_NM:FS_NM + 3]
    xc = fst[FS_CROSS:FS_CROSS + 3]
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
            if ist[IS_HAVE_N] == 1 and a0 * nm[0] + a1 * nm[1] + a2 * nm[2] < 0.0:
                a0, a1, a2 = -a0, -a1, -a2
            nm[0], nm[1], nm[2] = a0, a1, a2
            ist[IS_HAVE_N] = 1
        if ist[IS_HAVE_N] == 1:
            # rotation about n taking the projection of u(t−1) to that of u(t)
            d0 = up[0] * nm[0] + up[1] * nm[1] + up[2] * nm[2]
            d1 = u0 * nm[0] + u1 * nm[1] + u2 * nm[2]
            b00, b01, b02 = up[0] - d0 * nm[0], up[1] - d0 * nm[1], up[2] - d0 * nm[2]
            b10, b11, b12 = u0 - d1 * nm[0], u1 - d1 * nm[1], u2 - d1 * nm[2]
            x0 = b01 * b12 - b02 * b11
            x1 = b02 * b10 - b00 * b12
            x2 = b00 * b11 - b01 * b10
            fst[FS_TH] += np.arctan2(x0 * nm[0] + x1 * nm[1] + x2 * nm[2],
                                     b00 * b10 + b01 * b11 + b02 * b12)
    if nu > 1e-9:
        up[0], up[1], up[2] = p[0] / nu, p[1] / nu, p[2] / nu
    # ---- 4. low-pass (biquad, DF2T), causal de-mean, RLS AR(2) ----
    b0, b1, b2, a1_, a2_ = fp[FP_BQ], fp[FP_BQ + 1], fp[FP_BQ + 2], fp[FP_BQ + 3], fp[FP_BQ + 4]
    y = scratch[3, :2]
    for c in range(2):
        xv = fst[FS_TH] if c == 0 else th_h
        o = FS_BQ + 2 * c
        if n == 0:
            fst[o + 1] = (b2 - a2_) * xv
            fst[o] = (b1 - a1_) * xv + fst[o + 1]
            fst[FS_MEAN + c] = xv
        yv = b0 * xv + fst[o]
        fst[o] = b1 * xv - a1_ * yv + fst[o + 1]
        fst[o + 1] = b2 * xv - a2_ * yv
        fst[FS_MEAN + c] += fp[FP_AMEAN] * (yv - fst[FS_MEAN + c])
        y[c] = yv - fst[FS_MEAN + c]
    hist_x[hr, 0] = y[0]
    hist_x[hr, 1] = y[1]
    dval = 0.0
    if n >= 2:
        phi = scratch[4, :4]
        phi[0], phi[1] = fst[FS_Z1], fst[FS_Z1 + 1]
        phi[2], phi[3] = fst[FS_Z2], fst[FS_Z2 + 1]
        rls_update(theta, P, phi, y, fp[FP_LAM], fp[FP_TRMAX], work)
        # d(t) = (1/mn) Σ |A(t) − A(t−1)|²  (seed step 3, MSE matrix norm)
        for i in range(4):
            for c in range(2):
                dd = theta[i, c] - fst[FS_PREV + 2 * i + c]
                dval += dd * dd
                fst[FS_PREV + 2 * i + c] = theta[i, c]
        dval /= 8.0
    fst[FS_Z2], fst[FS_Z2 + 1] = fst[FS_Z1], fst[FS_Z1 + 1]
    fst[FS_Z1], fst[FS_Z1 + 1] = y[0], y[1]
    fst[FS_D] = dval
    sd = fst[FS_SD:FS_SD + 2]
    s = rls1_update(sd, dval, fp[FP_LAMD]) if n >= 4 else 0.0
    fst[FS_S] = s
    hist_s[hr] = s
    fst[FS_SMEAN] += fp[FP_ASMEAN] * (s - fst[FS_SMEAN])
    # ---- peak of s confirmed L frames later (online local maximum) ----
    L = ip[IP_LAG]
    t0 = n - L
    if t0 >= 4 + L:
        v = hist_s[t0 % H]
        ok = v > fp[FP_FLOOR] and v > fp[FP_REL] * fst[FS_SMEAN]
        j = 1
        while ok and j <= L:
            if hist_s[(t0 - j) % H] >= v or hist_s[(t0 + j) % H] > v:
                ok = False
            j += 1
        if ok:
            ist[IS_PEAK] = t0
            ev |= EV_PEAK
    ist[IS_N] = n + 1
    return ev


@njit(cache=True)
def limb_step_packed(joints, root, hinge, end, ib, fb, hist):
    """:func:`limb_step` on the packed state (``ib`` int64, ``fb`` float64, ``hist`` (H, 13));
    layout: the F_*, I_*, H_* offsets of this module."""
    k = ib[I_IP + IP_K]
    nr = max(k, 1) + 1
    return limb_step(joints, root, hinge, end, fb[F_FP:F_FP + N_FP], ib[I_IP:I_IP + N_IP],
                     ib[I_IS:I_IS + N_IS], fb[F_FS:F_FS + N_FS], fb[F_PS:F_PS + N_SUMS],
                     fb[F_CS:F_CS + N_SUMS], fb[F_RING:F_RING + 3 * nr].reshape((nr, 3)),
                     fb[F_TH:F_TH + 8].reshape((4, 2)), fb[F_P:F_P + 16].reshape((4, 4)),
                     fb[F_WORK:F_WORK + 4], hist[:, H_P:H_P + 3], hist[:, H_X:H_X + 2],
                     hist[:, H_S], hist[:, H_U:H_U + 6], hist[:, H_V],
                     fb[F_SCR:F_SCR + 20].reshape((5, 4)))

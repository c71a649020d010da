"""Kinematic segment descriptor (our addition to the seed's plane + [β1 f1 β2 f2] features).

The seed describes a segment by its motion plane (sign-normalised) and the damped-oscillation
features of its de-meaned angles. Both lose what several classes differ by: *where* the limb is
and *which way* it moves (bend vs bend_up, squat vs squat_up run through the same plane with
the same dynamics, in opposite directions). The descriptor keeps that, in the limb frame
(DESIGN §4.3), from the unit upper-limb vector u(t) and lower-limb vector l(t) of the segment's
own frames (the segmenter's history ring, so it costs one small numpy pass per closed segment):

==========  =====  ==========================================================================
slice       unit   meaning
==========  =====  ==========================================================================
0:3         –      u at the start (mean of the first ``EDGE`` frames, renormalised)
3:6         –      u at the end (last ``EDGE`` frames)
6:9         –      mean u (not renormalised: its norm shrinks with the swept arc)
9, 10       rad    hinge angle ∠(u, l) at start, end
11:14       rad    rotation vector Σ u(t−1) × u(t): signed excursion about the motion axis
14          s      duration
15:18       –      l at the end
18:22       –      TLS plane (a, b, c, d) of the segment's own upper-limb points, unit normal,
                   sign-normalised like the segmenter's planes (largest |component| > 0)
22:25       –      l at the start
==========  =====  ==========================================================================
"""
from __future__ import annotations

import numpy as np
from numba import njit

EDGE = 3
DIM = 25
#: named slices of the descriptor
LAYOUT = {"u_start": slice(0, 3), "u_end": slice(3, 6), "u_mean": slice(6, 9),
          "hinge": slice(9, 11), "rotation": slice(11, 14), "duration": slice(14, 15),
          "l_end": slice(15, 18), "plane": slice(18, 22), "l_start": slice(22, 25)}


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v * 0.0


def tls_plane(p: np.ndarray) -> np.ndarray:
    """Total-least-squares plane (a, b, c, d) of points (n, 3): unit normal = smallest
    principal axis, sign-normalised (largest-|.| component positive); NaN if n < 3."""
    if len(p) < 3:
        return np.full(4, np.nan)
    c = p.mean(axis=0)
    _w, v = np.linalg.eigh((p - c).T @ (p - c))
    n = v[:, 0]
    n = n * (1.0 if n[np.argmax(np.abs(n))] >= 0 else -1.0)
    return np.append(n, -n @ c)


def describe(u: np.ndarray, low: np.ndarray, p: np.ndarray, fps: float) -> np.ndarray:
    """Descriptor (DIM,) float64 of one segment.

    Parameters
    ----------
    u, low : (n, 3) unit upper- / lower-limb vectors in the limb frame, in time order.
    p : (n, 3) upper-limb vectors (metres) in the limb frame. fps : frame rate (Hz).
    """
    n = len(u)
    out = np.full(DIM, np.nan)
    if n == 0:
        return out
    e = min(EDGE, n)
    out[0:3] = _unit(u[:e].mean(0))
    out[3:6] = _unit(u[-e:].mean(0))
    out[6:9] = u.mean(0)
    cs = np.clip(np.sum(u * low, axis=1), -1.0, 1.0)
    out[9] = np.arccos(cs[:e]).mean()
    out[10] = np.arccos(cs[-e:]).mean()
    out[11:14] = np.cross(u[:-1], u[1:]).sum(0) if n > 1 else 0.0
    out[14] = n / float(fps)
    out[15:18] = _unit(low[-e:].mean(0))
    out[22:25] = _unit(low[:e].mean(0))
    out[18:22] = tls_plane(p)
    return out


def describe_ring(hist_u: np.ndarray, hist_p: np.ndarray, a: int, b: int, fps: float) -> np.ndarray:
    """:func:`describe` of frame counts [a, b) stored in ring buffers hist_u (H, 6) = [u | l]
    and hist_p (H, 3) at row count % H."""
    idx = np.arange(a, b) % hist_u.shape[0]
    hu = hist_u[idx]
    return describe(hu[:, :3], hu[:, 3:6], hist_p[idx], fps)


@njit(cache=True)
def describe_ring_nb(hist_u, hist_p, a, b, fps, out):
    """numba twin of :func:`describe_ring` (same result; no allocation except the 3×3 scatter).
    Writes ``out`` (DIM,)."""
    H = hist_u.shape[0]
    n = b - a
    for i in range(DIM):
        out[i] = np.nan
    if n <= 0:
        return
    e = min(EDGE, n)
    for c in range(9):
        out[c] = 0.0
    out[15] = out[16] = out[17] = 0.0
    out[22] = out[23] = out[24] = 0.0
    h0 = 0.0
    h1 = 0.0
    rx = ry = rz = 0.0
    cen = np.zeros(3)
    S = np.zeros((3, 3))
    for k in range(n):
        r = (a + k) % H
        ux, uy, uz = hist_u[r, 0], hist_u[r, 1], hist_u[r, 2]
        cs = ux * hist_u[r, 3] + uy * hist_u[r, 4] + uz * hist_u[r, 5]
        cs = min(1.0, max(-1.0, cs))
        if k < e:
            out[0] += ux
            out[1] += uy
            out[2] += uz
            h0 += np.arccos(cs)
            out[22] += hist_u[r, 3]
            out[23] += hist_u[r, 4]
            out[24] += hist_u[r, 5]
        if k >= n - e:
            out[3] += ux
            out[4] += uy
            out[5] += uz
            out[15] += hist_u[r, 3]
            out[16] += hist_u[r, 4]
            out[17] += hist_u[r, 5]
            h1 += np.arccos(cs)
        out[6] += ux / n
        out[7] += uy / n
        out[8] += uz / n
        if k > 0:
            q = (a + k - 1) % H
            vx, vy, vz = hist_u[q, 0], hist_u[q, 1], hist_u[q, 2]
            rx += vy * uz - vz * uy
            ry += vz * ux - vx * uz
            rz += vx * uy - vy * ux
        for c in range(3):
            cen[c] += hist_p[r, c] / n
    for o in (0, 3, 15, 22):
        nn = np.sqrt(out[o] ** 2 + out[o + 1] ** 2 + out[o + 2] ** 2)
        if nn > 1e-12:
            out[o] /= nn
            out[o + 1] /= nn
            out[o + 2] /= nn
        else:
            out[o] = out[o + 1] = out[o + 2] = 0.0
    out[9] = h0 / e
    out[10] = h1 / e
    out[11], out[12], out[13] = rx, ry, rz
    out[14] = n / fps
    if n < 3:
        return
    for k in range(n):
        r = (a + k) % H
        for i in range(3):
            for j in range(3):
                S[i, j] += (hist_p[r, i] - cen[i]) * (hist_p[r, j] - cen[j])
    _w, v = np.linalg.eigh(S)
    m = 0
    for c in range(1, 3):
        if abs(v[c, 0]) > abs(v[m, 0]):
            m = c
    sg = 1.0 if v[m, 0] >= 0.0 else -1.0
    d = 0.0
    for c in range(3):
        out[18 + c] = sg * v[c, 0]
        d -= sg * v[c, 0] * cen[c]
    out[21] = d

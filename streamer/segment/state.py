"""The state of one limb's segmentation kernel: one allocator, named slots, named views.

The kernel (:func:`streamer.segment.step.limb_step`) takes three buffers per limb — numba's
per-argument dispatch cost would dominate with one array per quantity:

- ``ib`` int64: the integer params ``IP_*``, then the integer state ``IS_*``;
- ``fb`` float64: the float params ``FP_*``, then the float state ``FS_*`` (scalars and small
  vectors), then the ring of the open plane's last points (its size depends on ``k``);
- ``hist`` (H, H_COLS) float64: per-frame history, row = frame count % H, columns ``H_*``.

Every slot is named once here by :class:`Layout` (offsets are module constants, which numba
freezes into the kernels: the names cost nothing at run time). :class:`LimbState` allocates
the buffers from a :class:`~streamer.segment.params.SegmentParams` and gives Python named
views of them (``state.P``, ``state.rls1``, ``state.hist_v``, …) — no code outside this module
and the kernels indexes a buffer by number.
"""
from __future__ import annotations

import numpy as np

from streamer.segment.params import SegmentParams, butter2
from streamer.segment.planes import N_SUMS


class Layout:
    """Sequential allocator of named slots in one flat buffer."""

    def __init__(self) -> None:
        self.size = 0

    def add(self, n: int = 1) -> int:
        """Reserve ``n`` consecutive slots; returns the offset of the first."""
        off = self.size
        self.size += n
        return off


_I = Layout()
# ---- int params (set once) ----
IP_M = _I.add()            # m: points that form an initial plane unconditionally
IP_K = _I.add()            # k: transition points removed from a closing plane
IP_N_MERGE = _I.add()      # merge test when the new plane has this many points
IP_PEAK_LAG = _I.add()     # a peak of s(t) is confirmed this many frames later
IP_HISTORY = _I.add()      # H, rows of ``hist``
IP_SG_HALF = _I.add()      # h of the Savitzky–Golay speed derivative (window 2h + 1)
IS_FIRST = _I.size
# ---- int state ----
IS_N = _I.add()            # frames processed (the frame count of the next frame)
IS_OWN = _I.add()          # points of the open plane
IS_MERGE_PENDING = _I.add()  # 1: the last closed plane still awaits its merge test
IS_RING_POS = _I.add()     # next write position in the ring of the open plane's last points
IS_PEAK_T = _I.add()       # on EV_PEAK: frame count of the confirmed peak of s(t)
IS_PLANE_START = _I.add()  # frame count of the open plane's first point
IS_HAVE_NORMAL = _I.add()  # 1 once FS_NORMAL holds a rotation axis
IS_EXIT_B = _I.add()       # on EV_EXIT: boundary (the closed plane's fit ends here)
IS_EXIT_A = _I.add()       # on EV_EXIT: the closed plane's first point
IS_MIN_T = _I.add()        # frame count of the running speed minimum
IS_MAX_T = _I.add()        # frame count of the running speed maximum
IS_EXT_KIND = _I.add()     # on EV_VEXT: 0 a minimum, 1 a maximum was confirmed
IS_EXT_T = _I.add()        # on EV_VEXT: its frame count
N_INT = _I.size

_F = Layout()
# ---- float params (set once) ----
FP_D_TH = _F.add()         # m, a point farther from the open plane closes it
FP_MIN_SPREAD = _F.add()   # m, below this 2nd principal std the plane normal is undetermined
FP_LAM = _F.add()          # RLS forgetting factor λ (eq. 3.2)
FP_LAM_D = _F.add()        # forgetting of the 1-D RLS smoothing of d(t)
FP_TRACE_MAX = _F.add()    # cap on trace(P)
FP_PEAK_FLOOR = _F.add()   # absolute floor of a peak of s(t)
FP_PEAK_REL = _F.add()     # a peak must exceed this × the running mean of s
FP_A_MEAN = _F.add()       # gain of the causal running mean subtracted from the angles
FP_A_SMEAN = _F.add()      # gain of the running mean of s(t)
FP_BIQUAD = _F.add(5)      # low-pass b0, b1, b2, a1, a2
FP_V_MARGIN = _F.add()     # rad/s, hysteresis of the speed extrema
FP_RISE = _F.add()         # a minimum is confirmed above min + max(margin, (rise − 1)·min)
FP_FALL = _F.add()         # a maximum is confirmed below max − max(margin, (1 − fall)·max)
FP_FPS = _F.add()          # Hz; 0 = no speed tracking (cues without bit 4)
FS_FIRST = _F.size
# ---- float state ----
FS_THETA_ROOT = _F.add()   # rad, θ_root accumulated about the plane normal
FS_U_PREV = _F.add(3)      # unit upper-limb vector of the previous frame
FS_NORMAL = _F.add(3)      # rotation axis of θ_root (sign kept continuous)
FS_CROSS_EMA = _F.add(3)   # decaying sum of u(t−1) × u(t): the axis while the plane is undetermined
FS_PLANE = _F.add(4)       # open plane (a, b, c, d) of the last fit
FS_EIG = _F.add(3)         # its covariance eigenvalues, descending (m²)
FS_BIQUAD_Z = _F.add(4)    # low-pass state (DF2T), two per angle
FS_MEAN = _F.add(2)        # running means of the two low-passed angles
FS_Y1 = _F.add(2)          # de-meaned angles y(t − 1)
FS_Y2 = _F.add(2)          # … y(t − 2)
FS_THETA_PREV = _F.add(8)  # Θ(t − 1) of the RLS AR(2), row-major (4, 2)
FS_D = _F.add()            # d(t) of the last frame
FS_RLS1 = _F.add(2)        # 1-D RLS smoothing of d: [estimate s, p]
FS_S_MEAN = _F.add()       # running mean of s(t)
FS_SEEK_MAX = _F.add()     # speed tracking: 0.0 seeking a minimum, 1.0 a maximum
FS_MIN_V = _F.add()        # rad/s, running speed minimum
FS_MAX_V = _F.add()        # rad/s, running speed maximum
FS_EXT_V = _F.add()        # on EV_VEXT: the confirmed extremum's speed
F_PLANE_S = _F.add(N_SUMS)   # scatter sums of the open plane
F_CLOSED_S = _F.add(N_SUMS)  # on EV_EXIT: scatter of the closed plane (its k last points removed)
F_THETA = _F.add(8)        # RLS parameters Θ (4, 2): Θᵀ = [A1 A2]
F_P = _F.add(16)           # RLS inverse information matrix P (4, 4)
F_WORK = _F.add(4)         # RLS scratch (4,)
F_VEC = _F.add(6)          # this frame's upper- and lower-limb vectors (2, 3), limb frame, m
F_TMP3 = _F.add(3)         # scratch (3,)
F_Y = _F.add(2)            # this frame's de-meaned angles
F_PHI = _F.add(4)          # RLS regressor [y(t−1); y(t−2)]
F_RING = _F.size           # ring of the open plane's last ring_rows(k) points (rows of 3)

_H = Layout()
H_P = _H.add(3)            # upper-limb vector p(t), limb frame, m
H_X = _H.add(2)            # de-meaned low-passed angles [θ_root, θ_hinge], rad
H_S = _H.add()             # smoothed AR-change signal s(t)
H_U = _H.add(6)            # unit upper- and lower-limb vectors
H_V = _H.add()             # limb speed, rad/s (written for frame count n − h)
H_COLS = _H.size


def ring_rows(k: int) -> int:
    """Rows of the ring of the open plane's last points (k transition points + the new one)."""
    return max(k, 1) + 1


class LimbState:
    """The kernel buffers of one limb (see the module docstring) and named views of them.

    Parameters
    ----------
    params : SegmentParams. fps : frame rate (Hz).
    """

    def __init__(self, params: SegmentParams, fps: float):
        p, self.params = params, params
        H = self.history = p.history
        self.ib = np.zeros(N_INT, np.int64)
        self.fb = np.zeros(F_RING + 3 * ring_rows(p.k))
        self.hist = np.zeros((H, H_COLS))
        self.ib[[IP_M, IP_K, IP_N_MERGE, IP_PEAK_LAG, IP_HISTORY, IP_SG_HALF]] = (
            p.m, p.k, p.n_merge, p.peak_lag, p.history, p.speed_half_window)
        f = self.fb
        f[[FP_D_TH, FP_MIN_SPREAD, FP_LAM, FP_LAM_D, FP_TRACE_MAX, FP_PEAK_FLOOR, FP_PEAK_REL]] = (
            p.d_th, p.min_spread, p.lam, p.lam_d, p.trace_max, p.peak_floor, p.peak_rel)
        f[FP_A_MEAN] = min(1.0, 1.0 / max(p.demean_s * fps, 1e-9))
        f[FP_A_SMEAN] = min(1.0, 1.0 / max(p.smean_s * fps, 1e-9))
        f[FP_BIQUAD:FP_BIQUAD + 5] = butter2(p.cutoff_hz, fps)
        f[[FP_V_MARGIN, FP_RISE, FP_FALL]] = (p.v_margin, p.rise, p.fall)
        f[FP_FPS] = fps if p.cues & 4 else 0.0
        # named views (they stay valid across reset())
        self.plane_s = f[F_PLANE_S:F_PLANE_S + N_SUMS]
        self.closed_s = f[F_CLOSED_S:F_CLOSED_S + N_SUMS]
        self.theta = f[F_THETA:F_THETA + 8].reshape(4, 2)
        self.P = f[F_P:F_P + 16].reshape(4, 4)
        self.rls1 = f[FS_RLS1:FS_RLS1 + 2]
        self.ring = f[F_RING:].reshape(-1, 3)
        self.hist_p = self.hist[:, H_P:H_P + 3]
        self.hist_x = self.hist[:, H_X:H_X + 2]
        self.hist_s = self.hist[:, H_S]
        self.hist_u = self.hist[:, H_U:H_U + 6]
        self.hist_v = self.hist[:, H_V]
        self.reset()

    def reset(self) -> None:
        """Zero the state (params stay); RLS priors P(0) = I/δ, 1-D RLS p(0) = 1."""
        self.ib[IS_FIRST:] = 0
        self.fb[FS_FIRST:] = 0.0
        self.hist[:] = 0.0
        self.P[:] = np.eye(4) / self.params.delta
        self.rls1[:] = (0.0, 1.0)

    def rows(self, a: int, b: int) -> np.ndarray:
        """History rows of frame counts [a, b)."""
        return np.arange(a, b) % self.history

    # ---- scalar slots read by the Python side ----
    @property
    def n(self) -> int:
        """Frames processed (= frame count of the next frame)."""
        return int(self.ib[IS_N])

    @property
    def plane_start(self) -> int:
        return int(self.ib[IS_PLANE_START])

    @property
    def exit_span(self) -> tuple[int, int]:
        """After EV_EXIT: the closed plane's own fit points [a, b) (frame counts)."""
        return int(self.ib[IS_EXIT_A]), int(self.ib[IS_EXIT_B])

    @property
    def peak_t(self) -> int:
        return int(self.ib[IS_PEAK_T])

    @property
    def extremum(self) -> tuple[int, int, float]:
        """After EV_VEXT: (0 minimum / 1 maximum, frame count, speed rad/s)."""
        return int(self.ib[IS_EXT_KIND]), int(self.ib[IS_EXT_T]), float(self.fb[FS_EXT_V])

    @property
    def running_min(self) -> tuple[int, float] | None:
        """The unconfirmed speed minimum while seeking one (None while seeking a maximum)."""
        if self.fb[FS_SEEK_MAX] != 0.0:
            return None
        return int(self.ib[IS_MIN_T]), float(self.fb[FS_MIN_V])

    @property
    def seeking_min(self) -> bool:
        return bool(self.fb[FS_SEEK_MAX] == 0.0)

"""Online per-limb motion segmentation (seed §3.2, DESIGN §4.3) → :class:`LimbSegment` records.

Per frame, :func:`streamer.segment.step.limb_step` (numba) runs the streaming part: limb frame,
greedy plane test, angles, low-pass + de-mean, RLS AR(2), d(t) and its peaks, and the limb
speed and its extrema. This module handles the rare events: plane close / merge
(:class:`streamer.segment.planegroups.PlaneGroups`), cuts, the per-segment AR(2) least-squares fit with
re-split on a large residual (seed step 6) and the features (plane, [β1 f1 β2 f2]).

Cut sources (``SegmentParams.cues``): 1 = plane boundaries and 2 = confirmed peaks of the
smoothed AR-change signal d(t) — together the seed's method (``cues = 3``); 4 = significant
minima of the limb speed (stops, starts and reversals; not in the seed). The default is 4:
on the synthetic ground truth (tools/eval_segmentation.py, held-out seeds) the seed's cues
reach F1 ≈ 0.70 at ±5 frames after tuning, speed minima ≈ 0.93; the seed's machinery still
supplies the planes, the AR features and the residual re-split. Cuts are processed in time
order (a cut closer than ``min_len`` to a stronger one is dropped: speed > plane > AR); a
segment is emitted once its end cut is final, with the plane of the group covering most of it.
The speed-cut decisions, including the low-latency rule and the provisional records of a
resting limb, live in :mod:`streamer.segment.speedcuts`.
"""
from __future__ import annotations

from collections import Counter
from typing import Protocol

import numpy as np

from streamer.messages import LimbSegment
from streamer.segment.descriptor import DIM, describe_ring_nb
from streamer.segment.features import ar2_fit_ring, ar_features_theta
from streamer.segment.gapfill import AnchoredFill, GapFiller, leg_spine_placeholder
from streamer.segment.params import SegmentParams, butter2
from streamer.segment.planegroups import PlaneGroups
from streamer.segment.planes import N_SUMS
from streamer.segment.speedcuts import SpeedCuts
from streamer.segment.step import (
    EV_EXIT,
    EV_MERGE_DUE,
    EV_MISSING,
    EV_PEAK,
    EV_VEXT,
    F_CS,
    F_FP,
    F_FS,
    F_P,
    F_PS,
    F_RING,
    F_SCR,
    F_TH,
    F_WORK,
    FP_AMEAN,
    FP_ASMEAN,
    FP_BQ,
    FP_DELTA,
    FP_DTH,
    FP_FALL,
    FP_FLOOR,
    FP_FPS,
    FP_LAM,
    FP_LAMD,
    FP_REL,
    FP_RISE,
    FP_SPREAD,
    FP_TRMAX,
    FP_VMARGIN,
    FS_EXT_V,
    FS_MN,
    FS_MODE,
    H_COLS,
    H_P,
    H_S,
    H_U,
    H_V,
    H_X,
    I_IP,
    I_IS,
    IP_H,
    IP_K,
    IP_LAG,
    IP_M,
    IP_NMERGE,
    IP_SGH,
    IS_EXIT_A,
    IS_EXIT_B,
    IS_EXT_K,
    IS_EXT_T,
    IS_MNT,
    IS_N,
    IS_PEAK,
    IS_PSTART,
    N_FP,
    N_FS,
    N_IP,
    N_IS,
    fbuf_size,
    limb_step_packed,
)
from streamer.skeleton import LIMB_INDEX, LIMBS, Limb

#: cut kinds, strongest first (a cut closer than min_len to a stronger one is dropped)
_PRIORITY = {"speed": 0, "plane": 1, "ar": 2, "forced": 3}

_LEG_ROOTS = (LIMBS[LIMB_INDEX["left_leg"]].root, LIMBS[LIMB_INDEX["right_leg"]].root)


class PrimitiveAssigner(Protocol):
    def assign(self, limb_name: str, plane: np.ndarray, features: np.ndarray,
               descriptor: np.ndarray | None = None) -> int: ...


class LimbSegmenter(SpeedCuts):
    """Online segmentation of one limb.

    Parameters
    ----------
    limb : Limb or limb name (``left_arm`` …). fps : frame rate (Hz).
    params : SegmentParams, or a dict of its fields (defaults if None). primitives : optional object with
        ``assign(limb_name, plane (4,), features (4,)) -> int``; without it primitive = -1.
    """

    def __init__(self, limb: Limb | str, fps: float, params: SegmentParams | dict | None = None,
                 primitives: PrimitiveAssigner | None = None):
        self.limb = LIMBS[LIMB_INDEX[limb]] if isinstance(limb, str) else limb
        self.fps = float(fps)
        if isinstance(params, dict):
            params = SegmentParams.from_dict(params)
        self.params = params or SegmentParams()
        self.primitives = primitives
        self.stats: Counter = Counter()
        self.seg_index = 0
        p = self.params
        self._fp = np.zeros(N_FP)
        self._fp[[FP_DTH, FP_SPREAD, FP_LAM, FP_LAMD, FP_TRMAX, FP_FLOOR, FP_REL, FP_DELTA]] = (
            p.d_th, p.min_spread, p.lam, p.lam_d, p.trace_max, p.peak_floor, p.peak_rel, p.delta)
        self._fp[FP_AMEAN] = min(1.0, 1.0 / max(p.demean_s * self.fps, 1e-9))
        self._fp[FP_ASMEAN] = min(1.0, 1.0 / max(p.smean_s * self.fps, 1e-9))
        self._fp[FP_BQ:FP_BQ + 5] = butter2(p.cutoff_hz, self.fps)
        self._fp[[FP_VMARGIN, FP_RISE, FP_FALL]] = (p.v_margin, p.rise, p.fall)
        self._fp[FP_FPS] = self.fps if p.cues & 4 else 0.0
        self._ip = np.zeros(N_IP, np.int64)
        self._ip[[IP_M, IP_K, IP_NMERGE, IP_LAG, IP_H, IP_SGH]] = (
            p.m, p.k, p.n_merge, p.peak_lag, p.history, p.speed_half_window)
        self._period_ns = int(round(1e9 / self.fps))
        self._filler = GapFiller(16, self.params.max_gap)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything (segment numbering continues)."""
        p, H = self.params, self.params.history
        # packed kernel state; the named arrays below are views into it
        self._ib = np.zeros(I_IS + N_IS, np.int64)
        self._fb = np.zeros(fbuf_size(p.k))
        self._hist = np.zeros((H, H_COLS))
        self._ib[I_IP:I_IP + N_IP] = self._ip
        self._fb[F_FP:F_FP + N_FP] = self._fp
        self._ist = self._ib[I_IS:I_IS + N_IS]
        self._fst = self._fb[F_FS:F_FS + N_FS]
        self._fst[17:19] = (0.0, 1.0)  # 1-D RLS state [estimate, p]
        self._plane_s = self._fb[F_PS:F_PS + N_SUMS]
        self._closed_s = self._fb[F_CS:F_CS + N_SUMS]
        nr = max(p.k, 1) + 1
        self._ring = self._fb[F_RING:F_RING + 3 * nr].reshape(nr, 3)
        self._theta = self._fb[F_TH:F_TH + 8].reshape(4, 2)
        self._P = self._fb[F_P:F_P + 16].reshape(4, 4)
        self._P[:] = np.eye(4) / p.delta
        self._work = self._fb[F_WORK:F_WORK + 4]
        self._scratch = self._fb[F_SCR:F_SCR + 20].reshape(5, 4)
        self._hist_p = self._hist[:, H_P:H_P + 3]
        self._hist_x = self._hist[:, H_X:H_X + 2]
        self._hist_s = self._hist[:, H_S]
        self._hist_u = self._hist[:, H_U:H_U + 6]
        self._hist_v = self._hist[:, H_V]
        self._vmax: tuple[int, float] | None = None  # last confirmed speed maximum
        self._vmin: tuple[int, float] | None = None  # confirmed minimum after it
        self._rest: int | None = None     # early: first frame count of the current rest (stop cut made)
        self._below: int | None = None    # early: first frame count of the current run below threshold
        self._hist_f = np.zeros(H, np.int64)
        self._hist_ns = np.zeros(H, np.int64)
        self._gap = 0
        self._last_ns = 0
        self._planes = PlaneGroups(p, self._hist_p, self._plane_s, self.stats)
        self._queue: list[tuple[int, str]] = []
        self._seg_start = 0

    def _ring_idx(self, a: int, b: int) -> np.ndarray:
        return np.arange(a, b) % self.params.history

    # ------------------------------------------------------------------ per frame
    def update(self, frame_index: int, stamp_ns: int, joints: np.ndarray) -> list[LimbSegment]:
        """Feed one skeleton frame (16, 3) metres; returns the segments closed by it."""
        j = self._filler.update(np.ascontiguousarray(joints, dtype=np.float64))
        return self._step(int(frame_index), int(stamp_ns), j)

    def _step(self, frame_index: int, stamp_ns: int, j64: np.ndarray) -> list[LimbSegment]:
        n = int(self._ist[IS_N])
        h = n % self.params.history
        self._hist_f[h] = frame_index
        self._hist_ns[h] = stamp_ns
        self._last_ns = stamp_ns  # segments closed by this frame (any path below) carry its stamp
        lb = self.limb
        if lb.root in _LEG_ROOTS:
            j64 = leg_spine_placeholder(j64)
        ev = limb_step_packed(j64, lb.root, lb.hinge, lb.end, self._ib, self._fb, self._hist)
        if ev == 0:
            self._gap = 0
            if n - self._seg_start >= self.params.max_len and self._planes.tentative is None:
                return self._force_cut(n + 1)
            if not (self.params.early and self.params.cues & 4):
                return []
        if ev & EV_MISSING:
            self._gap += 1
            self.stats["missing_frames"] += 1
            if self._gap == 1 and n > 0:  # (gaps ≤ max_gap were bridged by the GapFiller)
                out = self._end(n)
                self.reset_kernel_keep_numbering()
                return out
            return []
        self._gap = 0
        out: list[LimbSegment] = []
        pcuts: list[int] = []
        if ev & EV_EXIT:
            pcuts = self._planes.on_exit(self._closed_s, int(self._ist[IS_EXIT_A]),
                                         int(self._ist[IS_EXIT_B]), n, bool(ev & EV_MERGE_DUE))
        elif ev & EV_MERGE_DUE:
            pcuts = self._planes.on_merge_due(int(self._ist[IS_PSTART]), n)
        if pcuts and self.params.cues & 1:
            self._queue += [(c, "plane") for c in pcuts]
        if ev & EV_PEAK and self.params.cues & 2:
            self._queue.append((int(self._ist[IS_PEAK]) - self.params.ar_offset, "ar"))
        early = self.params.early and self.params.cues & 4
        if ev & EV_VEXT:
            ext = (int(self._ist[IS_EXT_T]), float(self._fst[FS_EXT_V]))
            if self._ist[IS_EXT_K] == 0:
                self._vmin = ext
            else:
                if self._vmin is not None:
                    self._queue += [(c, "speed") for c in self._resolve(self._vmax, self._vmin, ext)]
                self._vmax, self._vmin = ext, None
        if early:
            self._early(n - self.params.speed_half_window)
        out += self._process_queue()
        if early and self._rest is not None:
            out += self._provisional(n - self.params.speed_half_window)
        return out

    def reset_kernel_keep_numbering(self) -> None:
        idx = self.seg_index
        self.reset()
        self.seg_index = idx

    # ------------------------------------------------------------------ cuts & segments
    def _process_queue(self) -> list[LimbSegment]:
        """Turn queued cuts into segments, in time order, up to the tentative plane boundary."""
        out: list[LimbSegment] = []
        if not self._queue:
            return out
        self._queue.sort()
        tentative = self._planes.tentative
        horizon = tentative if tentative is not None and self.params.cues & 1 else 1 << 62
        if self.params.cues & 4 and not self.params.early:  # future speed cuts lie after the last confirmed maximum
            horizon = min(horizon, self._vmax[0] + 1 if self._vmax is not None else 0)
        ml = self.params.min_len
        keep = []
        q = self._queue
        for _i, (c, kind) in enumerate(q):
            if c >= horizon - ml:
                keep.append((c, kind))
                continue
            pr = _PRIORITY[kind]
            if any(abs(c2 - c) < ml and _PRIORITY[k2] < pr for c2, k2 in q):
                self.stats[f"dropped_{kind}_cuts"] += 1
                continue
            if c - self._seg_start < ml:
                self.stats[f"dropped_{kind}_cuts"] += 1
                continue
            out += self._emit(self._seg_start, c)
            self._seg_start = c
        self._queue = keep
        return out

    def _force_cut(self, n: int) -> list[LimbSegment]:
        a, ml = self._seg_start, self.params.min_len
        j = self._best_peak(a + ml, n - ml)
        c = j if j is not None else n - ml
        out = self._emit(a, c)
        self._seg_start = c
        self.stats["forced_cuts"] += 1
        return out

    def _best_peak(self, lo: int, hi: int) -> int | None:
        if hi - lo < 1:
            return None
        s = self._hist_s[self._ring_idx(lo - 1, hi + 1)]
        inner = s[1:-1]
        is_max = (inner > s[:-2]) & (inner >= s[2:])
        if not is_max.any():
            return None
        i = int(np.argmax(np.where(is_max, inner, -np.inf)))
        return lo + i

    def _pieces(self, a: int, b: int, depth: int = 0) -> list[tuple[int, int, np.ndarray, float]]:
        """Segment [a, b) (frame counts) after the seed's step 6: LS AR(2) fit (mean removed);
        if the RMS residual exceeds resid_tol, split at the largest interior peak of the
        smoothed AR-change signal and recurse."""
        theta = np.empty((4, 2))
        resid = ar2_fit_ring(self._hist_x, a, b, 1e-6, theta)
        ml = self.params.min_len
        if resid > self.params.resid_tol and b - a >= 2 * ml and depth < 8:
            j = self._best_peak(a + ml, b - ml)
            if j is not None:
                self.stats["resplits"] += 1
                return self._pieces(a, j, depth + 1) + self._pieces(j, b, depth + 1)
        return [(a, b, theta, resid)]

    def _emit(self, a: int, b: int, provisional: bool = False) -> list[LimbSegment]:
        out = []
        H = self.params.history
        pieces = [(a, b, *self._ar_fit(a, b))] if provisional else self._pieces(a, b)
        for s, e, theta, resid in pieces:
            plane = self._planes.plane_for(s, e)
            feats = np.empty(4)
            ar_features_theta(theta, self.fps, feats)
            desc = np.empty(DIM)
            describe_ring_nb(self._hist_u, self._hist_p, s, e, self.fps, desc)
            prim = -1
            if self.primitives is not None:
                prim = int(self.primitives.assign(self.limb.name, plane, feats, desc))
            last = (e - 1) % H
            out.append(LimbSegment(
                stamp_ns=int(self._last_ns), limb=self.limb.name, seg_index=self.seg_index,
                start_frame=int(self._hist_f[s % H]), end_frame=int(self._hist_f[last]) + 1,
                start_ns=int(self._hist_ns[s % H]),
                end_ns=int(self._hist_ns[last]) + self._period_ns, primitive=prim,
                residual=float(resid), plane=plane.astype(np.float32),
                features=feats.astype(np.float32), descriptor=desc.astype(np.float32),
                provisional=provisional))
            if not provisional:
                self.seg_index += 1
        return out

    def _ar_fit(self, a: int, b: int) -> tuple[np.ndarray, float]:
        theta = np.empty((4, 2))
        return theta, ar2_fit_ring(self._hist_x, a, b, 1e-6, theta)

    def _end(self, n: int) -> list[LimbSegment]:
        """Close everything at count ``n`` (exclusive): pending merge, queued cuts, open segment."""
        pcuts = self._planes.end(int(self._ist[IS_PSTART]), n)
        if pcuts and self.params.cues & 1:
            self._queue += [(c, "plane") for c in pcuts]
        if self.params.cues & 4:
            mn = self._vmin
            if mn is None and self._fst[FS_MODE] == 0.0 and np.isfinite(self._fst[FS_MN]):
                mn = (int(self._ist[IS_MNT]), float(self._fst[FS_MN]))
            if mn is not None and self._vmax is not None and self._rest is None:
                self._queue += [(c, "speed") for c in self._dip_cuts(self._vmax, mn, None)]
            self._vmax = (n, 0.0)  # release the horizon
            self._vmin = self._rest = self._below = None
        out = self._process_queue()
        if n - self._seg_start >= self.params.min_len:
            out += self._emit(self._seg_start, n)
        self._seg_start = n
        return out

    def flush(self) -> list[LimbSegment]:
        """End of stream: emit the open segment; the limb then starts afresh."""
        n = int(self._ist[IS_N])
        out = self._end(n) if n > 0 else []
        self.reset_kernel_keep_numbering()
        self._filler.reset()
        return out


class BodySegmenter:
    """The four limbs' :class:`LimbSegmenter` on one skeleton stream."""

    def __init__(self, fps: float, params: SegmentParams | dict | None = None,
                 primitives: PrimitiveAssigner | None = None):
        if isinstance(params, dict):
            params = SegmentParams.from_dict(params)
        self.limbs = [LimbSegmenter(lb, fps, params, primitives) for lb in LIMBS]
        self._filler = GapFiller(16, self.limbs[0].params.max_gap)
        self._chest = AnchoredFill(1, 2, 4, 7)   # chest from neck + shoulder yaw (arms' limb frame)

    def update(self, frame_index: int, stamp_ns: int, joints: np.ndarray) -> list[LimbSegment]:
        """Feed one skeleton frame (16, 3) metres (NaN = missing); returns closed segments."""
        raw = np.ascontiguousarray(joints, dtype=np.float64)
        self._chest.observe(raw)
        j64 = self._chest.fill(self._filler.update(raw))
        out: list[LimbSegment] = []
        for ls in self.limbs:
            out += ls._step(int(frame_index), int(stamp_ns), j64)
        return out

    def flush(self) -> list[LimbSegment]:
        self._filler.reset()
        self._chest.reset()
        return [s for ls in self.limbs for s in ls.flush()]

    def reset(self) -> None:
        self._filler.reset()
        self._chest.reset()
        for ls in self.limbs:
            ls.reset()


def segment_clip(joints: np.ndarray, fps: float, params: SegmentParams | dict | None = None,
                 primitives: PrimitiveAssigner | None = None) -> list[LimbSegment]:
    """Offline convenience: run the online segmenter over a clip (T, 16, 3) metres."""
    bs = BodySegmenter(fps, params, primitives)
    period = 1e9 / float(fps)
    out: list[LimbSegment] = []
    for t, j in enumerate(np.asarray(joints, np.float64)):
        out += bs.update(t, int(round(t * period)), j)
    return out + bs.flush()


def warm_joints(n: int = 90) -> np.ndarray:
    """A small synthetic skeleton clip (n, 16, 3) — upright body, all limbs swinging in
    changing planes, one NaN stretch — that exercises every kernel path (for warm-up)."""
    base = np.array([[0, 0, 1.0], [0, 0, 1.3], [0, 0, 1.5], [0, 0, 1.7], [0.2, 0, 1.45],
                     [0.2, 0, 1.15], [0.2, 0, 0.9], [-0.2, 0, 1.45], [-0.2, 0, 1.15],
                     [-0.2, 0, 0.9], [0.1, 0, 1.0], [0.1, 0, 0.55], [0.1, 0, 0.1],
                     [-0.1, 0, 1.0], [-0.1, 0, 0.55], [-0.1, 0, 0.1]])
    out = np.repeat(base[None], n, axis=0)
    t = np.arange(n) / 30.0
    a = 0.8 * np.sin(2 * np.pi * 0.7 * t)
    b = 0.5 * np.clip(np.sin(2 * np.pi * 0.35 * t), 0, None)
    for lb in LIMBS:
        r = base[lb.root]
        l1 = np.linalg.norm(base[lb.hinge] - r)
        l2 = np.linalg.norm(base[lb.end] - base[lb.hinge])
        u = np.stack([np.sin(b) * np.cos(a), np.sin(a), -np.cos(b) * np.cos(a)], axis=1)
        out[:, lb.hinge] = r + l1 * u
        out[:, lb.end] = out[:, lb.hinge] + l2 * u
    out[40:46, LIMBS[0].end] = np.nan
    return out

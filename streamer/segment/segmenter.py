"""Online per-limb motion segmentation (seed §3.2, DESIGN §4.3) → :class:`LimbSegment` records.

Per frame, :func:`streamer.segment.step.limb_step` (numba) runs the streaming part on the
limb's :class:`~streamer.segment.state.LimbState`: limb frame, greedy plane test, angles,
low-pass + de-mean, RLS AR(2), d(t) and its peaks, and the limb speed and its extrema. This
module handles the rare events and orders the cuts; its helpers are one state object each:
plane close / merge (:class:`streamer.segment.planegroups.PlaneGroups`), speed cuts
(:class:`streamer.segment.speedcuts.SpeedCuts`), and the records — per-segment AR(2)
least-squares fit with re-split on a large residual (seed step 6), features (plane,
[β1 f1 β2 f2]), descriptor (:class:`streamer.segment.records.SegmentRecords`).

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

import numpy as np

from streamer.messages import LimbSegment
from streamer.segment.gapfill import AnchoredFill, GapFiller
from streamer.segment.params import SegmentParams
from streamer.segment.planegroups import PlaneGroups
from streamer.segment.records import PrimitiveAssigner, SegmentRecords
from streamer.segment.speedcuts import SpeedCuts
from streamer.segment.state import LimbState
from streamer.segment.step import EV_EXIT, EV_MERGE_DUE, EV_MISSING, EV_PEAK, EV_VEXT, limb_step
from streamer.skeleton import CHEST, L_SHOULDER, LIMB_INDEX, LIMBS, NECK, R_SHOULDER, Limb

#: cut kinds, strongest first (a cut closer than min_len to a stronger one is dropped)
_PRIORITY = {"speed": 0, "plane": 1, "ar": 2, "forced": 3}


class LimbSegmenter:
    """Online segmentation of one limb.

    Parameters
    ----------
    limb : Limb or limb name (``left_arm`` …). fps : frame rate (Hz).
    params : SegmentParams, or a dict of its fields (defaults if None). primitives : optional object with
        ``assign(limb_name, plane (4,), features (4,)) -> int``; without it primitive = -1.
    stats : the counter to increment (a node passes its ``ctx.stats``, which heartbeats carry):
        ``missing_frames``, ``forced_cuts``, ``resplits``, ``dropped_<kind>_cuts``,
        ``plane_outliers``, ``plane_merges``, ``plane_cuts``; a fresh Counter if None.
    """

    def __init__(self, limb: Limb | str, fps: float, params: SegmentParams | dict | None = None,
                 primitives: PrimitiveAssigner | None = None, *, stats: Counter | None = None):
        self.limb = LIMBS[LIMB_INDEX[limb]] if isinstance(limb, str) else limb
        self.fps = float(fps)
        if isinstance(params, dict):
            params = SegmentParams.from_dict(params)
        self.params = params or SegmentParams()
        self.primitives = primitives
        self.stats = stats if stats is not None else Counter()
        self.state = LimbState(self.params, self.fps)
        self.speed = SpeedCuts(self.params, self.state)
        self.records = SegmentRecords(self.limb, self.fps, self.params, self.state, primitives, self.stats)
        self._filler = GapFiller(16, self.params.max_gap)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything (segment numbering continues)."""
        self.state.reset()
        self.speed.reset()
        self.records.reset()
        self._gap = 0
        self._planes = PlaneGroups(self.params, self.state.hist_p, self.state.plane_s, self.stats)
        self._queue: list[tuple[int, str]] = []
        self._seg_start = 0

    # ------------------------------------------------------------------ per frame
    def update(self, frame_index: int, stamp_ns: int, joints: np.ndarray) -> list[LimbSegment]:
        """Feed one skeleton frame (16, 3) metres; returns the segments closed by it."""
        j = self._filler.update(np.ascontiguousarray(joints, dtype=np.float64))
        return self._step(int(frame_index), int(stamp_ns), j)

    def _step(self, frame_index: int, stamp_ns: int, j64: np.ndarray) -> list[LimbSegment]:
        st, p = self.state, self.params
        n = st.n
        self.records.stamp(n, frame_index, stamp_ns)  # segments closed by this frame carry its stamp
        lb = self.limb
        ev = limb_step(j64, lb.root, lb.hinge, lb.end, st.ib, st.fb, st.hist)
        early = p.early and p.cues & 4
        if ev == 0:
            self._gap = 0
            if n - self._seg_start >= p.max_len and self._planes.tentative is None:
                return self._force_cut(n + 1)
            if not early:
                return []
        if ev & EV_MISSING:
            self._gap += 1
            self.stats["missing_frames"] += 1
            if self._gap == 1 and n > 0:  # (gaps ≤ max_gap were bridged by the GapFiller)
                out = self._end(n)
                self.reset()
                return out
            return []
        self._gap = 0
        pcuts: list[int] = []
        if ev & EV_EXIT:
            pcuts = self._planes.on_exit(st.closed_s, *st.exit_span, n, bool(ev & EV_MERGE_DUE))
        elif ev & EV_MERGE_DUE:
            pcuts = self._planes.on_merge_due(st.plane_start, n)
        if pcuts and p.cues & 1:
            self._queue += [(c, "plane") for c in pcuts]
        if ev & EV_PEAK and p.cues & 2:
            self._queue.append((st.peak_t - p.ar_offset, "ar"))
        if ev & EV_VEXT:
            self._queue += [(c, "speed") for c in self.speed.on_extremum()]
        t = n - p.speed_half_window
        if early:
            self._queue += [(c, "speed") for c in self.speed.early(t)]
        out = self._process_queue()
        if early and self.speed.provisional_due(t, self._seg_start):
            out += self._emit(self._seg_start, t + 1, provisional=True)
        return out

    # ------------------------------------------------------------------ cuts & segments
    def _process_queue(self) -> list[LimbSegment]:
        """Turn queued cuts into segments, in time order, up to the tentative plane boundary."""
        out: list[LimbSegment] = []
        if not self._queue:
            return out
        self._queue.sort()
        tentative = self._planes.tentative
        horizon = tentative if tentative is not None and self.params.cues & 1 else 1 << 62
        if self.params.cues & 4 and not self.params.early:
            horizon = min(horizon, self.speed.horizon)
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
        j = self.records.best_peak(a + ml, n - ml)
        c = j if j is not None else n - ml
        out = self._emit(a, c)
        self._seg_start = c
        self.stats["forced_cuts"] += 1
        return out

    def _emit(self, a: int, b: int, provisional: bool = False) -> list[LimbSegment]:
        return self.records.emit(a, b, self._planes, provisional)

    def _end(self, n: int) -> list[LimbSegment]:
        """Close everything at count ``n`` (exclusive): pending merge, queued cuts, open segment."""
        pcuts = self._planes.end(self.state.plane_start, n)
        if pcuts and self.params.cues & 1:
            self._queue += [(c, "plane") for c in pcuts]
        if self.params.cues & 4:
            self._queue += [(c, "speed") for c in self.speed.end(n)]
        out = self._process_queue()
        if n - self._seg_start >= self.params.min_len:
            out += self._emit(self._seg_start, n)
        self._seg_start = n
        return out

    def flush(self) -> list[LimbSegment]:
        """End of stream: emit the open segment; the limb then starts afresh."""
        n = self.state.n
        out = self._end(n) if n > 0 else []
        self.reset()
        self._filler.reset()
        return out


class BodySegmenter:
    """The four limbs' :class:`LimbSegmenter` on one skeleton stream.

    ``stats``: the counter all four limbs increment (a node passes its ``ctx.stats``; counters
    as in :class:`LimbSegmenter`, summed over the limbs); None: each limb counts into a Counter
    of its own (``limbs[i].stats``, per-limb numbers for evaluations).
    """

    def __init__(self, fps: float, params: SegmentParams | dict | None = None,
                 primitives: PrimitiveAssigner | None = None, *, stats: Counter | None = None):
        if isinstance(params, dict):
            params = SegmentParams.from_dict(params)
        self._stats = stats
        self.limbs = [LimbSegmenter(lb, fps, params, primitives, stats=stats) for lb in LIMBS]
        self._filler = GapFiller(16, self.limbs[0].params.max_gap)
        self._chest = AnchoredFill(CHEST, NECK, L_SHOULDER, R_SHOULDER)  # chest from neck + shoulder yaw

    @property
    def stats(self) -> Counter:
        """The shared counter, or (``stats=None``) the sum of the limbs' own counters."""
        return self._stats if self._stats is not None else sum((ls.stats for ls in self.limbs), Counter())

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

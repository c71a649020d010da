"""Speed-minimum cuts of the online limb segmentation (``SegmentParams.cues`` bit 4; not in
the seed): :class:`SpeedCuts`, the state object :class:`streamer.segment.segmenter.LimbSegmenter`
holds for them.

The numba kernel (:func:`streamer.segment.kinematics.speed_track`) tracks the limb speed v (the sum of the
upper- and lower-limb unit vectors' angular speeds, rad/s, known ``speed_half_window`` frames
late) and confirms its extrema with hysteresis. A dip between two maxima is a boundary when it
is deep enough; its cut(s) go where the speed leaves / re-enters a low band (one cut in the
middle of a short dip, a stop and a start around a rest).

``early = 0`` decides a dip only once the next maximum is confirmed (the look-ahead costs
~0.7 s). ``early = 1`` (default) decides without it: a stop is cut once v stayed below the band
of the previous peak for ``run_split`` frames, a short dip once v rose clearly out of it (past
the band, past min/dip and by v_margin), and only the start after a rest waits for the next
maximum — meanwhile the resting limb's open segment is published every ``open_every`` frames
as a provisional record, so consumers are not held up. Held-out F1 0.932 vs 0.937 at ±5
frames, emission latency median 10 frames vs 21 (tools/eval_segmentation.py).
"""
from __future__ import annotations

import numpy as np

from streamer.segment.params import SegmentParams
from streamer.segment.state import LimbState

Extremum = tuple[int, float]  # (frame count, speed rad/s)


class SpeedCuts:
    """Speed-cut decisions of one limb. Each method returns the cuts (frame counts) it made;
    the segmenter queues them with the other cut sources.

    Parameters
    ----------
    params : SegmentParams. state : the limb's kernel state (speed history ``hist_v``, the
        frame count and the extremum tracker are read from it, never written).

    Attributes
    ----------
    vmax : last confirmed speed maximum, or None. vmin : confirmed minimum after it, or None.
    rest : early: first frame count of the current rest (its stop cut was made), or None.
    below : early: first frame count of the current run below the rest threshold, or None.
    """

    def __init__(self, params: SegmentParams, state: LimbState):
        self.p, self.state = params, state
        self.reset()

    def reset(self) -> None:
        self.vmax: Extremum | None = None
        self.vmin: Extremum | None = None
        self.rest: int | None = None
        self.below: int | None = None

    @property
    def horizon(self) -> int:
        """``early = 0``: future speed cuts lie after the last confirmed maximum."""
        return self.vmax[0] + 1 if self.vmax is not None else 0

    def on_extremum(self) -> list[int]:
        """The kernel confirmed a speed extremum (EV_VEXT)."""
        kind, t, v = self.state.extremum
        if kind == 0:
            self.vmin = (t, v)
            return []
        cuts = self._resolve(self.vmax, self.vmin, (t, v)) if self.vmin is not None else []
        self.vmax, self.vmin = (t, v), None
        return cuts

    def end(self, n: int) -> list[int]:
        """End of the limb's stream at frame count ``n``: the pending dip, then a clean slate
        whose horizon is released."""
        mn, cuts = self.vmin, []
        if mn is None:
            mn = self.state.running_min
            mn = mn if mn is not None and np.isfinite(mn[1]) else None
        if mn is not None and self.vmax is not None and self.rest is None:
            cuts = self._dip_cuts(self.vmax, mn, None)
        self.vmax = (n, 0.0)
        self.vmin = self.rest = self.below = None
        return cuts

    def _dip_cuts(self, prev: tuple[int, float] | None, mn: tuple[int, float],
                  nxt: tuple[int, float] | None) -> list[int]:
        """Cuts (frame counts) of a speed minimum between two maxima (None = stream edge)."""
        p = self.p
        ref = min(prev[1] if prev else np.inf, nxt[1] if nxt else np.inf)
        if not (mn[1] < p.dip * ref and ref - mn[1] > p.v_margin):
            return []
        H = p.history
        left = right = None
        if prev is not None:
            a = max(prev[0] + 1, self.state.n - H + 1)
            v = self.state.hist_v[self.state.rows(a, mn[0] + 1)]
            low = np.flatnonzero(v < self._thr(prev))
            left = a + int(low[0]) if len(low) else None
        if nxt is not None:
            v = self.state.hist_v[self.state.rows(mn[0], nxt[0])]
            low = np.flatnonzero(v < self._thr(nxt))
            right = mn[0] + int(low[-1]) if len(low) else None
        off, e = p.speed_offset, p.edge_offset
        if left is not None and right is not None:
            if right - left >= p.run_split:
                return [left - e - off, right + e - off]
            return [(left + right) // 2 - off]
        if prev is None and right is not None:
            return [right + e - off]
        if nxt is None and left is not None:
            return [left - e - off]
        return [mn[0] - off]

    def _thr(self, peak: tuple[int, float] | None) -> float:
        p = self.p
        return max(p.v_floor, p.edge_frac * peak[1]) if peak is not None else p.v_floor

    def _resolve(self, prev, mn, nxt) -> list[int]:
        """Cuts of the dip ``mn`` after ``prev``; ``nxt`` = next maximum or, early, the
        frame/speed that proved the rise. After a rest whose stop was already cut only the
        start cut remains (decided at the next maximum, as :meth:`_dip_cuts` would)."""
        if self.rest is None:
            return self._dip_cuts(prev, mn, nxt)
        p, thr = self.p, self._thr(nxt)
        v = self.state.hist_v[self.state.rows(mn[0], nxt[0] + 1)]
        low = np.flatnonzero(v < thr)
        self.rest = None
        if not len(low):
            return []
        # (may fall before the end of the last provisional record, whose rest band was wider)
        return [mn[0] + int(low[-1]) + p.edge_offset - p.speed_offset]

    def early(self, t: int) -> list[int]:
        """Per frame (speed known up to frame count t): cut a stop once the limb rests, a dip
        once the speed rose clearly out of it (``SegmentParams.early``)."""
        if t < 0:
            return []
        p = self.p
        v = float(self.state.hist_v[t % p.history])
        band = self._thr(self.vmax)                     # where cuts go (as _dip_cuts)
        thr = max(band, p.rest_floor)                    # what counts as resting
        if self.vmin is not None:                       # a confirmed minimum, next max pending
            mn = self.vmin
            if self.rest is not None:                 # a start after a rest: cut at the next peak
                self.below = None
            elif self.vmax is not None and v >= max(band, mn[1] / p.dip, mn[1] + p.v_margin):
                # the next peak is not known yet: its edge threshold is taken from the previous one
                nxt = (t + 1, max(v, self.vmax[1]))
                cuts = self._resolve(self.vmax, mn, nxt)
                self.vmin = None
                self.below = None
                return cuts
            return []
        if v >= thr:
            self.below = None
            return []
        if self.below is None:
            self.below = t
        if self.rest is None and t - self.below >= p.run_split and self.state.seeking_min:
            pk = self.vmax
            self.rest = self.below        # still since the stream (re)started or a small move
            if pk is not None and pk[1] - thr > p.v_margin and self.below > pk[0]:   # a stop
                a = max(pk[0] + 1, self.state.n - p.history + 1)
                v_after = self.state.hist_v[self.state.rows(a, t + 1)]
                low = v_after < band if (v_after < band).any() else v_after < thr
                left = a + int(np.argmax(low))                                  # as _dip_cuts
                self.rest = left
                return [left - p.edge_offset - p.speed_offset]
        return []

    def provisional_due(self, t: int, seg_start: int) -> bool:
        """Publish the resting limb's open segment [seg_start, t] now (every ``open_every`` frames)?"""
        p = self.p
        return (self.rest is not None and self.below is not None and t + 1 - seg_start >= p.min_len
                and t % max(p.open_every, 1) == 0)

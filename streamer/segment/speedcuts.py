"""Speed-minimum cuts of the online limb segmentation (``SegmentParams.cues`` bit 4; not in
the seed), as a mixin of :class:`streamer.segment.segmenter.LimbSegmenter`.

The numba kernel (:func:`streamer.segment.step.speed_track`) tracks the limb speed v (the sum of the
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

from streamer.messages import LimbSegment
from streamer.segment.step import FS_MODE, IS_N


class SpeedCuts:
    """Speed-cut decisions; needs the segmenter's ``params``, ``_hist_v``, ``_ist``, ``_fst``,
    ``_queue``, ``_seg_start``, ``_ring_idx`` and ``_emit``."""

    def _dip_cuts(self, prev: tuple[int, float] | None, mn: tuple[int, float],
                  nxt: tuple[int, float] | None) -> list[int]:
        """Cuts (frame counts) of a speed minimum between two maxima (None = stream edge)."""
        p = self.params
        ref = min(prev[1] if prev else np.inf, nxt[1] if nxt else np.inf)
        if not (mn[1] < p.dip * ref and ref - mn[1] > p.v_margin):
            return []
        H = p.history
        left = right = None
        if prev is not None:
            a = max(prev[0] + 1, int(self._ist[IS_N]) - H + 1)
            v = self._hist_v[self._ring_idx(a, mn[0] + 1)]
            low = np.flatnonzero(v < self._thr(prev))
            left = a + int(low[0]) if len(low) else None
        if nxt is not None:
            v = self._hist_v[self._ring_idx(mn[0], nxt[0])]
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
        p = self.params
        return max(p.v_floor, p.edge_frac * peak[1]) if peak is not None else p.v_floor

    def _resolve(self, prev, mn, nxt) -> list[int]:
        """Cuts of the dip ``mn`` after ``prev``; ``nxt`` = next maximum or, early, the
        frame/speed that proved the rise. After a rest whose stop was already cut only the
        start cut remains (decided at the next maximum, as :meth:`_dip_cuts` would)."""
        if self._rest is None:
            return self._dip_cuts(prev, mn, nxt)
        p, thr = self.params, self._thr(nxt)
        v = self._hist_v[self._ring_idx(mn[0], nxt[0] + 1)]
        low = np.flatnonzero(v < thr)
        self._rest = None
        if not len(low):
            return []
        # (may fall before the end of the last provisional record, whose rest band was wider)
        return [mn[0] + int(low[-1]) + p.edge_offset - p.speed_offset]

    def _early(self, t: int) -> None:
        """Per frame (speed known up to frame count t): cut a stop once the limb rests, a dip
        once the speed rose clearly out of it (``SegmentParams.early``)."""
        if t < 0:
            return
        p = self.params
        v = float(self._hist_v[t % p.history])
        band = self._thr(self._vmax)                     # where cuts go (as _dip_cuts)
        thr = max(band, p.rest_floor)                    # what counts as resting
        if self._vmin is not None:                       # a confirmed minimum, next max pending
            mn = self._vmin
            if self._rest is not None:                 # a start after a rest: cut at the next peak
                self._below = None
            elif self._vmax is not None and v >= max(band, mn[1] / p.dip, mn[1] + p.v_margin):
                # the next peak is not known yet: its edge threshold is taken from the previous one
                nxt = (t + 1, max(v, self._vmax[1]))
                self._queue += [(c, "speed") for c in self._resolve(self._vmax, mn, nxt)]
                self._vmin = None
                self._below = None
            return
        if v >= thr:
            self._below = None
            return
        if self._below is None:
            self._below = t
        if self._rest is None and t - self._below >= p.run_split and self._fst[FS_MODE] == 0.0:
            pk = self._vmax
            self._rest = self._below        # still since the stream (re)started or a small move
            if pk is not None and pk[1] - thr > p.v_margin and self._below > pk[0]:   # a stop
                a = max(pk[0] + 1, int(self._ist[IS_N]) - p.history + 1)
                v_after = self._hist_v[self._ring_idx(a, t + 1)]
                low = v_after < band if (v_after < band).any() else v_after < thr
                left = a + int(np.argmax(low))                                  # as _dip_cuts
                self._rest = left
                self._queue.append((left - p.edge_offset - p.speed_offset, "speed"))

    def _provisional(self, t: int) -> list[LimbSegment]:
        """The resting limb's open segment, every ``open_every`` frames."""
        p = self.params
        if self._below is None or t + 1 - self._seg_start < p.min_len or t % max(p.open_every, 1):
            return []
        return self._emit(self._seg_start, t + 1, provisional=True)

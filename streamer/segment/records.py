"""From a span of frames to :class:`~streamer.messages.LimbSegment` records (seed §3.2.2.2,
§3.3.1): the segment's least-squares AR(2) fit with the seed's re-split (step 6), its
features [β1 f1 β2 f2], descriptor, plane and primitive, and its frame indices and times.
"""
from __future__ import annotations

from collections import Counter
from typing import Protocol

import numpy as np

from streamer.messages import LimbSegment
from streamer.segment.descriptor import DIM, describe_ring_nb
from streamer.segment.features import ar2_fit_ring, ar_features_theta
from streamer.segment.params import SegmentParams
from streamer.segment.planegroups import PlaneGroups
from streamer.segment.state import LimbState
from streamer.skeleton import Limb


class PrimitiveAssigner(Protocol):
    def assign(self, limb_name: str, plane: np.ndarray, features: np.ndarray,
               descriptor: np.ndarray | None = None) -> int: ...


class SegmentRecords:
    """Builds one limb's segment records from its kernel history.

    Parameters
    ----------
    limb, fps, params, primitives : as :class:`streamer.segment.segmenter.LimbSegmenter`.
    state : the limb's kernel state (``hist_x``, ``hist_s``, ``hist_u``, ``hist_p`` are read).
    stats : counter of ``resplits``.

    ``seg_index`` numbers the closed segments; it continues across :meth:`reset`.
    """

    def __init__(self, limb: Limb, fps: float, params: SegmentParams, state: LimbState,
                 primitives: PrimitiveAssigner | None, stats: Counter):
        self.limb, self.fps, self.params, self.state = limb, fps, params, state
        self.primitives, self.stats = primitives, stats
        self.seg_index = 0
        self._period_ns = int(round(1e9 / fps))
        self.reset()

    def reset(self) -> None:
        H = self.params.history
        self._frame = np.zeros(H, np.int64)   # frame index and capture time of each history row
        self._ns = np.zeros(H, np.int64)
        self._last_ns = 0

    def stamp(self, n: int, frame_index: int, stamp_ns: int) -> None:
        """Frame count ``n`` is frame ``frame_index`` captured at ``stamp_ns``; segments closed
        from now on carry this stamp."""
        h = n % self.params.history
        self._frame[h], self._ns[h] = frame_index, stamp_ns
        self._last_ns = stamp_ns

    def best_peak(self, lo: int, hi: int) -> int | None:
        """Frame count of the largest local maximum of s(t) in [lo, hi), or None."""
        if hi - lo < 1:
            return None
        s = self.state.hist_s[self.state.rows(lo - 1, hi + 1)]
        inner = s[1:-1]
        is_max = (inner > s[:-2]) & (inner >= s[2:])
        if not is_max.any():
            return None
        i = int(np.argmax(np.where(is_max, inner, -np.inf)))
        return lo + i

    def _ar_fit(self, a: int, b: int) -> tuple[np.ndarray, float]:
        theta = np.empty((4, 2))
        return theta, ar2_fit_ring(self.state.hist_x, a, b, 1e-6, theta)

    def _pieces(self, a: int, b: int, depth: int = 0) -> list[tuple[int, int, np.ndarray, float]]:
        """Segment [a, b) (frame counts) after the seed's step 6: LS AR(2) fit (mean removed);
        if the RMS residual exceeds resid_tol, split at the largest interior peak of the
        smoothed AR-change signal and recurse."""
        theta, resid = self._ar_fit(a, b)
        ml = self.params.min_len
        if resid > self.params.resid_tol and b - a >= 2 * ml and depth < 8:
            j = self.best_peak(a + ml, b - ml)
            if j is not None:
                self.stats["resplits"] += 1
                return self._pieces(a, j, depth + 1) + self._pieces(j, b, depth + 1)
        return [(a, b, theta, resid)]

    def emit(self, a: int, b: int, planes: PlaneGroups, provisional: bool = False) -> list[LimbSegment]:
        """Records of the segment [a, b) (frame counts): one, or more after re-splits; a
        provisional record (the open segment of a resting limb) is never split or numbered."""
        out = []
        H = self.params.history
        pieces = [(a, b, *self._ar_fit(a, b))] if provisional else self._pieces(a, b)
        for s, e, theta, resid in pieces:
            plane = planes.plane_for(s, e)
            feats = np.empty(4)
            ar_features_theta(theta, self.fps, feats)
            desc = np.empty(DIM)
            describe_ring_nb(self.state.hist_u, self.state.hist_p, s, e, self.fps, desc)
            prim = -1
            if self.primitives is not None:
                prim = int(self.primitives.assign(self.limb.name, plane, feats, desc))
            last = (e - 1) % H
            out.append(LimbSegment(
                stamp_ns=int(self._last_ns), limb=self.limb.name, seg_index=self.seg_index,
                start_frame=int(self._frame[s % H]), end_frame=int(self._frame[last]) + 1,
                start_ns=int(self._ns[s % H]),
                end_ns=int(self._ns[last]) + self._period_ns, primitive=prim,
                residual=float(resid), plane=plane.astype(np.float32),
                features=feats.astype(np.float32), descriptor=desc.astype(np.float32),
                provisional=provisional))
            if not provisional:
                self.seg_index += 1
        return out

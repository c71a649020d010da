"""Body action units and multiple feature streams (seed §3.4.1–3.4.2), batch and online.

The four limbs' primitive timelines are laid on one frame axis. Observations are sampled on
the global grid t = k·λ (frames): the label each limb holds at t (the latest of its
segments started at or before t; the first one before it starts) → one row of O (T × 4).
A unit ends where the limbs' primitive end times fall close together: at least
``min_limbs`` different limbs end within ``window`` frames (seed §3.4.1 (3)); the unit end
is the mean of those end times, and the next unit starts there (§3.4.1 (4)).

Online (:class:`UnitTracker`): segments of different limbs arrive interleaved, each limb's in
order. The observation at t is emitted once every limb has a closed segment reaching past
t + window (so boundaries ≤ t are already decided), or, for a limb that emitted nothing for
``timeout`` frames behind the most advanced limb, with the symbol :data:`UNKNOWN` for it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: symbol of a limb without data (marginalised by :mod:`streamer.recognise.hmm`)
UNKNOWN = -1
N_LIMBS = 4


@dataclass
class UnitParams:
    lam: int = 4            # sampling interval λ, frames
    window: int = 1         # end times of different limbs within this many frames coincide
    min_limbs: int = 3      # how many limbs must end together to close a unit
    min_len: int = 20       # frames; shorter units are not closed (their ends are skipped)
    max_len: int = 0        # frames; > 0 forces a boundary after this long without one
    timeout: int = 60       # frames a limb may lag the most advanced one before it is UNKNOWN

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class UnitTracker:
    """Online body action units from interleaved per-limb segments.

    ``add(limb, start, end, primitive, provisional)`` and ``flush()`` return events in time
    order: ``("obs", t, O_t (4,) int64)``, ``("end", b, None)`` (a unit closed at frame b) and
    ``("rest", t, None)`` just before an observation at which every limb rests (its segment
    at t was published as a provisional, resting one).
    """

    def __init__(self, params: UnitParams | None = None, n_limbs: int = N_LIMBS):
        self.p = params or UnitParams()
        self.n = n_limbs
        self.reset()

    def reset(self) -> None:
        # per limb: (start, end, primitive, provisional, rest = was published while resting)
        self.segs: list[list[tuple[int, int, int, bool, bool]]] = [[] for _ in range(self.n)]
        self.progress = np.full(self.n, -1, np.int64)   # end frame of each limb's last segment
        self.ends: list[tuple[int, int]] = []            # unevaluated (end frame, limb)
        self.bounds: list[int] = []                      # decided, not yet emitted
        self.last_bound = 0
        self.next_t = 0                                  # next grid sample index·λ
        self.origin: int | None = None
        self.dropped = 0

    # ---- input ---------------------------------------------------------------------------
    def add(self, limb: int, start: int, end: int, primitive: int, provisional: bool = False) -> list:
        """A segment [start, end) of ``limb``; ``provisional`` = the limb's open segment so
        far (it may be extended and relabelled by later records with the same start; the
        observations already emitted keep the label they were given)."""
        s = self.segs[limb]
        again = bool(s) and s[-1][0] == start and s[-1][3]    # supersedes a provisional record
        if end <= start or (end <= self.progress[limb] and not again):
            self.dropped += 1          # out of order or empty: ignored
            return []
        if self.origin is None:
            self.origin = int(start) - int(start) % self.p.lam
            self.next_t = self.origin
            self.last_bound = self.origin
        if again:
            s.pop()
        s.append((int(start), int(end), int(primitive), bool(provisional), bool(provisional or again)))
        self.progress[limb] = max(int(end), int(self.progress[limb]))
        if not provisional:
            self.ends.append((int(end), limb))
        return self._advance(self._frontier())

    def flush(self) -> list:
        """End of stream: decide and emit everything up to the most advanced limb."""
        if self.origin is None:
            return []
        top = int(self.progress.max())
        return self._advance(top + self.p.window, final_end=self._frontier())

    # ---- internals -----------------------------------------------------------------------
    def _frontier(self) -> int:
        lo, hi = int(self.progress.min()), int(self.progress.max())
        if self.p.timeout > 0:
            lo = max(lo, hi - self.p.timeout)
        return lo

    def _decide(self, frontier: int) -> None:
        p = self.p
        self.ends.sort()
        while self.ends and self.ends[0][0] + p.window <= frontier:
            e0 = self.ends[0][0]
            first: dict[int, int] = {}
            for e, l in self.ends:
                if e > e0 + p.window:
                    break
                first.setdefault(l, e)
            b = int(round(np.mean(list(first.values()))))
            if len(first) >= p.min_limbs and b - self.last_bound >= p.min_len:
                self._bound(b)
                self.ends = [x for x in self.ends if x[0] > e0 + p.window]
            else:
                self.ends.pop(0)
        if p.max_len > 0:
            while frontier - self.last_bound > p.max_len + p.window:
                self._bound(self.last_bound + p.max_len)

    def _bound(self, b: int) -> None:
        b = max(b, self.next_t, self.last_bound + 1)   # a late (timed-out) limb cannot reopen the past
        self.bounds.append(b)
        self.last_bound = b

    def _label(self, limb: int, t: int, at_flush: bool) -> tuple[int, bool]:
        """(primitive, resting) of ``limb`` at frame t."""
        s = self.segs[limb]
        if not s or (self.progress[limb] <= t and not at_flush):
            return UNKNOWN, False   # timed out: no closed segment of this limb reaches t
        i = 0
        while i + 1 < len(s) and s[i + 1][0] <= t:
            i += 1
        if i > 0:
            del s[:i]   # earlier segments are never needed again (t only grows)
        return s[0][2], s[0][4] and t < s[0][1]

    def _advance(self, frontier: int, final_end: int | None = None) -> list:
        self._decide(frontier)
        out: list = []
        limit = frontier - self.p.window if final_end is None else final_end
        while self.next_t < limit:
            t = self.next_t
            while self.bounds and self.bounds[0] <= t:
                out.append(("end", self.bounds.pop(0), None))
            lab = [self._label(l, t, final_end is not None) for l in range(self.n)]
            if all(r for _, r in lab):
                out.append(("rest", t, None))     # every limb rests at t (the unit before is over)
            out.append(("obs", t, np.array([x for x, _ in lab], np.int64)))
            self.next_t += self.p.lam
        if final_end is not None:
            while self.bounds:
                out.append(("end", self.bounds.pop(0), None))
            if final_end > self.last_bound:
                out.append(("end", final_end, None))
                self.last_bound = final_end
        return out


def units_from_segments(segments, params: UnitParams | None = None) -> list[tuple[int, int, np.ndarray]]:
    """Batch version: ``segments`` = iterable of (limb, start, end, primitive) in any order.

    Returns a list of units (start frame, end frame, O (T, 4) int64); units without any
    observation are dropped.
    """
    tr = UnitTracker(params)
    ev: list = []
    for limb, s, e, prim in sorted(segments, key=lambda x: (x[2], x[0])):
        ev += tr.add(int(limb), int(s), int(e), int(prim))
    ev += tr.flush()
    return split_events(ev, tr.origin or 0)


def split_events(events, origin: int = 0) -> list[tuple[int, int, np.ndarray]]:
    """Group a tracker's event list into units (start, end, O)."""
    units, cur, start = [], [], origin
    for kind, t, o in events:
        if kind == "obs":
            cur.append(o)
        elif kind == "end":
            if cur:
                units.append((start, t, np.array(cur, np.int64)))
            cur, start = [], t
    if cur:
        units.append((start, int(t) + 1, np.array(cur, np.int64)))
    return units


def sample_observations(segments, start: int, end: int, lam: int) -> np.ndarray:
    """O (T, 4) on the grid k·λ within [start, end) from (limb, start, end, primitive) tuples."""
    by_limb: list[list[tuple[int, int, int]]] = [[] for _ in range(N_LIMBS)]
    for limb, s, e, prim in segments:
        by_limb[int(limb)].append((int(s), int(e), int(prim)))
    for b in by_limb:
        b.sort()
    t0 = -(-int(start) // lam) * lam
    times = np.arange(t0, int(end), lam)
    out = np.full((len(times), N_LIMBS), UNKNOWN, np.int64)
    for l, segs in enumerate(by_limb):
        if not segs:
            continue
        starts = np.array([s[0] for s in segs])
        idx = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(segs) - 1)
        out[:, l] = np.array([s[2] for s in segs])[idx]
    return out

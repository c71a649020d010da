"""Online plane groups of one limb: refinement and merge of the greedy planes (seed §3.2.1).

The numba kernel (:mod:`streamer.segment.step`) grows the open plane and closes it when a point
leaves it (minus its k transition points). Here, on each close, the plane is refined (outliers
beyond ``d_th`` dropped, seed §3.2.1.1 step 2) and the *tentative* boundary to the next plane
is decided by the merge test (§3.2.1.2) once the next plane has ``n_merge`` points or closes:
merged → the open plane absorbs the previous one and the boundary disappears; else the
boundary is confirmed. Groups are kept with their time spans [start, end) (frame counts) so a
segment can be given the plane that covers most of it.
"""
from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from streamer.segment.params import SegmentParams
from streamer.segment.planes import is_planar, plane_from_scatter, refine_plane, scatter_of

_OPEN_END = 1 << 62


def plane_of(scatter: np.ndarray) -> np.ndarray:
    """Sign-normalised TLS plane (4,) of a scatter (10,)."""
    plane, w = np.empty(4), np.empty(3)
    plane_from_scatter(scatter, plane, w)
    return plane


class PlaneGroups:
    """Plane bookkeeping of one limb.

    Parameters
    ----------
    params : SegmentParams. hist_p : (H, 3) ring of upper-limb points (frame count % H).
    plane_s : (10,) the kernel's open-plane scatter (modified in place on a merge).
    stats : Counter for ``plane_outliers``, ``plane_merges``, ``plane_cuts``.
    """

    def __init__(self, params: SegmentParams, hist_p: np.ndarray, plane_s: np.ndarray,
                 stats: Counter):
        self.p, self.hist_p, self.plane_s, self.stats = params, hist_p, plane_s, stats
        self.prev: dict[str, Any] | None = None  # last closed group: scatter, ranges, start, end
        self.open_ranges: list[tuple[int, int]] = []  # fit ranges merged into the open group
        self.open_start = 0  # span start of the open group
        self.spans: list[tuple[int, int, np.ndarray]] = []  # decided groups: start, end, plane
        self.tentative: int | None = None  # boundary awaiting the merge decision

    def _points(self, ranges: list[tuple[int, int]], n: int) -> np.ndarray | None:
        ranges = [(a, b) for a, b in ranges if b > a]
        if not ranges or min(a for a, _ in ranges) <= n - self.p.history:
            return None  # (partly) overwritten in the ring
        H = self.p.history
        return self.hist_p[np.concatenate([np.arange(a, b) % H for a, b in ranges])]

    def on_exit(self, closed_s: np.ndarray, a: int, b: int, n: int, merge_due: bool) -> list[int]:
        """The open plane closed: own fit points [a, b), scatter ``closed_s``; the next plane
        starts at the boundary b. Returns newly confirmed boundaries."""
        closed = {"scatter": closed_s.copy(), "ranges": self.open_ranges + [(a, b)],
                  "start": self.open_start, "end": b}
        pts = self._points(closed["ranges"], n)
        if pts is not None and len(pts) >= 3:  # outlier refinement
            _, _, keep = refine_plane(pts, self.p.d_th)
            self.stats["plane_outliers"] += int((~keep).sum())
            closed["scatter"] = scatter_of(pts[keep])
        cuts: list[int] = []
        if merge_due:  # the previous plane vs this short one
            merged = self._decide(closed, n, cuts)
            closed = merged or closed
        self.prev, self.open_ranges, self.open_start = closed, [], b
        self.tentative = b
        return cuts

    def on_merge_due(self, own_start: int, n: int) -> list[int]:
        """The open plane reached ``n_merge`` points (own points [own_start, n])."""
        cuts: list[int] = []
        newer = {"scatter": self.plane_s, "ranges": [(own_start, n + 1)], "start": self.open_start,
                 "end": n + 1}
        if self._decide(newer, n, cuts) is not None:  # the open group absorbs the previous one
            self.plane_s += self.prev["scatter"]
            self.open_ranges = self.prev["ranges"] + self.open_ranges
            self.open_start = self.prev["start"]
            self.prev = None
        return cuts

    def end(self, own_start: int, n: int) -> list[int]:
        """End of the limb's stream: decide a pending boundary."""
        cuts: list[int] = []
        if self.tentative is not None:
            self._decide({"scatter": self.plane_s.copy(), "ranges": [(own_start, n)],
                          "start": self.open_start, "end": n}, n, cuts)
        return cuts

    def _decide(self, newer: dict, n: int, cuts: list[int]) -> dict | None:
        prev = self.prev
        if prev is not None and self._coplanar(prev, newer, n):
            self.stats["plane_merges"] += 1
            self.tentative = None
            return {"scatter": prev["scatter"] + newer["scatter"],
                    "ranges": prev["ranges"] + newer["ranges"], "start": prev["start"],
                    "end": newer["end"]}
        if prev is not None:
            self.spans.append((prev["start"], prev["end"], plane_of(prev["scatter"])))
            del self.spans[:-8]
        if self.tentative is not None:
            cuts.append(self.tentative)
            self.stats["plane_cuts"] += 1
        self.tentative = None
        return None

    def _coplanar(self, prev: dict, newer: dict, n: int) -> bool:
        """Seed merge test (λ3/λ1 < e_th on the merged scatter) and, where the points are still
        in the history, every point within ``merge_dist`` of the merged plane (online the new
        plane is short when tested, and a stub of another plane hides in the eigenvalue ratio)."""
        merged = prev["scatter"] + newer["scatter"]
        if not is_planar(merged, self.p.e_th):
            return False
        pts = self._points(prev["ranges"] + newer["ranges"], n)
        if pts is None:
            return True
        plane = plane_of(merged)
        return bool(np.abs(pts @ plane[:3] + plane[3]).max() <= self.p.merge_dist)

    def plane_for(self, a: int, b: int) -> np.ndarray:
        """Plane (4,) of the group covering most of [a, b) (running fit for the open group)."""
        cands: list[tuple[int, int, Any]] = list(self.spans)
        if self.prev is not None:
            cands.append((self.prev["start"], self.prev["end"], "prev"))
        cands.append((self.open_start, _OPEN_END, "open"))
        best, bo = cands[-1], -1
        for c in cands:
            ov = min(b, c[1]) - max(a, c[0])
            if ov > bo:
                best, bo = c, ov
        if isinstance(best[2], np.ndarray):
            return best[2]
        return plane_of(self.plane_s if best[2] == "open" else self.prev["scatter"])

"""The queue of one ``fresh`` input: every message in order, unless it waited too long.

A ``latest`` edge keeps one message, so a consumer descheduled for more than one frame period
(a 2-core machine running camera, pose, segment, recognise and recorder) loses sets it could
have processed a moment later. A ``fresh`` edge queues instead and drops only what is older
than its budget ``max_lag_ms`` when the consumer comes to take it: the age of a message is
the time since its producer published it (header ``sent_ns``, the producer's wall clock; a
negative age from clock skew counts as 0), not since its capture, so a replay that keeps its
recorded stamps is not all stale. No zmq here: :mod:`.inputs` feeds it.
"""
from __future__ import annotations

from collections import Counter, deque
from typing import Any


class FreshQueue:
    """Messages of input ``name``, oldest first, at most ``cap`` of them.

    Every message pushed is either returned by :meth:`pop` or counted in ``stats``:
    ``dropped_stale_<name>`` (older than ``max_lag_ms`` when its turn came) or
    ``dropped_<name>`` (the queue was full: the oldest one went).

    Parameters
    ----------
    name : str
        The input's name (for the counters).
    max_lag_ms : float
        Freshness budget, ms (> 0).
    cap : int
        Most messages held (≥ 1); the consumer's receive queue is as long.
    stats : Counter
        Where the drops are counted.
    """

    def __init__(self, name: str, max_lag_ms: float, cap: int, stats: Counter):
        self.budget_ns = int(max_lag_ms * 1e6)
        self.cap = max(1, int(cap))
        self.stats = stats
        self._stale, self._full = f"dropped_stale_{name}", f"dropped_{name}"
        self._q: deque[tuple[int, Any]] = deque()

    def __len__(self) -> int:
        return len(self._q)

    def push(self, sent_ns: int, item: Any) -> None:
        """Queue ``item`` published at ``sent_ns`` (ns, wall clock)."""
        if len(self._q) >= self.cap:
            self._q.popleft()
            self.stats[self._full] += 1
        self._q.append((int(sent_ns), item))

    def pop(self, now_ns: int) -> Any | None:
        """The oldest item not older than the budget at ``now_ns`` (None: none left); the
        stale ones before it are dropped and counted."""
        q = self._q
        while q:
            sent, item = q.popleft()
            if now_ns - sent <= self.budget_ns:
                return item
            self.stats[self._stale] += 1
        return None

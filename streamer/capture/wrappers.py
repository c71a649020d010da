"""Frame sources around frame sources: reconnecting cameras, wall-clock stamps, paced replay, loops.

Each wrapper is itself a :class:`~streamer.capture.base.FrameSource` (``cameras``, ``open``,
``read``, ``close``); the camera node stacks them (:func:`streamer.capture.live_source`):

- :class:`ReconnectingSource` — a camera that stops delivering (unplugged, frozen, driver error:
  its ``read`` raises CaptureError) is reported in one log line, closed and reopened with
  exponential backoff while ``read`` returns ``[]``; frames already delivered stay delivered.
  A reopen succeeds when frames flow again, not when ``open`` returns: a camera that opens but
  delivers nothing (no USB bandwidth left, a frozen device) is a failed attempt, backing off.
  Counted in ``stats``: ``camera_lost``, ``reopen_ok``, ``reopen_failed``, ``camera_down_ms``.
- :class:`WallClockSource` — device stamps (CLOCK_MONOTONIC: V4L2 buffers, DepthAI's host
  steady clock) moved onto the wall clock (ns since the epoch, what ``sent_ns`` and consumers
  use), by one offset measured at construction, so ``now − stamp_ns`` is the latency.
- :class:`PacedSource` — a recorded source released at ``speed`` × its recorded rate, each read
  when its first frame is due, and (``restamp``) stamped with the replay-time wall clock, as if
  captured now (``stamp' = t0 + (stamp − s0) / speed``).
- :class:`LoopingSource` — a file source started again at its end, stamps continuing one frame
  period after the last (soak tests of hours from a short recording).
"""
from __future__ import annotations

import dataclasses
import logging
import time
from collections import Counter
from collections.abc import Callable

import numpy as np

from streamer.capture.base import Frame, FrameSource
from streamer.errors import CaptureError

log = logging.getLogger(__name__)


def _restamp(frames: list[Frame], f: Callable[[int], int]) -> list[Frame]:
    return [dataclasses.replace(fr, stamp_ns=int(f(fr.stamp_ns))) for fr in frames]


class ReconnectingSource:
    """Reopen ``src`` with backoff when a read raises CaptureError (see the module docstring).

    Parameters
    ----------
    src : the device source; ``open()`` may be called again after ``close()``.
    stats : counter to count in (the node's stats, so the counts reach its heartbeats).
    backoff_s : (first, longest) wait between reopen attempts, doubling in between (s).
    """

    def __init__(self, src: FrameSource, stats: Counter | None = None, backoff_s: tuple[float, float] = (0.5, 8.0),
                 logger: logging.Logger | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        self.src, self.cameras = src, src.cameras
        self.stats = stats if stats is not None else Counter()
        self.first, self.longest = float(backoff_s[0]), float(backoff_s[1])
        self.log = logger or log
        self.clock, self.sleep = clock, sleep
        self.lost_at: float | None = None
        self._delay, self._next, self._attempts, self._noted = self.first, 0.0, 0, 0.0
        self._trial = False              # reopened, no frame yet

    @property
    def lost(self) -> bool:
        return self.lost_at is not None

    def open(self) -> None:
        self.src.open()
        self.cameras = self.src.cameras

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        if self.lost_at is None or self._trial:
            try:
                frames = self.src.read(timeout_s)
            except CaptureError as e:
                if self._trial:          # reopened, but it still delivers nothing: a failed attempt
                    self._close_quietly()
                    self._failed(self.clock(), e)
                else:
                    self._lose(e)
                return []
            if self._trial and frames:   # back only once frames flow again
                gap = self.clock() - self.lost_at
                self.stats["reopen_ok"] += 1
                self.stats["camera_down_ms"] += int(gap * 1000)
                self.log.warning("camera back after %.1f s (reopened at attempt %d)", gap, self._attempts)
                self.lost_at, self._trial = None, False
            return frames
        now = self.clock()
        if now < self._next:
            self.sleep(min(timeout_s, self._next - now))
            return []
        self._attempts += 1
        try:
            self.src.open()
        except CaptureError as e:
            self._failed(now, e)
            return []
        self._trial = True
        return []

    def _failed(self, now: float, e: CaptureError) -> None:
        self._trial = False
        self.stats["reopen_failed"] += 1
        self._delay = min(2 * self._delay, self.longest)
        self._next = self.clock() + self._delay
        if now - self._noted >= 30.0:
            self._noted = now
            self.log.warning("camera still lost after %.0f s (%d reopen attempts, retrying every ≤ %g s): %s",
                             now - self.lost_at, self._attempts, self.longest, e.problem)

    def _lose(self, e: CaptureError) -> None:
        self.stats["camera_lost"] += 1
        self.log.error("camera lost: %s — reopening with backoff %g…%g s; the pipeline stays up", e.problem,
                       self.first, self.longest)
        self._close_quietly()
        self.lost_at = self._noted = self.clock()
        self._delay, self._attempts = self.first, 0
        self._next = self.lost_at + self._delay

    def _close_quietly(self) -> None:
        try:
            self.src.close()
        except Exception:   # a device that vanished may fail to close; it is gone either way
            self.log.debug("closing a lost camera raised", exc_info=True)

    def close(self) -> None:
        self._close_quietly()


class WallClockSource:
    """Frames of ``src`` with their CLOCK_MONOTONIC stamps moved to the wall clock (ns)."""

    def __init__(self, src: FrameSource):
        self.src, self.cameras = src, src.cameras
        self.offset_ns = time.time_ns() - time.monotonic_ns()

    def open(self) -> None:
        self.src.open()
        self.cameras = self.src.cameras

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        frames = self.src.read(timeout_s)
        return frames if not frames else _restamp(frames, lambda s: s + self.offset_ns)

    def close(self) -> None:
        self.src.close()


class PacedSource:
    """``src`` (recorded stamps) released at ``speed`` × real time; ``restamp``: on the replay clock.

    A read waits at most ``timeout_s`` for its frames to be due and returns ``[]`` while they
    are not (so a caller stays responsive across pauses in the recording).
    """

    def __init__(self, src: FrameSource, speed: float = 1.0, restamp: bool = True,
                 clock: Callable[[], int] = time.monotonic_ns, wall: Callable[[], int] = time.time_ns,
                 sleep: Callable[[float], None] = time.sleep):
        if speed <= 0:
            raise ValueError("PacedSource needs speed > 0 (0 = as fast as possible: use the source itself)")
        self.src, self.cameras, self.speed, self.restamp = src, src.cameras, float(speed), restamp
        self.clock, self.wall, self.sleep = clock, wall, sleep
        self._pending: list[Frame] | None = None
        self._s0: int | None = None
        self._m0 = self._w0 = 0

    def open(self) -> None:
        self.src.open()
        self.cameras = self.src.cameras

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        if self._pending is None:
            frames = self.src.read(timeout_s)
            if not frames:
                return frames
            self._pending = frames
        st = min(f.stamp_ns for f in self._pending)
        if self._s0 is None:
            self._s0, self._m0, self._w0 = st, self.clock(), self.wall()
        due = self._m0 + (st - self._s0) / self.speed
        wait = (due - self.clock()) / 1e9
        if wait > 0:
            self.sleep(min(wait, timeout_s))
            if wait > timeout_s:
                return []
        frames, self._pending = self._pending, None
        if self.restamp:
            frames = _restamp(frames, lambda s: self._w0 + round((s - self._s0) / self.speed))
        return frames

    def close(self) -> None:
        self.src.close()


class LoopingSource:
    """A file source made by ``factory()`` read again and again; stamps go on increasing.

    ``loops`` counts the restarts. The frame period (for the gap at the seam) is the median
    spacing of the first pass's read stamps.
    """

    def __init__(self, factory: Callable[[], FrameSource]):
        self.factory = factory
        self.src = factory()
        self.cameras = self.src.cameras
        self.loops = 0
        self._offset = 0
        self._first_raw: int | None = None
        self._last = self._next_start = 0
        self._stamps: list[int] = []

    def open(self) -> None:
        self.src.open()
        self.cameras = self.src.cameras

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        frames = self.src.read(timeout_s)
        if frames is None:
            if not self._stamps:
                return None                     # an empty file would loop forever
            gaps = np.diff(np.unique(self._stamps))
            period = int(np.median(gaps)) if gaps.size else 33_333_333
            self.src.close()
            self.src = self.factory()
            self.src.open()
            self.loops += 1
            self._first_raw = None
            self._next_start = self._last + max(period, 1)
            return []
        if not frames:
            return frames
        first = min(f.stamp_ns for f in frames)
        if self._first_raw is None:
            self._first_raw = first
            self._offset = (self._next_start - first) if self.loops else 0
        out = _restamp(frames, lambda s: s + self._offset) if self._offset else frames
        self._last = max(f.stamp_ns for f in out)
        if not self.loops and len(self._stamps) < 1000:
            self._stamps.append(first)
        return out

    def close(self) -> None:
        self.src.close()

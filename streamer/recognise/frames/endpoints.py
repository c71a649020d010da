"""Endpoint detection of an isolated clip: where the performer stands still before and after.

A single-action clip from a user is rarely cut to the action; the performer often stands still
for seconds before and after it. The filler states (:mod:`.filler`) take frames that no class
explains, but a still pose is explained well by every class's first and last states (they model
the rest pose the training clips start and end in), each a little differently, and over seconds
of standing those small differences outweigh the action (MSR Action3D validation, 2 s of
standing added either side: 90.7 → 78.2 %; with the ends trimmed 90.7 %). As a speech recogniser
drops the silence around an utterance (voice activity detection), :func:`action_span` finds the
still frames at either end of a clip, and
:func:`~streamer.recognise.frames.recognizer.classify` with ``trim=True`` (``streamer evaluate
--trim-still-ends``, its default for frames models; docs/frames.md) scores the observations between them. The
features are still computed over the whole clip (their running medians of size, facing and floor
see the standing too).

A frame is still when the ``STILL_KTH``-th fastest joint moves slower than ``STILL_SPEED`` body
lengths (pelvis–neck) per second, the joints first through a running median over
``STILL_MEDIAN_S`` and a moving average over ``STILL_SMOOTH_S``: Kinect jitter of about a
centimetre stays well below it, a joint thrown away for a frame is no motion, and the
second-fastest joint moves in a one-arm action (hand and elbow). An end is trimmed only when it
stands still for ``STILL_MIN_S`` or longer, and then down to ``STILL_MARGIN_S`` next to the
motion: a shorter rest is the clip's own (the training clips start and end with one; trimming
those too cut short clips by a third, MSR validation −2 of 341). Nothing here is learnt: the
thresholds are in body lengths and seconds.
"""
from __future__ import annotations

from collections import deque
from dataclasses import replace
from itertools import islice

import numpy as np

from streamer.messages import ActionLabel
from streamer.skeleton import NECK, PELVIS

#: still: the STILL_KTH-th fastest joint below this speed [pelvis–neck lengths / s]
STILL_SPEED = 0.2
STILL_KTH = 2
#: a running median over this long [s] first (a joint thrown away for a frame or two is no motion)
STILL_MEDIAN_S = 0.2
#: the joints' moving average before the speeds [s]
STILL_SMOOTH_S = 0.5
#: still time kept next to the motion at either end [s]
STILL_MARGIN_S = 0.3
#: an end is trimmed only if it stands still this long [s]: a shorter rest is part of the clip
STILL_MIN_S = 1.0
#: a burst of motion shorter than this [s] is jitter, not the action
STILL_BURST_S = 0.25
#: a body length below this [m] (no body seen) counts as this
MIN_SIZE_M = 0.05
FALLBACK_SIZE_M = 0.5


def held(joints: np.ndarray) -> np.ndarray:
    """(T, J, 3) with each missing (NaN) entry holding its last seen value, and before it is first
    seen its first seen value (a body picked up late does not jump into view); 0 if never seen."""
    x = np.array(joints, np.float64)
    for t in range(1, len(x)):                 # forward: the last seen value
        bad = np.isnan(x[t])
        x[t][bad] = x[t - 1][bad]
    for t in range(len(x) - 2, -1, -1):        # backward, for what was missing from the start
        bad = np.isnan(x[t])
        x[t][bad] = x[t + 1][bad]
    return np.nan_to_num(x)


def still_frames(joints: np.ndarray, fps: float) -> np.ndarray:
    """(T,) bool: the frames of ``joints`` (T, 16, 3) [m] at ``fps`` [Hz] in which the body is still."""
    T = len(joints)
    if T == 0:
        return np.zeros(0, bool)
    x = held(joints)
    h = round(STILL_MEDIAN_S * fps) // 2
    if h > 0:
        padded = np.concatenate([x[:1].repeat(h, 0), x, x[-1:].repeat(h, 0)])
        x = np.median(np.lib.stride_tricks.sliding_window_view(padded, 2 * h + 1, axis=0), axis=-1)
    w = max(1, round(STILL_SMOOTH_S * fps))
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, 0)])
    lo = np.clip(np.arange(T) - w // 2, 0, T)
    hi = np.clip(np.arange(T) + w - w // 2, 0, T)
    smooth = (c[hi] - c[lo]) / (hi - lo)[:, None, None]
    speed = np.linalg.norm(np.diff(smooth, axis=0, prepend=smooth[:1]), axis=-1) * fps   # (T, J) m/s
    j = np.asarray(joints, np.float64)
    lengths = np.linalg.norm(j[:, NECK] - j[:, PELVIS], axis=-1)
    lengths = lengths[np.isfinite(lengths)]
    size = float(np.median(lengths)) if len(lengths) else 0.0
    if size < MIN_SIZE_M:
        size = FALLBACK_SIZE_M
    k = min(STILL_KTH, speed.shape[1])
    return -np.sort(-speed, axis=1)[:, k - 1] < STILL_SPEED * size


def _without_bursts(moving: np.ndarray, shortest: int) -> np.ndarray:
    """``moving`` (T,) bool without its runs shorter than ``shortest`` frames."""
    out = moving.copy()
    edges = np.flatnonzero(np.diff(np.concatenate([[False], moving, [False]]).astype(np.int8)))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a < shortest:
            out[a:b] = False
    return out


def action_span(joints: np.ndarray, fps: float) -> tuple[int, int]:
    """Frames [a, b) of ``joints`` (T, 16, 3) [m] at ``fps`` [Hz] to score: an end that stands still
    for ``STILL_MIN_S`` or longer is cut to ``STILL_MARGIN_S`` before the first (after the last)
    moving frame, a shorter one kept; the whole clip when it never moves."""
    moving = np.flatnonzero(_without_bursts(~still_frames(joints, fps), round(STILL_BURST_S * fps)))
    if len(moving) == 0:
        return 0, len(joints)
    m, least = round(STILL_MARGIN_S * fps), STILL_MIN_S * fps
    lead, trail = int(moving[0]), len(joints) - 1 - int(moving[-1])
    return (lead - m if lead >= least else 0), (len(joints) - trail + m if trail >= least else len(joints))


#: StillEnds keeps this many seconds of joints: a unit that began further back keeps its start
KEEP_S = 120.0


class StillEnds:
    """The still ends of streamed units, left out of their final labels: ``add(frame, joints)``
    every frame, ``trim(label)`` every label out of the decoder, ``reset()`` at a new stream.

    A final label's frames [start, end) go through :func:`action_span`, as an isolated clip's:
    an end where the performer stands still for ``STILL_MIN_S`` or more (before an action, or
    after it while the decoder still holds the unit) is cut to ``STILL_MARGIN_S`` next to the
    motion. The start is decided once per unit, with its first final label, so a revision keeps
    it (the rule of :mod:`streamer.recognise.labels`); a revision whose trimmed extent equals
    the last one published is dropped (``None``). Provisional labels pass as they are.
    """

    def __init__(self, fps: float, keep_s: float = KEEP_S):
        self.fps = float(fps)
        self.frames: deque = deque(maxlen=max(1, int(keep_s * fps)))
        self.reset()

    def reset(self) -> None:
        self.frames.clear()
        self.first = 0                             # frame index of frames[0]
        self.start: dict[int, int] = {}            # unit_index → its trimmed start frame
        self.last: dict[int, tuple[int, int]] = {}   # unit_index → the last extent published

    def add(self, frame: int, joints: np.ndarray) -> None:
        if not self.frames or frame != self.first + len(self.frames):   # a new run of frames
            self.frames.clear()
            self.first = frame
        elif len(self.frames) == self.frames.maxlen:
            self.first += 1
        self.frames.append(np.array(joints, np.float64))     # a copy: callers may reuse their array

    def trim(self, lab: ActionLabel) -> ActionLabel | None:
        if not lab.final:
            return lab
        u, s0, e0 = lab.unit_index, lab.start_frame, lab.end_frame
        a, b = s0 - self.first, e0 - self.first
        start, end = self.start.get(u), e0
        a0 = max(a, 0)                             # a start older than the buffer: its end only
        if b <= len(self.frames) and b - a0 >= 3:
            lo, hi = action_span(np.array(list(islice(self.frames, a0, b))), self.fps)   # O(n): no deque indexing
            if hi - lo >= 3:
                if start is None and a >= 0:
                    start = s0 + lo
                end = self.first + a0 + hi
        start = s0 if start is None else start
        end = max(end, start + 1)
        self.start[u] = start
        for k in [k for k in self.start if k < u - 8]:     # units long closed
            self.start.pop(k)
            self.last.pop(k, None)
        if self.last.get(u) == (start, end):
            return None
        self.last[u] = (start, end)
        ns = 1e9 / self.fps
        return replace(lab, start_frame=int(start), end_frame=int(end), start_ns=int(lab.start_ns + (start - s0) * ns),
                       end_ns=int(lab.end_ns + (end - e0) * ns))

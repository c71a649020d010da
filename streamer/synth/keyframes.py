"""Keyframed pose timelines with minimum-jerk interpolation, and their ground truth.

Each group (trunk and the four limbs, :data:`streamer.synth.performer.GROUPS`) has its own
keyframes (time in seconds, 4 channel values in degrees). Between consecutive keyframes a group
moves along a minimum-jerk profile (zero velocity and acceleration at both ends; Flash & Hogan
1985): x(s) = x0 + (x1 − x0)(10 s³ − 15 s⁴ + 6 s⁵), s ∈ [0, 1]. A group that is not told to move
holds its pose. A limb's motion-primitive boundaries are the keyframes adjacent to a segment that
actually moves (any channel changes by more than ``move_deg``).

Co-articulation: when a group's movement directly follows another one (no hold between), the
next submovement may start early, by ``blend`` × the previous segment's duration, and the two
minimum-jerk submovements superpose (Flash & Henis 1991): the limb does not stop at the
keyframe. The boundary of such a pair is placed in the middle of the overlap.
"""
from __future__ import annotations

import numpy as np

from streamer.skeleton import LIMB_NAMES
from streamer.synth.performer import CHANNELS, GROUP_CHANNELS, GROUP_OFFSET, GROUPS, channel_limits

#: a limb keyframe segment counts as a movement if some channel changes by more than this (deg)
MOVE_DEG = 4.0
#: a group never stops between two movements for less than this (s): shorter gaps are closed
MIN_HOLD_S = 0.1


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile on s ∈ [0, 1] (clipped)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def interpolate(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Minimum-jerk interpolation of keyframes.

    Parameters
    ----------
    times : (K,) increasing seconds.  values : (K, C).  t : (T,) seconds.

    Returns
    -------
    (T, C); holds the first/last keyframe outside [times[0], times[-1]].
    """
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    if len(times) == 1:
        return np.repeat(values[:1], len(t), axis=0)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    dt = times[k + 1] - times[k]
    s = min_jerk((t - times[k]) / np.where(dt > 0, dt, 1.0))
    return values[k] + (values[k + 1] - values[k]) * s[:, None]


class Timeline:
    """Builds per-group keyframes phase by phase.

    Parameters
    ----------
    start : (20,) degrees — the pose at t = 0.
    """

    def __init__(self, start: np.ndarray):
        start = np.asarray(start, float)
        self.t = 0.0
        self.keys: dict[str, list[tuple[float, np.ndarray]]] = {
            g: [(0.0, start[GROUP_OFFSET[g]:GROUP_OFFSET[g] + 4].copy())] for g in GROUPS}
        self.first_move: float | None = None
        self.last_move: float | None = None
        #: fraction of the previous segment by which a directly following movement starts early
        self.blend = 0.0
        self.mark_t = 0.0
        # per group, per key: lead (s) by which the segment starting at that key begins early
        self.leads: dict[str, list[float]] = {g: [0.0] for g in GROUPS}

    def pose(self) -> np.ndarray:
        """(20,) degrees — the latest keyframe of every group (the pose once all moves end)."""
        return np.concatenate([self.keys[g][-1][1] for g in GROUPS])

    def group(self, g: str) -> np.ndarray:
        return self.keys[g][-1][1].copy()

    def mark(self) -> None:
        """Start tracking the first/last movement times (for unit bounds); movements before the
        mark are not co-articulated with later ones."""
        self.first_move = self.last_move = None
        self.mark_t = self.t

    def move(self, dur: float, targets: dict[str, dict[str, float]],
             spans: dict[str, tuple[float, float]] | None = None) -> None:
        """One phase of ``dur`` seconds; each group in ``targets`` moves to the given channel
        values (unnamed channels keep their value) during [a, b]·dur of the phase
        (``spans[group]``, default (0, 1)); other groups hold."""
        if dur <= 0:
            raise ValueError(f"phase duration {dur} must be > 0")
        spans = spans or {}
        t0 = self.t
        for g, tgt in targets.items():
            a, b = spans.get(g, (0.0, 1.0))
            a, b = min(max(a, 0.0), 1.0), min(max(b, 0.0), 1.0)
            if b - a < 0.05:
                b = min(1.0, a + 0.05)
                a = b - 0.05
            ta, tb = t0 + a * dur, t0 + b * dur
            keys = self.keys[g]
            last_t, last_v = keys[-1]
            new = last_v.copy()
            names = GROUP_CHANNELS[g]
            for ch, val in tgt.items():
                new[names.index(ch)] = val
            lim = channel_limits(g)
            new = np.array([min(max(float(v), lo), hi) for v, (lo, hi) in zip(new, lim)])
            leads = self.leads[g]
            moved = len(keys) >= 2 and np.max(np.abs(keys[-1][1] - keys[-2][1])) > 1e-9
            if moved and ta - last_t < MIN_HOLD_S:
                ta = last_t                 # no sub-0.1 s stops: the next movement follows on
            if ta > last_t + 1e-9:
                keys.append((ta, last_v.copy()))
                leads.append(0.0)
            elif moved and self.blend > 0 and last_t > self.mark_t + 1e-9:
                leads[-1] = self.blend * (keys[-1][0] - keys[-2][0])
            keys.append((tb, new))
            leads.append(0.0)
            if np.max(np.abs(new - last_v)) > 1e-9:
                self.first_move = ta if self.first_move is None else min(self.first_move, ta)
                self.last_move = tb if self.last_move is None else max(self.last_move, tb)
        self.t = t0 + dur

    def hold(self, dur: float) -> None:
        self.t += max(0.0, dur)

    def render(self, t: np.ndarray) -> np.ndarray:
        """(T, 20) degrees at times ``t`` (T,) seconds."""
        q = np.empty((len(t), len(CHANNELS)))
        for g in GROUPS:
            times = np.array([k[0] for k in self.keys[g]])
            vals = np.array([k[1] for k in self.keys[g]])
            o = GROUP_OFFSET[g]
            leads = np.array(self.leads[g])
            if not leads.any():
                q[:, o:o + 4] = interpolate(times, vals, t)
                continue
            # superposed submovements: v0 + sum_k dv_k * mj((t - a_k) / (b_k - a_k))
            a, b = times[:-1] - leads[:-1], times[1:]
            dv = np.diff(vals, axis=0)
            s = min_jerk((t[:, None] - a[None]) / np.maximum(b - a, 1e-9)[None])
            out = vals[0] + s @ dv
            for c, (lo, hi) in enumerate(channel_limits(g)):
                np.clip(out[:, c], lo, hi, out=out[:, c])
            q[:, o:o + 4] = out
        return q

    def bounds(self, fps: float, n_frames: int, move_deg: float = MOVE_DEG) -> dict[str, np.ndarray]:
        """Ground-truth primitive boundaries per limb: sorted unique frames (int64) of the
        keyframes that start or end a moving segment; limbs that never move are absent."""
        out: dict[str, np.ndarray] = {}
        for g in LIMB_NAMES:
            keys = self.keys[g]
            times = np.array([k[0] for k in keys])
            vals = np.array([k[1] for k in keys])
            if len(keys) < 2:
                continue
            moving = np.max(np.abs(np.diff(vals, axis=0)), axis=1) > move_deg
            if not moving.any():
                continue
            at = np.zeros(len(keys), bool)
            at[:-1] |= moving
            at[1:] |= moving
            when = times - 0.5 * np.array(self.leads[g])       # mid-overlap for blended pairs
            f = np.unique(np.clip(np.rint(when[at] * fps).astype(np.int64), 0, n_frames - 1))
            out[g] = f
        return out


def physiological_noise(q: np.ndarray, fps: float, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """Add postural sway (0.1–0.6 Hz) and tremor (band-limited, ~8 Hz smoothing) to angles.

    Parameters
    ----------
    q : (T, 20) degrees.  fps : frames per second.  scale : 0 disables, 1 = typical.

    Returns
    -------
    (T, 20) degrees, clipped to the channel limits.
    """
    T = q.shape[0]
    if scale <= 0 or T == 0:
        return q
    t = np.arange(T) / fps
    amp = np.tile([0.8, 0.4, 0.5, 1.0], len(GROUPS)) * scale
    amp[GROUP_OFFSET["trunk"]] = 0.8 * scale
    freq = rng.uniform(0.1, 0.6, size=(2, q.shape[1]))
    phase = rng.uniform(0, 2 * np.pi, size=(2, q.shape[1]))
    sway = (np.sin(2 * np.pi * freq[0] * t[:, None] + phase[0])
            + 0.5 * np.sin(2 * np.pi * freq[1] * t[:, None] + phase[1])) * (amp / 1.5)
    w = max(1, int(round(0.06 * fps)))
    white = rng.standard_normal((T + w - 1, q.shape[1]))
    kern = np.ones(w) / np.sqrt(w)
    tremor = np.stack([np.convolve(white[:, c], kern, mode="valid") for c in range(q.shape[1])], axis=1)
    out = q + sway + 0.25 * scale * tremor
    for g in GROUPS:
        o = GROUP_OFFSET[g]
        for c, (lo, hi) in enumerate(channel_limits(g)):
            np.clip(out[:, o + c], lo, hi, out=out[:, o + c])
    return out

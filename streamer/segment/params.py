"""Parameters of the online limb segmentation (seed §3.2, DESIGN §4.3)."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from streamer.config import dataclass_from_dict
from streamer.errors import ConfigError

#: longest history ring (frames): the segmenter's per-limb buffers scale with it
MAX_HISTORY = 1 << 15


def field_range(name: str, typ: type) -> tuple[float, float]:
    """Inclusive range of one field on its own (:meth:`SegmentParams.__post_init__` also
    checks the fields against each other, e.g. history > max_len)."""
    if name in ("lam", "lam_d"):
        return (1e-6, 1.0)
    if name == "cues":
        return (0, 7)
    if name == "early":
        return (0, 1)
    lo = -MAX_HISTORY if name.endswith("_offset") else 0
    return (lo, MAX_HISTORY) if typ is int else (float(lo), 1e12)


@dataclass(frozen=True)
class SegmentParams:
    """All tunables of :class:`streamer.segment.segmenter.LimbSegmenter` (units in brackets).

    Defaults of the speed-minimum and segment groups were tuned by coordinate descent on
    synthetic sessions of tuning seeds 0–7 (tools/tune_segmentation.py), never on the
    held-out report seeds of tools/eval_segmentation.py (1000–1019).

    Plane segmentation / merge (seed §3.2.1)
        d_th [m]: a point farther than this from the open plane closes it.
        m: points that form an initial plane unconditionally.
        k: transition points removed from a closing plane (also: the plane boundary is put
        k frames before the first point beyond ``d_th``).
        min_spread [m]: while the plane's 2nd principal std is below this, its normal is
        undetermined (a point or a short arc) and every point is accepted.
        e_th: merge consecutive planes while λ3/λ1 of the merged scatter < e_th.
        merge_dist [m]: … and only if every point of both is within this of the merged plane
        (online the new plane is short when tested; the eigenvalue ratio alone would let a
        stub of a different plane merge).
        n_merge: the merge test of a new plane with its predecessor runs when the new plane
        has this many points (or when it closes earlier).
    Angles / AR change detection (seed §3.2.2)
        cutoff_hz [Hz]: causal 2nd-order Butterworth low-pass of [θ_root, θ_hinge].
        demean_s [s]: time constant of the causal running mean subtracted from the angles.
        lam: RLS forgetting factor λ (eq. 3.2). lam_d: forgetting of the 1-D RLS smoothing
        of d(t). delta: RLS prior precision (P(0) = I/δ). trace_max: anti-wind-up cap on tr P.
        peak_lag [frames]: a local maximum of the smoothed d is confirmed this many frames
        later. peak_floor: absolute floor of a peak. peak_rel: a peak must also exceed
        peak_rel × the running mean of the smoothed d (time constant smean_s [s]).
        ar_offset [frames]: the cut is put this many frames before the confirmed peak
        (compensates the RLS/smoothing lag).
        resid_tol [rad]: a segment whose RMS AR(2) one-step residual exceeds this is split
        again at its largest interior peak (seed step 6).
    Speed minima (not in the seed; ``cues`` bit 4)
        speed_half_window [frames]: h of the central Savitzky–Golay derivative (window 2h+1,
        so the speed is known h frames late) of the unit upper/lower-limb vectors; the limb
        speed v is the sum of the two derivative magnitudes [rad/s].
        v_margin [rad/s], rise, fall: hysteresis of the speed extrema (a minimum is confirmed
        when v > min + max(v_margin, (rise − 1)·min), a maximum when
        v < max − max(v_margin, (1 − fall)·max)).
        dip: a minimum between two maxima is a boundary if min < dip × the smaller maximum.
        edge_frac, v_floor [rad/s]: a rest between two moves spans from the first frame after
        the previous peak with v < max(v_floor, edge_frac·peak) to the last frame before the
        next peak below the same relative to that peak; if it is at least run_split frames
        long it gives two cuts (stop at edge − edge_offset, start at edge + edge_offset),
        else one in its middle. speed_offset [frames]: all speed cuts are moved this much
        earlier.
        early: 1 = decide speed cuts without waiting for the next maximum (low latency):
        a stop is cut once the speed stayed below max(v_floor, edge_frac·previous peak) for
        run_split frames, a dip once the speed rose past that threshold, past min/dip and
        by v_margin; while a limb rests its open segment is published every ``open_every``
        frames as a provisional record. rest_floor [rad/s]: lowest threshold of that rest
        band (a still limb seen through 2 mm joint noise and tremor shows 0.1–0.4 rad/s). 0 = the original look-ahead rule (the next maximum
        must be confirmed first).
    Cut sources
        cues: bit mask — 1 plane boundaries, 2 AR-change peaks (the seed: 1 | 2 = 3),
        4 speed minima. Nearby cuts (< min_len apart): speed beats plane beats AR.
    Segments
        min_len / max_len [frames]: cuts closer than min_len to the previous one are
        dropped; a segment reaching max_len is cut at its largest interior peak.
        max_gap [frames]: a joint missing for up to this many frames is bridged by
        constant-velocity extrapolation (:class:`streamer.segment.gapfill.GapFiller`); a limb whose
        joints stay missing longer closes its open segment and restarts when they return.
        history [frames]: ring-buffer length (must exceed max_len).
    """

    d_th: float = 0.03
    m: int = 8
    k: int = 3
    min_spread: float = 0.02
    e_th: float = 0.02
    merge_dist: float = 0.03
    n_merge: int = 10
    cutoff_hz: float = 5.0
    demean_s: float = 2.0
    lam: float = 0.95
    lam_d: float = 0.7
    delta: float = 1e-2
    trace_max: float = 1e8
    peak_lag: int = 4
    peak_floor: float = 1e-8
    peak_rel: float = 1.0
    smean_s: float = 5.0
    ar_offset: int = 0
    resid_tol: float = 0.05
    speed_half_window: int = 5
    v_margin: float = 0.3
    rise: float = 1.2
    fall: float = 0.9
    dip: float = 0.8
    edge_frac: float = 0.15
    v_floor: float = 0.1
    edge_offset: int = 1
    speed_offset: int = 0
    run_split: int = 3
    early: int = 1
    rest_floor: float = 0.2
    open_every: int = 3
    cues: int = 4
    min_len: int = 5
    max_len: int = 600
    max_gap: int = 5
    history: int = 2048

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or (
                    v < 0 and not f.name.endswith("_offset")):
                raise ConfigError(f"segmentation param {f.name} = {v!r} must be a finite number ≥ 0")
        if not (0 < self.lam <= 1 and 0 < self.lam_d <= 1):
            raise ConfigError(f"lam = {self.lam}, lam_d = {self.lam_d} must be in (0, 1]")
        if self.m < 3 or self.min_len < 3:
            raise ConfigError(f"m = {self.m} and min_len = {self.min_len} must be ≥ 3")
        if self.history > MAX_HISTORY:
            raise ConfigError(f"history = {self.history} is above {MAX_HISTORY} frames", "lower history")
        for f in fields(self):   # frame counts index the history ring: none may exceed it
            v = getattr(self, f.name)
            if f.type in (int, "int") and abs(v) > self.history:
                raise ConfigError(f"segmentation param {f.name} = {v} is above history = {self.history}",
                                  "frame counts must stay within the history ring")
        if not (0 <= self.cues <= 7 and self.early in (0, 1)):
            raise ConfigError(f"cues = {self.cues}, early = {self.early}: cues is a bit mask 0..7, early 0 or 1")
        if self.history <= self.max_len + 2 * self.peak_lag + 4:
            raise ConfigError(f"history = {self.history} must exceed max_len = {self.max_len}",
                              "raise history or lower max_len")

    @classmethod
    def seed(cls, **over) -> SegmentParams:
        """The seed's cut sources only (plane boundaries + AR-change peaks, ``cues = 3``) with
        the AR/plane parameters tuned for them on the tuning seeds (tools/tune_segmentation.py
        --seed-mode); the default (speed minima) is more accurate — see the module docs."""
        base = {"cues": 3, "early": 0, "d_th": 0.05, "k": 5, "cutoff_hz": 14.0, "lam": 0.8, "lam_d": 0.3, "peak_lag": 3,
                    "peak_rel": 0.5, "ar_offset": 4, "min_len": 8}
        return cls(**{**base, **over})

    @classmethod
    def from_dict(cls, d: dict) -> SegmentParams:
        """From a config's or a model file's table; unknown keys, wrong types and values out of
        range → ConfigError naming them."""
        return dataclass_from_dict(cls, d, "segmentation param",
                                   {f.name: (-1e3, 1e3) for f in fields(cls) if f.name.endswith("_offset")})


def butter2(cutoff_hz: float, fps: float) -> np.ndarray:
    """2nd-order Butterworth low-pass biquad (b0, b1, b2, a1, a2) by the bilinear transform
    (a cutoff at or above Nyquist gives the identity filter)."""
    if cutoff_hz <= 0 or cutoff_hz >= 0.5 * fps:
        return np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    kk = math.tan(math.pi * cutoff_hz / fps)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * kk + kk * kk)
    b0 = kk * kk * norm
    return np.array([b0, 2 * b0, b0, 2 * (kk * kk - 1) * norm,
                     (1 - math.sqrt(2.0) * kk + kk * kk) * norm])

"""Clip files as one live skeleton stream: the logic of the ``clips`` source node.

The clips are laid end to end on one timeline at ``fps`` (each resampled to it, linearly, as
``streamer evaluate`` does), separated by ``gap_s`` seconds in which no performer is seen (every
joint missing). Frame k of the stream has ``frame_index`` k and ``stamp_ns`` = k · 10⁹ / fps —
stream time from 0, like a synthetic recording, not the wall clock. :meth:`ClipStream.records`
yields, in order, one ``("joints", Joints3D)`` per frame and, right after the last frame of each
true unit, ``("units", TruthUnit)`` (a continuous clip's ``segments``; a single-action clip is
one unit spanning it) — the same records a synthetic session's ``truth/units`` carries, so the
monitor node and ``tools/eval_live.py`` score either. :meth:`ClipStream.joints` is the whole
timeline as one array, for the offline reference (segment it with
:func:`streamer.segment.segmenter.segment_clip` at ``fps``: it sees exactly the live frames).
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from streamer.errors import ConfigError
from streamer.io.clips import Clip, clip_units, expand_paths, resample
from streamer.messages import Joints3D, Record, TruthUnit
from streamer.skeleton import N_JOINTS

FLAG_OK, FLAG_MISSING = 0, 3     # Joints3D.flags: measured / missing


def clip_files(paths: list[str], base_dir: str | Path = ".") -> list[str]:
    """Clip files named by ``paths`` (files, directories searched for ``*.npz``, globs),
    relative ones against ``base_dir``; ConfigError names a missing path or an empty result."""
    if not isinstance(paths, list) or not paths or not all(isinstance(p, str) for p in paths):
        raise ConfigError(f"param 'paths' = {paths!r} must be a non-empty list of clip paths",
                          'e.g. paths = ["clips/", "more/*.npz"]')
    full = [p if Path(p).is_absolute() else str(Path(base_dir) / p) for p in paths]
    out = expand_paths(full, "*.npz", lambda p: ConfigError(
        f"param 'paths': {p!r} does not exist", "give clip files, directories or globs (relative to the config file)"))
    if not out:
        from streamer.io.sources import import_remedy
        raise ConfigError(f"param 'paths': no .npz clip files in {', '.join(paths)}", import_remedy(
            full, "import some with `streamer import-clips` or make them with `streamer synth-clips`"))
    return sorted(out)


def stamp_ns(frame: int, fps: float) -> int:
    """Stream time of frame ``frame`` (ns from the first frame)."""
    return int(round(frame * 1e9 / fps))


class ClipStream:
    """Clips on one timeline at ``fps`` (default: their common rate) with ``gap_s`` between them."""

    def __init__(self, clips: list[Clip], fps: float | None = None, gap_s: float = 1.0):
        if not clips:
            raise ConfigError("no clips to stream", "give clip files")
        rates = sorted({float(c.fps) for c in clips})
        if fps is None and len(rates) > 1:
            raise ConfigError(f"the clips have different frame rates ({', '.join(f'{r:g}' for r in rates)})",
                              "set param 'fps' (the model's rate) to resample them all")
        if (fps is not None and fps <= 0) or gap_s < 0:
            raise ConfigError(f"fps = {fps}, gap_s = {gap_s}", "use fps > 0 and gap_s >= 0")
        self.clips = list(clips)
        self.fps = float(fps if fps is not None else rates[0])
        self.gap = int(round(gap_s * self.fps))
        self.spans: list[tuple[int, int]] = []      # [start, end) of each clip on the timeline
        t = 0
        for c in self.clips:
            n = self._length(c)
            self.spans.append((t, t + n))
            t += n + self.gap
        self.n_frames = self.spans[-1][1]

    def _length(self, c: Clip) -> int:
        if abs(c.fps - self.fps) < 1e-9:
            return c.n_frames
        return max(1, int(np.floor((c.n_frames - 1) * self.fps / c.fps)) + 1)   # as resample()

    def clip_joints(self, i: int) -> np.ndarray:
        """Clip ``i`` at the stream's rate, (n, 16, 3) float64 metres."""
        return resample(self.clips[i].joints, self.clips[i].fps, self.fps)

    def truth(self) -> list[tuple[int, int, str]]:
        """Every true unit (start, end, label) on the timeline, in order."""
        out = []
        for c, (a, b) in zip(self.clips, self.spans):
            out += [(a + s, a + e, lab) for s, e, lab in clip_units(c, self.fps, b - a)]
        return out

    def joints(self) -> np.ndarray:
        """The whole timeline (n_frames, 16, 3) float64, NaN in the gaps."""
        out = np.full((self.n_frames, N_JOINTS, 3), np.nan)
        for i, (a, b) in enumerate(self.spans):
            out[a:b] = self.clip_joints(i)
        return out

    def records(self, first: int = 0) -> Iterator[tuple[str, Record]]:
        """("joints", Joints3D) per frame and ("units", TruthUnit) after each unit's last frame;
        frames numbered from ``first`` (a loop's next pass)."""
        empty = np.full((N_JOINTS, 3), np.nan, np.float32)
        prev_end = first
        for i, (a, b) in enumerate(self.spans):
            a, b = a + first, b + first
            for k in range(prev_end, a):                     # the gap before this clip
                yield "joints", self._joints3d(k, empty)
            j = self.clip_joints(i).astype(np.float32)   # (frames of clip i only: memory stays small)
            ends: dict[int, list] = {}
            for s, e, lab in clip_units(self.clips[i], self.fps, b - a):
                ends.setdefault(min(e, b - a) - 1, []).append((s, e, lab))
            for f in range(b - a):
                yield "joints", self._joints3d(a + f, j[f])
                for s, e, lab in ends.get(f, ()):
                    yield "units", TruthUnit(stamp_ns=stamp_ns(a + f, self.fps), start_frame=a + s,
                                             end_frame=a + e, start_ns=stamp_ns(a + s, self.fps),
                                             end_ns=stamp_ns(a + e, self.fps), label=str(lab))
            prev_end = b

    def _joints3d(self, k: int, j: np.ndarray) -> Joints3D:
        ok = np.isfinite(j).all(axis=1)
        return Joints3D(stamp_ns=stamp_ns(k, self.fps), frame_index=k, joints=np.ascontiguousarray(j, np.float32),
                        valid=ok, flags=np.where(ok, FLAG_OK, FLAG_MISSING).astype(np.uint8),
                        reproj_px=np.full(N_JOINTS, np.nan, np.float32))

"""File-backed frame sources: a recording's FrameSet streams, video files, image globs.

- :class:`RecordingSource` — FrameSet messages of an MCAP recording. Per-camera streams
  (``cam_0/frames``, … one camera per FrameSet, as ``streamer synth`` writes them) are read by
  default, else the (first) multi-camera FrameSet topic (``camera/frames`` of a live recording
  or of ``streamer demo``); every image becomes one :class:`Frame` with the camera's own stamp
  (``stamps_ns[i]``). One ``read`` returns the frames of one message.
- :class:`VideoSource` — one video file per camera (``cv2.VideoCapture``); frame k of every
  file is read together and stamped ``start_ns + k / fps``.
- :class:`ImageSource` — one glob per camera, files paired in sorted order, same stamping.
"""
from __future__ import annotations

import glob
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from streamer.capture.base import Frame, decode_image
from streamer.errors import CaptureError
from streamer.io.recording import RecordingReader
from streamer.messages import FrameSet


class RecordingSource:
    """Frames of the FrameSet messages of a recording.

    Parameters
    ----------
    path : the .mcap file.
    cameras : keep only these cameras (default: all, in order of first appearance is not
        known before reading, so ``cameras`` lists them when given).
    topics : keep only these topics. Default: every FrameSet topic whose sets hold *one*
        camera (the per-camera streams; a recording from ``streamer synth`` also holds the
        already-synchronised ``camera/frames``, which would duplicate every frame).
    grey : decode JPEG/PNG to grey.
    """

    def __init__(self, path: str | Path, cameras: Sequence[str] | None = None, topics: Sequence[str] | None = None,
                 grey: bool = False):
        self.path = Path(path)
        self.cameras = tuple(cameras or ())
        self._topics = set(topics) if topics else None
        self.grey = grey
        self._it: Iterator | None = None
        self.reader: RecordingReader | None = None
        #: the multi-camera FrameSet topic read when the recording has no per-camera streams
        self.synced_topic: str | None = None

    def open(self) -> None:
        if not self.cameras:
            self.cameras = self._scan_cameras()
        self.reader = RecordingReader(self.path)   # raises CaptureError if missing
        self._it = iter(self.reader)

    def _scan_cameras(self, max_messages: int = 500) -> tuple[str, ...]:
        """Camera names of the first ``max_messages`` messages (in order of appearance). Without
        ``topics`` and without per-camera streams, the multi-camera FrameSet topics are used."""
        names: list[str] = []
        multi: dict[str, list[str]] = {}
        for k, m in enumerate(RecordingReader(self.path, warn=False)):   # open() reads it again
            if k >= max_messages:
                break
            fs = m.record
            if not isinstance(fs, FrameSet):
                continue
            if (m.topic in self._topics) if self._topics is not None else len(fs.cameras) == 1:
                names += [c for c in fs.cameras if c not in names]
            elif self._topics is None:
                multi.setdefault(m.topic, list(fs.cameras))
        if not names and multi:
            self.synced_topic = next(iter(multi))        # one synchronised topic (more would repeat frames)
            self._topics = {self.synced_topic}
            names = multi[self.synced_topic]
        if not names:
            raise CaptureError(f"recording {str(self.path)!r} has no FrameSet messages",
                               "record the camera node's frames (a recorder with topic camera/frames), or render a "
                               "session with `streamer synth`")
        return tuple(names)

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        if self._it is None:
            raise CaptureError("RecordingSource.read before open()")
        for m in self._it:
            fs = m.record
            if not isinstance(fs, FrameSet):
                continue
            if (m.topic not in self._topics) if self._topics is not None else len(fs.cameras) != 1:
                continue
            out = []
            for i, cam in enumerate(fs.cameras):
                if self.cameras and cam not in self.cameras:
                    continue
                img = decode_image(fs.images[i], fs.encoding, fs.sizes[i], self.grey)
                if img is not None:
                    st = int(fs.stamps_ns[i]) if len(fs.stamps_ns) > i and fs.stamps_ns[i] else int(fs.stamp_ns)
                    out.append(Frame(cam, st, img, int(fs.frame_index)))
            if out:
                return out
        return None

    def close(self) -> None:
        if self._it is not None:
            self._it.close()                   # the reader's generator closes the file
        self._it = None


class _LockstepSource:
    """Base of sources that read frame k of every camera together."""

    def __init__(self, cameras: Sequence[str], fps: float, start_ns: int | None):
        self.cameras = tuple(cameras)
        self.fps = float(fps)
        self.start_ns = start_ns
        self._k = 0

    def _stamp(self) -> int:
        if self.start_ns is None:
            self.start_ns = time.monotonic_ns()
        return int(self.start_ns + round(self._k * 1e9 / self.fps))


class VideoSource(_LockstepSource):
    """One video file per camera, read in lockstep. ``read`` returns one frame per camera
    that still has frames; ``None`` once every file has ended."""

    def __init__(self, paths: Sequence[str | Path], cameras: Sequence[str] | None = None, fps: float | None = None,
                 start_ns: int | None = None, grey: bool = False):
        self.paths = [str(p) for p in paths]
        if not self.paths:
            raise CaptureError("no video files given", "pass one video per camera")
        super().__init__(cameras or [f"cam_{i}" for i in range(len(self.paths))], fps or 0.0, start_ns)
        if len(self.cameras) != len(self.paths):
            raise CaptureError(f"{len(self.paths)} videos for {len(self.cameras)} camera names",
                               "give one name per video")
        self.grey = grey
        self._caps: list[cv2.VideoCapture] = []

    def open(self) -> None:
        for p in self.paths:
            if not Path(p).is_file():
                self.close()
                raise CaptureError(f"video file {p!r} not found", "check the path")
            c = cv2.VideoCapture(p)
            if not c.isOpened():
                c.release()
                self.close()
                raise CaptureError(f"video file {p!r} does not open", "use a format OpenCV decodes (MJPG, FFV1, mp4v)")
            self._caps.append(c)
        if self.fps <= 0:
            f = self._caps[0].get(cv2.CAP_PROP_FPS)
            self.fps = float(f) if f and f > 0 else 30.0

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        if not self._caps:
            raise CaptureError("VideoSource.read before open()")
        st = self._stamp()
        out = []
        for name, c in zip(self.cameras, self._caps):
            ok, img = c.read()
            if ok:
                if self.grey and img.ndim == 3:
                    img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
                out.append(Frame(name, st, img, self._k))
        self._k += 1
        return out or None

    def close(self) -> None:
        for c in self._caps:
            c.release()
        self._caps = []


class ImageSource(_LockstepSource):
    """One glob per camera; the sorted files are paired in order."""

    def __init__(self, patterns: Sequence[str], cameras: Sequence[str] | None = None, fps: float = 30.0,
                 start_ns: int | None = None, grey: bool = False):
        super().__init__(cameras or [f"cam_{i}" for i in range(len(patterns))], fps, start_ns)
        self.patterns = list(patterns)
        if len(self.cameras) != len(self.patterns):
            raise CaptureError(f"{len(self.patterns)} globs for {len(self.cameras)} camera names", "give one name per glob")
        self.grey = grey
        self._files: list[list[str]] = []

    def open(self) -> None:
        self._files = [sorted(glob.glob(p)) for p in self.patterns]
        for p, f in zip(self.patterns, self._files):
            if not f:
                raise CaptureError(f"no files match {p!r}", "quote the glob and check the path")
        if len({len(f) for f in self._files}) != 1:
            raise CaptureError(f"the globs match different numbers of files {[len(f) for f in self._files]}",
                               "give the same number of images per camera")

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        if not self._files:
            raise CaptureError("ImageSource.read before open()")
        if self._k >= len(self._files[0]):
            return None
        st = self._stamp()
        out = []
        for name, files in zip(self.cameras, self._files):
            img = cv2.imread(files[self._k], cv2.IMREAD_GRAYSCALE if self.grey else cv2.IMREAD_UNCHANGED)
            if img is None:
                raise CaptureError(f"image {files[self._k]!r} does not decode", "remove or replace the file")
            out.append(Frame(name, st, np.ascontiguousarray(img), self._k))
        self._k += 1
        return out

    def close(self) -> None:
        self._files = []

"""Frame sources behind one protocol (:class:`~streamer.capture.base.FrameSource`) and the
logic that turns their frames into synchronised FrameSets (:class:`FrameSetAssembler`).

Sources: :class:`RecordingSource`, :class:`VideoSource`, :class:`ImageSource` (files),
:class:`V4L2Source` (webcams), :class:`DepthAISource` (hardware-synced OAK cameras).
"""
from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from streamer.capture.base import (
    ENCODINGS,
    Frame,
    FrameSource,
    decode_image,
    encode_image,
    frameset_images,
    make_frameset,
)
from streamer.capture.files import ImageSource, RecordingSource, VideoSource
from streamer.capture.sync import ApproxTimeSync
from streamer.capture.v4l2 import V4L2Source
from streamer.errors import CaptureError
from streamer.messages import FrameSet

SOURCES = ("recording", "video", "images", "v4l2", "depthai")
log = logging.getLogger(__name__)


class FrameSetAssembler:
    """Pair the frames of a source into FrameSets (nearest stamps within ``slop_ms``).

    ``hardware_synced`` sources (DepthAI) deliver complete sets already: they are passed
    through unpaired. ``stats()`` holds the synchroniser's matched/dropped counts.
    """

    def __init__(self, cameras: Sequence[str], slop_ms: float, queue_size: int = 10, encoding: str = "jpeg",
                 quality: int = 90, hardware_synced: bool = False):
        if encoding not in ENCODINGS:
            raise CaptureError(f"encoding {encoding!r} is unknown", f"use one of {', '.join(ENCODINGS)}")
        self.cameras = tuple(cameras)
        self.sync = ApproxTimeSync(self.cameras, int(round(slop_ms * 1e6)), queue_size)
        self.encoding, self.quality, self.hw = encoding, int(quality), hardware_synced
        self.index = 0

    def update(self, frames: Sequence[Frame]) -> list[FrameSet]:
        out = []
        if self.hw:
            by = {f.camera: f for f in frames}
            if by:
                out.append(self._emit([by.get(c) for c in self.cameras]))
            return out
        for f in frames:
            if f.camera not in self.sync.names:
                continue
            for s in self.sync.update(f.camera, f.stamp_ns, f):
                out.append(self._emit([item for _, item in s]))
        return out

    def _emit(self, frames: list[Frame | None]) -> FrameSet:
        fs = make_frameset(frames, self.cameras, self.index, self.encoding, self.quality)
        self.index += 1
        return fs

    def flush(self) -> int:
        return self.sync.flush()

    def stats(self) -> dict[str, int]:
        return self.sync.stats()


def make_source(kind: str, *, path: str | None = None, paths: Sequence[str] = (), devices: Sequence[Any] = (),
                cameras: Sequence[str] = (), fps: float = 30.0, size: Sequence[int] | None = None,
                fourcc: str | None = "MJPG", grey: bool = False, **depthai_kw: Any) -> FrameSource:
    """Build a source from node-style parameters; raises CaptureError naming what is missing."""
    cams = list(cameras) or None
    if kind == "recording":
        if not path:
            raise CaptureError("source 'recording' needs path = the .mcap file")
        return RecordingSource(path, cameras=cams, grey=grey)
    if kind == "video":
        if not paths:
            raise CaptureError("source 'video' needs paths = one video file per camera")
        return VideoSource(paths, cams, fps=fps or None, grey=grey)
    if kind == "images":
        if not paths:
            raise CaptureError("source 'images' needs paths = one glob per camera")
        return ImageSource(paths, cams, fps=fps or 30.0, grey=grey)
    if kind == "v4l2":
        return V4L2Source(list(devices), cams, size=tuple(size) if size else None, fps=fps or None,
                          fourcc=fourcc or None, grey=grey)
    if kind == "depthai":
        from streamer.capture.depthai import DepthAISource
        kw = dict(depthai_kw)
        if size:
            kw["size"] = tuple(size)
        if paths and cams and len(cams) != len(paths):
            raise CaptureError(f"{len(paths)} replay videos for {len(cams)} camera names", "give one name per video")
        if paths:
            kw["replay"] = dict(zip(cams or [f"cam_{i}" for i in range(len(paths))], paths))
        return DepthAISource(cameras=cams or ("left", "right"), fps=fps or 30.0, **kw)
    raise CaptureError(f"source {kind!r} is unknown", f"use one of {', '.join(SOURCES)}")


def source_images(src: FrameSource, slop_ms: float | None = None,
                  queue_size: int = 30) -> Iterator[list[np.ndarray | None]]:
    """The images of an opened source, one list per frame set in ``src.cameras`` order (None =
    that camera has no frame in the set), until the source is exhausted; then it is closed.

    Parameters
    ----------
    src : an opened FrameSource.
    slop_ms : None = the frames of one ``read`` belong together (lockstep files); else pair
        them by stamps within this many ms (:class:`ApproxTimeSync`; unpaired frames are
        dropped and logged).
    queue_size : frames per camera waiting for partners (pairing only).
    """
    names = list(src.cameras)
    sync = ApproxTimeSync(names, int(slop_ms * 1e6), queue_size=queue_size) if slop_ms is not None else None
    try:
        while (frames := src.read()) is not None:
            if sync is None:
                by = {f.camera: f.image for f in frames}
                if by:
                    yield [by.get(c) for c in names]
                continue
            for f in frames:
                for s in sync.update(f.camera, f.stamp_ns, f.image):
                    yield [img for _, img in s]
    finally:
        src.close()
    if sync is not None and (sync.flush() or sum(sync.dropped.values())):
        log.info("unpaired frames dropped: %s", dict(sync.dropped))


__all__ = [
    "SOURCES",
    "ApproxTimeSync",
    "CaptureError",
    "Frame",
    "FrameSetAssembler",
    "FrameSource",
    "ImageSource",
    "RecordingSource",
    "V4L2Source",
    "VideoSource",
    "decode_image",
    "encode_image",
    "frameset_images",
    "make_frameset",
    "make_source",
    "source_images",
]

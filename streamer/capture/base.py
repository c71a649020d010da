"""The frame-source protocol shared by cameras, video files, image globs and recordings.

A source is opened, read repeatedly, and closed::

    src.open()
    while (frames := src.read(timeout_s=0.1)) is not None:
        for f in frames:            # Frame(camera, stamp_ns, image)
            ...
    src.close()

``read`` returns the frames that arrived (possibly an empty list on a timeout that the
source considers harmless) or ``None`` when the source is exhausted (end of file). A camera
that fails raises :class:`~streamer.errors.CaptureError` naming the device and the remedy;
frames already returned by earlier ``read`` calls are never taken back.

Stamps are ``time.monotonic_ns()``-style host times (V4L2 buffers carry CLOCK_MONOTONIC) or
the recorded stamps of a file source.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from streamer.errors import CaptureError
from streamer.messages import FrameSet


@dataclass(frozen=True)
class Frame:
    """One image of one camera: ``image`` is uint8 (H, W) grey or (H, W, 3) BGR."""

    camera: str
    stamp_ns: int
    image: np.ndarray
    seq: int = -1          # the device's own frame counter when it has one (DepthAI), else -1


@runtime_checkable
class FrameSource(Protocol):
    """What every capture source implements."""

    cameras: tuple[str, ...]

    def open(self) -> None: ...

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None: ...

    def close(self) -> None: ...


# ---- FrameSet encoding ------------------------------------------------------------------
ENCODINGS = ("jpeg", "png", "gray8")


def encode_image(img: np.ndarray, encoding: str = "jpeg", quality: int = 90) -> bytes:
    """uint8 image → bytes in ``encoding`` (gray8 = raw row-major grey)."""
    if encoding == "gray8":
        g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        return np.ascontiguousarray(g, np.uint8).tobytes()
    ext = {"jpeg": ".jpg", "png": ".png"}.get(encoding)
    if ext is None:
        raise CaptureError(f"image encoding {encoding!r} is unknown", f"use one of {', '.join(ENCODINGS)}")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if encoding == "jpeg" else []
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise CaptureError(f"could not encode a {img.shape} image as {encoding}")
    return buf.tobytes()


def decode_image(data: bytes, encoding: str, size: tuple[int, int] | np.ndarray, grey: bool = False) -> np.ndarray | None:
    """Bytes of one FrameSet image → uint8 array (None for ``b""`` = camera delivered nothing)."""
    if not data:
        return None
    if encoding == "gray8":
        w, h = int(size[0]), int(size[1])
        if len(data) != w * h:
            raise CaptureError(f"gray8 image has {len(data)} bytes, expected {w}×{h}")
        return np.frombuffer(data, np.uint8).reshape(h, w)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CaptureError(f"a {encoding} image in a FrameSet does not decode", "the recording may be corrupt")
    return img


def frameset_images(fs: FrameSet, grey: bool = False) -> list[np.ndarray | None]:
    """All images of a FrameSet, in ``fs.cameras`` order."""
    return [decode_image(b, fs.encoding, fs.sizes[i], grey) for i, b in enumerate(fs.images)]


def make_frameset(frames: list[Frame | None], cameras: tuple[str, ...], frame_index: int, encoding: str = "jpeg",
                  quality: int = 90, ref: int = 0) -> FrameSet:
    """Frames in ``cameras`` order (None = missing) → FrameSet; ``stamp_ns`` = camera ``ref``'s
    stamp (or the first present one)."""
    imgs, stamps, sizes = [], [], []
    for f in frames:
        if f is None:
            imgs.append(b"")
            stamps.append(0)
            sizes.append((0, 0))
        else:
            imgs.append(encode_image(f.image, encoding, quality))
            stamps.append(int(f.stamp_ns))
            sizes.append((f.image.shape[1], f.image.shape[0]))
    present = [i for i, f in enumerate(frames) if f is not None]
    if not present:
        raise CaptureError("a frame set with no frames")
    r = ref if frames[ref] is not None else present[0]
    return FrameSet(stamp_ns=int(stamps[r]), frame_index=int(frame_index), cameras=tuple(cameras), encoding=encoding,
                    images=tuple(imgs), stamps_ns=np.array(stamps, np.int64), sizes=np.array(sizes, np.int32))

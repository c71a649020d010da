"""What the pose node hands the estimator: the grey views of a FrameSet in calibration order
(bad input counted, never raised)."""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence

import cv2
import numpy as np

from streamer.messages import FrameSet


def decode_view(fs: FrameSet, i: int, stats: Counter, log: logging.Logger) -> np.ndarray | None:
    """Image ``i`` of ``fs`` as uint8 (H, W) grey; None (counted) when missing or undecodable."""
    b = fs.images[i]
    if not b:
        stats["missing_image"] += 1
        return None
    if fs.encoding == "gray8":
        w, h = (int(x) for x in fs.sizes[i]) if i < len(fs.sizes) else (0, 0)
        img = np.frombuffer(b, np.uint8).reshape(h, w) if w * h == len(b) and w * h > 0 else None
    elif fs.encoding in ("jpeg", "png"):
        img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE)
    else:
        img = None
    if img is None or img.ndim != 2:
        stats["bad_image"] += 1
        log.warning("pose: frame %d camera %s: image does not decode (%s, %d bytes)",
                    fs.frame_index, fs.cameras[i], fs.encoding, len(b))
        return None
    return img


def frameset_views(fs: FrameSet, index: dict[str, int], sizes: Sequence[tuple[int, int]], stats: Counter,
                   log: logging.Logger) -> list[np.ndarray | None] | None:
    """The views of ``fs`` in calibration order (``index``: camera name → position; ``sizes``: the
    calibrated (w, h) of each). Counted: ``unknown_camera``, ``missing_image``, ``bad_image``
    (undecodable or of another size), ``bad_frame`` (no usable view: returns None)."""
    images: list[np.ndarray | None] = [None] * len(sizes)
    for i, cam in enumerate(fs.cameras[:len(fs.images)]):
        v = index.get(cam)
        if v is None:
            stats["unknown_camera"] += 1
            continue
        img = decode_view(fs, i, stats, log)
        if img is not None and (img.shape[1], img.shape[0]) != tuple(sizes[v]):
            stats["bad_image"] += 1
            img = None
        images[v] = img
    missing = len(sizes) - len({index.get(c) for c in fs.cameras} - {None})
    if missing > 0:
        stats["missing_image"] += missing
    if all(im is None for im in images):
        stats["bad_frame"] += 1
        return None
    return images

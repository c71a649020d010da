"""What the pose node hands the estimator: the grey views of a FrameSet in calibration order
(bad input counted, never raised)."""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from streamer.config import shown
from streamer.errors import ConfigError
from streamer.geometry.camera import calibration_world, load_calibration
from streamer.messages import FrameSet

log = logging.getLogger(__name__)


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
    (undecodable or of another size; the latter also ``wrong_size``, and its first occurrence
    logged as one warning naming the sizes), ``bad_frame`` (no usable view: returns None)."""
    images: list[np.ndarray | None] = [None] * len(sizes)
    for i, cam in enumerate(fs.cameras[:len(fs.images)]):
        v = index.get(cam)
        if v is None:
            stats["unknown_camera"] += 1
            continue
        img = decode_view(fs, i, stats, log)
        if img is not None and (img.shape[1], img.shape[0]) != tuple(sizes[v]):
            stats["bad_image"] += 1
            stats["wrong_size"] += 1
            if stats["wrong_size"] == 1:
                (w, h), (cw, ch) = (img.shape[1], img.shape[0]), sizes[v]
                log.warning("pose: camera %s delivers %dx%d frames but the calibration is for %dx%d: its frames "
                            "are skipped (counted bad_image, wrong_size) — re-calibrate at %dx%d, or set the "
                            "camera node's size = [%d, %d]", cam, w, h, cw, ch, w, h, cw, ch)
            img = None
        images[v] = img
    missing = len(sizes) - len({index.get(c) for c in fs.cameras} - {None})
    if missing > 0:
        stats["missing_image"] += missing
    if all(im is None for im in images):
        stats["bad_frame"] += 1
        return None
    return images


_WARNED_Y_DOWN: set[str] = set()


def warn_if_not_z_up(path: str, log: logging.Logger = log, data: bytes | None = None) -> bool:
    """Warn (and return True) when calibration ``path`` (or ``data``, the calibration a recording
    ``path`` holds) was made with ``--world camera0``: its world is camera 0's optical frame (y
    down), and the recogniser takes z as up. Once per file and process (``streamer label``
    plans, then opens the pose node, in one)."""
    if calibration_world(path, data) != "camera0":
        return False
    if (key := str(Path(path).resolve())) in _WARNED_Y_DOWN:
        return True
    _WARNED_Y_DOWN.add(key)
    log.warning("calibration %s: its world is camera 0's optical frame (y down, not z up): joints are "
                "triangulated right, but the recogniser's up is wrong and its labels will be too — "
                "re-run `streamer calibrate` with --world camera0-level (camera 0 level) or --world board:F "
                "(the board flat on the floor in frame F), docs/capture.md", shown(path))
    return True


def check_device_upstream(producer: str, kind: str, params: dict) -> None:
    """ConfigError unless a pose node's ``calibration = "device"`` is fed by a DepthAI camera node
    (only that node writes the device calibration; any other would leave pose uncalibrated)."""
    if kind == "camera" and params.get("source") == "depthai":
        return
    what = f"source = {params.get('source')!r}" if kind == "camera" else f"a {kind!r} node"
    raise ConfigError(f'calibration = "device" needs a depthai camera node on input frames, but node {producer!r} '
                      f"is {what}", "calibrate with a board (docs/session-guide.md, 3a) and set calibration = "
                      '"calibration.toml"; for a recording of an OAK, calibration_from_recording = "TAKE.mcap"')


def check_calibration_views(path: str, names: Sequence[str], size: Sequence[int] | None, producer: str) -> None:
    """ConfigError when calibration ``path`` cannot be read, lacks one of the camera ``names``
    the ``producer`` node declares, or calibrated one at another size than its ``size`` (w, h):
    each would leave the pose node without a usable view (zero joints, zero labels)."""
    cams = {c.name: tuple(c.size) for c in load_calibration(path)}
    warn_if_not_z_up(path)
    extra = [n for n in names if n not in cams]
    if extra and len(names) - len(extra) >= 2:       # pose triangulates from the calibrated ones
        log.warning("calibration %s has no camera %s of node %r: pose uses the %d calibrated ones", shown(path),
                    ", ".join(map(repr, extra)), producer, len(names) - len(extra))
    elif extra:
        theirs = ", ".join(f'"{c}"' for c in cams)
        raise ConfigError(f"calibration {shown(path)} has no camera {extra[0]!r} (node {producer!r} names its "
                          f"cameras {', '.join(names)}; the calibration's are {', '.join(cams)})",
                          f"set cameras = [{theirs}] in node {producer!r} (the calibration's, in its order), "
                          "or re-calibrate these cameras")
    want = tuple(size) if size else None
    for name in [n for n in names if n in cams] or cams:
        if want is not None and cams[name] != want:
            raise ConfigError(f"calibration {shown(path)} is for {cams[name][0]}x{cams[name][1]} images of {name!r} "
                              f"but node {producer!r} asks for size = [{want[0]}, {want[1]}]",
                              f"re-calibrate at {want[0]}x{want[1]}, or set size = [{cams[name][0]}, "
                              f"{cams[name][1]}] in node {producer!r}")

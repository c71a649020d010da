"""V4L2 webcams through ``cv2.VideoCapture(device, cv2.CAP_V4L2)``.

Each camera is a device index (``0``) or path (``/dev/video0``). On open the FOURCC, size and
fps are requested and read back: a device that ignores them raises CaptureError
(``strict_format``) or logs a warning. ``read`` grabs every camera first and then retrieves
(the grabs are as close in time as the driver allows) and stamps each frame with the V4L2
buffer time (``CAP_PROP_POS_MSEC``, CLOCK_MONOTONIC) when the backend reports one, else the
host's ``time.monotonic_ns()`` at the grab. Webcams are not synchronised: pair their frames
with :class:`streamer.capture.sync.ApproxTimeSync`.

A camera that stops delivering (unplugged, driver error) raises CaptureError naming it; the
frames returned by earlier reads are unaffected.
"""
from __future__ import annotations

import glob
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2

from streamer.capture.base import Frame
from streamer.errors import CaptureError

log = logging.getLogger(__name__)


def _default_opener(dev: int | str) -> Any:
    return cv2.VideoCapture(dev, cv2.CAP_V4L2)


def available_devices() -> list[str]:
    return sorted(glob.glob("/dev/video*"))


NO_DEVICE_REMEDY = ("no V4L2 cameras: plug a webcam in (`ls /dev/video*` must list it); in a container pass "
                    "--device /dev/video0; without permission add yourself to the 'video' group")


def check_present(name: str, dev: int | str) -> None:
    """CaptureError when camera ``name``'s device (``/dev/videoN`` or a path) does not exist."""
    where = f"/dev/video{dev}" if isinstance(dev, int) else str(dev)
    if not Path(where).exists():
        have = available_devices()
        raise CaptureError(f"camera {name!r}: device {where} does not exist",
                           f"plug the camera in or pick one of {', '.join(have)}" if have else NO_DEVICE_REMEDY)
    from streamer.capture.discovery import list_v4l2
    nodes = list_v4l2()
    node = next((d for d in nodes if Path(d.path).resolve() == Path(where).resolve()), None)
    if node is not None and (node.error or not node.capture):
        cams = [d.path for d in nodes if d.capture and not d.error]
        raise CaptureError(f"camera {name!r}: {where} is not a camera node "
                           f"({node.error or 'no video capture: a webcam has a second node for metadata'})",
                           f"use one that `streamer devices` lists with formats: {', '.join(cams)}" if cams
                           else NO_DEVICE_REMEDY)


def _fourcc_str(v: float) -> str:
    i = int(v)
    return "".join(chr((i >> (8 * k)) & 0xFF) for k in range(4))


class V4L2Source:
    """Several V4L2 cameras.

    Parameters
    ----------
    devices : per camera an index or a ``/dev/videoN`` path.
    cameras : names (default ``cam_0``…).
    size : requested (width, height) px; fps : requested frame rate.
    fourcc : requested pixel format, e.g. ``"MJPG"`` (most webcams reach full rate only with
        it) or ``"YUYV"``; None leaves the driver's default.
    grey : convert frames to grey.
    strict_format : refuse a device that does not deliver the requested size/fourcc.
    timeout_s : a grab that waits longer fails (``CAP_PROP_READ_TIMEOUT_MSEC``, where the
        backend honours it; otherwise the driver's own select timeout, ~10 s).
    opener : device → VideoCapture-like object (tests inject a fake here).
    """

    def __init__(self, devices: Sequence[int | str], cameras: Sequence[str] | None = None,
                 size: tuple[int, int] | None = (640, 480), fps: float | None = 30.0, fourcc: str | None = "MJPG",
                 grey: bool = False, strict_format: bool = False, timeout_s: float = 2.0,
                 opener: Callable[[int | str], Any] = _default_opener):
        if not devices:
            raise CaptureError("no V4L2 devices given", "set devices = [0, 1] or ['/dev/video0', '/dev/video2']")
        self.devices = list(devices)
        self.cameras = tuple(cameras or [f"cam_{i}" for i in range(len(self.devices))])
        if len(self.cameras) != len(self.devices):
            raise CaptureError(f"{len(self.devices)} devices for {len(self.cameras)} camera names", "give one name per device")
        if fourcc is not None and len(fourcc) != 4:
            raise CaptureError(f"fourcc {fourcc!r} must have 4 characters", "e.g. MJPG or YUYV")
        self.size, self.fps, self.fourcc = size, fps, fourcc
        self.grey, self.strict, self.timeout_s = grey, strict_format, float(timeout_s)
        self._open = opener
        self._caps: list[Any] = []
        self._k = 0

    def _describe(self, dev: int | str) -> str:
        return f"/dev/video{dev}" if isinstance(dev, int) else str(dev)

    def open(self) -> None:
        try:
            for name, dev in zip(self.cameras, self.devices):
                self._caps.append(self._open_one(name, dev))
        except CaptureError:
            self.close()
            raise

    def _open_one(self, name: str, dev: int | str) -> Any:
        where = self._describe(dev)
        have = available_devices()
        if self._open is _default_opener and isinstance(dev, str):
            check_present(name, dev)
        cap = self._open(dev)
        if cap is None or not cap.isOpened():
            raise CaptureError(f"camera {name!r}: {where} does not open with V4L2",
                               f"check that it exists and is not in use (found: {have or 'no /dev/video* devices'}); "
                               "add the user to the 'video' group")
        cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(self.timeout_s * 1000))
        if self.fourcc:
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*self.fourcc))
        if self.size:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        if self.fps:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        got_size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        got_fourcc = _fourcc_str(cap.get(cv2.CAP_PROP_FOURCC))
        got_fps = cap.get(cv2.CAP_PROP_FPS)
        problems = []
        if self.size and got_size != tuple(self.size):
            problems.append(f"size {got_size[0]}×{got_size[1]} instead of {self.size[0]}×{self.size[1]}")
        if self.fourcc and got_fourcc != self.fourcc:
            problems.append(f"format {got_fourcc!r} instead of {self.fourcc!r}")
        if self.fps and got_fps and got_fps > 0 and abs(got_fps - self.fps) > 0.02 * self.fps:   # 0: not reported
            problems.append(f"{got_fps:g} fps instead of {self.fps:g}")
        if problems:
            msg = f"camera {name!r} ({where}) delivers {', '.join(problems)}"
            if self.strict:
                cap.release()
                raise CaptureError(msg, "pick a mode the camera supports (v4l2-ctl --list-formats-ext)")
            log.warning("%s", msg)
        return cap

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        if not self._caps:
            raise CaptureError("V4L2Source.read before open()")
        stamps = []
        for name, dev, cap in zip(self.cameras, self.devices, self._caps):
            if not cap.grab():
                raise CaptureError(f"camera {name!r} ({self._describe(dev)}) stopped delivering frames "
                                   f"(no frame within {self.timeout_s:g} s, or unplugged)",
                                   "check the cable and USB bandwidth (two webcams on one hub may not fit "
                                   "uncompressed: use fourcc MJPG) and restart the node")
            host = time.monotonic_ns()
            ms = cap.get(cv2.CAP_PROP_POS_MSEC)
            stamps.append(int(ms * 1e6) if ms and ms > 0 else host)
        out = []
        for name, dev, cap, st in zip(self.cameras, self.devices, self._caps, stamps):
            ok, img = cap.retrieve()
            if not ok or img is None:
                raise CaptureError(f"camera {name!r} ({self._describe(dev)}) returned an undecodable frame",
                                   "try another fourcc (YUYV) or a lower resolution")
            if self.grey and img.ndim == 3:
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            out.append(Frame(name, st, img, self._k))
        self._k += 1
        return out

    def close(self) -> None:
        for c in self._caps:
            try:
                c.release()
            except Exception:
                log.debug("releasing a V4L2 capture raised", exc_info=True)
        self._caps = []

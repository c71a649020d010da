"""A test double of the V4L2 device layer (what ``cv2.VideoCapture(dev, cv2.CAP_V4L2)`` returns):
cameras that deliver frames, stop the way an unplugged webcam does (``grab()`` fails), refuse to
reopen a few times, then come back. Everything above it — ``V4L2Source``, the reconnecting
wrapper, the camera node, the runner — is the real code.

``python tests/camera_double.py CONFIG NODE_ID --run-dir D`` runs camera node NODE_ID through the
real runner with this double in place of cv2.VideoCapture (no webcam needed).
"""
from __future__ import annotations

import sys
import time

import cv2
import numpy as np


class FakeWebcam:
    """One opened device: honours 640×480 MJPG; frame k is an image filled with k % 251."""

    def __init__(self, owner: FlakyDevices, dev, opened: bool):
        self.owner, self.dev, self.opened = owner, dev, opened
        self.props = {cv2.CAP_PROP_FRAME_WIDTH: 640.0, cv2.CAP_PROP_FRAME_HEIGHT: 480.0,
                      cv2.CAP_PROP_FOURCC: float(cv2.VideoWriter_fourcc(*"MJPG")), cv2.CAP_PROP_FPS: 30.0}
        self.released = False

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        return True

    def get(self, prop):
        if prop == cv2.CAP_PROP_POS_MSEC:     # V4L2 buffer time: CLOCK_MONOTONIC, ms
            return time.monotonic() * 1000.0
        return self.props.get(prop, 0.0)

    def grab(self):
        return self.owner.grab(self.dev)

    def retrieve(self):
        k = self.owner.frames[self.dev]
        return True, np.full((480, 640, 3), k % 251, np.uint8)

    def release(self):
        self.released = True


class FlakyDevices:
    """Devices ``0, 1, …``; device ``fail_dev`` stops after ``deliver`` frames (its grab fails), then
    its next ``refuse`` opens fail (``isOpened()`` False), then it opens and delivers again.

    ``pace``: grabs wait for the next frame time at ``fps`` (a real camera's rate).
    """

    def __init__(self, deliver: int = 30, refuse: int = 2, fail_dev=1, fps: float = 30.0, pace: bool = True):
        self.deliver, self.refuse, self.fail_dev, self.fps, self.pace = deliver, refuse, fail_dev, fps, pace
        self.frames: dict = {}
        self.opens: dict = {}
        self.stopped = False
        self.refused = 0
        self._due = 0.0

    def open(self, dev, api=None) -> FakeWebcam:
        self.opens[dev] = self.opens.get(dev, 0) + 1
        self.frames.setdefault(dev, 0)
        if dev == self.fail_dev and self.stopped and self.refused < self.refuse:
            self.refused += 1
            return FakeWebcam(self, dev, opened=False)
        return FakeWebcam(self, dev, opened=True)

    def grab(self, dev) -> bool:
        if dev == self.fail_dev and not self.stopped and self.frames[dev] >= self.deliver:
            self.stopped = True
        if dev == self.fail_dev and self.stopped and self.refused < self.refuse:
            return False                       # unplugged: the driver gives nothing
        if self.pace and dev == min(self.frames):      # one wait per set: the first camera's grab
            now = time.monotonic()
            if self._due > now:
                time.sleep(self._due - now)
            self._due = max(now, self._due) + 1 / self.fps
        self.frames[dev] += 1
        return True


def cv2_with(open_device) -> object:
    """The cv2 module with ``VideoCapture`` replaced by ``open_device(dev, api)`` (the test double)."""

    class _CV2:
        VideoCapture = staticmethod(open_device)

        def __getattr__(self, name):
            return getattr(cv2, name)

    return _CV2()


def install(devices: FlakyDevices) -> None:
    """Put ``devices`` where streamer.capture.v4l2 opens cameras (its ``cv2.VideoCapture``)."""
    import streamer.capture.v4l2 as v4l2
    v4l2.cv2 = cv2_with(devices.open)


if __name__ == "__main__":
    import logging

    from nodes import KINDS
    from streamer.config import load_pipeline
    from streamer.runtime.runner import run_node

    config, node_id, _flag, run_dir = sys.argv[1:5]
    logging.basicConfig(level=logging.INFO, format=f"%(levelname)s [{node_id}] %(name)s: %(message)s")
    install(FlakyDevices(deliver=45, refuse=2, fail_dev=1))
    sys.exit(run_node(load_pipeline(config), node_id, run_dir, kinds=KINDS))

"""DepthAI (OAK) stereo pairs through the depthai v3 API, hardware-synchronised.

Live: one ``dai.node.Camera`` per socket (default CAM_B = left mono, CAM_C = right mono)
requesting a GRAY8 output of ``size`` at ``fps``, all linked into a ``dai.node.Sync`` on
the device; each ``MessageGroup`` it emits is one hardware-synced set. Stamps are the
frames' ``getTimestamp()`` — device capture time converted to the host's steady clock — and
``seq`` the sensor sequence number (equal across a synced set).

Replay (``replay = {name: video}``): the same Sync node, run on the host, is fed by
``dai.node.ReplayVideo`` nodes in a host-only pipeline (``dai.Pipeline(False)``): no device
needed, used by the tests.

Telemetry: depthai phones home by default; ``DEPTHAI_TELEMETRY=0`` is set before importing
it unless the user set the variable (opt in with ``DEPTHAI_TELEMETRY=1``). Device discovery
(``getAllAvailableDevices``, ~0.5 s) runs first, so a missing device fails fast instead of
after the ~11 s default search.
"""
from __future__ import annotations

import datetime
import logging
import os
import time
from collections.abc import Mapping, Sequence
from typing import Any

from streamer.capture.base import Frame
from streamer.errors import CaptureError

log = logging.getLogger(__name__)


def import_depthai() -> Any:
    os.environ.setdefault("DEPTHAI_TELEMETRY", "0")
    try:
        import depthai as dai
    except ImportError as e:  # pragma: no cover - depthai is a dependency
        raise CaptureError(f"depthai is not installed ({e})", "pip install depthai") from None
    return dai


def td_ns(td: datetime.timedelta) -> int:
    """Exact integer nanoseconds of a timedelta (µs resolution)."""
    return (td.days * 86400 + td.seconds) * 1_000_000_000 + td.microseconds * 1000


def available_devices() -> list[Any]:
    return list(import_depthai().Device.getAllAvailableDevices())


NO_DEVICE_REMEDY = ("plug the OAK into a USB3 port, install the udev rule (echo 'SUBSYSTEM==\"usb\", "
                    "ATTRS{idVendor}==\"03e7\", MODE=\"0666\"' | sudo tee /etc/udev/rules.d/80-movidius.rules, "
                    "then replug it); in a container pass -v /dev/bus/usb:/dev/bus/usb "
                    "--device-cgroup-rule='c 189:* rmw'; no other program may hold it")
OPEN_REMEDY = ("replug it; another process may be using it; 'insufficient permissions' means the udev rule "
               "(streamer devices prints it) or, in a container, the USB passthrough is missing")


def find_device(device_id: str | None = None) -> Any:
    """The ``DeviceInfo`` of the first available device (or of ``device_id``); CaptureError if none."""
    devs = available_devices()
    if not devs:
        raise CaptureError("no DepthAI device found", NO_DEVICE_REMEDY)
    if not device_id:
        return devs[0]
    match = [d for d in devs if device_id in (d.getDeviceId(), d.name)]
    if not match:
        raise CaptureError(f"DepthAI device {device_id!r} not found", f"available: {[d.getDeviceId() for d in devs]}")
    return match[0]


def read_device_calibration(device_id: str | None = None) -> tuple[str, Any]:
    """(device id, its ``CalibrationHandler``): opens the device briefly (not while a pipeline holds it)."""
    dai = import_depthai()
    info = find_device(device_id)
    try:
        with dai.Device(info) as dev:
            return info.getDeviceId(), dev.readCalibration()
    except RuntimeError as e:
        raise CaptureError(f"DepthAI device {info.getDeviceId()} does not open or has no calibration: {e}",
                           OPEN_REMEDY) from None


def check_replay_video(name: str, path: str) -> int:
    """CaptureError unless ``path`` is a video OpenCV decodes a frame of (ReplayVideo, fed a file
    it cannot open, only logs a warning from its thread and the replay ends with no set); its
    frame count (0 if the container does not say)."""
    if not os.path.isfile(path):
        raise CaptureError(f"replay video {path!r} for camera {name!r} not found", "check the path")
    import cv2
    cap = cv2.VideoCapture(path)
    try:
        ok = cap.isOpened() and cap.read()[0]
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    finally:
        cap.release()
    if not ok:
        raise CaptureError(f"replay video {path!r} for camera {name!r} does not decode",
                           "use a format OpenCV decodes (MJPG, FFV1, mp4v)")
    return max(frames, 0)


class DepthAISource:
    """A hardware-synced DepthAI camera set (or its host-side replay).

    Parameters
    ----------
    cameras : names, one per socket (default left, right).
    sockets : board sockets, e.g. ("CAM_B", "CAM_C").
    size, fps : requested output (px, Hz).
    device_id : a device's id/name to pick one of several (default: the first found).
    sync_ms : largest stamp spread inside a set (Sync node threshold).
    replay : {camera name: video file} — host-only replay instead of a device.
    stall_s : live only — no synced set for this long raises CaptureError (a stalled device
        or a socket without a sensor never completes a set).
    calibration_json : a depthai calibration JSON (``eepromToJsonFile``) used instead of the
        device's EEPROM by :meth:`calibration` (the only calibration a replay has).

    After the first synced set, ``frame_intrinsics`` maps each camera to the (3, 3) intrinsics
    and (w, h) size the device attached to its frames (``ImgFrame.getTransformation()``), when it
    attached plausible ones (a replay attaches an identity).
    """

    def __init__(self, cameras: Sequence[str] = ("left", "right"), sockets: Sequence[str] = ("CAM_B", "CAM_C"),
                 size: tuple[int, int] = (640, 400), fps: float = 30.0, device_id: str | None = None,
                 sync_ms: float = 10.0, replay: Mapping[str, str] | None = None, queue_size: int = 4,
                 stall_s: float = 5.0, calibration_json: str | None = None):
        self.cameras = tuple(replay.keys()) if replay else tuple(cameras)
        self.sockets = tuple(sockets)
        if not replay and len(self.sockets) != len(self.cameras):
            raise CaptureError(f"{len(self.sockets)} sockets for {len(self.cameras)} cameras", "give one socket per camera")
        self.size, self.fps, self.device_id = tuple(size), float(fps), device_id
        self.sync_ms, self.replay, self.queue_size = float(sync_ms), dict(replay or {}), int(queue_size)
        self._p: Any = None
        self._q: Any = None
        self._live = not replay
        self.stall_s = float(stall_s)
        self._last_set = 0.0
        self._device: Any = None
        self.device_name = "replay"
        self.calibration_json = calibration_json
        self.frame_intrinsics: dict[str, tuple[Any, tuple[int, int]]] | None = None
        self.dropped_sets = 0                # sets the device (or replay) made that never reached read()
        self._seq: int | None = None
        self._replay_frames = 0

    def calibration(self) -> Any:
        """The ``dai.CalibrationHandler`` of the opened device (or ``calibration_json``); None for
        a replay without one."""
        if self.calibration_json:
            from streamer.capture.oak_calibration import load_handler
            return load_handler(self.calibration_json)
        if self._device is None:
            return None
        try:
            return self._device.readCalibration()
        except RuntimeError as e:
            raise CaptureError(f"DepthAI device {self.device_name} has no readable calibration: {e}",
                               "calibrate with a board (record a take of it, then streamer calibrate "
                               "--recording TAKE.mcap: docs/session-guide.md, 3a)") from None

    def open(self) -> None:
        dai = import_depthai()
        if self._live:
            info = find_device(self.device_id)
            try:
                self._device = dai.Device(info)
                self.device_name = info.getDeviceId()
                p = dai.Pipeline(self._device)
            except RuntimeError as e:
                self.close()
                raise CaptureError(f"DepthAI device {info.getDeviceId()} does not open: {e}",
                                   OPEN_REMEDY) from None
        else:
            self._replay_frames = min(check_replay_video(name, path) for name, path in self.replay.items())
            p = dai.Pipeline(False)
        try:
            self._build(dai, p)
            p.start()
        except (RuntimeError, CaptureError) as e:
            self._p = p
            self.close()                 # the device is released: a reopen must find it free
            if isinstance(e, CaptureError):
                raise
            w, h = self.size
            raise CaptureError(f"the DepthAI pipeline does not start on {self.device_name}: {e}",
                               f"check that sockets {list(self.sockets)} exist on the device and that it "
                               f"delivers {w}x{h} at {self.fps:g} fps (OAK-D mono: 1280x800, 640x400)") from None
        self._p = p
        self._last_set, self._seq = time.monotonic(), None

    def _build(self, dai: Any, p: Any) -> None:
        sync = p.create(dai.node.Sync)
        sync.setSyncThreshold(datetime.timedelta(milliseconds=self.sync_ms))
        if self._live:
            for name, sock in zip(self.cameras, self.sockets):
                try:
                    socket = getattr(dai.CameraBoardSocket, sock)
                except AttributeError:
                    raise CaptureError(f"board socket {sock!r} is unknown", "use CAM_A, CAM_B, CAM_C, …") from None
                cam = p.create(dai.node.Camera).build(socket)
                cam.requestOutput(self.size, dai.ImgFrame.Type.GRAY8, fps=self.fps).link(sync.inputs[name])
        else:
            sync.setRunOnHost(True)
            for name, path in self.replay.items():
                r = p.create(dai.node.ReplayVideo)
                r.setReplayVideoFile(path)
                r.setOutFrameType(dai.ImgFrame.Type.GRAY8)
                r.setLoop(False)
                r.setFps(self.fps)
                r.out.link(sync.inputs[name])
                sync.inputs[name].setBlocking(True)
        # a replay waits for its reader (a file has no reason to lose sets); a device never waits
        self._q = sync.out.createOutputQueue(maxSize=self.queue_size, blocking=not self._live)

    def read(self, timeout_s: float = 0.1) -> list[Frame] | None:
        if self._p is None:
            raise CaptureError("DepthAISource.read before open()")
        dai = import_depthai()
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                msg = self._q.tryGet()
            except dai.MessageQueue.QueueException:   # closed: the pipeline ended / device lost
                return self._ended()
            if msg is not None:
                out = []
                for name in self.cameras:
                    f = msg[name]
                    if isinstance(f, dai.ImgFrame):
                        out.append(Frame(name, td_ns(f.getTimestamp()), f.getCvFrame(), int(f.getSequenceNum())))
                self._count_gap(out[0].seq if out else None)
                if self.frame_intrinsics is None:
                    self.frame_intrinsics = self._intrinsics(msg)
                self._last_set = time.monotonic()
                return out
            if not self._p.isRunning():
                return self._ended()
            if self._live and time.monotonic() - self._last_set > self.stall_s:
                raise CaptureError(f"the DepthAI device delivered no synced set for {self.stall_s:g} s",
                                   f"check that sockets {list(self.sockets)} have sensors and that sync_ms "
                                   f"({self.sync_ms:g}) exceeds the cameras' offset")
            if time.monotonic() >= deadline:
                return []
            time.sleep(0.002)

    def _intrinsics(self, msg: Any) -> dict[str, tuple[Any, tuple[int, int]]]:
        out = {}
        for name in self.cameras:
            try:
                t = msg[name].getTransformation()
                K, size = t.getIntrinsicMatrix(), tuple(int(v) for v in t.getSize())
            except Exception:  # older firmware/replay frames: nothing to compare with
                continue
            if t.isValid() and K[0][0] > 10 and K[1][1] > 10:
                out[name] = (K, size)
        return out

    def _count_gap(self, seq: int | None) -> None:
        """Sensor sequence numbers skipped between two sets: sets dropped by a full host queue."""
        if seq is not None and self._seq is not None and seq > self._seq + 1:
            if not self.dropped_sets:
                log.warning("DepthAI sets dropped before the camera node read them (the host did not keep up; "
                            "counted in device_dropped_sets)")
            self.dropped_sets += seq - self._seq - 1
        self._seq = seq if seq is not None else self._seq

    def _ended(self) -> None:
        if self._live:
            raise CaptureError("the DepthAI device stopped (unplugged or crashed)",
                               "check the cable and power; restart the node")
        if self._replay_frames and self._seq is not None:        # sets still queued when the replay stopped
            self.dropped_sets += max(0, self._replay_frames - 1 - self._seq)
        self._replay_frames = 0
        return None

    def close(self) -> None:
        if self._p is not None:
            try:
                self._p.stop()
                self._p.wait()
            except Exception:
                log.debug("depthai pipeline teardown raised", exc_info=True)
            self._p = None
            self._q = None
        if self._device is not None:
            try:
                self._device.close()
            except Exception:
                log.debug("closing the depthai device raised", exc_info=True)
            self._device = None

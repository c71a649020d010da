"""What the camera node does between a frame source and its FrameSets (:class:`CameraSession`).

- live sources (``v4l2``, ``depthai``): a :class:`~streamer.capture.wrappers.ReconnectingSource`
  (a lost camera is reopened with backoff, the node stays up) under a
  :class:`~streamer.capture.wrappers.WallClockSource` (stamps on the wall clock);
- file sources (``recording``, ``video``, ``images``): optionally looped, and at ``speed`` > 0
  paced by their stamps and stamped with the replay time (``restamp``), so latencies measured
  downstream are those a live session would show;
- a DepthAI source publishes its factory calibration for ``calibration = "device"`` consumers
  (:class:`streamer.capture.oak_calibration.DeviceCalibration`), written before the first set.

:meth:`CameraSession.framesets` yields FrameSets, and ``None`` whenever a read brought nothing
to publish (so the runner keeps its heartbeats going while a camera waits or reconnects). It
counts ``late_framesets``: sets that leave more than ``late_ms`` after their capture.
"""
from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from streamer.capture import FrameSetAssembler, make_source
from streamer.capture.base import FrameSource
from streamer.capture.wrappers import LoopingSource, PacedSource, ReconnectingSource, WallClockSource
from streamer.errors import ConfigError
from streamer.messages import FrameSet

LIVE = ("v4l2", "depthai")
log = logging.getLogger(__name__)


class CameraSession:
    """A source stack + FrameSet assembler for the camera node.

    Parameters
    ----------
    kind : source kind (:data:`streamer.capture.SOURCES`); source_kw : :func:`make_source` keywords.
    slop_ms, queue_size, encoding, quality : the :class:`FrameSetAssembler`'s.
    speed : file sources: × real time (0 = as fast as possible, recorded stamps kept).
    restamp : file sources at speed > 0: stamps on the replay clock (else the recorded ones).
    loop : file sources: start again at the end.
    stats : the node's counters (``camera_lost``, ``reopen_ok``, ``sync_*`` … reach its heartbeats).
    device_calibration : (path, required) for a DepthAI source: where to write its calibration.
    backoff_s : reopen backoff of live sources (first, longest), s.
    late_ms : a set assembled more than this after its capture stamp counts in ``late_framesets``
        (live, or replayed with replay-time stamps); ``lag_ms_max`` is the largest lag seen. A V4L2
        driver queue of 4 buffers at 30 fps overflows after ≈ 133 ms: a late set means frames lost.
    """

    def __init__(self, kind: str, source_kw: dict[str, Any], *, slop_ms: float = 15.0, queue_size: int = 10,
                 encoding: str = "jpeg", quality: int = 90, speed: float = 1.0, restamp: bool = True,
                 loop: bool = False, stats: Counter | None = None, logger: logging.Logger | None = None,
                 device_calibration: tuple[Path, bool] | None = None, backoff_s: tuple[float, float] = (0.5, 8.0),
                 late_ms: float = 133.0):
        self.kind, self.kw = kind, dict(source_kw)
        self.live = kind in LIVE
        self.stats = stats if stats is not None else Counter()
        self.log = logger or log
        self.speed, self.restamp, self.loop, self.backoff_s = float(speed), restamp, loop, backoff_s
        self.asm_args = (slop_ms, queue_size, encoding, quality)
        self.late_ns = int(late_ms * 1e6) if self.live or (self.speed > 0 and restamp) else None
        self.device_calibration = device_calibration if kind == "depthai" else None
        self.src: FrameSource | None = None
        self.device: Any = None          # the DepthAISource, for its calibration
        self.calib: Any = None
        self.asm: FrameSetAssembler | None = None

    def _make(self) -> FrameSource:
        src = make_source(self.kind, **self.kw)
        if self.kind == "depthai":
            self.device = src
        return src

    def open(self, cameras: Sequence[str] = ()) -> None:
        if self.live:
            src: FrameSource = ReconnectingSource(self._make(), self.stats, self.backoff_s, self.log)
            src = WallClockSource(src)
        else:
            src = LoopingSource(self._make) if self.loop else self._make()
            if self.speed > 0:
                src = PacedSource(src, self.speed, self.restamp)
        src.open()
        self.src = src
        try:
            names = list(cameras) or list(src.cameras)
            if not names:
                raise ConfigError("param 'cameras' is needed for this source", "list the camera names")
            slop, qs, enc, q = self.asm_args
            self.asm = FrameSetAssembler(names, slop, qs, enc, q, hardware_synced=self.kind == "depthai")
            if self.device_calibration is not None:
                from streamer.capture.oak_calibration import DeviceCalibration
                path, required = self.device_calibration
                self.calib = DeviceCalibration(self.device, self.kw.get("sockets", ("CAM_B", "CAM_C")), names, path,
                                               required, self.log)
                self.calib.check(tuple(self.kw.get("size") or (640, 400)))
        except Exception:
            self.close()                       # release the devices before reporting the error
            raise

    def framesets(self, timeout_s: float = 0.1) -> Iterator[FrameSet | None]:
        """FrameSets until the source ends (file sources; live ones never do), ``None`` when idle."""
        src, asm = self.src, self.asm
        while True:
            frames = src.read(timeout_s)
            if frames is None:
                asm.flush()
                self.update_stats()
                return
            sets = asm.update(frames) if frames else []
            if not sets:
                yield None
            for fs in sets:
                if self.calib is not None and not self.calib.written:
                    self.calib.write(fs)
                self.stats["framesets"] += 1
                if self.late_ns is not None:
                    lag = time.time_ns() - fs.stamp_ns
                    self.stats["late_framesets"] += lag > self.late_ns
                    self.stats["lag_ms_max"] = max(self.stats["lag_ms_max"], lag // 1_000_000)
                if fs.frame_index % 30 == 0:
                    self.update_stats()
                yield fs

    def update_stats(self) -> None:
        if self.asm is not None:
            for k, v in self.asm.stats().items():
                self.stats[k] = v
        if getattr(self.device, "dropped_sets", 0):
            self.stats["device_dropped_sets"] = self.device.dropped_sets
        loops = getattr(self._innermost_loop(), "loops", 0)
        if loops:
            self.stats["loops"] = loops

    def _innermost_loop(self) -> Any:
        s = self.src
        while s is not None and not isinstance(s, LoopingSource):
            s = getattr(s, "src", None)
        return s

    def close(self) -> None:
        if self.src is not None:
            self.src.close()
            self.src = None


SOCKETS = tuple(f"CAM_{c}" for c in "ABCDEFGHIJ") + ("RGB", "LEFT", "RIGHT", "CENTER")   # dai.CameraBoardSocket


def check_params(params: dict[str, Any], files: Sequence[str]) -> None:
    """The camera node's cross-parameter checks (`streamer plan`): ConfigError naming the fix."""
    if len(params["size"]) == 1:
        raise ConfigError("param 'size' must be [width, height]", "or [] for the camera's default")
    if params["loop"] and params["source"] not in files:
        raise ConfigError(f"param 'loop' needs a file source, not {params['source']!r}", "remove loop = true")
    if params["source"] == "v4l2":
        devs, cams = params["devices"], params["cameras"]
        if not devs:
            raise ConfigError("source 'v4l2' needs param 'devices'", "devices = [0, 2] or [\"/dev/video0\", "
                              "\"/dev/video2\"] (`streamer devices` lists them)")
        if cams and len(cams) != len(devs):
            raise ConfigError(f"{len(cams)} cameras for {len(devs)} devices", "give one camera name per device")
    if params["source"] != "depthai":
        return
    bad = [s for s in params["sockets"] if s not in SOCKETS]
    if bad:
        raise ConfigError(f"param 'sockets': {bad[0]!r} is not a DepthAI board socket",
                          "use CAM_A (colour), CAM_B, CAM_C (the mono pair), … CAM_J")
    cams, n = params["cameras"], len(params["paths"]) or len(params["sockets"])
    if cams and len(cams) != n:
        what, one = ("videos in paths", "video") if params["paths"] else ("sockets", "socket")
        raise ConfigError(f"{len(cams)} cameras for {n} {what}", f"give one camera name per {one}")


def preflight(source: str, devices: list, cameras: list, device_id: str | None, paths: list) -> None:
    """Before a run starts any process: the live devices a camera source needs are present
    (CaptureError naming the missing one). A V4L2 device that exists but does not open, or an
    OAK replaying videos host-side, is left to the camera node itself."""
    if source == "v4l2":
        from streamer.capture.v4l2 import check_present
        for name, dev in zip(list(cameras) + [f"cam_{i}" for i in range(len(cameras), len(devices))], devices):
            check_present(name, dev)
    elif source == "depthai" and not paths:
        from streamer.capture.depthai import find_device
        find_device(device_id)

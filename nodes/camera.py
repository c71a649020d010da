"""``camera``: a frame source → synchronised FrameSets on ``frames``.

    [[nodes]]
    id = "camera"
    kind = "camera"
    [nodes.params]
    source = "v4l2"             # recording | video | images | v4l2 | depthai
    devices = [0, 2]            # v4l2: indices or /dev/videoN paths (`streamer devices` lists them)
    cameras = ["left", "right"] # names (must match the calibration's camera names)
    slop_ms = 15.0              # pairing tolerance for unsynchronised cameras
    encoding = "jpeg"           # or "gray8" / "png"; quality = 90 for JPEG

``source = "recording"`` reads the per-camera ``<cam>/frames`` streams of ``path`` (or its
multi-camera FrameSets when it has no per-camera streams, as ``streamer demo`` writes them) and
pairs them like live webcams, at ``speed`` × real time (0 = as fast as possible); at speed > 0
the frames are stamped with the replay time (``restamp = false`` keeps the recorded stamps).
``video``/``images`` read ``paths`` (one file/glob per camera) in lockstep; ``loop = true``
starts file sources again at their end. ``depthai`` sets are hardware-synced (``paths`` =
per-camera videos replays them host-side without a device); the device's factory calibration
is published for pose nodes with ``calibration = "device"`` (``calibration_json`` replaces the
device's EEPROM, e.g. for a replay). Live cameras are stamped on the wall clock; a camera that
stops delivering is reported in one line and reopened with backoff (≤ ``reopen_max_s``), the
node stays up. Each FrameSet's ``stamp_ns`` is the first camera's capture time.
Stats: ``sync_matched``, ``sync_dropped_<cam>`` (unpaired), ``framesets``, ``late_framesets`` (left more
than ``late_ms`` after capture: a live driver queue overflows), ``lag_ms_max``, ``camera_lost``, ``reopen_ok``,
``reopen_failed``, ``camera_down_ms``, ``loops``, ``device_dropped_sets`` (depthai: sensor seq gaps, sets lost).
"""
from __future__ import annotations

from pathlib import Path

from streamer.capture import SOURCES
from streamer.capture.oak_calibration import device_calibration_cameras, device_calibration_path
from streamer.capture.session import LIVE, CameraSession, check_params, preflight
from streamer.config import recording_remedy
from streamer.messages import FrameSet
from streamer.runtime.node import Node, Param

FILES = ("recording", "video", "images")
MAX_CAMERAS = 16


class CameraNode(Node):
    kind = "camera"
    outputs = {"frames": FrameSet}
    params = {
        "source": Param(str, required=True, help=f"one of {', '.join(SOURCES)}", choices=SOURCES),
        "path": Param(str, None, path=True, help="source 'recording': the .mcap file"),
        "paths": Param(list, [], help="video files / image globs, one per camera (relative to the config)",
                       items=str, length=(0, MAX_CAMERAS)),
        "devices": Param(list, [], help="v4l2: device indices or /dev/videoN paths", items=(int, str),
                         length=(0, MAX_CAMERAS), min=0, max=4095),
        "cameras": Param(list, [], help="camera names, in calibration order", items=str, length=(0, MAX_CAMERAS)),
        "slop_ms": Param(float, 15.0, help="largest stamp spread within a FrameSet (ms)", min=0.0, max=10_000.0),
        "queue_size": Param(int, 10, help="frames per camera waiting for partners", min=1, max=1000),
        "fps": Param(float, 30.0, help="requested rate (v4l2/depthai) or stamping rate (images)", min=0.1, max=1000.0),
        "size": Param(list, [], help="requested [width, height] (v4l2/depthai)", items=int, min=1, max=16384,
                      length=(0, 2)),
        "fourcc": Param(str, "MJPG", help="v4l2 pixel format (4 characters)", length=(4, 4)),
        "sockets": Param(list, ["CAM_B", "CAM_C"], help="depthai board sockets", items=str, length=(1, MAX_CAMERAS)),
        "device_id": Param(str, "", help="depthai device id (default: the first found)"),
        "calibration_json": Param(str, None, path=True, help="depthai: a calibration JSON instead of the device's"),
        "encoding": Param(str, "jpeg", help="jpeg, png or gray8", choices=("jpeg", "png", "gray8")),
        "quality": Param(int, 90, help="JPEG quality", min=1, max=100),
        "grey": Param(bool, True, help="deliver grey images (markers need no colour)"),
        "speed": Param(float, 1.0, help="files: × real time, 0 = as fast as possible", min=0.0, max=1000.0),
        "restamp": Param(bool, True, help="files at speed > 0: stamp frames with the replay time"),
        "loop": Param(bool, False, help="recording/video/images: start again at the end"),
        "reopen_max_s": Param(float, 8.0, help="live: longest wait between reopens of a lost camera (s)", min=0.5, max=3600.0),
        "late_ms": Param(float, 133.0, help="a set this long after its capture is late (ms)", min=0.0, max=60_000.0),
    }

    @classmethod
    def check_params(cls, params) -> None:
        check_params(params, FILES)

    @classmethod
    def preflight(cls, params) -> None:        # `streamer run`: a camera not plugged in is said at once
        preflight(params["source"], params["devices"], params["cameras"], params["device_id"] or None, params["paths"])

    @classmethod
    def missing_file_remedy(cls, name, path):
        return recording_remedy(path) if name == "path" else None

    @classmethod
    def declared_views(cls, p) -> tuple[list[str], list[int] | None]:   # for pose: names, [w, h] asked of live cameras
        return p["cameras"], (p["size"] or None) if p["source"] in LIVE else None

    def open(self) -> None:
        p = self.p
        paths = [v if Path(v).is_absolute() else str(Path(self.ctx.config_dir) / v) for v in p["paths"]]
        kw = {"path": p["path"], "paths": paths, "devices": p["devices"], "cameras": p["cameras"], "fps": p["fps"],
              "size": p["size"] or None, "fourcc": p["fourcc"], "grey": p["grey"]}
        calib = None
        if p["source"] == "depthai":
            kw |= {"sockets": p["sockets"], "device_id": p["device_id"] or None, "sync_ms": p["slop_ms"],
                   "calibration_json": p["calibration_json"]}
            needed = self.id in device_calibration_cameras(self.ctx.pipeline_text).values()
            calib = (device_calibration_path(self.ctx.run_dir, self.id), needed)
        self.session = CameraSession(p["source"], kw, slop_ms=p["slop_ms"], queue_size=p["queue_size"],
                                     encoding=p["encoding"], quality=p["quality"],
                                     speed=0.0 if p["source"] in LIVE else p["speed"], restamp=p["restamp"],
                                     loop=p["loop"], stats=self.stats, logger=self.log, device_calibration=calib,
                                     backoff_s=(0.5, p["reopen_max_s"]), late_ms=p["late_ms"])
        self.session.open(p["cameras"])

    def produce(self):
        return (None if fs is None else ("frames", fs) for fs in self.session.framesets())

    def flush(self):
        self.session.update_stats()
        return ()

    def close(self) -> None:
        if getattr(self, "session", None) is not None:
            self.session.close()

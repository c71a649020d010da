"""``pose``: frame sets of two (or more) cameras → a corrected 3D stick figure per set.

ArUco markers (one per joint) are detected in every image, triangulated over the views that
saw them and corrected by IK (:mod:`streamer.pose.estimator`). Bad input is counted and skipped, the
stream goes on: ``bad_image`` (does not decode / wrong size), ``missing_image`` (a camera
delivered nothing), ``unknown_camera`` (name not in the calibration), ``unknown_marker``,
``bad_frame`` (no usable image at all)::

    [nodes.params]
    calibration = "calibration.toml"          # or calibration_from_recording = "session.mcap"
    marker_ids = [0, 1, 2, ...]               # one per joint, JOINT_NAMES order
    ik = { hinge_max_deg = 160.0 }            # streamer.pose.ik.IKParams overrides
"""
from __future__ import annotations

import cv2
import numpy as np

from streamer.errors import ConfigError
from streamer.geometry.camera import load_calibration
from streamer.io.replay import recording_calibration
from streamer.messages import FrameSet, Joints3D
from streamer.pose.estimator import PoseEstimator, warm_up
from streamer.pose.ik import IKParams
from streamer.pose.markers import ArucoJointDetector
from streamer.runtime.node import Input, Node, Param
from streamer.skeleton import DEFAULT_MARKER_IDS


class Pose(Node):
    kind = "pose"
    inputs = {"frames": Input(FrameSet, "latest")}
    outputs = {"joints": Joints3D}
    params = {
        "calibration": Param(str, None, "aniposelib-style calibration TOML (see streamer/geometry/camera.py)", path=True),
        "calibration_from_recording": Param(str, None, "use the calibration.toml attachment of this .mcap",
                                            path=True),
        "dictionary": Param(str, "DICT_4X4_50", "ArUco dictionary of the joint markers"),
        "marker_ids": Param(list, list(DEFAULT_MARKER_IDS), "marker id per joint, in JOINT_NAMES order"),
        "ik": Param(dict, {}, "IK parameter overrides (streamer.pose.ik.IKParams fields)"),
    }

    def open(self) -> None:
        p = self.p
        if (p["calibration"] is None) == (p["calibration_from_recording"] is None):
            raise ConfigError("pose: give exactly one of 'calibration' and 'calibration_from_recording'")
        cams = load_calibration(p["calibration"]) if p["calibration"] else \
            recording_calibration(p["calibration_from_recording"])
        ik = IKParams.from_dict(p["ik"])
        self.cams = {c.name: i for i, c in enumerate(cams)}
        self.sizes = [c.size for c in cams]
        self.est = PoseEstimator(cams, p["marker_ids"], ik, ArucoJointDetector(p["dictionary"]), stats=self.ctx.stats)
        warm_up()

    def _decode(self, fs: FrameSet, i: int) -> np.ndarray | None:
        b = fs.images[i]
        if not b:
            self.count("missing_image")
            return None
        if fs.encoding == "gray8":
            w, h = (int(x) for x in fs.sizes[i]) if i < len(fs.sizes) else (0, 0)
            img = np.frombuffer(b, np.uint8).reshape(h, w) if w * h == len(b) and w * h > 0 else None
        elif fs.encoding in ("jpeg", "png"):
            img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE)
        else:
            img = None
        if img is None or img.ndim != 2:
            self.count("bad_image")
            self.log.warning("pose: frame %d camera %s: image does not decode (%s, %d bytes)",
                             fs.frame_index, fs.cameras[i], fs.encoding, len(b))
            return None
        return img

    def on_input(self, name, fs: FrameSet):
        images: list[np.ndarray | None] = [None] * len(self.sizes)
        for i, cam in enumerate(fs.cameras[:len(fs.images)]):
            v = self.cams.get(cam)
            if v is None:
                self.count("unknown_camera")
                continue
            img = self._decode(fs, i)
            if img is not None and (img.shape[1], img.shape[0]) != self.sizes[v]:
                self.count("bad_image")
                img = None
            images[v] = img
        missing = len(self.sizes) - len({self.cams.get(c) for c in fs.cameras} - {None})
        if missing > 0:
            self.count("missing_image", missing)
        if all(im is None for im in images):
            self.count("bad_frame")
            return []
        self.count("frames")
        return [("joints", self.est.update(images, fs.stamp_ns, fs.frame_index))]

    def on_upstream_restart(self, name: str) -> None:
        self.est.reset(bones=False)

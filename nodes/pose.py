"""``pose``: frame sets of two (or more) cameras → a corrected 3D stick figure per set.

ArUco markers (one per joint) are detected in every image, triangulated over the views that
saw them and corrected by IK (:mod:`streamer.pose.estimator`). Bad input is counted and skipped, the
stream goes on: ``bad_image`` (does not decode / wrong size: also ``wrong_size``, one warning),
``missing_image`` (a camera delivered nothing), ``unknown_camera`` (name not in the calibration),
``unknown_marker``, ``bad_frame`` (no usable image at all). ``streamer plan`` checks a calibration
file against the camera node's ``cameras`` and ``size``::

    [nodes.params]
    calibration = "calibration.toml"          # or calibration_from_recording = "session.mcap"
    marker_ids = [0, 1, 2, ...]               # one per joint, JOINT_NAMES order
    ik = { hinge_max_deg = 160.0 }            # streamer.pose.ik.IKParams overrides
    policy = "fresh"                         # every frame unless it waited > max_lag_ms (live default),
    max_lag_ms = 200.0                       #   or "latest" (newest only), or "all" (replays matching offline runs)

``calibration = "device"``: the factory calibration the DepthAI camera node feeding ``frames``
read from its device (:mod:`streamer.capture.oak_calibration`), loaded when the first frame
set arrives (the camera writes it before publishing any); until then frames count as
``no_calibration``.
"""
from __future__ import annotations

from streamer.capture.oak_calibration import DEVICE, device_calibration_cameras, device_calibration_path
from streamer.config import calibration_remedy, recording_remedy
from streamer.errors import ConfigError
from streamer.geometry.camera import load_calibration
from streamer.io.replay import recording_attachment, recording_calibration
from streamer.messages import FrameSet, Joints3D
from streamer.pose.estimator import PoseEstimator, warm_up
from streamer.pose.ik import IKParams
from streamer.pose.inputs import check_calibration_views, check_device_upstream, frameset_views, warn_if_not_z_up
from streamer.pose.markers import ArucoJointDetector, aruco_dictionary, marker_lookup
from streamer.runtime.node import POLICIES, Input, Node, Param
from streamer.skeleton import DEFAULT_MARKER_IDS, N_JOINTS


class Pose(Node):
    kind = "pose"
    dynamic_io = True
    outputs = {"joints": Joints3D}
    params = {
        "calibration": Param(str, None, "aniposelib-style calibration TOML (see streamer/geometry/camera.py), or "
                             "\"device\" (an OAK's factory calibration)", path=True, literals=(DEVICE,)),
        "calibration_from_recording": Param(str, None, "use the calibration.toml attachment of this .mcap",
                                            path=True),
        "dictionary": Param(str, "DICT_4X4_50", "ArUco dictionary of the joint markers", check=aruco_dictionary),
        "marker_ids": Param(list, list(DEFAULT_MARKER_IDS), "marker id per joint, in JOINT_NAMES order",
                            items=int, min=0, max=100_000, check=lambda ids: marker_lookup(ids, N_JOINTS)),
        "ik": Param(dict, {}, "IK parameter overrides (streamer.pose.ik.IKParams fields)", check=IKParams.from_dict),
        "policy": Param(str, "fresh", "frames input: fresh (live: every frame unless it waited longer than "
                        "max_lag_ms; never slows the camera), latest (only the newest frame) or all (every frame, "
                        "in order, with backpressure: replays that must match offline results)", choices=POLICIES),
        "max_lag_ms": Param(float, 200.0, "policy fresh: frames that waited longer than this (ms) are dropped "
                            "(counted dropped_stale_frames)", min=1.0, max=60_000.0),
    }

    @classmethod
    def input_specs(cls, params):
        return {"frames": Input(FrameSet, params.get("policy") or "fresh", max_lag_ms=params.get("max_lag_ms") or 200.0)}

    @classmethod
    def check_params(cls, params) -> None:
        if (params["calibration"] is None) == (params["calibration_from_recording"] is None):
            raise ConfigError("pose: give exactly one of 'calibration' and 'calibration_from_recording'",
                              "calibration = \"calib.toml\" or calibration_from_recording = \"session.mcap\"")

    @classmethod
    def check_upstream(cls, params, upstream) -> None:
        prod, pcls, pparams = upstream.get("frames", ("", None, {}))
        if params["calibration"] == DEVICE and pcls is not None:
            check_device_upstream(prod, pcls.kind, pparams)
        views = getattr(pcls, "declared_views", None)
        if views is not None and params["calibration"] not in (None, DEVICE) and any(views(pparams)):
            check_calibration_views(params["calibration"], *views(pparams), prod)

    @classmethod
    def missing_file_remedy(cls, name, path):
        return calibration_remedy(path) if name == "calibration" else recording_remedy(path)

    def open(self) -> None:
        p = self.p
        self.est, self.ik = None, IKParams.from_dict(p["ik"])
        if p["calibration"] == DEVICE:
            cam = device_calibration_cameras(self.ctx.pipeline_text).get(self.id, "camera")
            self.device_file = device_calibration_path(self.ctx.run_dir, cam)
        else:
            self._setup(load_calibration(p["calibration"]) if p["calibration"] else
                        recording_calibration(p["calibration_from_recording"]))
            cal = p["calibration"] or p["calibration_from_recording"]        # a recording's: its attachment
            warn_if_not_z_up(cal, self.log, None if p["calibration"] else recording_attachment(cal, "calibration.toml"))
        warm_up()

    def _setup(self, cams) -> None:
        self.cams = {c.name: i for i, c in enumerate(cams)}
        self.sizes = [c.size for c in cams]
        self.est = PoseEstimator(cams, self.p["marker_ids"], self.ik, ArucoJointDetector(self.p["dictionary"]),
                                 stats=self.ctx.stats)

    def on_input(self, name, fs: FrameSet):
        if self.est is None:
            if not self.device_file.is_file():
                self.count("no_calibration")
                if self.stats["no_calibration"] == 1:
                    self.log.error("pose: calibration = \"device\" but %s was not written — the camera node "
                                   "must be a depthai source (see its log); or use `streamer calibrate --from-depthai`",
                                   self.device_file)
                return []
            self._setup(load_calibration(self.device_file))
            self.log.info("pose: using the device calibration %s", self.device_file)
        images = frameset_views(fs, self.cams, self.sizes, self.stats, self.log)
        if images is None:
            return []
        self.count("frames")
        return [("joints", self.est.update(images, fs.stamp_ns, fs.frame_index))]

    def on_upstream_restart(self, name: str) -> None:
        if self.est is not None:
            self.est.reset(bones=False)

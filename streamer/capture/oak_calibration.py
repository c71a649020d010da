"""An OAK's factory calibration (a ``dai.CalibrationHandler``) → our cameras (aniposelib layout).

What depthai stores, and how it is converted (checked against a handler built host-side with
known values in ``tests/test_oak_calibration.py``):

- **Intrinsics** at the calibration resolution (``getDefaultIntrinsics`` → K₀, W₀ × H₀; for the
  OAK-D mono cameras 1280 × 800). The camera node requests ``size`` with depthai's default
  ``ImgResizeMode.CROP``: the sensor image is cropped to the output's aspect ratio about its
  centre, then scaled, so s = max(w / W₀, h / H₀) and
  K = [[s fx, 0, s cx − (s W₀ − w)/2], [0, s fy, s cy − (s H₀ − h)/2], [0, 0, 1]].
  (depthai's own ``getCameraIntrinsics(w, h)`` scales by the width and shifts the centre, which
  is the crop only when the aspect ratios match; the live node also compares with the
  intrinsics the device attaches to its frames, see ``nodes/camera.py``.)
- **Distortion**: 14 coefficients of OpenCV's rational model (k1 k2 p1 p2 k3 k4 k5 k6 s1–s4 τx
  τy) for ``CameraModel.Perspective`` — used as they are. Fisheye and other models are refused.
- **Extrinsics**: ``getCameraExtrinsics(src, dst)`` is the 4 × 4 transform taking a point in
  ``src``'s camera frame to ``dst``'s, x_dst = R x_src + t, with t in **centimetres** (the
  handler's default length unit; on an OAK-D, CAM_B → CAM_C has t ≈ (−7.5, 0, 0) cm: the right
  camera sits 7.5 cm to the left camera's +x). We take camera 0 (the first socket) as the
  reference: cam i's world → camera transform is [R_i0 | t_i0 / 100] after the world transform.
- **World frame**: z up, as recognition needs. The OAK knows no floor, so the world is camera 0's
  frame turned z-up (``camera0-level``, as ``streamer calibrate --world camera0-level``):
  correct when the OAK stands level (no roll, no pitch); origin at camera 0's centre.
"""
from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from streamer.calib.solve import CalibrationError
from streamer.geometry.camera import Camera, dumps_calibration
from streamer.io.atomic import atomic_write

#: camera0-level: x_w = x_c, y_w = z_c, z_w = −y_c (see streamer.calib.rig); camera-0 point = LEVEL.T @ world
LEVEL = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
CM = 0.01


def crop_intrinsics(K0: np.ndarray, calib_size: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """Intrinsics (3, 3) px of a ``size`` (w, h) output made from a ``calib_size`` image by a
    centred crop to the output's aspect ratio and a uniform scale (depthai ``ImgResizeMode.CROP``)."""
    (W0, H0), (w, h) = calib_size, size
    s = max(w / W0, h / H0)
    K = np.array(K0, np.float64) * np.array([[s, s, s], [s, s, s], [0, 0, 1]])
    K[0, 2] -= (s * W0 - w) / 2
    K[1, 2] -= (s * H0 - h) / 2
    K[2] = (0.0, 0.0, 1.0)
    return K


def _socket(dai: Any, name: str) -> Any:
    try:
        return getattr(dai.CameraBoardSocket, name)
    except AttributeError:
        raise CalibrationError(f"board socket {name!r} is unknown", "use CAM_A, CAM_B, CAM_C, …") from None


def cameras_from_depthai(calib: Any, sockets: Sequence[str] = ("CAM_B", "CAM_C"),
                         names: Sequence[str] = ("cam_0", "cam_1"), size: tuple[int, int] = (640, 480)) -> list[Camera]:
    """Our cameras (world z-up, metres) from a ``dai.CalibrationHandler`` for the given sockets.

    Parameters
    ----------
    calib : the handler (``device.readCalibration()``, or built/loaded host-side).
    sockets : board sockets in our camera order; the first one is the reference (camera 0).
    names : camera names (the FrameSet's ``cameras``), one per socket.
    size : (width, height) px the camera node delivers.

    Raises CalibrationError naming the socket when the handler lacks its data.
    """
    from streamer.capture.depthai import import_depthai
    dai = import_depthai()
    if len(names) != len(sockets):
        raise CalibrationError(f"{len(sockets)} sockets for {len(names)} camera names", "give one name per socket")
    socks = [_socket(dai, s) for s in sockets]
    cams = []
    for name, sname, sock in zip(names, sockets, socks):
        try:
            K0, W0, H0 = calib.getDefaultIntrinsics(sock)
            model = calib.getDistortionModel(sock)
            dist = np.array(calib.getDistortionCoefficients(sock), np.float64)
        except RuntimeError as e:
            raise CalibrationError(f"the DepthAI calibration has no intrinsics for socket {sname} ({e})",
                                   "pick the sockets the device has (streamer devices), or calibrate with a board "
                                   "(a take of it, then streamer calibrate --recording TAKE.mcap)") from None
        if model != dai.CameraModel.Perspective:
            raise CalibrationError(f"socket {sname} is calibrated with the {str(model).rsplit('.', 1)[-1]} model",
                                   "only the perspective (OpenCV rational) model is supported: calibrate with a board")
        if sock == socks[0]:
            R0, t0 = np.eye(3), np.zeros(3)
        else:
            try:
                T = np.array(calib.getCameraExtrinsics(socks[0], sock), np.float64)   # x_sock = R x_ref + t, cm
            except RuntimeError as e:
                raise CalibrationError(f"the DepthAI calibration links no extrinsics {sockets[0]} → {sname} ({e})",
                                       "calibrate the pair with a board (a take of it, then streamer "
                                       "calibrate --recording TAKE.mcap)") from None
            R0, t0 = T[:3, :3], T[:3, 3] * CM
        # world → camera: x_c = R0 (LEVELᵀ x_w) + t0
        cams.append(Camera(name=str(name), size=(int(size[0]), int(size[1])),
                           K=crop_intrinsics(np.array(K0), (int(W0), int(H0)), size), dist=dist,
                           R=R0 @ LEVEL.T, t=t0))
    return cams


def load_handler(path: str | Path) -> Any:
    """A ``dai.CalibrationHandler`` from a depthai calibration JSON (``eepromToJsonFile``)."""
    from streamer.capture.depthai import import_depthai
    dai = import_depthai()
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"depthai calibration file {str(p)!r} not found",
                               "save one with `dai.Device().readCalibration().eepromToJsonFile(PATH)`")
    try:
        json.loads(p.read_text())
        return dai.CalibrationHandler(p)
    except (RuntimeError, ValueError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{p} is not a depthai calibration JSON ({e})") from None


# ---- the device calibration a live camera node shares with pose and the recorder ---------------
DEVICE = "device"


def device_calibration_path(run_dir: str | Path, camera_id: str) -> Path:
    """Where camera node ``camera_id`` puts the calibration it read from its device."""
    return Path(run_dir) / f"{camera_id}.device-calibration.toml"


def write_device_calibration(path: Path, cams: list[Camera], metadata: dict[str, Any]) -> None:
    """Write atomically (a reader never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, dumps_calibration(cams, metadata))


def device_calibration_cameras(pipeline_text: str) -> dict[str, str]:
    """Pose node id → id of the camera node whose device calibration it uses
    (``calibration = "device"``; the producer of its ``frames`` input)."""
    if not pipeline_text:
        return {}
    out = {}
    for n in tomllib.loads(pipeline_text).get("nodes", []):
        if (n.get("params") or {}).get("calibration") == DEVICE:
            topic = str((n.get("inputs") or {}).get("frames", "camera/frames"))
            out[str(n.get("id"))] = topic.partition("/")[0]
    return out


class DeviceCalibration:
    """A DepthAI source's factory calibration, published as a calibration TOML at ``path`` for
    ``calibration = "device"`` consumers (pose; the recorder stores it in the recording).

    :meth:`check` converts once when the source opens (so a device without a usable calibration
    fails before any frame, if ``required``); :meth:`write` converts again for the size of the
    first FrameSet and writes the file before that set is published. When the device attached
    intrinsics to its frames that differ from the conversion by more than ``tol_px``, the
    device's are used (its ISP knows how it cropped) and a warning says so.
    """

    def __init__(self, source: Any, sockets: Sequence[str], names: Sequence[str], path: Path, required: bool,
                 logger: Any, tol_px: float = 0.5):
        self.source, self.sockets, self.names = source, tuple(sockets), tuple(names)
        self.path, self.required, self.log, self.tol_px = Path(path), required, logger, tol_px
        self.handler: Any = None
        self.written = False

    def check(self, size: tuple[int, int]) -> None:
        try:
            h = self.source.calibration()
            if h is None:
                raise CalibrationError("a DepthAI replay has no device calibration",
                                       "give the camera node calibration_json = a depthai calibration JSON "
                                       "(eepromToJsonFile), or calibrate with a board")
            cameras_from_depthai(h, self.sockets, self.names, size)
            self.handler = h
        except CalibrationError as e:
            if self.required:
                raise
            self.log.warning("no device calibration published: %s", e)

    def write(self, fs: Any) -> None:
        self.written = True
        if self.handler is None:
            return
        size = next((int(w), int(h)) for w, h in fs.sizes if w > 0)
        cams = cameras_from_depthai(self.handler, self.sockets, self.names, size)
        for cam in cams:
            K, got = (getattr(self.source, "frame_intrinsics", None) or {}).get(cam.name, (None, None))
            if K is not None and tuple(got) == size and np.abs(np.array(K) - cam.K).max() > self.tol_px:
                self.log.warning("camera %s: the device reports intrinsics %s for its frames, %.1f px from the "
                                 "factory-calibration conversion %s; using the device's", cam.name,
                                 np.round(K, 1).tolist(), float(np.abs(np.array(K) - cam.K).max()),
                                 np.round(cam.K, 1).tolist())
                cam.K = np.array(K, np.float64)
        meta = {"tool": "streamer camera node", "source": f"depthai factory calibration "
                f"({getattr(self.source, 'device_name', 'device')})", "sockets": list(self.sockets),
                "size": list(size), "world": "camera0-level"}
        write_device_calibration(self.path, cams, meta)
        self.log.info("device calibration (%s) written to %s", ", ".join(self.sockets), self.path)

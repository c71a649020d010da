"""OAK factory calibration → our cameras, on a ``dai.CalibrationHandler`` built host-side with
known intrinsics, distortion and stereo extrinsics (centimetres, depthai's src → dst direction),
checked against an independent projection oracle (cv2.projectPoints in the device's own frames)."""
from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from streamer.calib.solve import CalibrationError
from streamer.capture.oak_calibration import (
    cameras_from_depthai,
    crop_intrinsics,
    device_calibration_cameras,
    load_handler,
)
from streamer.geometry.camera import load_calibration

dai = pytest.importorskip("depthai")
S = dai.CameraBoardSocket
K_B = np.array([[801.5, 0, 652.25], [0, 802.0, 395.5], [0, 0, 1]])
K_C = np.array([[798.0, 0, 633.0], [0, 799.0, 407.0], [0, 0, 1]])
D_B = [-4.1, 13.9, 0.0012, -0.0008, -8.2, -4.0, 13.6, -7.9, 0.001, 0.0, -0.002, 0.0, 0.0, 0.0]
D_C = [0.05, -0.11, 0.0004, 0.0003, 0.02] + [0.0] * 9
R_BC = cv2.Rodrigues(np.array([0.012, -0.021, 0.004]))[0]
T_BC_CM = np.array([-7.503, 0.042, -0.118])        # x_C = R x_B + t, cm: CAM_C sits at +7.5 cm along B's x


def oak_handler():
    h = dai.CalibrationHandler()
    for s, K, D in ((S.CAM_B, K_B, D_B), (S.CAM_C, K_C, D_C)):
        h.setCameraIntrinsics(s, K.tolist(), 1280, 800)
        h.setDistortionCoefficients(s, D)
        h.setCameraType(s, dai.CameraModel.Perspective)
    h.setCameraExtrinsics(S.CAM_B, S.CAM_C, R_BC.tolist(), T_BC_CM.tolist())
    return h


def device_pixels(X_b: np.ndarray, size=(640, 480)):
    """Oracle: pixels of points given in CAM_B's frame (m), as the device images them at 1280×800,
    then mapped into the centred crop + scale the camera node requests (ImgResizeMode.CROP)."""
    s = max(size[0] / 1280, size[1] / 800)
    x0, y0 = (1280 - size[0] / s) / 2, (800 - size[1] / s) / 2          # crop origin in sensor pixels
    X_c = X_b @ R_BC.T + T_BC_CM / 100.0
    out = []
    for X, K, D in ((X_b, K_B, D_B), (X_c, K_C, D_C)):
        uv = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, np.array(D))[0].reshape(-1, 2)
        out.append((uv - [x0, y0]) * s)
    return out


def test_conversion_projects_like_the_device():
    cams = cameras_from_depthai(oak_handler(), ("CAM_B", "CAM_C"), ("cam_0", "cam_1"), (640, 480))
    assert [c.name for c in cams] == ["cam_0", "cam_1"] and all(c.size == (640, 480) for c in cams)
    rng = np.random.default_rng(3)
    X_b = np.c_[rng.uniform(-1, 1, 40), rng.uniform(-0.8, 0.8, 40), rng.uniform(1.5, 4.0, 40)]   # in front
    level = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])              # camera 0 held level: z up = −y_b
    X_w = X_b @ level.T
    for cam, want in zip(cams, device_pixels(X_b)):
        np.testing.assert_allclose(cam.project(X_w), want, atol=2e-3)   # px
    # metres, and the right camera on the left camera's right (+x), at the device's height
    np.testing.assert_allclose(cams[1].center, level @ (-R_BC.T @ T_BC_CM / 100.0), atol=1e-6)
    assert abs(np.linalg.norm(cams[1].center) - np.linalg.norm(T_BC_CM) / 100) < 1e-6
    assert cams[1].center[0] > 0.07 and np.allclose(cams[0].center, 0)
    assert cams[0].dist.size == 14 and np.allclose(cams[0].dist, D_B, atol=1e-6)   # rational model kept


def test_crop_intrinsics_reference_values():
    K = crop_intrinsics(K_B, (1280, 800), (640, 480))            # 4:3 from 16:10: crop the width, scale 0.6
    np.testing.assert_allclose(K, [[0.6 * 801.5, 0, 0.6 * 652.25 - 64], [0, 0.6 * 802, 0.6 * 395.5], [0, 0, 1]])
    K = crop_intrinsics(K_B, (1280, 800), (1280, 720))           # crop 40 rows top and bottom, no scale
    np.testing.assert_allclose(K, [[801.5, 0, 652.25], [0, 802, 355.5], [0, 0, 1]])
    np.testing.assert_allclose(crop_intrinsics(K_B, (1280, 800), (640, 400)), K_B * [[.5, .5, .5], [.5, .5, .5],
                                                                                         [0, 0, 1]])


def test_refuses_what_it_cannot_convert(tmp_path):
    h = oak_handler()
    with pytest.raises(CalibrationError, match="no intrinsics for socket CAM_A"):
        cameras_from_depthai(h, ("CAM_A", "CAM_B"))
    with pytest.raises(CalibrationError, match="socket 'CAM_Z' is unknown"):
        cameras_from_depthai(h, ("CAM_B", "CAM_Z"))
    h.setCameraType(S.CAM_C, dai.CameraModel.Fisheye)
    with pytest.raises(CalibrationError, match="CAM_C is calibrated with the Fisheye model"):
        cameras_from_depthai(h)
    lonely = dai.CalibrationHandler()
    for s in (S.CAM_B, S.CAM_C):
        lonely.setCameraIntrinsics(s, K_B.tolist(), 1280, 800)
        lonely.setDistortionCoefficients(s, D_B)
    with pytest.raises(CalibrationError, match="no extrinsics CAM_B → CAM_C"):
        cameras_from_depthai(lonely)
    with pytest.raises(CalibrationError, match="not found"):
        load_handler(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{]")
    with pytest.raises(CalibrationError, match="not a depthai calibration JSON"):
        load_handler(tmp_path / "bad.json")


def test_calibrate_from_depthai_json_writes_our_file(tmp_path):
    js = tmp_path / "oak.json"
    assert oak_handler().eepromToJsonFile(js)
    out = tmp_path / "calib.toml"
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "calibrate", "--from-depthai", str(js), "--size",
                        "640x480", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    cams = load_calibration(out)
    ref = cameras_from_depthai(oak_handler())
    for a, b in zip(cams, ref):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.t, b.t)
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
    assert "depthai factory calibration" in out.read_text()


def test_calibrate_from_depthai_without_a_device_is_one_line():
    if dai.Device.getAllAvailableDevices():
        pytest.skip("a DepthAI device is attached")
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "calibrate", "--from-depthai", "--out", "/tmp/x.toml"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "no DepthAI device found" in err[0] and "Traceback" not in r.stderr


def test_which_pose_nodes_want_the_device_calibration():
    text = """
[[nodes]]
id = "cam"
kind = "camera"
[[nodes]]
id = "pose"
kind = "pose"
params = { calibration = "device" }
inputs = { frames = "cam/frames" }
[[nodes]]
id = "pose2"
kind = "pose"
params = { calibration = "calibration.toml" }
"""
    assert device_calibration_cameras(text) == {"pose": "cam"}
    assert device_calibration_cameras("") == {}


def test_device_calibration_flows_from_the_camera_node_to_pose_and_the_recording(tmp_path):
    """camera node (DepthAI host-side replay; a calibration JSON stands in for the device's EEPROM)
    → writes the converted calibration before its first set → pose (calibration = "device") loads
    it at its first frame → the recorder stores it as calibration.toml."""
    from nodes.camera import CameraNode
    from nodes.pose import Pose
    from nodes.recorder import Recorder
    from streamer.capture.oak_calibration import device_calibration_path
    from streamer.io.recording import RecordingReader
    from streamer.runtime.node import NodeContext

    js = tmp_path / "oak.json"
    assert oak_handler().eepromToJsonFile(js)
    for c, name in enumerate(("left", "right")):
        w = cv2.VideoWriter(str(tmp_path / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 96), False)
        for k in range(6):
            w.write(np.full((96, 160), 20 * k + 5 * c, np.uint8))
        w.release()
    text = """
[[nodes]]
id = "oak"
kind = "camera"
[[nodes]]
id = "pose"
kind = "pose"
params = { calibration = "device" }
inputs = { frames = "oak/frames" }
"""

    def ctx(nid):
        return NodeContext(node_id=nid, config_dir=tmp_path, run_dir=tmp_path / "run", pipeline_text=text)

    cam = CameraNode("oak", {"source": "depthai", "paths": ["left.avi", "right.avi"], "cameras": ["left", "right"],
                             "fps": 15.0, "slop_ms": 30.0, "calibration_json": "oak.json", "encoding": "gray8"},
                     ctx("oak"))
    pose = Pose("pose", {"calibration": "device"}, ctx("pose"))
    rec = Recorder("rec", {"path": "take.mcap", "topics": ["oak/frames"]}, ctx("rec"))
    pose.open()
    rec.open()
    f = device_calibration_path(tmp_path / "run", "oak")
    assert not f.exists()
    cam.open()
    try:
        sets = []
        for item in cam.produce():
            if item is not None:
                if not sets:
                    assert f.is_file()                 # written before the first set is published
                sets.append(item[1])
    finally:
        cam.close()
    assert len(sets) == 6 and sets[0].cameras == ("left", "right")
    cams = load_calibration(f)
    ref = cameras_from_depthai(oak_handler(), ("CAM_B", "CAM_C"), ("left", "right"), (160, 96))
    assert [c.size for c in cams] == [(160, 96)] * 2
    for a, b in zip(cams, ref):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.t, b.t)
    out = [o for fs in sets for o in pose.on_input("frames", fs)]
    assert len(out) == 6 and pose.stats["no_calibration"] == 0   # no markers in these frames: joints unknown
    for fs in sets:
        rec.on_input("oak/frames", fs)
    rec.close()
    r = RecordingReader(tmp_path / "take.mcap")
    assert sum(1 for _ in r) == 6
    assert r.attachments["calibration.toml"] == f.read_bytes()

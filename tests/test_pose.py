"""The pose node: images → Joints3D, bad input counted (the stream goes on), calibration errors,
and a golden recording replayed camera → pose through real processes.

Regenerate the golden file (after an intended change of the pose stage) with
``STREAMER_REGEN_GOLDEN=1 pytest tests/test_pose.py -k golden``.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from _kit import REST, make_cams, render_markers

from nodes.pose import Pose
from streamer.errors import ConfigError
from streamer.geometry.camera import dumps_calibration, save_calibration
from streamer.io.recording import RecordingWriter, read_all
from streamer.messages import FLAG_TRIANGULATED, FrameSet
from streamer.runtime.node import NodeContext, run_inline
from streamer.skeleton import JOINT_INDEX as JI

GOLDEN = Path(__file__).parent / "golden" / "pose_joints.npz"
N_GOLDEN = 24


def open_motion(rng: np.random.Generator, T: int) -> np.ndarray:
    """(T, 16, 3) arms out sideways and legs apart (markers do not overlap in the images), swinging."""
    out = np.empty((T, 16, 3))
    ph = rng.uniform(0, 2 * np.pi, 8)
    for k in range(T):
        t = k / 30.0
        J = np.array(REST)
        J[JI["pelvis"], 2] += 0.08                                  # clear of the hip markers
        for side, sgn in (("l", 1.0), ("r", -1.0)):
            s, e, h = (JI[f"{side}_{n}"] for n in ("shoulder", "elbow", "hand"))
            up = 0.35 * np.sin(2 * np.pi * 0.7 * t + ph[0 if sgn > 0 else 1])   # arm elevation (rad)
            flex = 0.5 + 0.4 * np.sin(2 * np.pi * 0.5 * t + ph[2 if sgn > 0 else 3])
            d1 = np.array([sgn * np.cos(up), 0.0, np.sin(up)])
            d2 = np.array([sgn * np.cos(up + flex), -0.0, np.sin(up + flex)])
            J[e] = J[s] + 0.28 * d1
            J[h] = J[e] + 0.25 * d2
            hip, knee, foot = (JI[f"{side}_{n}"] for n in ("hip", "knee", "foot"))
            spread = 0.15 + 0.05 * np.sin(2 * np.pi * 0.4 * t + ph[4 if sgn > 0 else 5])
            J[knee] = J[hip] + 0.43 * np.array([sgn * np.sin(spread), -0.05, -np.cos(spread)])
            J[foot] = J[knee] + 0.42 * np.array([sgn * np.sin(spread), 0.08, -np.cos(spread)])
        yaw = 0.2 * np.sin(2 * np.pi * 0.3 * t + ph[6])
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        out[k] = J @ Rz.T + [0.05 * np.sin(2 * np.pi * 0.2 * t + ph[7]), 0.0, 0.05]
    return out


def scene(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    cams = make_cams(2, distance=2.6, spread_deg=60)
    return cams, open_motion(rng, n), rng


def frame_set(cams, X, k, rng, encoding="jpeg", marker_ids=range(16)) -> FrameSet:
    """One FrameSet of markers (20 px, mildly tilted) drawn at the joints' projections."""
    imgs, sizes = [], []
    for c in cams:
        img, _ = render_markers(c.project(X), marker_ids, side_px=20, size=c.size, rng=rng,
                                tilt_deg=float(rng.uniform(0, 20)))
        if encoding == "gray8":
            imgs.append(img.tobytes())
        else:
            imgs.append(cv2.imencode(".jpg" if encoding == "jpeg" else ".png", img,
                                     [cv2.IMWRITE_JPEG_QUALITY, 92] if encoding == "jpeg" else [])[1].tobytes())
        sizes.append(c.size)
    return FrameSet(stamp_ns=10**9 + k * 33_333_333, frame_index=k, cameras=tuple(c.name for c in cams),
                    encoding=encoding, images=tuple(imgs), stamps_ns=np.full(len(cams), 10**9 + k * 33_333_333),
                    sizes=np.array(sizes, np.int32))


def make_node(tmp_path, cams, **params) -> Pose:
    save_calibration(tmp_path / "calib.toml", cams)
    return Pose("pose", {"calibration": "calib.toml", **params}, NodeContext.for_tests("pose", tmp_path))


def test_node_triangulates_rendered_markers(tmp_path):
    cams, X, rng = scene(6)
    node = make_node(tmp_path, cams)
    out = run_inline(node, [("frames", frame_set(cams, X[k], k, rng)) for k in range(6)])
    assert [o for o, _ in out] == ["joints"] * 6
    j = [r for _, r in out]
    assert [r.frame_index for r in j] == list(range(6)) and j[3].stamp_ns == 10**9 + 3 * 33_333_333
    tri = np.stack([r.flags == FLAG_TRIANGULATED for r in j])
    assert tri.mean() > 0.8
    err = np.linalg.norm(np.stack([r.joints for r in j]) - X, axis=2)
    assert np.median(err[tri]) < 0.005
    assert node.stats["frames"] == 6 and node.stats["bad_image"] == 0


def test_gray8_and_png_decode_like_jpeg(tmp_path):
    cams, X, _ = scene(1)
    res = []
    for enc in ("gray8", "png"):
        node = make_node(tmp_path, cams)
        res.append(run_inline(node, [("frames", frame_set(cams, X[0], 0, np.random.default_rng(1), enc))])[0][1])
    assert res[0].equals(res[1])


def test_bad_input_is_counted_and_the_stream_goes_on(tmp_path):
    cams, X, rng = scene(8)
    fs = [frame_set(cams, X[k], k, rng) for k in range(8)]
    feed = [fs[0], fs[1],
            fs[2].replace(images=(b"\xff\xd8 not a jpeg", fs[2].images[1])),        # undecodable image
            fs[3].replace(images=(fs[3].images[0], b"")),                          # camera delivered nothing
            fs[4].replace(cameras=(cams[0].name, "stranger")),                     # camera not in calibration
            fs[5].replace(images=(b"", b"")),                                      # nothing usable at all
            fs[6].replace(encoding="bmp"),                                         # unknown encoding
            fs[7]]
    node = make_node(tmp_path, cams)
    out = run_inline(node, [("frames", f) for f in feed])
    st = node.stats
    assert st["bad_image"] == 1 + 2 and st["missing_image"] == 1 + 1 + 2 and st["unknown_camera"] == 1
    assert st["bad_frame"] == 2                                                     # fs5, fs6: no output
    assert [r.frame_index for _, r in out] == [0, 1, 2, 3, 4, 7]
    last = out[-1][1]
    assert (last.flags == FLAG_TRIANGULATED).mean() > 0.8                           # recovered


def test_frames_of_another_size_than_the_calibration_warn_once(tmp_path, caplog):
    """A 640x512 calibration with 640x480 cameras gave zero labels, silently (only bad_image counted)."""
    import dataclasses
    cams, X, rng = scene(3)
    node = make_node(tmp_path, [dataclasses.replace(c, size=(640, 512)) for c in cams])
    with caplog.at_level("WARNING"):
        out = run_inline(node, [("frames", frame_set(cams, X[k], k, rng)) for k in range(3)])
    warned = [r.getMessage() for r in caplog.records if "calibration is for" in r.getMessage()]
    assert warned == [f"pose: camera {cams[0].name} delivers 640x480 frames but the calibration is for 640x512: its "
                      "frames are skipped (counted bad_image, wrong_size) — re-calibrate at 640x480, or set the "
                      "camera node's size = [640, 512]"], warned
    assert out == [] and node.stats["bad_image"] == node.stats["wrong_size"] == 6 and node.stats["bad_frame"] == 3


@pytest.mark.parametrize("world,warns", [("camera0", True), ("camera0-level", False), (None, False)])
def test_a_calibration_not_z_up_warns_at_open_and_at_plan(tmp_path, caplog, world, warns):
    """`streamer calibrate` without --world wrote camera 0's optical frame (y down) as the world: the
    joints were right, the labels wrong, and nothing said so."""
    from streamer.pose.inputs import check_calibration_views
    cams, _, _ = scene(1)
    save_calibration(tmp_path / "calib.toml", cams, {"world": world} if world else None)
    node = Pose("pose", {"calibration": "calib.toml"}, NodeContext.for_tests("pose", tmp_path))
    save_calibration(tmp_path / "other.toml", cams, {"world": world} if world else None)
    with caplog.at_level("WARNING"):
        node.open()
        check_calibration_views(str(tmp_path / "calib.toml"), [c.name for c in cams], None, "camera")  # said once
        check_calibration_views(str(tmp_path / "other.toml"), [c.name for c in cams], None, "camera")
    said = [r.getMessage() for r in caplog.records if "not z up" in r.getMessage()]
    assert len(said) == (2 if warns else 0), said                   # once per file (label: plan + node)
    assert not warns or ("calib.toml" in said[0] and "other.toml" in said[1])
    assert all("--world camera0-level" in m for m in said)


@pytest.mark.parametrize("world,warns", [("camera0", True), ("camera0-level", False)])
def test_a_recorded_calibration_not_z_up_warns_too(tmp_path, caplog, world, warns):
    """calibration_from_recording (replay-session.toml; `streamer label` of an OAK recording) read
    the recorded calibration without looking at its world: a y-down rig went unsaid there."""
    cams, _, _ = scene(1)
    with RecordingWriter(tmp_path / "s.mcap") as w:
        w.attach("calibration.toml", dumps_calibration(cams, {"world": world}).encode(), "application/toml")
    node = Pose("pose", {"calibration_from_recording": "s.mcap"}, NodeContext.for_tests("pose", tmp_path))
    with caplog.at_level("WARNING"):
        node.open()
    said = [r.getMessage() for r in caplog.records if "not z up" in r.getMessage()]
    assert len(said) == warns and all("s.mcap" in m for m in said), said


def test_unknown_marker_id_is_counted_and_ignored(tmp_path):
    cams, X, rng = scene(2)
    ids = list(range(16))
    ids[3] = 33                                                                     # the head wears a stranger
    node = make_node(tmp_path, cams)
    out = run_inline(node, [("frames", frame_set(cams, X[k], k, rng, marker_ids=ids)) for k in range(2)])
    assert node.stats["unknown_marker"] >= 3 and len(out) == 2
    assert out[0][1].flags[3] != FLAG_TRIANGULATED


def test_custom_marker_ids_map_to_joints(tmp_path):
    cams, X, rng = scene(1)
    ids = [i + 20 for i in range(16)]
    node = make_node(tmp_path, cams, marker_ids=ids)
    out = run_inline(node, [("frames", frame_set(cams, X[0], 0, rng, marker_ids=ids))])
    assert node.stats["unknown_marker"] == 0 and (out[0][1].flags == FLAG_TRIANGULATED).mean() > 0.8


BAD_CALIBRATIONS = {
    "matrix": ("[[600.0, 0.0, 320.0], [0.0, 600.0, 240.0]]", "3×3"),
    "rotation": ("[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]", "not a rotation"),
}


@pytest.mark.parametrize("field", sorted(BAD_CALIBRATIONS))
def test_bad_calibration_fails_at_open(tmp_path, field):
    cams, _, _ = scene(1)
    text = dumps_calibration(cams)
    lines = text.splitlines()
    i = next(n for n, ln in enumerate(lines) if ln.startswith(f"{field} = "))
    lines[i] = f"{field} = {BAD_CALIBRATIONS[field][0]}"
    (tmp_path / "calib.toml").write_text("\n".join(lines))
    node = Pose("pose", {"calibration": "calib.toml"}, NodeContext.for_tests("pose", tmp_path))
    with pytest.raises(ConfigError, match=BAD_CALIBRATIONS[field][1]):
        node.open()


def test_param_errors(tmp_path):
    cams, _, _ = scene(1)
    with pytest.raises(ConfigError, match="unknown ik param"):
        make_node(tmp_path, cams, ik={"hinge_mx_deg": 150}).open()
    with pytest.raises(ConfigError, match="exactly one"):
        Pose("pose", {}, NodeContext.for_tests("pose", tmp_path)).open()
    with pytest.raises(ConfigError, match="16 joints"):
        make_node(tmp_path, cams, marker_ids=[1, 2, 3]).open()
    with pytest.raises(ConfigError, match="dictionary"):
        make_node(tmp_path, cams, dictionary="DICT_7X7_9").open()


def write_golden_recording(path: Path, n: int = N_GOLDEN) -> None:
    cams, X, rng = scene(n, seed=7)
    with RecordingWriter(path) as w:
        w.attach("calibration.toml", dumps_calibration(cams).encode(), "application/toml")
        for k in range(n):
            w.write("camera/frames", frame_set(cams, X[k], k, rng))


def test_calibration_from_recording_and_missing_attachment(tmp_path):
    write_golden_recording(tmp_path / "s.mcap", 1)
    node = Pose("pose", {"calibration_from_recording": "s.mcap"}, NodeContext.for_tests("pose", tmp_path))
    node.open()
    assert len(node.sizes) == 2
    with RecordingWriter(tmp_path / "bare.mcap") as w:
        w.write("camera/frames", read_all(tmp_path / "s.mcap")[0][0].record)
    with pytest.raises(ConfigError, match=r"no calibration\.toml"):
        Pose("pose", {"calibration_from_recording": "bare.mcap"}, NodeContext.for_tests("pose", tmp_path)).open()


PIPELINE = """
[pipeline]
name = "golden_pose"
[[nodes]]
id = "camera"                   # stands in for the recorded camera node
kind = "replayer"
params = { path = "in.mcap", topics = ["camera/frames"], speed = 0.5 }
[[nodes]]
id = "pose"
kind = "pose"
inputs = { frames = "camera/frames" }
params = { calibration_from_recording = "in.mcap", policy = "all" }   # every frame: the golden needs them all
[[nodes]]
id = "rec"
kind = "recorder"
params = { path = "out.mcap", topics = ["pose/joints"] }
"""


def _stack(records) -> dict[str, np.ndarray]:
    return {"frame_index": np.array([r.frame_index for r in records]),
            "joints": np.stack([r.joints for r in records]), "flags": np.stack([r.flags for r in records]),
            "valid": np.stack([r.valid for r in records])}


def _compare(got: dict[str, np.ndarray], ref) -> None:
    assert np.array_equal(got["frame_index"], ref["frame_index"])
    assert np.array_equal(got["flags"], ref["flags"]) and np.array_equal(got["valid"], ref["valid"])
    np.testing.assert_allclose(got["joints"], ref["joints"], atol=1e-5, equal_nan=True)


@pytest.fixture(scope="module")
def golden_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("golden")
    write_golden_recording(d / "in.mcap")
    return d


def test_golden_in_process(golden_dir):
    node = Pose("pose", {"calibration_from_recording": "in.mcap"}, NodeContext.for_tests("pose", golden_dir))
    got = _stack([r for _, r in run_inline(node, [("frames", m.record) for m in read_all(golden_dir / "in.mcap")[0]])])
    if os.environ.get("STREAMER_REGEN_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        np.savez_compressed(GOLDEN, **got)
    _compare(got, np.load(GOLDEN))


@pytest.mark.slow
def test_golden_over_processes(golden_dir, tmp_path):
    """camera (replayer of the recording) → pose → recorder as three OS processes over ZeroMQ.

    pose reads the frames losslessly (``policy = "all"``): on the default ``latest`` edge a
    loaded machine may drop a frame, and pose's state (bone lengths, predictions) then makes
    every later frame differ from the golden file (a fresh-clone CI run failed so)."""
    (tmp_path / "in.mcap").symlink_to(golden_dir / "in.mcap")
    (tmp_path / "pipe.toml").write_text(PIPELINE)
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "run", "pipe.toml", "--run-dir",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=90, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    msgs = [m.record for m in read_all(tmp_path / "out.mcap")[0] if m.topic == "pose/joints"]
    _compare(_stack(msgs), np.load(GOLDEN))


def _kernel_signatures() -> dict[str, list]:
    import numba
    return {f"{name}.{k}": list(v.signatures) for name, mod in list(sys.modules.items())
            if name.startswith("streamer.") for k, v in vars(mod).items()
            if isinstance(v, numba.core.registry.CPUDispatcher)}


def test_warm_up_compiles_every_kernel_signature_the_frames_use(golden_dir):
    """After open() (warm-up), the first frames compile nothing more: a kernel specialised on the
    first real frame costs ~0.1–0.2 s, and a live pose node drops the frames that arrive meanwhile."""
    node = Pose("pose", {"calibration_from_recording": "in.mcap"}, NodeContext.for_tests("pose", golden_dir))
    node.open()
    before = _kernel_signatures()
    for m in read_all(golden_dir / "in.mcap")[0]:
        node.on_input("frames", m.record)
    new = {k: [s for s in v if s not in before.get(k, [])] for k, v in _kernel_signatures().items()}
    assert not {k: v for k, v in new.items() if v}

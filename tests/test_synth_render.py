"""Synthetic camera sessions: rendered markers are detectable where the truth says, occlusion,
determinism, the MCAP layout (topics, counts, attachments, clocks) and the CLI."""
from __future__ import annotations

import json
import re
from collections import Counter

import cv2
import numpy as np
import pytest

from streamer.cli import main
from streamer.io.recording import read_all
from streamer.io.replay import recording_calibration
from streamer.skeleton import JOINT_INDEX, N_JOINTS
from streamer.synth.motion import generate_action, random_performer
from streamer.synth.render import DEFAULT_MARKER_M, CameraRenderer
from streamer.synth.rig import CameraClock, make_clocks, make_rig
from streamer.synth.session import interpolate, smooth_orientations, write_session
from streamer.synth.visibility import (
    BEHIND_MARKER,
    BEHIND_TORSO,
    FACING_AWAY,
    NO_MARKER,
    VISIBLE,
    inside_convex,
    quads_overlap,
)

_PARAMS = cv2.aruco.DetectorParameters()
_PARAMS.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_CONTOUR  # as streamer.pose.markers does
DETECTOR = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), _PARAMS)


def _centre(c: np.ndarray) -> np.ndarray:
    """Marker centre = intersection of the corner diagonals (exact under perspective)."""
    p0, p1, p2, p3 = c.reshape(4, 2).astype(float)
    d1, d2 = p2 - p0, p3 - p1
    s = np.linalg.solve(np.column_stack([d1, -d2]), p1 - p0)[0]
    return p0 + s * d1


def _detect(img: np.ndarray) -> dict[int, np.ndarray]:
    corners, ids, _ = DETECTOR.detectMarkers(img)
    return {} if ids is None else {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}


@pytest.fixture(scope="module")
def motion():
    rng = np.random.default_rng(11)
    return generate_action("punch", random_performer(rng, height=1.75), rng)


@pytest.fixture(scope="module")
def rig():
    return make_rig(np.random.default_rng(5), 2, distance_m=3.0, separation_deg=60, resolution=(640, 480))


def test_rig_looks_at_performer(rig):
    for c in rig:
        f_lo, f_hi = 320 / np.tan(np.radians(30)), 320 / np.tan(np.radians(26))  # default hfov 52–60°
        assert c.size == (640, 480) and 0.99 * f_lo < c.K[0, 0] < 1.01 * f_hi
        uv = c.project(np.array([[0.0, 0.0, 1.0]]))[0]
        assert np.all(np.abs(uv - np.array(c.size) / 2) < 60)  # target near the image centre
        assert abs(np.linalg.norm(c.center[:2]) - 3.0) < 1e-9
    a, b = (c.center[:2] / np.linalg.norm(c.center[:2]) for c in rig)
    assert np.degrees(np.arccos(a @ b)) == pytest.approx(60.0)


def test_markers_detected_at_true_projections(motion, rig):
    """At 640×480 and 3 m, unobstructed markers are found with their ids, centred within 1 px."""
    rng = np.random.default_rng(0)
    T = motion.n_frames
    n_vis = n_found = 0
    errs = []
    for cam in rig:
        r = CameraRenderer(cam, rng, noise=4.0)
        tilt, roll = smooth_orientations(rng, T, motion.fps, 30.0)
        for k in range(0, T, 6):
            res = r.render(motion.joints[k], rng, tilt=tilt[k], roll=roll[k], blur=0.8)
            found = _detect(res.image)
            assert set(found) <= set(range(N_JOINTS)), "no foreign ids"
            drawn = set(np.flatnonzero(np.isin(res.state, (0, 1, 2))))
            assert set(found) <= drawn, "only drawn markers are detected"
            vis = np.flatnonzero(res.visible)
            n_vis += len(vis)
            for j in vis:
                if j in found:
                    n_found += 1
                    errs.append(np.linalg.norm(_centre(found[j]) - res.uv[j]))
                    assert np.abs(found[j] - res.corners[j]).max() < 2.5
    assert n_vis > 100
    assert n_found / n_vis > 0.95
    errs = np.array(errs)
    assert np.median(errs) < 0.5 and errs.max() < 1.0


def _standing(motion):
    return motion.joints[0].copy()


def test_occluded_and_averted_markers_not_drawn(motion, rig):
    cam = rig[0]
    rng = np.random.default_rng(1)
    r = CameraRenderer(cam, rng, noise=0.0)
    J = _standing(motion)
    lh, rh, chest = JOINT_INDEX["l_hand"], JOINT_INDEX["r_hand"], JOINT_INDEX["chest"]
    c = cam.center
    # left hand 0.4 m straight behind the right hand along the camera ray
    ray = J[rh] - c
    J[lh] = J[rh] + 0.4 * ray / np.linalg.norm(ray)
    # right elbow 0.35 m behind the torso centre
    mid = J[[JOINT_INDEX[n] for n in ("l_shoulder", "r_shoulder", "l_hip", "r_hip")]].mean(0)
    ray = mid - c
    re = JOINT_INDEX["r_elbow"]
    J[re] = mid + 0.35 * ray / np.linalg.norm(ray)
    tilt = np.zeros((N_JOINTS, 2))
    lk = JOINT_INDEX["l_knee"]
    tilt[lk] = np.radians([85.0, 0.0])  # turned away beyond max_view_deg = 80
    res = r.render(J, rng, tilt=tilt, blur=0.0)
    assert res.state[lh] == BEHIND_MARKER and res.state[rh] == VISIBLE
    assert res.state[re] == BEHIND_TORSO
    assert res.state[lk] == FACING_AWAY
    assert res.state[chest] != BEHIND_TORSO
    found = _detect(res.image)
    assert lh not in found and re not in found and lk not in found and rh in found
    # without the occluding marker the left hand is drawn and found
    J2 = J.copy()
    J2[rh] = np.nan
    res2 = r.render(J2, rng, tilt=tilt, blur=0.0)
    assert res2.state[lh] == VISIBLE and lh in _detect(res2.image)


def test_dropout_and_occluders():
    rng = np.random.default_rng(2)
    cam = make_rig(rng, 1, distance_m=3.0)[0]
    J = generate_action("kick", random_performer(rng), rng).joints[0]
    r = CameraRenderer(cam, rng)
    assert (r.render(J, rng, dropout=1.0).state == 3).all()
    box = np.array([[0, 0], [640, 0], [640, 480], [0, 480]], float)
    res = r.render(J, rng, occluders=[(box, 90)])
    assert not res.visible.any() and _detect(res.image) == {}


def test_polygon_kernels_against_opencv():
    rng = np.random.default_rng(3)
    for _ in range(200):
        A = (rng.uniform(0, 50, 2) + cv2.boxPoints(((0, 0), tuple(rng.uniform(5, 30, 2)), rng.uniform(0, 90))))
        B = (rng.uniform(0, 50, 2) + cv2.boxPoints(((0, 0), tuple(rng.uniform(5, 30, 2)), rng.uniform(0, 90))))
        area, _ = cv2.intersectConvexConvex(A.astype(np.float32), B.astype(np.float32))
        if area > 1e-3 or area == 0:
            assert quads_overlap(A[None], B[None])[0, 0] == (area > 0)
        p = rng.uniform(0, 80, (1, 2))
        expect = cv2.pointPolygonTest(A.astype(np.float32), tuple(map(float, p[0])), False) >= 0
        assert inside_convex(p, A[None])[0, 0] == expect


def _session(tmp_path, name, motion, seed=4, **kw):
    rng = np.random.default_rng(seed)
    cams = make_rig(rng, 2, distance_m=3.0, separation_deg=60)
    J = motion.joints[:24]
    units = [(2, 12, "punch"), (12, 24, "kick")]
    s = write_session(tmp_path / name, J, 30.0, cams, rng, units=units, seed=seed, **kw)
    return s, cams, J, units


def test_session_round_trip(tmp_path, motion):
    s, cams, J, units = _session(tmp_path, "a.mcap", motion, clock_offset_ms=9.0, clock_jitter_ms=0.0,
                                 frame_drop=0.1)
    msgs, rd = read_all(s.path)
    assert not rd.truncated and rd.errors == 0
    by = Counter(m.topic for m in msgs)
    T = len(J)
    assert by["cam_0/frames"] == T - s.frames_dropped[0] and by["cam_1/frames"] == T - s.frames_dropped[1]
    assert sum(s.frames_dropped) > 0
    assert by["camera/frames"] == by["cam_0/frames"] == s.sets_written
    assert by["truth/joints"] == T and by["truth/units"] == 2
    # attachments: the true rig and every generation parameter
    cal = recording_calibration(s.path)
    for a, b in zip(cal, cams):
        assert a.name == b.name and np.allclose(a.K, b.K) and np.allclose(a.R, b.R) and np.allclose(a.t, b.t)
    info = json.loads(rd.attachments["synth.json"])
    assert info["seed"] == 4 and info["marker_m"] == pytest.approx(DEFAULT_MARKER_M)
    assert info["marker_ids"]["l_hand"] == JOINT_INDEX["l_hand"] and info["units"][1] == [12, 24, "kick"]
    assert rd.meta["streamer"]["fps"] == "30.0" and rd.meta["streamer"]["resolution"] == "640x480"
    # clocks: camera 1 captures 9 ms after camera 0, no jitter → exact
    st = {t: {m.record.frame_index: m.record.stamp_ns for m in msgs if m.topic == t}
          for t in ("cam_0/frames", "cam_1/frames")}
    for k, t1 in st["cam_1/frames"].items():
        assert t1 == info["start_ns"] + k * round(1e9 / 30) + 9_000_000
    # the synchronised stream carries the per-camera images and stamps; truth matches the set
    single = {(m.topic.split("/")[0], m.record.frame_index): m.record for m in msgs if m.topic.startswith("cam_")}
    truth = {m.record.frame_index: m.record for m in msgs if m.topic == "truth/joints"}
    for m in (m for m in msgs if m.topic == "camera/frames"):
        fs = m.record
        assert fs.cameras == ("cam_0", "cam_1") and fs.stamp_ns == fs.stamps_ns[0] == truth[fs.frame_index].stamp_ns
        for i, cam in enumerate(fs.cameras):
            if fs.images[i]:
                k = int(round((fs.stamps_ns[i] - info["start_ns"] - (9_000_000 if i else 0)) * 30 / 1e9))
                src = single[(cam, k)]
                assert src.images[0] == fs.images[i] and src.stamp_ns == fs.stamps_ns[i]
                img = cv2.imdecode(np.frombuffer(fs.images[i], np.uint8), cv2.IMREAD_GRAYSCALE)
                assert img.shape == (480, 640)
            else:
                assert fs.stamps_ns[i] == 0
    for k, tj in truth.items():
        np.testing.assert_allclose(tj.joints, J[k], atol=1e-6)
    us = [m.record for m in msgs if m.topic == "truth/units"]
    assert [(u.start_frame, u.end_frame, u.label) for u in us] == units
    assert us[0].stamp_ns == truth[11].stamp_ns and us[0].start_ns == truth[2].stamp_ns


def test_session_detection_after_jpeg(tmp_path, motion):
    s, cams, J, _ = _session(tmp_path, "d.mcap", motion)
    msgs, _ = read_all(s.path)
    seen = tot = 0
    for m in msgs:
        if m.topic != "camera/frames":
            continue
        for cam, b in zip(cams, m.record.images):
            img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE)
            uv = cam.project(J[m.record.frame_index])
            for j, c in _detect(img).items():
                seen += 1
                tot += np.linalg.norm(_centre(c) - uv[j]) < 1.5
    assert seen >= 0.5 * len(J) * 2 * N_JOINTS * min(s.visible_rate)
    assert tot / seen > 0.9


def test_clock_jitter_and_offsets():
    rng = np.random.default_rng(6)
    c0, c1 = make_clocks(2, 30.0, offset_ms=12.0, jitter_ms=2.0)
    a, b = c0.capture_times(3000, rng, 0), c1.capture_times(3000, rng, 0)
    d = b - a
    assert np.mean(d) == pytest.approx(12e6, abs=2e5)
    assert np.std(d) == pytest.approx(np.sqrt(2) * 2e6, rel=0.1)
    assert (np.diff(a) > 0).all()
    assert (CameraClock(33_333_333).capture_times(5, rng) == np.arange(5) * 33_333_333).all()


def test_jittered_session_truth_is_interpolated(tmp_path, motion):
    s, _cams, J, _ = _session(tmp_path, "j.mcap", motion, clock_jitter_ms=3.0)
    msgs, rd = read_all(s.path)
    start = json.loads(rd.attachments["synth.json"])["start_ns"]
    stamps = np.array([m.record.stamp_ns for m in msgs if m.topic == "cam_1/frames"])
    resid = (stamps - start) - np.arange(len(stamps)) * round(1e9 / 30)
    assert 1.5e6 < np.std(resid) < 4.5e6
    for m in (m for m in msgs if m.topic == "truth/joints"):
        f = (m.record.stamp_ns - start) * 30 / 1e9
        np.testing.assert_allclose(m.record.joints, interpolate(J, f), atol=1e-5)


def test_determinism(tmp_path, motion):
    a = read_all(_session(tmp_path, "x.mcap", motion, seed=8, clock_jitter_ms=1.0, dropout=0.1, occluders=1.0)[0].path)
    b = read_all(_session(tmp_path, "y.mcap", motion, seed=8, clock_jitter_ms=1.0, dropout=0.1, occluders=1.0)[0].path)
    c = read_all(_session(tmp_path, "z.mcap", motion, seed=9)[0].path)
    assert len(a[0]) == len(b[0])
    assert all(x.topic == y.topic and x.record.equals(y.record) for x, y in zip(a[0], b[0]))
    assert a[1].attachments == b[1].attachments
    assert not all(x.record.equals(y.record) for x, y in zip(a[0], c[0]) if x.topic == y.topic)


def test_cli(tmp_path, capsys):
    out = tmp_path / "cli.mcap"
    rc = main(["synth", str(out), "--seed", "3", "--script", "kick,punch", "--seconds", "1.5", "--speed", "1.5",
               "--clock-offset-ms", "5", "--calibration-sequence", "2"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "cam_1" in text and "1 units: kick" in text
    msgs, rd = read_all(out)
    by = Counter(m.topic for m in msgs)
    assert by["camera/frames"] == by["truth/joints"] == 45 and by["truth/units"] == 1
    assert {"calibration.toml", "synth.json"} <= set(rd.attachments)
    cal, crd = read_all(tmp_path / "cli_calib.mcap")
    assert Counter(m.topic for m in cal) == {"cam_0/frames": 2, "cam_1/frames": 2, "camera/frames": 2}
    assert "calibration.toml" in crd.attachments
    # same seed → same content
    out2 = tmp_path / "cli2.mcap"
    assert main(["synth", str(out2), "--seed", "3", "--script", "kick,punch", "--seconds", "1.5", "--speed", "1.5",
                 "--clock-offset-ms", "5"]) == 0
    m2, _ = read_all(out2)
    assert all(x.record.equals(y.record) for x, y in zip(msgs, m2))
    assert main(["synth", str(tmp_path / "bad.mcap"), "--script", "bend_up"]) == 2


def test_stream_selection(tmp_path, motion):
    s, *_ = _session(tmp_path, "p.mcap", motion, synced=False, frame_drop=0.2)
    by = Counter(m.topic for m in read_all(s.path)[0])
    assert "camera/frames" not in by and by["cam_1/frames"] == s.frames_written[1] == 24 - s.frames_dropped[1]
    s, *_ = _session(tmp_path, "q.mcap", motion, per_camera=False)
    by = Counter(m.topic for m in read_all(s.path)[0])
    assert set(by) == {"camera/frames", "truth/joints", "truth/units"} and by["camera/frames"] == 24


def test_truth_markers_attachment(tmp_path, motion):
    import io
    s, cams, J, _ = _session(tmp_path, "t.mcap", motion, frame_drop=0.1)
    _, rd = read_all(s.path)
    z = np.load(io.BytesIO(rd.attachments["truth_markers.npz"]))
    assert z["state"].shape == (2, 24, N_JOINTS) and list(z["cameras"]) == ["cam_0", "cam_1"]
    assert ((z["state"][:, :, 0] < 0).sum(1) == s.frames_dropped).all()
    k = int(np.flatnonzero(z["state"][1, :, 0] >= 0)[3])
    start = json.loads(rd.attachments["synth.json"])["start_ns"]
    f = (z["stamps_ns"][1, k] - start) * 30 / 1e9
    np.testing.assert_allclose(z["uv"][1, k], cams[1].project(interpolate(J, f)), atol=1e-3)
    assert z["state_names"][0] == "visible" and 0 < s.joint_visible_rate().mean() < 1


def test_marker_size_in_pixels_and_layouts(motion, rig):
    from streamer.synth.render import marker_sizes
    cam = rig[0]
    sizes = marker_sizes(0.14, "compact")
    assert sizes[JOINT_INDEX["l_hand"]] == 0.14 and sizes[JOINT_INDEX["l_hip"]] == pytest.approx(0.0896)
    rng = np.random.default_rng(7)
    J = _standing(motion)
    res = CameraRenderer(cam, rng, marker_m=sizes).render(J, rng, blur=0.0)
    side = np.linalg.norm(np.diff(res.corners, axis=1, append=res.corners[:, :1]), axis=2).mean(1)
    expect = cam.K[0, 0] * sizes / np.linalg.norm(J - cam.center, axis=1)  # face-on: f · size / distance
    np.testing.assert_allclose(side, expect, rtol=0.06)
    assert sizes[JOINT_INDEX["pelvis"]] == 0 and res.state[JOINT_INDEX["pelvis"]] == NO_MARKER
    # compact torso markers overlap less: more of them are unobstructed over a motion
    vis = {}
    for layout in ("uniform", "compact"):
        r = CameraRenderer(cam, np.random.default_rng(1), marker_m=marker_sizes(0.14, layout))
        vis[layout] = sum(int(r.render(motion.joints[k], rng).visible.sum()) for k in range(0, motion.n_frames, 5))
    assert vis["compact"] > vis["uniform"]


def test_nearest_frame_matching_against_brute_force():
    from streamer.synth.session import _match
    rng = np.random.default_rng(12)
    for _ in range(20):
        ref = np.sort(rng.integers(0, 10**6, 30))
        other = np.sort(rng.integers(0, 10**6, 25))
        ok = rng.random(25) < 0.8
        got = _match(ref, other, ok, 20_000)
        for r, g in zip(ref, got):
            d = np.where(ok, np.abs(other - r), np.iinfo(np.int64).max)
            best = int(np.argmin(d))
            assert g == (best if d[best] <= 20_000 else -1) or (g >= 0 and d[g] == d[best])


@pytest.mark.parametrize("argv, msg", [
    (["--cameras", "0"], r"--cameras 0 is out of range — give a value in \[1, 64\]"),
    (["--noise", "-1"], r"--noise -1 is out of range — give a value in \[0, 255\]"),
    (["--dropout", "1.5"], r"--dropout 1.5 is out of range — give a value in \[0, 1\)"),
    (["--distance", "0:3"], r"--distance 0 is out of range — give a value > 0"),
    (["--frame-drop", "1"], r"--frame-drop 1 is out of range"),
    (["--jpeg-quality", "0"], r"--jpeg-quality 0 is out of range"),
    (["--units", "0"], r"--units must be ≥ 1"),
    (["--script", "kick,jump"], r"unknown action 'jump' — use one of"),
    (["--joint-marker-m", "knee=0.1"], r"--joint-marker-m 'knee=0.1': expected JOINT=METRES")])
def test_cli_bad_options_name_the_option_and_write_nothing(tmp_path, capsys, argv, msg):
    out = tmp_path / "o.mcap"
    assert main(["synth", str(out), "--seconds", "0.2", *argv]) == 2
    err = capsys.readouterr().err
    assert re.search(msg, err), err
    assert not out.exists()


def test_cli_refuses_an_existing_out_unless_overwrite(tmp_path, capsys):
    """``cp example.mcap real.mcap; streamer synth real.mcap`` rendered over the real recording."""
    real = tmp_path / "real.mcap"
    real.write_bytes(b"a real recording")
    assert main(["synth", str(real), "--seconds", "0.2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "already exists" in err and "--overwrite" in err, err
    assert real.read_bytes() == b"a real recording"
    # the calibration recording too, before anything is rendered
    new, calib = tmp_path / "new.mcap", tmp_path / "new_calib.mcap"
    calib.write_bytes(b"a real calibration take")
    assert main(["synth", str(new), "--seconds", "0.2", "--calibration-sequence", "1"]) == 2
    assert "--calibration-out" in capsys.readouterr().err and not new.exists()
    assert calib.read_bytes() == b"a real calibration take"
    assert main(["synth", str(real), "--seconds", "0.2", "--overwrite"]) == 0
    assert Counter(m.topic for m in read_all(real)[0])["camera/frames"] == 6

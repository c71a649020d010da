"""Calibration: board specs, corner detection on rendered boards (oracle: the true projection),
rig calibration against the virtual rig's truth, world frame, errors, CLI; real data sets
(caliscope ChArUco, XIMEA chessboard) against their reference solutions when present."""
from __future__ import annotations

import csv
import re
import tomllib

import _kit as kit
import cv2
import numpy as np
import pytest

from streamer.calib import BoardDetector, BoardSpec, CalibrationError, Intrinsics, board_from_dict, calibrate_rig
from streamer.calib.bundle import distort_project, rodrigues_batch
from streamer.capture import VideoSource, source_images
from streamer.cli import main
from streamer.errors import ConfigError
from streamer.geometry.camera import Camera, load_calibration
from streamer.synth.charuco import DEFAULT_BOARD, camera_board_poses, random_board_poses, render_charuco_views


def look_at(name: str, centre, target):
    """A camera of the rig: 600 px focal, fy 0.2 % longer, principal point off centre, distorted."""
    return kit.look_at(name, centre, target, dist=(-0.12, 0.05, 0.001, -0.0005, 0.0), pp_offset=(3, -2), aspect=1.002)


def rig() -> list[Camera]:
    """Two 640×480 cameras 3 m apart converging at 60° on a point 3 m away, 1.5 m high."""
    tgt = [0, 0, 1.0]
    return [look_at("a", [-1.5, -2.6, 1.5], tgt), look_at("b", [1.5, -2.6, 1.5], tgt)]


def relative(ca: Camera, cb: Camera) -> tuple[np.ndarray, np.ndarray]:
    R = cb.R @ ca.R.T
    return R, cb.t - R @ ca.t


def angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(R)[0])))


@pytest.fixture(scope="module")
def session():
    cams = rig()
    rng = np.random.default_rng(7)
    poses = random_board_poses(cams, 16, rng) + camera_board_poses(cams[0], 8, rng) + camera_board_poses(cams[1], 8, rng)
    views = render_charuco_views(cams, DEFAULT_BOARD, poses, rng)
    det = BoardDetector(DEFAULT_BOARD)
    dets = [[det.detect(v[c]) for v in views] for c in range(2)]
    return cams, poses, views, dets


# ---- board specs -----------------------------------------------------------------------
def test_board_from_caliscope_keys():
    b = board_from_dict({"columns": 4, "rows": 5, "dictionary": "DICT_4X4_1000", "aruco_scale": 0.75,
                         "square_size_override_cm": 5.4, "inverted": True, "legacy_pattern": False})
    assert b.square_m == pytest.approx(0.054) and b.marker_m == pytest.approx(0.0405) and b.inverted
    assert b.n_corners == 12 and b.corners_m().shape == (12, 3)


@pytest.mark.parametrize("raw", [{"columns": 4, "rows": 5, "square_m": 0.05, "marker_m": 0.06},
                                 {"columns": 4, "rows": 5, "square_m": 0.05, "dictionary": "DICT_NOPE"},
                                 {"columns": 1, "rows": 5, "square_m": 0.05},
                                 {"columns": 4, "rows": 5}])
def test_bad_board_is_config_error(raw):
    with pytest.raises(ConfigError):
        board_from_dict(raw)


# ---- kernels against OpenCV -------------------------------------------------------------
def test_vectorised_projection_matches_opencv():
    rng = np.random.default_rng(0)
    X = rng.uniform([-1, -1, 2], [1, 1, 4], size=(50, 3))
    K = np.array([[600.0, 0, 320], [0, 602, 240], [0, 0, 1]])
    for dist in (np.array([-0.2, 0.05, 0.001, -0.002, 0.01]), np.array([0.1, -0.2, 0.001, 0.002, 0.05, 0.02, -0.01, 0.03])):
        ref = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, dist)[0].reshape(-1, 2)
        np.testing.assert_allclose(distort_project(X, K, dist), ref, atol=1e-9)
    r = rng.normal(size=(5, 3))
    for rv, Rm in zip(r, rodrigues_batch(r)):
        np.testing.assert_allclose(Rm, cv2.Rodrigues(rv)[0], atol=1e-12)


# ---- rendering + detection --------------------------------------------------------------
def test_rendered_corners_match_true_projection(session):
    cams, poses, _, dets = session
    errs = []
    for c, cam in enumerate(cams):
        for (R, t), d in zip(poses, dets[c]):
            if len(d):
                errs.append(cam.project(DEFAULT_BOARD.corners_m()[d.ids] @ R.T + t) - d.uv)
    e = np.vstack(errs)
    assert len(e) > 500
    assert np.sqrt(np.mean(np.sum(e ** 2, axis=1))) < 0.3
    assert np.abs(e.mean(axis=0)).max() < 0.03          # no systematic offset (pixel-centre convention)


def test_mirrored_and_inverted_boards_are_found(session):
    cams, poses, views, dets = session
    k = next(i for i in range(16) if len(dets[0][i]) == DEFAULT_BOARD.n_corners)
    img = views[k][0]
    w = img.shape[1]
    m = BoardDetector(DEFAULT_BOARD).detect(np.ascontiguousarray(img[:, ::-1]))
    assert m.mirrored and len(m) == len(dets[0][k])
    # the flipped image's own coordinates: x_flipped = w − 1 − x_original
    np.testing.assert_allclose(m.uv[:, 0], w - 1 - dets[0][k].uv[:, 0], atol=0.05)
    np.testing.assert_allclose(m.uv[:, 1], dets[0][k].uv[:, 1], atol=0.05)
    assert len(BoardDetector(DEFAULT_BOARD, try_mirror=False).detect(np.ascontiguousarray(img[:, ::-1]))) == 0
    inv = BoardSpec(**{**DEFAULT_BOARD.to_toml_dict(), "inverted": True})
    iv = render_charuco_views(cams[:1], inv, [poses[k]], np.random.default_rng(1))[0][0]
    assert np.mean(iv[dets[0][k].uv[:, 1].astype(int), dets[0][k].uv[:, 0].astype(int)]) > 0  # rendered
    assert len(BoardDetector(inv).detect(iv)) == len(dets[0][k])
    assert len(BoardDetector(DEFAULT_BOARD, try_mirror=False).detect(iv)) == 0


def test_chessboard_render_and_detect():
    cams = rig()
    spec = BoardSpec(kind="chessboard", columns=6, rows=8, square_m=0.12)
    rng = np.random.default_rng(3)
    poses = camera_board_poses(cams[0], 3, rng, spec=spec)
    views = render_charuco_views(cams[:1], spec, poses, rng)
    det = BoardDetector(spec)
    for (R, t), v in zip(poses, views):
        d = det.detect(v[0])
        assert len(d) == 48
        truth = cams[0].project(spec.corners_m() @ R.T + t)
        err = np.linalg.norm(truth - d.uv, axis=1)
        err_rev = np.linalg.norm(truth[::-1] - d.uv, axis=1)   # 180°-symmetric order is allowed
        assert min(np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(err_rev ** 2))) < 0.3


# ---- calibration ------------------------------------------------------------------------
def test_rig_calibration_recovers_truth(session):
    cams, _, _, dets = session
    res = calibrate_rig(dets, DEFAULT_BOARD, [c.size for c in cams], ["a", "b"], model="k2", refine="extrinsics")
    for est, true in zip(res.cameras, cams):
        assert est.rms_px < 0.3
        np.testing.assert_allclose(np.diag(est.K)[:2], np.diag(true.K)[:2], rtol=0.01)
        np.testing.assert_allclose(est.K[:2, 2], true.K[:2, 2], atol=6)
    R0, T0 = relative(*cams)
    R1, T1 = relative(*res.cameras)
    assert angle_deg(R1 @ R0.T) < 0.2
    # 32 views at 0.1 px corner noise leave ≈ 0.3 % focal uncertainty, hence the tolerance
    assert np.linalg.norm(T1 - T0) < 0.02 * np.linalg.norm(T0)
    np.testing.assert_allclose(res.cameras[0].R, np.eye(3), atol=1e-12)   # world = camera 0
    # a final bundle adjustment of intrinsics too uses the stereo constraints: better focal
    full = calibrate_rig(dets, DEFAULT_BOARD, [c.size for c in cams], ["a", "b"], model="k2")   # refine="all"
    R2, T2 = relative(*full.cameras)
    assert all(c.rms_px < 0.3 for c in full.cameras) and angle_deg(R2 @ R0.T) < 0.3
    assert np.linalg.norm(T2 - T0) < 0.005 * np.linalg.norm(T0)
    for est, true in zip(full.cameras, cams):
        np.testing.assert_allclose(np.diag(est.K)[:2], np.diag(true.K)[:2], rtol=0.003)


def test_joint_refinement_drops_a_contradicting_view_and_reports_sigma(session):
    cams, _, _, dets = session
    f = next(i for i in range(16) if len(dets[1][i]) >= 12 and len(dets[0][i]) >= 12)
    bad = [list(dc) for dc in dets]
    d = bad[1][f]
    bad[1][f] = d.__class__(d.ids, d.uv[::-1].copy())          # corner order reversed: a gross error
    res = calibrate_rig(bad, DEFAULT_BOARD, [c.size for c in cams], ["a", "b"], model="k2")
    assert (1, f) in res.info["bundle_dropped_views"] and len(res.info["bundle_dropped_views"]) <= 2
    for est, true in zip(res.cameras, cams):
        assert est.rms_px < 0.3
        np.testing.assert_allclose(np.diag(est.K)[:2], np.diag(true.K)[:2], rtol=0.003)
    # formal σ of the joint solve: positive, and the actual focal errors are within 4σ
    for est, true, sd in zip(res.cameras, cams, res.info["intrinsic_std"]):
        sd = np.asarray(sd)
        assert np.all(sd > 0) and np.all(np.abs(np.diag(est.K)[:2] - np.diag(true.K)[:2]) < 4 * sd[:2] + 0.05)


def test_square_pixels_and_fixed_principal_point(session):
    cams, _, _, dets = session
    res = calibrate_rig(dets, DEFAULT_BOARD, [c.size for c in cams], model="k2", aspect="square",
                        fix_principal_point=True)
    for est, true in zip(res.cameras, cams):
        assert est.K[0, 0] == pytest.approx(est.K[1, 1], rel=1e-12)
        np.testing.assert_allclose(est.K[:2, 2], [(true.size[0] - 1) / 2, (true.size[1] - 1) / 2], atol=0.51)
        # truth: fy = 1.002 fx and the centre 3.6 px off — a worse but still close fit
        np.testing.assert_allclose(est.K[0, 0], true.K[0, 0], rtol=0.01)
        assert est.rms_px < 0.5


def test_world_frame_from_floor_board(session):
    cams, poses, _, dets = session
    f = next(i for i in range(16) if len(dets[0][i]) >= 12)
    res = calibrate_rig(dets, DEFAULT_BOARD, [c.size for c in cams], world=f"board:{f}", model="k2")
    R, t = poses[f]
    # the board of frame f, expressed in the calibrated world frame: z ≈ 0, cameras above it
    X_cam = DEFAULT_BOARD.corners_m() @ R.T + t
    X_cam0 = X_cam @ cams[0].R.T + cams[0].t
    X_world = (X_cam0 - res.cameras[0].t) @ res.cameras[0].R
    assert np.abs(X_world[:, 2]).max() < 0.01
    np.testing.assert_allclose(X_world[0, :2], [DEFAULT_BOARD.square_m, -DEFAULT_BOARD.square_m], atol=0.01)
    assert all(c.center[2] > 0.5 for c in res.cameras)
    lvl = calibrate_rig(dets, DEFAULT_BOARD, [c.size for c in cams], world="camera0-level", model="k2")
    np.testing.assert_allclose(lvl.cameras[0].center, 0, atol=1e-12)
    np.testing.assert_allclose(lvl.cameras[0].R @ [0, 0, 1.0], [0, -1.0, 0], atol=1e-12)   # world up = camera −y


def test_too_few_views_says_how_many(session):
    cams, _, _, dets = session
    few = [dc[:3] for dc in dets]
    with pytest.raises(CalibrationError, match=r"only 3 of 3 views .* 4 are needed"):
        calibrate_rig(few, DEFAULT_BOARD, [c.size for c in cams])
    blank = [[d.__class__(d.ids[:0], d.uv[:0]) for d in dc] for dc in dets]
    with pytest.raises(CalibrationError, match="only 0 of"):
        calibrate_rig(blank, DEFAULT_BOARD, [c.size for c in cams])


def test_cli_calibrate_images(session, tmp_path, capsys):
    cams, _, views, _ = session
    for k, v in enumerate(views):
        for c in range(2):
            cv2.imwrite(str(tmp_path / f"c{c}_{k:03d}.png"), v[c])
    out = tmp_path / "cal.toml"
    b = DEFAULT_BOARD
    rc = main(["calibrate", "--images", str(tmp_path / "c0_*.png"), str(tmp_path / "c1_*.png"), "--board", "charuco",
               "--columns", str(b.columns), "--rows", str(b.rows), "--square-m", str(b.square_m),
               "--marker-m", str(b.marker_m), "--dictionary", b.dictionary, "--model", "k2", "--out", str(out)])
    assert rc == 0
    got = load_calibration(out)
    assert len(got) == 2 and all(c.rms_px < 0.3 for c in got)
    meta = tomllib.loads(out.read_text())["metadata"]
    assert meta["board"] == "charuco" and meta["frames"] == len(views)
    assert meta["refine"] == "all" and len(meta["intrinsic_std_px"]) == 2
    assert meta["world"] == "camera0" and "note: world = camera 0's optical frame" in capsys.readouterr().out
    assert all(0 < sd[0] < 0.01 * c.K[0, 0] for sd, c in zip(meta["intrinsic_std_px"], got))   # focal σ < 1 %
    vids = []
    for c in range(2):
        vids.append(str(tmp_path / f"v{c}.avi"))
        w = cv2.VideoWriter(vids[-1], cv2.VideoWriter_fourcc(*"FFV1"), 10, cams[c].size, False)
        for v in views:
            w.write(v[c])
        w.release()
    out2 = tmp_path / "cal_v.toml"
    assert main(["calibrate", "--videos", *vids, "--columns", str(b.columns), "--rows", str(b.rows), "--every", "2",
                 "--square-m", str(b.square_m), "--marker-m", str(b.marker_m), "--dictionary", b.dictionary,
                 "--model", "k2", "--world", "camera0-level", "--out", str(out2)]) == 0
    assert "note: world" not in capsys.readouterr().out
    assert tomllib.loads(out2.read_text())["metadata"]["frames"] == (len(views) + 1) // 2
    assert main(["calibrate", "--images", str(tmp_path / "c0_00[0-2].png"), str(tmp_path / "c1_00[0-2].png"),
                 "--columns", "5", "--rows", "7", "--square-m", "0.16", "--marker-m", "0.12", "--out", str(out)]) == 2


def test_cli_calibrate_recording_per_camera_streams(session, tmp_path):
    from streamer.capture import make_frameset
    from streamer.capture.base import Frame
    from streamer.io.recording import RecordingWriter
    cams, _, views, _ = session
    rec = tmp_path / "cal.mcap"
    rng = np.random.default_rng(0)
    with RecordingWriter(rec) as w:
        for k, v in enumerate(views):
            t = 10**9 + k * 100_000_000
            for c, cam in enumerate(cams):     # unsynchronised stamps, within the 5 ms default slop
                st = t + int(rng.integers(0, 3_000_000)) * c
                w.write(f"{cam.name}/frames", make_frameset([Frame(cam.name, st, v[c])], (cam.name,), k, "png"))
    out = tmp_path / "cal.toml"
    b = DEFAULT_BOARD
    assert main(["calibrate", "--recording", str(rec), "--columns", str(b.columns), "--rows", str(b.rows),
                 "--square-m", str(b.square_m), "--marker-m", str(b.marker_m), "--dictionary", b.dictionary,
                 "--model", "k2", "--out", str(out)]) == 0
    got = load_calibration(out)
    assert [c.name for c in got] == ["a", "b"]
    R0, T0 = relative(*cams)
    R1, T1 = relative(*got)
    # (refine="all", the default: 0.20°; intrinsics fixed: 0.17° — pp noise of this 32-view session)
    assert angle_deg(R1 @ R0.T) < 0.3 and np.linalg.norm(T1 - T0) < 0.02 * np.linalg.norm(T0)
    assert main(["calibrate", "--recording", str(tmp_path / "none.mcap"), "--columns", "5", "--rows", "7",
                 "--square-m", "0.16", "--out", str(out)]) == 2


# ---- real data --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ximea(shared_data):
    """Detections of 13 of the 25 real XIMEA stereo pairs, and the reference baseline (m)."""
    import glob
    d = shared_data / "stereo-chessboard-ximea-barryliang"
    spec = BoardSpec(kind="chessboard", columns=6, rows=9, square_m=0.024)
    det = BoardDetector(spec)
    pairs = [(sorted(glob.glob(str(d / "left*.jpg")))[i], sorted(glob.glob(str(d / "right*.jpg")))[i]) for i in range(0, 25, 2)]
    dets = [[det.detect(cv2.imread(p[s], 0)) for p in pairs] for s in range(2)]
    fs = cv2.FileStorage(str(d / "extrinsics.yml"), cv2.FILE_STORAGE_READ)
    T_ref = fs.getNode("T").mat().ravel() / 1000        # the reference is in mm
    fs.release()
    return spec, dets, float(np.linalg.norm(T_ref))


@pytest.mark.parametrize("model", ["k3", "rational"])
def test_ximea_stereo_baseline(ximea, model):
    """The reference was solved with the rational model: ours too (its k4-k6 were ignored by the
    stereo step, a 13 px fit and a 203 mm baseline reported as fine)."""
    spec, dets, base = ximea
    res = calibrate_rig(dets, spec, [(640, 512)] * 2, ["left", "right"], model=model)
    assert abs(np.linalg.norm(res.cameras[1].t) - base) < 0.002
    assert all(c.rms_px < 0.5 for c in res.cameras)
    assert all(v["rms_px"] < 0.5 for v in res.info["pairs"].values())


def test_a_poor_stereo_fit_is_refused(ximea):
    """Images of the two cameras not taken together (here: the right ones shifted by one pair) fit
    each camera alone but not the rig: one line, not a calibration."""
    from streamer.calib.solve import CalibrationError
    spec, dets, _ = ximea
    shifted = [dets[0], dets[1][1:] + dets[1][:1]]
    with pytest.raises(CalibrationError, match=r"stereo fit of left and right is poor: rms \d+\.\d+ px.*right is not connected") as e:
        calibrate_rig(shifted, spec, [(640, 512)] * 2, ["left", "right"])
    assert "same instants" in e.value.remedy


def test_calibrate_keeps_the_calibration_it_replaces(tmp_path):
    from streamer.io.atomic import keep_previous
    out = tmp_path / "calibration.toml"
    assert keep_previous(str(out)) is None and not list(tmp_path.iterdir())
    out.write_text("old rig")
    assert keep_previous(str(out), "old rig") is None and not (tmp_path / "calibration.toml.bak").exists()
    assert keep_previous(str(out)) == tmp_path / "calibration.toml.bak"
    assert (tmp_path / "calibration.toml.bak").read_text() == "old rig"


def test_caliscope_corners_and_extrinsics(shared_data, monkeypatch, caplog):
    from streamer.calib import load_board
    d = shared_data / "charuco-4cam-caliscope"
    spec = load_board(d / "charuco.toml")
    det = BoardDetector(spec)
    ref = tomllib.loads((d / "camera_array.toml").read_text())["cameras"]
    sync = {}
    with open(d / "calibration/extrinsic/timestamps.csv") as fh:
        for r in csv.DictReader(fh):
            sync.setdefault(int(r["cam_id"]), []).append(int(r["sync_index"]))
    xy = {}
    with open(d / "calibration/extrinsic/xy.csv") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        xy[int(r["cam_id"]), int(r["sync_index"]), int(r["keypoint_id"])] = (float(r["img_loc_x"]), float(r["img_loc_y"]))
    dets = []
    for c in range(4):
        video = VideoSource([d / f"calibration/extrinsic/cam_{c}.mp4"])
        video.open()
        frames = [det.detect(img) for img, in source_images(video)]
        dets.append(frames)
        diffs = np.array([np.subtract(uv, xy[c, s, i]) for s, dd in zip(sorted(sync[c]), frames)
                          for i, uv in zip(dd.ids, dd.uv) if (c, s, i) in xy])
        assert len(diffs) > 0.9 * sum(1 for k in xy if k[0] == c)
        med = np.median(diffs, axis=0)
        # caliscope maps mirrored detections (camera 1 sees the board from behind) back with
        # x = w − x instead of w − 1 − x: a 1 px offset in x, nothing else
        assert np.abs(med - ([-1.0, 0.0] if c == 1 else [0.0, 0.0])).max() < 0.25
    intr = [Intrinsics(np.array(ref[str(c)]["matrix"]), np.array(ref[str(c)]["distortions"]), 0.0, [], [], [], np.zeros(0))
            for c in range(4)]
    res = calibrate_rig(dets, spec, [(1280, 720)] * 4, intrinsics=intr, refine="extrinsics")
    for a in range(4):
        for b in range(a + 1, 4):
            ca = Camera("a", (1280, 720), intr[a].K, intr[a].dist, np.array(ref[str(a)]["rotation"]), ref[str(a)]["translation"])
            cb = Camera("b", (1280, 720), intr[b].K, intr[b].dist, np.array(ref[str(b)]["rotation"]), ref[str(b)]["translation"])
            R0, T0 = relative(ca, cb)
            R1, T1 = relative(res.cameras[a], res.cameras[b])
            assert np.linalg.norm(T1 - T0) < 0.01 and angle_deg(R1 @ R0.T) < 1.0
    # one poor pair of a 4-camera rig is left out with a warning, not a refusal of the rig
    import dataclasses

    from streamer.calib import rig as rig_mod
    real = rig_mod.stereo_pair

    def poor_01(*a, **k):
        pr = real(*a, **k)
        return dataclasses.replace(pr, rms=50.0) if (pr.a, pr.b) == (0, 1) else pr
    monkeypatch.setattr(rig_mod, "stereo_pair", poor_01)
    with caplog.at_level("WARNING", logger=rig_mod.__name__):
        again = calibrate_rig(dets, spec, [(1280, 720)] * 4, intrinsics=intr, refine="extrinsics")
    assert "the stereo fit of cam_0 and cam_1 is poor: rms 50.00 px" in caplog.text and "left out" in caplog.text
    R0, T0 = relative(res.cameras[0], res.cameras[1])
    R1, T1 = relative(again.cameras[0], again.cameras[1])
    assert np.linalg.norm(T1 - T0) < 0.01 and angle_deg(R1 @ R0.T) < 1.0


def test_cli_calibrate_input_errors_name_the_problem_and_the_fix(tmp_path, capsys):
    from streamer.io.recording import RecordingWriter
    from streamer.messages import Heartbeat
    board = ["--columns", "5", "--rows", "7", "--square-m", "0.04", "--marker-m", "0.03", "--out",
             str(tmp_path / "cal.toml")]
    (tmp_path / "junk.avi").write_text("not a video")
    (tmp_path / "junk.mcap").write_text("not a recording")
    with RecordingWriter(tmp_path / "hb.mcap") as w:           # a recording without any frames
        w.write("pose/heartbeat", Heartbeat(stamp_ns=1, node="pose", state="running", pid=1, stats={}))
    cases = [(["--videos", str(tmp_path / "missing.avi")], "video file .*missing.avi.* not found — check the path"),
             (["--videos", str(tmp_path / "junk.avi")], "junk.avi.* does not open — use a format OpenCV decodes"),
             (["--images", str(tmp_path / "none_*.png")], "no files match .* — quote the glob"),
             (["--recording", str(tmp_path / "missing.mcap")], "missing.mcap.* not found — check the path"),
             (["--recording", str(tmp_path / "junk.mcap")], "not an MCAP file"),
             (["--recording", str(tmp_path / "hb.mcap")], "has no FrameSet messages — record the camera")]
    for src, msg in cases:
        assert main(["calibrate", *src, *board]) == 2, src
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and re.search(msg, err), (src, err)
    assert not (tmp_path / "cal.toml").exists()

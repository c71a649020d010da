"""`streamer export`: BVH, TRC, C3D and annotation files, each checked by an independent reader
(bvhio and pybvh for BVH, OpenSim's own TRC reader, ezc3d for C3D, pympi-ling for ELAN)."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from streamer.cli import main
from streamer.codec import to_jsonable
from streamer.export import export_session, load_session
from streamer.export.bvh import HIERARCHY, TO_FILE, bvh_joint_positions, format_bvh, solve_bvh
from streamer.export.mocap import TRC_FROM_WORLD, c3d_bytes, trc_text
from streamer.io.atomic import atomic_write
from streamer.io.clips import Clip, save_clip
from streamer.io.recording import RecordingReader, RecordingWriter
from streamer.messages import ActionLabel, Joints3D, LimbSegment, TruthUnit
from streamer.skeleton import JOINT_INDEX, JOINT_NAMES
from streamer.synth.motion import generate_session, random_performer

FPS = 30.0
T0 = 1_700_000_000_000_000_000
NS = 10**9 / FPS


def ns(f: float) -> int:
    """Capture time of frame ``f`` (integer ns, like a camera's)."""
    return T0 + int(round(f * NS))


@pytest.fixture(scope="module")
def motion():
    """A continuous synthetic session (exact bone lengths) and the same with 3 mm joint noise,
    whose bone lengths vary from frame to frame like a real pose stage's output."""
    rng = np.random.default_rng(7)
    m = generate_session(["punch", "squat", "squat_up", "kick", "bend", "bend_up", "march"], random_performer(rng), rng,
                         fps=FPS)
    exact = m.joints.astype(np.float64)
    return exact, exact + rng.normal(0.0, 0.003, exact.shape), m.units


def _bvhio_positions(path) -> np.ndarray:
    """Joint origins (F, 16, 3), metres, world frame, as bvhio computes them."""
    with warnings.catch_warnings():        # its PyGLM dependency announces a future import path
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        import bvhio
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    F = len(root.Keyframes) if root.Keyframes else 0
    out = np.full((F, len(JOINT_NAMES), 3), np.nan)
    for f in range(F):
        root.loadPose(f)
        for name, j, parent, rest in HIERARCHY:
            if rest is not None or parent is None:
                w = joints[name].PositionWorld
                out[f, j] = (w.x, w.y, w.z)
    return out @ TO_FILE


def test_bvh_reread_by_bvhio_reproduces_joints_within_1mm(motion, tmp_path):
    _, noisy, _ = motion
    X = noisy.copy()
    X[40:55, JOINT_INDEX["l_elbow"]] = np.nan          # a joint lost for half a second
    X[90:93, JOINT_INDEX["pelvis"]] = np.nan
    m = solve_bvh(X, FPS)
    (tmp_path / "s.bvh").write_text(format_bvh(m))
    P = _bvhio_positions(tmp_path / "s.bvh")
    assert P.shape == X.shape
    err = np.linalg.norm(P - X, axis=-1)
    measured = ~m.filled & np.isfinite(X).all(-1)
    assert measured.sum() > 0.95 * measured.size
    assert err[measured].max() < 1e-3                   # the acceptance: 1 mm over the whole session
    # only the lost joints and what hangs off them are filled, and only in those frames
    assert m.filled[40:55, JOINT_INDEX["l_hand"]].all() and not m.filled[40:55, JOINT_INDEX["r_hand"]].any()
    assert m.filled[90:93].all() and not m.filled[:40].any()
    assert np.isfinite(P).all()                         # a player gets a pose in every frame


def test_bvh_rigid_read_by_pybvh_matches_forward_kinematics(motion, tmp_path):
    import pybvh
    exact, noisy, _ = motion
    for X, tol in ((exact, 1e-3), (noisy, None)):
        m = solve_bvh(X, FPS, stretch=False)
        (tmp_path / "r.bvh").write_text(format_bvh(m))
        b = pybvh.read_bvh_file(str(tmp_path / "r.bvh"))
        Q = b.joint_positions()
        P = np.empty_like(X)
        names = list(b.joint_names)
        for name, j, parent, rest in HIERARCHY:
            if rest is not None or parent is None:
                P[:, j] = Q[:, names.index(name)]
        P = P @ TO_FILE
        np.testing.assert_allclose(P, bvh_joint_positions(m), atol=1e-5)   # same FK as ours
        assert b.frame_time == pytest.approx(1 / FPS, rel=1e-6)
        if tol is not None:                                # rigid bones reproduce exact-length skeletons
            assert np.abs(P - X).max() < tol
        else:                                              # ... and cannot follow varying lengths
            assert np.abs(P - X).max() > 1e-3


BLENDER_SCRIPT = """
import builtins, json, sys
import bpy
_open = builtins.open   # Debian's Blender 3.4 importer opens files with mode 'rU', gone in Python 3.11
builtins.open = lambda f, mode="r", *a, **k: _open(f, mode.replace("U", ""), *a, **k)
path, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=True, update_scene_duration=True)   # the defaults
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
sc, frames = bpy.context.scene, []
for f in range(sc.frame_start, sc.frame_end + 1):
    sc.frame_set(f)
    frames.append({b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones})
json.dump({"fps": sc.render.fps / sc.render.fps_base, "frames": frames}, open(out, "w"))
"""


@pytest.mark.skipif(shutil.which("blender") is None, reason="Blender is not installed (apt-get install blender)")
def test_bvh_plays_in_blender(motion, tmp_path):
    """Blender's own BVH importer, default settings: its bone heads are our joints, in metres, z up."""
    _, noisy, _ = motion
    X = noisy[:90]
    (tmp_path / "s.bvh").write_text(format_bvh(solve_bvh(X, FPS)))
    (tmp_path / "check.py").write_text(BLENDER_SCRIPT)
    r = subprocess.run(["blender", "-b", "--factory-startup", "--python", str(tmp_path / "check.py"), "--",
                        str(tmp_path / "s.bvh"), str(tmp_path / "out.json")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and (tmp_path / "out.json").is_file(), r.stdout[-2000:] + r.stderr[-2000:]
    d = json.loads((tmp_path / "out.json").read_text())
    assert d["fps"] == pytest.approx(FPS, rel=1e-6) and len(d["frames"]) >= len(X)
    P = np.array([[fr[name] for name, _j, parent, rest in HIERARCHY if rest is not None or parent is None]
                  for fr in d["frames"][:len(X)]])
    cols = [j for _n, j, parent, rest in HIERARCHY if rest is not None or parent is None]
    assert np.abs(P - X[:, cols]).max() < 1e-5


def test_bvh_own_reader_reads_the_export(motion, tmp_path):
    from streamer.io.bvh import load_bvh
    _, noisy, _ = motion
    (tmp_path / "s.bvh").write_text(format_bvh(solve_bvh(noisy, FPS, scale=100.0)))   # centimetres
    clip = load_bvh(tmp_path / "s.bvh")                    # units found by the standing height
    want = noisy - np.r_[np.median(noisy[:, 0, :2], axis=0), 0.0]   # load_bvh centres the pelvis track
    assert clip.fps == pytest.approx(FPS)
    assert np.abs(clip.joints - want).max() < 1e-4


@pytest.mark.parametrize("lost", [("l_hip",), ("l_hip", "r_hip", "l_knee", "r_knee", "l_foot", "r_foot"),
                                  ("l_shoulder",)])
def test_bvh_reproduces_the_measured_joints_when_a_hip_or_shoulder_is_lost(motion, lost):
    """The pelvis → chest and chest → neck bones can be aimed without the hip or shoulder line
    that twists them: a lost hip (or no legs at all: an upper-body capture) leaves the chest
    and everything above it where they were measured, not where the last pelvis frame puts them."""
    _, noisy, _ = motion
    X = noisy.copy()
    X[60:120, [JOINT_INDEX[n] for n in lost]] = np.nan
    m = solve_bvh(X, FPS)
    err = np.linalg.norm(bvh_joint_positions(m) - X, axis=-1)
    up = [JOINT_INDEX[n] for n in ("chest", "neck", "head", "r_shoulder", "r_elbow", "r_hand")]
    assert np.nanmax(err[60:120][:, up]) < 1e-5
    assert not m.filled[60:120][:, up].any()


def test_trc_read_by_opensim_equals_the_joints(motion, tmp_path):
    opensim = pytest.importorskip("opensim")
    _, noisy, _ = motion
    X = noisy[:120].copy()
    X[10:20, JOINT_INDEX["r_hand"]] = np.nan
    X[30:33, JOINT_INDEX["r_foot"]] = np.nan                # the last marker of a row
    for units, scale, tol in (("m", 1.0, 6e-7), ("mm", 1000.0, 6e-4)):
        path = tmp_path / f"s_{units}.trc"
        path.write_text(trc_text(X, FPS, path.name, units=units))
        tab = opensim.TimeSeriesTableVec3(str(path))
        assert tab.getTableMetaDataAsString("Units") == units
        assert float(tab.getTableMetaDataAsString("DataRate")) == FPS
        assert list(tab.getColumnLabels()) == list(JOINT_NAMES)
        np.testing.assert_allclose(np.array(list(tab.getIndependentColumn())), np.arange(len(X)) / FPS, atol=1e-6)
        A = np.array([[[*tab.getDependentColumnAtIndex(j)[i].to_numpy()] for j in range(len(JOINT_NAMES))]
                      for i in range(tab.getNumRows())])
        want = X @ TRC_FROM_WORLD.T * scale
        np.testing.assert_array_equal(np.isnan(A), np.isnan(want))          # missing = OpenSim's NaN
        assert np.nanmax(np.abs(A - want)) < tol
        # Y up: the TRC's Y column is the world's height
        np.testing.assert_allclose(A[..., 1], X[..., 2] * scale, atol=tol)


def test_c3d_round_trips_through_ezc3d(motion, tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    _, noisy, _ = motion
    X = noisy.copy()
    X[5:9, JOINT_INDEX["head"]] = np.nan
    (tmp_path / "s.c3d").write_bytes(c3d_bytes(X, FPS))
    c = ezc3d.c3d(str(tmp_path / "s.c3d"))
    pt = c["parameters"]["POINT"]
    assert [s.strip() for s in pt["LABELS"]["value"]] == list(JOINT_NAMES)
    assert pt["UNITS"]["value"][0].strip() == "mm" and float(pt["RATE"]["value"][0]) == FPS
    P = np.transpose(c["data"]["points"][:3], (2, 1, 0))             # (F, 16, 3) mm
    want = (X * 1000.0).astype(np.float32).astype(np.float64)
    np.testing.assert_array_equal(np.isnan(P), np.isnan(X))
    assert np.nanmax(np.abs(P - want)) == 0.0                          # float32 in, float32 out


def _write_session(path, joints, units, provisional=True, early=0):
    """A recording like the replay config records: pose/joints (with one dropped frame and an
    invalid joint), segments (one superseded provisional record), labels, true units. ``early``
    > 0: each final label is published that many frames before its unit's end, then revised."""
    rng = np.random.default_rng(0)
    classes = ("bend", "kick", "punch", "squat")
    with RecordingWriter(path) as w:
        for f, j in enumerate(joints):
            if f == 17:
                continue                                              # dropped by the camera
            valid = np.ones(16, bool)
            valid[JOINT_INDEX["l_foot"]] = f != 30
            w.write("pose/joints", Joints3D(stamp_ns=ns(f), frame_index=100 + f,
                                            joints=j.astype(np.float32), valid=valid,
                                            flags=np.zeros(16, np.uint8), reproj_px=np.zeros(16, np.float32)))
        for limb in ("left_arm", "right_leg"):
            for k, (a, b) in enumerate([(0, 40), (40, 90)]):
                if provisional and k == 1:
                    w.write("segment/segments", LimbSegment(
                        stamp_ns=ns(80), limb=limb, seg_index=k, start_frame=100 + a, end_frame=100 + 80,
                        start_ns=ns(a), end_ns=ns(80), primitive=9, residual=0.0,
                        plane=np.zeros(4, np.float32), features=np.zeros(4, np.float32),
                        descriptor=np.zeros(0, np.float32), provisional=True))
                w.write("segment/segments", LimbSegment(
                    stamp_ns=ns(b), limb=limb, seg_index=k, start_frame=100 + a, end_frame=100 + b,
                    start_ns=ns(a), end_ns=ns(b), primitive=k + 1, residual=0.0,
                    plane=np.zeros(4, np.float32), features=np.zeros(4, np.float32),
                    descriptor=np.zeros(0, np.float32)))
        for k, (a, b, lab) in enumerate(units):
            post = rng.dirichlet(np.ones(len(classes)))
            ends = [(b - early, False), (b - early, True)] + ([(b, True)] if early else [])
            for e, final in ends:
                w.write("recognise/labels", ActionLabel(
                    stamp_ns=ns(e), unit_index=k, start_frame=100 + a, end_frame=100 + e,
                    start_ns=ns(a), end_ns=ns(e), label=lab if final else "kick", final=final,
                    classes=classes, posterior=post, log_likelihood=np.log(post)))
            w.write("truth/units", TruthUnit(stamp_ns=ns(b), start_frame=a, end_frame=b,
                                             start_ns=ns(a), end_ns=ns(b), label=lab))


@pytest.fixture
def recording(motion, tmp_path):
    exact, _, _ = motion
    units = [(5, 60, "punch"), (60, 120, "squat"), (130, 180, "bend")]
    _write_session(tmp_path / "s.mcap", exact[:200], units)
    return tmp_path / "s.mcap", exact[:200], units


def test_session_reads_joints_gaps_and_annotations(recording):
    path, X, units = recording
    s = load_session([str(path)])
    assert s.fps == pytest.approx(FPS) and s.t0_ns == T0 and s.n_frames == 200 and s.joints_topic == "pose/joints"
    assert np.isnan(s.joints[17]).all() and np.isnan(s.joints[30, JOINT_INDEX["l_foot"]]).all()
    ok = np.isfinite(s.joints)
    np.testing.assert_allclose(s.joints[ok], X.astype(np.float32).astype(np.float64)[ok])
    au = s.level("action_unit")
    assert [(i.start_frame, i.end_frame, i.label) for i in au] == units    # finals only, frames from 0
    assert au[0].start_s == pytest.approx(5 / FPS) and abs(sum(au[0].posterior.values()) - 1) < 1e-9
    prims = s.level("primitive")
    assert [(i.tier, i.end_frame, i.label) for i in prims] == [
        ("left_arm", 40, "1"), ("left_arm", 90, "2"), ("right_leg", 40, "1"), ("right_leg", 90, "2")]
    assert [(i.start_frame, i.label) for i in s.level("truth_unit")] == [(a, lab) for a, _, lab in units]


def test_revised_labels_export_with_their_units_end(motion, tmp_path):
    """Final labels published 20 frames early and revised at their units' ends export as one
    annotation per unit, spanning it, from the recording and from a label output alike."""
    exact, _, _ = motion
    units = [(5, 60, "punch"), (60, 120, "squat"), (130, 180, "bend")]
    _write_session(tmp_path / "r.mcap", exact[:200], units, early=20)
    s = load_session([str(tmp_path / "r.mcap")])
    assert [(i.start_frame, i.end_frame, i.label) for i in s.level("action_unit")] == units
    with open(tmp_path / "r.jsonl", "w") as f:
        for m in RecordingReader(tmp_path / "r.mcap"):
            if m.topic == "recognise/labels":
                f.write(json.dumps({"topic": m.topic, **to_jsonable(m.record)}) + "\n")
    only = load_session([str(tmp_path / "r.jsonl")])
    assert [(i.start_frame - 100, i.end_frame - 100, i.label) for i in only.level("action_unit")] == units


def test_export_cli_writes_every_format_atomically(recording, tmp_path, capsys):
    path, _, units = recording
    out = tmp_path / "out"
    assert main(["export", str(path), "--to", str(out)]) == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted(["s.bvh", "s.trc", "s.c3d", "s.annotations.json", "s.annotations.csv", "s.eaf",
                            "s.timeline.png"])                       # and no temporary file left behind
    err = capsys.readouterr().err
    assert "200 frames at 30 fps (pose/joints)" in err and "BVH: joints reproduced within 0.000 mm" in err
    doc = json.loads((out / "s.annotations.json").read_text())
    assert [r["label"] for r in doc["levels"]["action_unit"]] == [u[2] for u in units]
    rows = (out / "s.annotations.csv").read_text().splitlines()
    assert rows[0].split(",")[:3] == ["level", "tier", "index"] and len(rows) == 1 + 3 + 3 + 4
    assert main(["export", str(path), "--to", str(out), "--formats", "trc,json", "--name", "x"]) == 0
    assert (out / "x.trc").is_file() and (out / "x.annotations.json").is_file() and not (out / "x.bvh").exists()


def test_a_re_export_keeps_a_file_edited_since_as_bak(recording, tmp_path, capsys):
    """Re-exporting wrote over an .eaf the user had corrected in ELAN (docs/export.md suggests it)."""
    path, _, _ = recording
    out = tmp_path / "out"
    assert main(["export", str(path), "--to", str(out), "--formats", "eaf,trc"]) == 0
    assert main(["export", str(path), "--to", str(out), "--formats", "eaf,trc"]) == 0      # the same files again
    eaf = out / "s.eaf"
    eaf.write_text(re.sub(r' DATE="[^"]*"', ' DATE="2000-01-01T00:00:00+00:00"', eaf.read_text(), count=1))
    assert main(["export", str(path), "--to", str(out), "--formats", "eaf,trc"]) == 0      # a later second
    assert not list(out.glob("*.bak")) and "replaced" not in capsys.readouterr().err
    (out / "s.eaf").write_text("<corrected in ELAN/>")
    assert main(["export", str(path), "--to", str(out), "--formats", "eaf,trc"]) == 0
    assert (out / "s.eaf.bak").read_text() == "<corrected in ELAN/>" and not (out / "s.trc.bak").exists()
    assert "s.eaf replaced: the file it replaces is kept as s.eaf.bak" in capsys.readouterr().err


def test_json_states_the_rate_the_marker_files_state(recording, tmp_path):
    """The annotations JSON said "fps": 30.000000300000004 (estimated from integer-ns stamps)
    where the TRC, C3D and BVH of the same export say 30."""
    import c3d

    path, _, _ = recording
    s = load_session([str(path)])
    assert s.fps != 30.0 and s.fps == pytest.approx(30.0)          # the estimate is not exactly 30
    res = export_session(s, tmp_path / "o", ["json", "trc", "c3d"])
    by = {f.suffix: f for f in res.files}
    doc = json.loads(by[".json"].read_text())
    trc_rate = by[".trc"].read_text().splitlines()[2].split("\t")[0]
    with open(by[".c3d"], "rb") as f, warnings.catch_warnings():
        warnings.simplefilter("ignore")                              # "No analog data found in file."
        c3d_rate = c3d.Reader(f).point_rate
    assert doc["fps"] == 30.0 and trc_rate == "30" and c3d_rate == 30.0


def test_elan_file_is_valid_xml_that_pympi_opens(recording, tmp_path):
    from pympi.Elan import Eaf
    path, _, units = recording
    res = export_session(load_session([str(path)]), tmp_path / "o", ["eaf"])
    ET.parse(res.files[0])                                             # well-formed XML
    eaf = Eaf(str(res.files[0]))
    tiers = set(eaf.get_tier_names())
    assert {"truth units", "action units", "action units posterior", "primitives left_arm",
            "primitives right_leg"} <= tiers
    got = sorted(eaf.get_annotation_data_for_tier("action units"))
    assert [(a, b, v) for a, b, v in got] == [(round(s * 1000 / FPS), round(e * 1000 / FPS), lab)
                                              for s, e, lab in units]
    assert len(eaf.get_annotation_data_for_tier("action units posterior")) == len(units)


def test_elan_tier_annotations_do_not_overlap_where_labels_share_a_frame(motion, tmp_path):
    """UTKinect's label files end a unit on the frame the next starts on (sitDown 562-730,
    standUp 730-862): the clip's units overlap by one frame, an ELAN tier's may not."""
    from pympi.Elan import Eaf
    exact, _, _ = motion
    save_clip(tmp_path / "c.npz", Clip(joints=exact[:90].astype(np.float32), fps=FPS,
                                      segments=np.array([(0, 31), (30, 61), (61, 90)]), segment_labels=("a", "b", "c")))
    res = export_session(load_session([str(tmp_path / "c.npz")]), tmp_path / "o", ["eaf", "json"])
    got = sorted(Eaf(str(tmp_path / "o" / "c.eaf")).get_annotation_data_for_tier("truth units"))
    assert got == [(0, 1033, "a"), (1033, 2033, "b"), (2033, 3000, "c")]
    doc = json.loads(next(p for p in res.files if p.suffix == ".json").read_text())
    assert [r["start_frame"] for r in doc["levels"]["truth_unit"]] == [0, 30, 61]        # the data as it is


def test_label_output_merges_with_the_recording(recording, tmp_path):
    path, _, units = recording
    lines = [json.dumps({"topic": "recognise/labels", "type": "ActionLabel", "unit_index": 0, "start_frame": 100 + 10,
                         "end_frame": 100 + 50, "start_ns": ns(10), "end_ns": ns(50),
                         "label": "kick", "final": True, "classes": ["kick", "punch"], "posterior": [0.9, 0.1]})]
    (tmp_path / "l.jsonl").write_text("\n".join(lines) + "\n")
    s = load_session([str(path), str(tmp_path / "l.jsonl")])
    assert [(i.start_frame, i.end_frame, i.label, i.score) for i in s.level("action_unit")] == [(10, 50, "kick", 0.9)]
    assert len(s.level("truth_unit")) == len(units) and s.n_frames == 200
    only = load_session([str(tmp_path / "l.jsonl")])                      # labels alone: annotations only
    lab = only.level("action_unit")[0]             # without joints, the recorded frame numbers stay
    assert only.joints is None and lab.start_frame == 110 and lab.start_s == pytest.approx(110 / FPS)
    res = export_session(only, tmp_path / "o")
    assert sorted(p.suffix for p in res.files) == [".csv", ".eaf", ".json", ".png"]
    assert any("no joints" in n for n in res.notes)


def test_elan_keeps_a_unit_inside_another_at_its_own_time(motion, tmp_path):
    """UTKinect s03_e01 labels a throw (frames 1442-1471) inside a push (1107-1641): the throw was
    written as a 1 ms annotation at the push's end (109.4 s, not 96.1 s), the other cases' rule
    (start where the previous one ends) moving it out of its own span. It goes to a second tier."""
    from pympi.Elan import Eaf
    exact, _, _ = motion
    save_clip(tmp_path / "c.npz", Clip(joints=exact[:90].astype(np.float32), fps=FPS, segment_labels=(
        "push", "throw", "pull"), segments=np.array([(0, 61), (20, 30), (60, 90)])))
    export_session(load_session([str(tmp_path / "c.npz")]), tmp_path / "o", ["eaf"])
    eaf = Eaf(str(tmp_path / "o" / "c.eaf"))
    assert sorted(eaf.get_annotation_data_for_tier("truth units")) == [(0, 2033, "push"), (2033, 3000, "pull")]
    assert sorted(eaf.get_annotation_data_for_tier("truth units (2)")) == [(667, 1000, "throw")]


def test_labels_of_two_recognisers_are_not_mixed_in_one_tier(recording, tmp_path, capsys):
    path, _, units = recording
    rec = [json.dumps({"topic": topic, "type": "ActionLabel", "unit_index": 0, "start_frame": 100 + a,
                       "end_frame": 100 + b, "start_ns": ns(a), "end_ns": ns(b), "label": lab, "final": True,
                       "classes": [lab], "posterior": [1.0]}) for topic, a, b, lab in
           [("recognise/labels", 10, 50, "kick"), ("recognise2/labels", 12, 48, "punch")]]
    (tmp_path / "l.jsonl").write_text("\n".join(rec) + "\n")
    assert main(["export", str(path), str(tmp_path / "l.jsonl"), "--to", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "several ActionLabel topics (recognise/labels, recognise2/labels)" in err and "--labels" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
    s = load_session([str(path), str(tmp_path / "l.jsonl")], labels_topic="recognise2/labels")
    assert [(i.start_frame, i.label) for i in s.level("action_unit")] == [(12, "punch")]
    assert [i.label for i in load_session([str(path)], labels_topic="recognise/labels").level("action_unit")] == \
        [lab for *_, lab in units]


def test_clip_export(motion, tmp_path):
    exact, _, units = motion
    save_clip(tmp_path / "c.npz", Clip(joints=exact.astype(np.float32), fps=FPS,
                                      segments=np.array([(a, b) for a, b, _ in units]),
                                      segment_labels=tuple(lab for _, _, lab in units)))
    assert main(["export", str(tmp_path / "c.npz"), "--to", str(tmp_path / "o"), "--formats", "bvh,csv"]) == 0
    rows = (tmp_path / "o" / "c.annotations.csv").read_text().splitlines()[1:]
    assert [r.split(",")[7] for r in rows] == [lab for _, _, lab in units]


def test_a_clip_whose_bones_are_never_seen_exports_without_bvh(motion, tmp_path, capsys):
    """Without --formats, a format the source cannot fill is skipped with a note (docs/export.md):
    two joints give no bone lengths for a BVH, but TRC, C3D and the annotations are written."""
    exact, _, _ = motion
    X = exact[:40].copy()
    X[:, 2:] = np.nan
    save_clip(tmp_path / "c.npz", Clip(joints=X.astype(np.float32), fps=FPS, label="kick"))
    assert main(["export", str(tmp_path / "c.npz"), "--to", str(tmp_path / "o")]) == 0
    out = capsys.readouterr()
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == sorted(
        f"c{x}" for x in (".trc", ".c3d", ".annotations.json", ".annotations.csv", ".eaf", ".timeline.png"))
    assert "never seen together): skipped bvh" in out.err
    assert main(["export", str(tmp_path / "c.npz"), "--to", str(tmp_path / "o"), "--formats", "bvh"]) == 2
    assert "leave out bvh" in capsys.readouterr().err


def test_several_clips_are_refused_not_merged(motion, tmp_path, capsys):
    """`streamer export clips/*.npz --to out/` wrote one file set: the first clip's joints under
    the last clip's true units. Sources merge into one session; two clips are two sessions."""
    exact, _, _ = motion
    for name, lab in (("a", "kick"), ("b", "squat")):
        save_clip(tmp_path / f"{name}.npz", Clip(joints=exact[:30].astype(np.float32), fps=FPS, label=lab))
    assert main(["export", str(tmp_path / "a.npz"), str(tmp_path / "b.npz"), "--to", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: 2 clips given") and "export each on its own" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_bad_inputs_give_one_line(recording, tmp_path, capsys):
    path, _, _ = recording
    with RecordingWriter(tmp_path / "empty.mcap"):
        pass
    with RecordingWriter(tmp_path / "nojoints.mcap") as w:
        w.write("truth/units", TruthUnit(stamp_ns=ns(0), start_frame=0, end_frame=9, start_ns=ns(0),
                                         end_ns=ns(9), label="kick"))
    (tmp_path / "file").write_text("x")
    (tmp_path / "prov.jsonl").write_text(json.dumps({"topic": "recognise/labels", "type": "ActionLabel", "final": False,
                                                      "unit_index": 0, "label": "kick"}) + "\n")
    cases = [([str(tmp_path / "empty.mcap")], "holds no joints and no final labels"),
             ([str(tmp_path / "prov.jsonl")], "provisional ones are not exported"),     # labels, none decided
             ([str(tmp_path / "nojoints.mcap"), "--formats", "bvh"], "has no joints"),
             ([str(path), "--joints", "cam/joints"], "not a joints topic"),
             ([str(tmp_path / "missing.mcap")], "not found"),
             ([str(tmp_path / "file")], "unknown kind")]
    for argv, text in cases:
        assert main(["export", *argv, "--to", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and text in err and len(err.strip().splitlines()) == 1, err
    assert main(["export", str(path), "--to", str(tmp_path / "file" / "sub")]) == 2      # through a file
    err = capsys.readouterr().err
    assert "cannot create directory" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit):
        main(["export", str(path), "--to", str(tmp_path / "o"), "--formats", "fbx"])


def test_a_name_with_a_path_is_refused(recording, tmp_path, capsys):
    """`--name ../evil` wrote DIR/../evil.trc, outside --to."""
    path, _, _ = recording
    for name in ("../evil", "sub/x", "..", "", str(tmp_path / "abs")):
        assert main(["export", str(path), "--to", str(tmp_path / "o"), "--name", name, "--formats", "trc"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --name") and "path separator" in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.rglob("*.trc"))
    assert main(["export", str(path), "--to", str(tmp_path / "o"), "--name", "take..1", "--formats", "trc"]) == 0
    assert (tmp_path / "o" / "take..1.trc").is_file()


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    import os
    target = tmp_path / "a.txt"
    atomic_write(target, "old")

    def boom(a, b):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    from streamer.errors import ConfigError
    with pytest.raises(ConfigError, match="No space left"):
        atomic_write(target, "new")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]

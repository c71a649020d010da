"""Importers of public skeleton data (MSR Action3D, UTKinect, HDM05 ASF/AMC) into clips."""
from __future__ import annotations

import re

import numpy as np
import pytest
from _kit import bone_lengths

from streamer.errors import SchemaError
from streamer.io.asfamc import forward_kinematics, read_amc, read_asf
from streamer.io.clips import load_clip, save_clip
from streamer.io.importers import MSR_ACTIONS, load_asf_amc, load_msr_action3d, load_utkinect, read_utkinect_labels
from streamer.skeleton import JOINT_INDEX as J
from streamer.skeleton import torso_frame

ASF = """:version 1.10
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name upper
     direction 1 0 0
     length 10
     axis 0 0 90 XYZ
    dof rx
  end
  begin
     id 2
     name lower
     direction 0 -1 0
     length 5
     axis 0 0 0 XYZ
    dof rz
  end
:hierarchy
  begin
    root upper
    upper lower
  end
"""
AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 0 20 0 0 0 0
upper 0
lower 0
2
root 1 20 0 0 90 0
upper 90
lower 90
"""


def test_asf_amc_forward_kinematics_reference(tmp_path):
    (tmp_path / "s.asf").write_text(ASF)
    (tmp_path / "m.amc").write_text(AMC)
    skel = read_asf(tmp_path / "s.asf")
    assert skel.bones["upper"].dof == ("rx",) and skel.bones["root"].children == ["upper"]
    fk = forward_kinematics(skel, read_amc(tmp_path / "m.amc"))
    u = 0.0254 / 0.45
    s_up, e_up = fk["upper"]
    _, e_lo = fk["lower"]
    # frame 1: rest pose — root at (0, 20, 0), upper along +x, lower along −y
    np.testing.assert_allclose(s_up[0], [0, 20 * u, 0], atol=1e-12)
    np.testing.assert_allclose(e_up[0], [10 * u, 20 * u, 0], atol=1e-12)
    np.testing.assert_allclose(e_lo[0], [10 * u, 15 * u, 0], atol=1e-12)
    # frame 2, the Acclaim formula by hand: R = R_parent · C · M · Cᵀ, M = Rz·Ry·Rx of the dofs;
    # root: R = Ry(90); upper: C = Rz(90) (axis 0 0 90), M = Rx(90); lower: C = I, M = Rz(90)
    def rx(a):
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    def ry(a):
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rz(a):
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])

    root = np.array([1 * u, 20 * u, 0])
    R_up = ry(90) @ rz(90) @ rx(90) @ rz(90).T
    end_up = root + R_up @ np.array([10 * u, 0, 0])
    R_lo = R_up @ rz(90)
    end_lo = end_up + R_lo @ np.array([0, -5 * u, 0])
    np.testing.assert_allclose(e_up[1], end_up, atol=1e-12)
    np.testing.assert_allclose(e_lo[1], end_lo, atol=1e-12)
    lengths = np.linalg.norm(e_lo - e_up, axis=1)
    np.testing.assert_allclose(lengths, 5 * u, atol=1e-12)


def test_asf_errors(tmp_path):
    (tmp_path / "x.asf").write_text(":version 1\n")
    with pytest.raises(SchemaError):
        read_asf(tmp_path / "x.asf")
    (tmp_path / "x.amc").write_text(":FULLY-SPECIFIED\n")
    with pytest.raises(SchemaError):
        read_amc(tmp_path / "x.amc")
    with pytest.raises(SchemaError):
        load_msr_action3d(tmp_path / "nope.txt")



def test_msr_action3d(shared_data, tmp_path):
    root = shared_data / "msr-action3d" / "real_world_coordinates"
    c = load_msr_action3d(root / "a05_s01_e01_skeleton3D.txt")
    assert c.label == "forward_punch" and c.subject == "s01" and c.fps == 15.0
    assert c.joints.shape == (44, 16, 3)
    j = c.joints.astype(float)
    # z up, floor at ~0; the performer faces the sensor: back along +y, own left along +x
    assert np.all(j[:, J["head"], 2] > j[:, J["pelvis"], 2] + 0.3)
    assert np.all(j[:, J["pelvis"], 2] > j[:, J["l_foot"], 2] + 0.4)
    R = torso_frame(j[0])
    assert R[0, 0] > 0.8 and R[1, 1] > 0.8 and R[2, 2] > 0.95
    # the subjects used the right arm for one-arm actions (Li et al. 2010)
    moved = []
    for a in (1, 5, 6):
        for s in (1, 2, 3, 5):
            jj = load_msr_action3d(root / f"a{a:02d}_s{s:02d}_e01_skeleton3D.txt").joints.astype(float)
            moved.append(np.nanstd(jj[:, J["r_hand"]], axis=0).sum() > np.nanstd(jj[:, J["l_hand"]], axis=0).sum())
    assert np.mean(moved) > 0.9
    bad = load_msr_action3d(root / "a13_s09_e02_skeleton3D.txt")     # the known all-zero file
    assert np.isnan(bad.joints).all() and bad.label == MSR_ACTIONS[12]
    save_clip(tmp_path / "c.npz", c)
    back = load_clip(tmp_path / "c.npz")
    np.testing.assert_array_equal(back.joints, c.joints)
    assert back.label == c.label and back.subject == "s01"


def test_utkinect(shared_data):
    root = shared_data / "utkinect-action3d" / "joints"
    labels = read_utkinect_labels(root / "actionLabel.txt")
    assert len(labels) == 20 and sum(len(v) for v in labels.values()) == 199
    c = load_utkinect(root / "joints_s01_e01.txt")
    assert c.is_continuous and c.fps == 15.0 and len(c.segments) == 10
    assert c.segment_labels[0] == "walk" and "clapHands" in c.segment_labels
    assert np.all(c.segments[:, 0] < c.segments[:, 1]) and c.segments.max() <= c.n_frames
    # frame numbers 190..2300-ish at 30 Hz → ~70 s at 15 fps
    raw = np.loadtxt(root / "joints_s01_e01.txt")
    assert abs(c.n_frames - (raw[-1, 0] - raw[0, 0]) / 2) <= 2
    j = c.joints.astype(float)
    ok = np.isfinite(j).all(axis=(1, 2))
    assert ok.mean() > 0.9
    # walking moves the pelvis by metres, clapping much less
    s, e = c.segments[0]
    assert np.ptp(j[s:e][ok[s:e], J["pelvis"], :2], axis=0).max() > 1.0
    # Kinect bone lengths vary but stay human
    bl = np.nanmedian(bone_lengths(j[ok]), axis=0)
    assert np.all((bl > 0.05) & (bl < 0.6))
    assert np.median(j[ok, J["head"], 2]) > 1.2


def test_hdm05(shared_data):
    root = shared_data / "hdm05-subset11"
    c = load_asf_amc(root / "train" / "10" / "HDM_bd_squat1Reps_001_120.amc")
    assert c.label == "squat1Reps" and c.subject == "bd" and c.fps == 30.0
    j = c.joints.astype(float)
    bl = bone_lengths(j)
    assert bl.std(axis=0).max() < 2e-3                               # rigid bones (float32 rounding)
    assert 1.4 < j[0, J["head"], 2] < 2.0 and abs(j[0, J["l_foot"], 2] - 0.1) < 0.08
    assert j[0, J["pelvis"], 2] - j[:, J["pelvis"], 2].min() > 0.25    # the squat drops the hips
    assert torso_frame(j[0])[2, 2] > 0.9
    native = load_asf_amc(root / "train" / "10" / "HDM_bd_squat1Reps_001_120.amc", fps=None)
    assert native.fps == 120.0 and abs(native.n_frames - 4 * c.n_frames) < 4
    d = native.joints[::4].astype(float) - j                     # equal up to the centring offset
    np.testing.assert_allclose(d - d[0, 0], 0.0, atol=1e-5)
    with pytest.raises(SchemaError):
        load_asf_amc(root / "train" / "10" / "HDM_bd_squat1Reps_001_120.amc", fps=50.0)
    # kickLFront: the left foot rises (the ASF l/r are the performer's)
    for p in sorted((root / "train" / "6").glob("*.amc"))[:4]:
        k = load_asf_amc(p).joints
        assert k[:, J["l_foot"], 2].max() > k[:, J["r_foot"], 2].max() + 0.2, p.name


def test_import_clips_cli(shared_data, tmp_path):
    import argparse

    from streamer.commands import import_clips

    def main(argv):
        p = argparse.ArgumentParser()
        import_clips.add_arguments(p)
        return import_clips.run(p.parse_args(argv[1:]))

    src = shared_data / "utkinect-action3d" / "joints" / "joints_s02_e01.txt"
    assert main(["import-clips", "utkinect", str(src), str(tmp_path / "u")]) == 0
    c = load_clip(tmp_path / "u" / "joints_s02_e01.npz")
    assert c.is_continuous and len(c.segment_labels) >= 9
    amc = sorted((shared_data / "hdm05-subset11" / "test" / "6").glob("*.amc"))[0]
    assert main(["import-clips", "amc", str(amc), str(tmp_path / "h"), "--fps", "60"]) == 0
    assert load_clip(tmp_path / "h" / (amc.stem + ".npz")).fps == 60.0
    from streamer.errors import ConfigError
    with pytest.raises(ConfigError):
        main(["import-clips", "msr", str(tmp_path / "missing"), str(tmp_path / "m")])


BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine1
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Neck
    {
      OFFSET 0 10 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT Head
      {
        OFFSET 0 5 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET 0 10 0
        }
      }
    }
%ARMS%
  }
%LEGS%
}
MOTION
Frames: 2
Frame Time: 0.008333
%FRAMES%
"""


def _bvh_text() -> str:
    arms, legs = [], []
    for side, sx in (("Left", 1), ("Right", -1)):
        arms.append(f"""    JOINT {side}Arm
    {{
      OFFSET {10 * sx} 8 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT {side}ForeArm
      {{
        OFFSET 0 -12 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT {side}Hand
        {{
          OFFSET 0 -11 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site
          {{
            OFFSET 0 -5 0
          }}
        }}
      }}
    }}""")
        legs.append(f"""  JOINT mixamorig:{side}UpLeg
  {{
    OFFSET {5 * sx} -5 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT {side}Leg
    {{
      OFFSET 0 -42 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT {side}Foot
      {{
        OFFSET 0 -41 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {{
          OFFSET 0 -5 6
        }}
      }}
    }}
  }}""")
    n_ch = 6 + 3 * (3 + 6 + 6)
    f1 = [0.0] * n_ch
    f2 = [0.0] * n_ch
    f2[0:6] = [3.0, 90.0, 0.0, 0.0, 0.0, 90.0]       # root moved, turned 90° about y
    f2[6 + 3 * 3] = 90.0                              # LeftArm Zrotation 90 (arm out sideways)
    frames = "\n".join(" ".join(str(v) for v in f) for f in (f1, f2))
    return BVH.replace("%ARMS%", "\n".join(arms)).replace("%LEGS%", "\n".join(legs)).replace("%FRAMES%", frames)


def test_bvh_forward_kinematics_reference(tmp_path):
    from streamer.io.bvh import load_bvh
    (tmp_path / "m.bvh").write_text(_bvh_text())
    c = load_bvh(tmp_path / "m.bvh", fps=None)
    assert c.fps == pytest.approx(120.0, rel=1e-3) and c.joints.shape == (2, 16, 3) and c.label == "m"
    j = c.joints.astype(float)
    # frame 1 (rest): centimetres detected; y-up → z-up; the left arm is at +x
    assert c.extra["scale"] == 0.01
    np.testing.assert_allclose(j[0, J["head"]] - j[0, J["pelvis"]], [0, 0, 0.30], atol=1e-6)
    np.testing.assert_allclose(j[0, J["l_elbow"]] - j[0, J["l_shoulder"]], [0, 0, -0.12], atol=1e-6)
    np.testing.assert_allclose(j[0, J["l_foot"]] - j[0, J["l_hip"]], [0, 0, -0.83], atol=1e-6)
    assert j[0, J["l_shoulder"], 0] > 0 > j[0, J["r_shoulder"], 0]
    # frame 2, by hand in file axes: R_root = Ry(90), R_larm = Ry(90)·Rz(90)
    ry = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)
    rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    hips = np.array([3.0, 90.0, 0.0])
    sh = hips + ry @ np.array([0, 10, 0]) + ry @ np.array([10, 8, 0])
    el = sh + ry @ rz @ np.array([0, -12, 0])
    to_world = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    got_sh = j[1, J["l_shoulder"]] - j[1, J["pelvis"]]
    got_el = j[1, J["l_elbow"]] - j[1, J["pelvis"]]
    np.testing.assert_allclose(got_sh, to_world @ (sh - hips) * 0.01, atol=1e-6)
    np.testing.assert_allclose(got_el, to_world @ (el - hips) * 0.01, atol=1e-6)
    # the root translation (3, 90, 0) cm shows up in the pelvis (centring subtracts the median x, y)
    np.testing.assert_allclose(j[1, J["pelvis"]] - j[0, J["pelvis"]], [0.03, 0, 0.90], atol=1e-6)
    # errors: a missing joint, a truncated file
    with pytest.raises(SchemaError):
        load_bvh(tmp_path / "m.bvh", names={"l_hand": "NoSuchJoint"})
    (tmp_path / "bad.bvh").write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0\n")
    with pytest.raises(SchemaError):
        load_bvh(tmp_path / "bad.bvh")


def test_import_clips_wrong_source_names_the_problem_and_the_fix(tmp_path, capsys):
    from streamer.cli import main
    d = tmp_path / "utk"
    d.mkdir()
    (d / "joints_s01_e01.txt").write_text("1 0 0 0\n")
    (tmp_path / "empty").mkdir()
    cases = [(["msr", str(d)], r"no msr files .* found in .*utk — it holds utkinect files: pass that FORMAT"),
             (["msr", str(tmp_path / "empty")], r"no msr files .* — point SRC at the data set's skeleton files"),
             (["amc", str(tmp_path / "nope")], r"source .*nope.* does not exist — pass files, directories or globs")]
    for argv, msg in cases:
        assert main(["import-clips", *argv, str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert re.search(msg, err), err
    assert not (tmp_path / "out").exists()


def test_cut_units_keeps_context_out_of_the_neighbours():
    from streamer.io.clips import Clip, cut_units
    j = np.arange(100 * 48, dtype=np.float32).reshape(100, 16, 3)
    c = Clip(joints=j, fps=10.0, segments=np.array([[5, 20], [22, 40], [70, 95]]),
             segment_labels=("a", "b", "c"), subject="s01", path="x.txt", extra={"dataset": "d"})
    u = cut_units(c, 1.0)                                  # 10 frames each side at most
    assert [x.label for x in u] == ["a", "b", "c"] and all(not x.is_continuous for x in u)
    spans = [(int(x.joints[0, 0, 0]) // 48, int(x.joints[-1, 0, 0]) // 48 + 1) for x in u]
    assert spans == [(0, 22), (20, 50), (60, 100)]         # cut at the ends and at a's / b's / c's neighbours
    assert u[1].extra == {"dataset": "d", "unit": 1, "unit_start": 22, "unit_end": 40, "context_s": 1.0}
    assert u[2].subject == "s01" and u[2].fps == 10.0
    assert [len(x.joints) for x in cut_units(c)] == [15, 18, 25]
    single = Clip(joints=j, fps=10.0, label="a")
    assert cut_units(single, 2.0) == [single]


def test_utkinect_as_isolated_units(shared_data, tmp_path, capsys):
    from streamer.cli import main
    root = shared_data / "utkinect-action3d" / "joints"
    argv = ["import-clips", "utkinect", str(root / "joints_s01_e01.txt"), str(tmp_path / "u"), "--units",
            "--labels", str(root / "actionLabel_modified.txt")]
    assert main(argv) == 0
    ctx = [a if a != str(tmp_path / "u") else str(tmp_path / "c") for a in argv] + ["--context", "1.5"]
    assert main(ctx) == 0
    names = sorted(p.name for p in (tmp_path / "u").glob("*.npz"))
    assert len(names) == 10 and names[0] == "joints_s01_e01_u00_walk.npz"
    c = load_clip(tmp_path / "u" / "joints_s01_e01_u09_clapHands.npz")
    whole = load_utkinect(root / "joints_s01_e01.txt", labels=root / "actionLabel_modified.txt")
    s, e = whole.segments[9]
    assert c.label == "clapHands" and c.subject == "s01" and not c.is_continuous
    np.testing.assert_array_equal(c.joints, whole.joints[s:e])
    wide = load_clip(tmp_path / "c" / "joints_s01_e01_u09_clapHands.npz")   # 1.5 s before, the recording's end after
    n0 = s - max(s - 22, whole.segments[8][1])
    np.testing.assert_array_equal(wide.joints, whole.joints[s - n0:min(whole.n_frames, e + 22)])
    msr = next((shared_data / "msr-action3d").rglob("a01_s01_e01_skeleton3D.txt"))
    assert main(["import-clips", "msr", str(msr), str(tmp_path / "m"), "--units"]) == 0
    assert "1 single-action clips written whole" in capsys.readouterr().out


def test_a_grid_point_on_a_sample_before_a_gap_keeps_it():
    """A sample exactly on the output grid, followed by a gap over max_gap_s, came out missing
    (the gap after it was taken for the gap around it): 2 frames of UTKinect s01_e01."""
    from streamer.io.importers import uniform_grid
    t = np.array([0.0, 0.1, 0.2, 1.0, 1.1])             # a 0.8 s gap after 0.2
    v = np.arange(5.0)[:, None] * np.array([[1.0, 10.0]])
    res, near = uniform_grid(t, v, 10.0, max_gap_s=0.3)
    assert res.shape == (12, 2) and list(near[:3]) == [0, 1, 2]
    assert np.allclose(res[[0, 1, 2, 10, 11]], v)                   # every sample on the grid, kept
    assert np.isnan(res[3:10]).all()                                  # inside the gap: missing

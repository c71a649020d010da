"""Synthetic motion generator: kinematic validity, ground truth consistency, determinism, IO."""
from __future__ import annotations

import numpy as np
import pytest
from _kit import bone_lengths

from streamer.errors import ConfigError
from streamer.io.clips import load_clip, save_clip
from streamer.skeleton import BONES, JOINT_INDEX, LIMB_NAMES, LIMBS, torso_frame
from streamer.synth.motion import (
    ACTIONS,
    Performer,
    corrupt,
    generate_action,
    generate_session,
    random_performer,
    random_script,
    random_variation,
)
from streamer.synth.performer import GROUP_OFFSET


def _hinge_deg(j: np.ndarray) -> np.ndarray:
    out = []
    for limb in LIMBS:
        u = j[:, limb.hinge] - j[:, limb.root]
        v = j[:, limb.end] - j[:, limb.hinge]
        out.append(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, -1))))
    return np.stack(out, 1)


@pytest.fixture(scope="module")
def perf() -> Performer:
    return random_performer(np.random.default_rng(7))


@pytest.fixture(scope="module")
def motions(perf):
    rng = np.random.default_rng(11)
    out = {}
    for a in ACTIONS:
        sp, amp = random_variation(rng)
        out[a] = generate_action(a, perf, rng, speed=sp, amplitude=amp, rest_before_s=0.3, rest_after_s=0.2,
                                 position=(0.5, -0.2, 0.0), facing_deg=30.0)
    return out


def test_performer_proportions():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = random_performer(rng)
        assert 1.5 <= p.height <= 1.95
        leg = p.dims["thigh"] + p.dims["shank"] + p.dims["ankle"]
        assert 0.45 < leg / p.height < 0.60          # Winter: hip height ≈ 0.53 H
        assert 0.17 < p.dims["upper_arm"] / p.height < 0.20
    q = random_performer(np.random.default_rng(1), height=1.8)
    assert q.height == 1.8 and q.bone_lengths.shape == (len(BONES),)


def test_fk_sign_conventions(perf):
    """Reference poses: channel meanings and the world frame at facing 0 (left = +x, forward = −y)."""
    from streamer.synth.kinematics import body_fk, place
    from streamer.synth.performer import CHANNELS
    ci = {c: i for i, c in enumerate(CHANNELS)}
    d = perf.dims

    def pose(**kw):
        q = np.zeros((1, len(CHANNELS)))
        for k, v in kw.items():
            q[0, ci[k]] = v
        return place(body_fk(perf, q), perf, facing_deg=0.0)[0]

    j = pose()
    la = j[JOINT_INDEX["l_hand"]] - j[JOINT_INDEX["l_shoulder"]]
    np.testing.assert_allclose(la, [0, 0, -(d["upper_arm"] + d["forearm"])], atol=1e-12)   # hangs
    assert j[JOINT_INDEX["l_shoulder"], 0] > 0 > j[JOINT_INDEX["r_shoulder"], 0]            # left = +x
    np.testing.assert_allclose(j[JOINT_INDEX["l_foot"], 2], d["ankle"], atol=1e-12)
    j = pose(left_arm_flex=90.0)                                    # arm straight forward (−y)
    np.testing.assert_allclose(j[JOINT_INDEX["l_hand"]] - j[JOINT_INDEX["l_shoulder"]],
                               [0, -(d["upper_arm"] + d["forearm"]), 0], atol=1e-12)
    j = pose(right_arm_abd=90.0)                                    # arm out to the right side (−x)
    np.testing.assert_allclose(j[JOINT_INDEX["r_hand"]] - j[JOINT_INDEX["r_shoulder"]],
                               [-(d["upper_arm"] + d["forearm"]), 0, 0], atol=1e-12)
    j = pose(left_arm_hinge=90.0)                                   # forearm folds forward
    np.testing.assert_allclose(j[JOINT_INDEX["l_hand"]] - j[JOINT_INDEX["l_elbow"]], [0, -d["forearm"], 0], atol=1e-12)
    j = pose(right_leg_flex=90.0, right_leg_hinge=90.0)             # thigh forward, shank down
    np.testing.assert_allclose(j[JOINT_INDEX["r_knee"]] - j[JOINT_INDEX["r_hip"]], [0, -d["thigh"], 0], atol=1e-12)
    np.testing.assert_allclose(j[JOINT_INDEX["r_foot"]] - j[JOINT_INDEX["r_knee"]], [0, 0, -d["shank"]], atol=1e-12)
    j = pose(left_leg_hinge=90.0)                                   # knee folds the shank backward (+y)
    np.testing.assert_allclose(j[JOINT_INDEX["l_foot"]] - j[JOINT_INDEX["l_knee"]], [0, d["shank"], 0], atol=1e-12)
    j = pose(trunk_pitch=90.0)                                      # bent forward: neck ahead of the pelvis
    sp = j[JOINT_INDEX["neck"]] - j[JOINT_INDEX["pelvis"]]
    assert sp[1] < -0.8 * (d["spine_lower"] + d["spine_upper"]) and abs(sp[0]) < 1e-12
    j = pose(trunk_yaw=40.0, trunk_roll=10.0)                       # turn and lean to the left
    R = torso_frame(j)
    assert R[2, 0] > 0.05                                           # spine leans towards +x
    w = place(body_fk(perf, np.zeros((1, len(CHANNELS)))), perf, facing_deg=90.0)[0]
    assert w[JOINT_INDEX["l_shoulder"], 1] > w[JOINT_INDEX["r_shoulder"], 1]                # turned CCW


def test_bone_lengths_constant_and_equal_to_performer(perf, motions):
    for a, m in motions.items():
        bl = bone_lengths(m.joints)
        assert m.joints.shape == (m.n_frames, 16, 3) and m.joints.dtype == np.float64, a
        assert np.all(bl.std(axis=0) < 1e-9), a
        np.testing.assert_allclose(bl.mean(axis=0), perf.bone_lengths, atol=1e-9, err_msg=a)


def test_hinge_angles_in_range(motions):
    for a, m in motions.items():
        h = _hinge_deg(m.joints)
        assert h.min() >= -1e-6 and h.max() <= 160.0, a
        # geometric hinge angle equals the generating channel
        hinge_ch = m.angles[:, [GROUP_OFFSET[n] + 3 for n in LIMB_NAMES]]
        np.testing.assert_allclose(h, hinge_ch, atol=1e-6, err_msg=a)


def test_feet_on_floor_and_upright_start(perf, motions):
    for a, m in motions.items():
        feet = m.joints[:, [JOINT_INDEX["l_foot"], JOINT_INDEX["r_foot"]], 2]
        np.testing.assert_allclose(feet.min(axis=1), perf.dims["ankle"], atol=1e-9, err_msg=a)
        assert np.nanmin(m.joints[..., 2]) >= perf.dims["ankle"] - 1e-9
    rest = generate_action("kick", perf, np.random.default_rng(0), rest_before_s=0.5, tremor=0.0)
    R = torso_frame(rest.joints[0])
    # facing 0: performer's left = +x, back = +y (torso_frame ≈ identity, spine slightly pitched)
    assert R[0] @ [1, 0, 0] > 0.99 and R[1] @ [0, 1, 0] > 0.95 and R[2] @ [0, 0, 1] > 0.95


def test_action_semantics(perf, motions):
    j = {a: m.joints for a, m in motions.items()}
    z0 = perf.dims["thigh"] + perf.dims["shank"] + perf.dims["ankle"]
    # squat drops the pelvis a lot, bend does not
    assert j["squat"][-1, 0, 2] < 0.75 * z0 < j["bend"][-1, 0, 2]
    # bend brings the head down below the standing shoulder height
    assert j["bend"][-1, JOINT_INDEX["head"], 2] < j["bend"][0, JOINT_INDEX["l_shoulder"], 2]
    # kick raises one foot high; march raises feet; punch moves a hand far forward
    assert j["kick"][:, [12, 15], 2].max() > 0.25 * perf.height
    assert j["march"][:, [12, 15], 2].max() > 0.2 * perf.height
    assert j["uppercut"][:, [6, 9], 2].max() > j["uppercut"][0, JOINT_INDEX["neck"], 2]


def test_units_and_bounds_consistent(motions):
    for a, m in motions.items():
        assert m.label == a and len(m.units) == 1
        s, e, lab = m.units[0]
        assert lab == a and 0 <= s < e <= m.n_frames
        assert s >= int(0.3 * m.fps) - 1                 # rest before is not part of the unit
        assert m.primitive_bounds, a
        for limb, f in m.primitive_bounds.items():
            assert limb in LIMB_NAMES
            assert f.dtype == np.int64 and np.all(np.diff(f) > 0) and len(f) >= 2
            assert s - 1 <= f[0] and f[-1] <= e + 1, (a, limb, f, m.units)
        # a limb without boundaries is (nearly) still
        for limb in set(LIMB_NAMES) - set(m.primitive_bounds):
            o = GROUP_OFFSET[limb]
            assert np.ptp(m.angles[:, o:o + 4], axis=0).max() < 8.0, (a, limb)
        # and a limb with boundaries moves: its angles change between its first and last bound
        for limb, f in m.primitive_bounds.items():
            o = GROUP_OFFSET[limb]
            assert np.ptp(m.angles[f[0]:f[-1] + 1, o:o + 4], axis=0).max() > 4.0, (a, limb)


def test_one_sided_actions_follow_style(perf):
    for a, limb in (("kick", "leg"), ("punch", "arm"), ("uppercut", "arm")):
        for side in ("left", "right"):
            m = generate_action(a, perf, np.random.default_rng(3), style={"side": side}, tremor=0.0)
            o = {s: GROUP_OFFSET[f"{s}_{limb}"] for s in ("left", "right")}
            amp = {s: m.angles[:, o[s]].max() for s in o}          # flexion excursion
            other = "left" if side == "right" else "right"
            assert amp[side] > amp[other] + 20.0, (a, side, amp)


def test_determinism(perf):
    a = generate_session(random_script(np.random.default_rng(5), 6), perf, np.random.default_rng(9))
    b = generate_session(random_script(np.random.default_rng(5), 6), perf, np.random.default_rng(9))
    np.testing.assert_array_equal(a.joints, b.joints)
    assert a.units == b.units
    assert random_performer(np.random.default_rng(3)).name == random_performer(np.random.default_rng(3)).name
    c = generate_session(random_script(np.random.default_rng(5), 6), perf, np.random.default_rng(10))
    n = min(len(a.joints), len(c.joints))
    assert not np.array_equal(a.joints[:n], c.joints[:n])


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_session_continuous(perf, fps):
    rng = np.random.default_rng(21)
    script = random_script(rng, 15)
    m = generate_session(script, perf, rng, fps=fps)
    assert [u[2] for u in m.units] == script
    starts = np.array([u[0] for u in m.units])
    ends = np.array([u[1] for u in m.units])
    assert np.all(starts[1:] >= ends[:-1]) and np.all(ends > starts) and ends[-1] <= m.n_frames
    step = np.linalg.norm(np.diff(m.joints, axis=0), axis=-1)          # (T-1, 16) m per frame
    # no teleporting: every joint's speed stays physiological (< 10 m/s; fast strikes reach ~6–9)
    assert step.max() * fps < 10.0
    # and at every unit junction the motion is slow (min-jerk ends; a pose jump would be metres/s)
    junction = np.unique(np.clip(np.concatenate([starts, ends - 1]), 0, len(step) - 1))
    assert step[junction].max() * fps < 1.5
    bl = bone_lengths(m.joints)
    assert np.all(bl.std(axis=0) < 1e-9)
    # a limb's primitives last at least ~0.07 s (no near-duplicate boundaries)
    for f in m.primitive_bounds.values():
        assert np.diff(f).min(initial=99) >= 0.07 * fps - 1e-9
    # marches stop advancing after a few steps: the performer stays near the start position
    feet = m.joints[:, [JOINT_INDEX["l_foot"], JOINT_INDEX["r_foot"]], :2].mean(axis=1)
    assert np.linalg.norm(feet - feet[0], axis=1).max() < 1.2
    # at 30 fps the session lasts about 15 × 1–2 s
    assert 10.0 < m.n_frames / fps < 60.0


def test_fidgets_are_primitives_outside_units(perf):
    script = ["punch", "rest", "kick", "rest", "march"]
    quiet = generate_session(script, perf, np.random.default_rng(4), rest_s=(1.0, 1.2))
    busy = generate_session(script, perf, np.random.default_rng(4), rest_s=(1.0, 1.2), fidget=1.0)
    assert [u[2] for u in busy.units] == script[::2]

    def outside(m):
        inside = np.zeros(m.n_frames + 1, bool)
        for s, e, _ in m.units:
            inside[s:e + 1] = True
        return sum(int((~inside[f]).sum()) for k, f in m.primitive_bounds.items() if k.endswith("arm"))

    assert outside(quiet) == 0 and outside(busy) >= 4           # two fidgets: start, turn, end each


def test_turning_between_units(perf):
    script = ["punch", "kick", "uppercut", "punch", "kick", "march", "punch"]
    m = generate_session(script, perf, np.random.default_rng(8), turn_deg=30.0, facing_deg=10.0)
    yaw = []
    for j in m.joints:
        R = torso_frame(j)
        yaw.append(np.degrees(np.arctan2(R[0, 1], R[0, 0])))       # direction of the performer's left
    yaw = np.array(yaw)
    assert np.ptp(yaw) > 8.0 and np.all(np.abs(yaw - 10.0) < 30.0 + 15.0)  # turns; trunk yaw adds a bit
    assert np.all(bone_lengths(m.joints).std(axis=0) < 1e-9)
    step = np.linalg.norm(np.diff(m.joints, axis=0), axis=-1)
    assert step.max() * m.fps < 10.0
    feet = m.joints[:, [JOINT_INDEX["l_foot"], JOINT_INDEX["r_foot"]], 2]
    assert np.all(feet.min(axis=1) > perf.dims["ankle"] - 1e-9)
    same = generate_session(script, perf, np.random.default_rng(8), facing_deg=10.0)
    assert [u[2] for u in same.units] == [u[2] for u in m.units] == script


def test_random_script_valid():
    rng = np.random.default_rng(0)
    seen = set()
    for n in (1, 2, 15, 16, 40):
        for _ in range(20):
            s = random_script(rng, n)
            assert len(s) == n
            seen.update(s)
            for i, a in enumerate(s):
                if a in ("bend", "squat"):
                    assert i + 1 < n and s[i + 1] == a + "_up"
                if a in ("bend_up", "squat_up"):
                    assert i > 0 and s[i - 1] == a[:-3]
    assert seen == set(ACTIONS)
    s = random_script(rng, 30, rest_prob=0.5)
    assert sum(a != "rest" for a in s) == 30 and "rest" in s and s[-1] != "rest"
    m = generate_session(s, random_performer(rng), rng)            # a valid script
    assert [u[2] for u in m.units] == [a for a in s if a != "rest"]


def test_invalid_scripts_raise(perf):
    rng = np.random.default_rng(0)
    for bad in (["bend_up"], ["bend", "kick"], ["squat", "bend_up"], ["jump"]):
        with pytest.raises(ConfigError):
            generate_session(bad, perf, rng)
    with pytest.raises(ConfigError):
        generate_action("jump", perf, rng)
    with pytest.raises(ConfigError):
        generate_action("kick", perf, rng, style={"side": "middle"})
    with pytest.raises(ConfigError):
        generate_action("march", perf, rng, style={"variant": "moonwalk"})
    m = generate_session(["bend", "rest", "bend_up", "rest"], perf, rng)   # rest holds the posture
    assert [u[2] for u in m.units] == ["bend", "bend_up"]


def test_corrupt():
    rng = np.random.default_rng(0)
    j = np.zeros((4000, 16, 3))
    c = corrupt(j, rng, noise_mm=5.0, dropout=0.1)
    miss = np.isnan(c[..., 0])
    assert np.array_equal(miss, np.isnan(c).any(-1)) and np.array_equal(miss, np.isnan(c).all(-1))
    assert 0.07 < miss.mean() < 0.13
    assert abs(np.nanstd(c) - 0.005) < 0.0003
    assert not np.isnan(j).any()                                   # input untouched
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], miss[:, 0].astype(int), [0]]))))[::2]
    assert runs.mean() > 1.5                                      # occlusions come in bursts
    np.testing.assert_array_equal(corrupt(j, rng), j)


def test_clip_round_trip(tmp_path, perf, motions):
    m = motions["punch"]
    save_clip(tmp_path / "a.npz", m.to_clip())
    c = load_clip(tmp_path / "a.npz")
    assert c.label == "punch" and c.fps == m.fps and c.subject == perf.name
    np.testing.assert_allclose(c.joints, m.joints, atol=1e-5)
    np.testing.assert_array_equal(c.primitive_bounds, m.bounds_rows())
    s = generate_session(["kick", "squat", "squat_up"], perf, np.random.default_rng(2))
    save_clip(tmp_path / "s.npz", s.to_clip())
    c = load_clip(tmp_path / "s.npz")
    assert c.label is None and c.segment_labels == ("kick", "squat", "squat_up")
    np.testing.assert_array_equal(c.segments, [(u[0], u[1]) for u in s.units])
    rows = c.primitive_bounds
    assert set(rows[:, 0]) <= set(range(4)) and rows[:, 1].max() < c.n_frames


def _synth_clips(argv: list[str]) -> int:
    """Run the ``streamer synth-clips`` sub-command (its own parser; the full CLI imports every
    command, which is slow under load)."""
    import argparse

    from streamer.commands import synth_clips
    p = argparse.ArgumentParser()
    synth_clips.add_arguments(p)
    return synth_clips.run(p.parse_args(argv))


def test_cli_writes_files(tmp_path):
    out = tmp_path / "clips"
    args = ["--per-class", "2", "--performers", "3", "--continuous", "2", "--units", "5", "--fps", "60",
            "--seed", "4", "--noise-mm", "3", "--dropout", "0.02"]
    assert _synth_clips([str(out)] + args) == 0
    files = sorted(p.name for p in out.glob("*.npz"))
    assert len(files) == 8 * 2 + 2 and "session_001.npz" in files and "march_001.npz" in files
    c = load_clip(out / "kick_000.npz")
    assert c.label == "kick" and c.fps == 60.0 and np.isnan(c.joints).any()
    s = load_clip(out / "session_000.npz")
    assert len(s.segment_labels) == 5
    assert (out / "synth_manifest.json").is_file()
    _synth_clips([str(tmp_path / "again")] + args)
    np.testing.assert_array_equal(load_clip(tmp_path / "again" / "kick_000.npz").joints, c.joints)
    with pytest.raises(ConfigError):
        _synth_clips([str(tmp_path / "x"), "--actions", "jump"])
    assert _synth_clips([str(tmp_path / "seed"), "--per-class", "seed", "--actions", "bend_up,march"]) == 0
    assert len(list((tmp_path / "seed").glob("bend_up_*.npz"))) == 43
    assert len(list((tmp_path / "seed").glob("march_*.npz"))) == 50


def test_cli_refuses_to_mix_data_sets_or_write_nothing(tmp_path):
    """synth-clips into a folder of clips would overwrite some, keep others and write a manifest of
    only the new ones; a file as OUTDIR, or nothing to write, is refused too (one line each)."""
    out = tmp_path / "clips"
    assert _synth_clips([str(out), "--per-class", "1", "--actions", "bend"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(ConfigError, match="already holds clips") as e:
        _synth_clips([str(out), "--per-class", "2", "--actions", "bend,kick"])
    assert str(out) in str(e.value) and "new or empty directory" in e.value.remedy
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    (out / "bend_000.npz").unlink()                      # the manifest alone still describes a data set
    with pytest.raises(ConfigError, match="already holds clips"):
        _synth_clips([str(out), "--per-class", "1"])
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(ConfigError, match="is a file, not a directory") as e:
        _synth_clips([str(tmp_path / "f.txt"), "--per-class", "1"])
    assert e.value.remedy
    with pytest.raises(ConfigError, match="nothing to write"):
        _synth_clips([str(tmp_path / "none"), "--per-class", "0"])
    assert not (tmp_path / "none").exists()
    with pytest.raises(ConfigError, match="--rest-prob cannot be combined"):   # before any clip is written
        _synth_clips([str(tmp_path / "both"), "--per-class", "1", "--continuous", "1", "--plant", "default",
                      "--rest-prob", "0.3"])
    assert not (tmp_path / "both").exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not a clip")          # other files are no obstacle
    assert _synth_clips([str(tmp_path / "other"), "--per-class", "0", "--continuous", "1", "--units", "2"]) == 0

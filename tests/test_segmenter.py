"""Online limb segmentation (streamer.segment.segmenter): AR features, boundaries, planes, robustness,
online == offline."""
import itertools

import numpy as np
import pytest

from streamer.geometry.rotation import axis_rotation
from streamer.messages import LimbSegment
from streamer.segment.features import ar_features, fit_ar2
from streamer.segment.segmenter import BodySegmenter, LimbSegmenter, SegmentParams, segment_clip
from streamer.skeleton import LIMBS

FPS = 30.0
BASE = np.array([[0, 0, 1.0], [0, 0, 1.3], [0, 0, 1.5], [0, 0, 1.7], [0.2, 0, 1.45],
                 [0.2, 0, 1.15], [0.2, 0, 0.9], [-0.2, 0, 1.45], [-0.2, 0, 1.15],
                 [-0.2, 0, 0.9], [0.1, 0, 1.0], [0.1, 0, 0.55], [0.1, 0, 0.1],
                 [-0.1, 0, 1.0], [-0.1, 0, 0.55], [-0.1, 0, 0.1]])


def _arm_clip(keys, rng=None, noise=0.0):
    """Left arm through keyposes (flex about x, abduction about y, hinge, duration s, hold s)
    with minimum-jerk moves; returns joints (T, 16, 3) and the true boundary frames."""
    _poses, bounds, t = [], [], 0
    q = np.array(keys[0][:3], float)
    seg = []
    for flex, abd, hinge, dur, hold in keys[1:]:
        q1 = np.array([flex, abd, hinge], float)
        n = int(round(dur * FPS))
        s = np.arange(n) / n
        mj = s ** 3 * (10 - 15 * s + 6 * s * s)
        bounds.append(t)
        seg += [q + (q1 - q) * m for m in mj]
        t += n
        bounds.append(t)
        h = int(round(hold * FPS))
        seg += [q1] * h
        t += h
        q = q1
    seg = [np.array(keys[0][:3], float)] * 15 + seg + [q] * 20
    bounds = np.array(bounds) + 15
    J = np.repeat(BASE[None], len(seg), axis=0).astype(float)
    lb = LIMBS[0]
    for i, (flex, abd, hinge) in enumerate(seg):
        R = axis_rotation(0, np.radians(flex)) @ axis_rotation(1, np.radians(abd))
        up = R @ np.array([0, 0, -0.3])
        lo = R @ axis_rotation(0, np.radians(hinge)) @ np.array([0, 0, -0.25])
        J[i, lb.hinge] = J[i, lb.root] + up
        J[i, lb.end] = J[i, lb.hinge] + lo
    if noise:
        J += rng.normal(scale=noise, size=J.shape)
    return J, bounds


KEYS = [(0, 0, 10, 0, 0), (80, 0, 20, 0.8, 0.5), (80, 0, 100, 0.5, 0.0), (10, 0, 15, 0.9, 0.6),
        (10, 70, 15, 0.8, 0.0), (10, 0, 60, 0.7, 0.5)]


def _limb_bounds(segs, limb, T):
    return sorted({f for s in segs if s.limb == limb and not s.provisional
                   for f in (s.start_frame, s.end_frame) if 0 < f < T})


def test_ar_features_recover_damped_oscillations():
    t = np.arange(200) / FPS
    x = np.c_[np.exp(-1.5 * t) * np.cos(2 * np.pi * 0.8 * t + 0.3),
              np.exp(-0.5 * t) * np.cos(2 * np.pi * 2.0 * t)]
    a1, a2, resid = fit_ar2(x, ridge=0.0)
    assert resid < 1e-9
    f = ar_features(a1, a2, FPS)
    # dominant mode first: |λ| = e^(−βτ) is larger for the smaller damping
    np.testing.assert_allclose(f, [0.5, 2.0, 1.5, 0.8], atol=1e-6)


def test_ar_features_real_modes_and_conjugate_pairs():
    a1, a2 = np.diag([1.2, 0.5]), np.diag([-0.35, 0.0])  # eigen: 0.7, 0.5 (ch0), 0.5, 0 (ch1)
    f = ar_features(a1, a2, FPS)
    np.testing.assert_allclose(f, [-np.log(0.7) * FPS, 0.0, -np.log(0.5) * FPS, 0.0], atol=1e-6)


def test_boundaries_of_a_constructed_arm_motion():
    rng = np.random.default_rng(0)
    J, truth = _arm_clip(KEYS, rng, noise=0.002)
    ls = LimbSegmenter("left_arm", FPS)
    segs = []
    for t, j in enumerate(J):
        segs += ls.update(t, t, j)
    segs += ls.flush()
    prov = [s for s in segs if s.provisional]
    segs = [s for s in segs if not s.provisional]
    pred = np.array(_limb_bounds(segs, "left_arm", len(J)))
    # every true boundary found within ±4 frames, and no more than one spurious cut
    d = np.abs(pred[:, None] - truth[None, :])
    assert (d.min(axis=0) <= 4).all(), (pred, truth)
    assert (d.min(axis=1) > 4).sum() <= 1, (pred, truth)
    # segments tile time, are labelled -1 without a model and carry finite features
    assert segs[0].start_frame == 0 and segs[-1].end_frame == len(J)
    assert all(a.end_frame == b.start_frame for a, b in itertools.pairwise(segs))
    assert all(s.primitive == -1 and np.isfinite(s.features).all() for s in segs)
    # the rests between moves were published while open: each provisional record is superseded
    # by the closed segment with its seg_index and start, which ends at most a few frames sooner
    assert len({s.seg_index for s in prov}) >= 3
    closed = {s.seg_index: s for s in segs}
    for s in prov:
        c = closed[s.seg_index]
        assert c.start_frame == s.start_frame and c.end_frame >= s.end_frame - 10, (s, c)


def test_segment_planes_in_limb_frame():
    """Flexion about x (sagittal) then abduction about y (frontal): planes (1,0,0,~0), (0,1,0,·)."""
    J, truth = _arm_clip([(0, 0, 10, 0, 0), (80, 0, 10, 1.0, 0.5), (80, 70, 10, 1.0, 0.5)])
    segs = [s for s in segment_clip(J, FPS) if s.limb == "left_arm"]
    mid = lambda s: (s.start_frame + s.end_frame) / 2  # noqa: E731
    flex = [s for s in segs if truth[0] + 3 < mid(s) < truth[1] - 3]
    abd = [s for s in segs if truth[2] + 3 < mid(s) < truth[3] - 3]
    assert flex and abd
    for s in flex:
        np.testing.assert_allclose(s.plane[:3], [1, 0, 0], atol=0.05)
        assert abs(s.plane[3]) < 0.02
    for s in abd:  # the arm is flexed by 80° about x, then abducts about its rotated y
        n = axis_rotation(0, np.radians(80)) @ np.array([0, 1.0, 0])
        assert abs(abs(s.plane[:3] @ n) - 1) < 0.02


def test_missing_limb_emits_nothing_while_missing_and_others_unaffected():
    J, _ = _arm_clip(KEYS, np.random.default_rng(1), noise=0.002)
    # the right arm and legs copy a moving pattern too, so they produce segments
    for lb in LIMBS[1:]:
        J[:, lb.hinge] = J[:, LIMBS[0].hinge] - BASE[LIMBS[0].root] + BASE[lb.root]
        J[:, lb.end] = J[:, LIMBS[0].end] - BASE[LIMBS[0].root] + BASE[lb.root]
    ref = segment_clip(J, FPS)
    Jm = J.copy()
    Jm[60:150, LIMBS[0].hinge] = np.nan
    got = segment_clip(Jm, FPS)
    for limb in ("right_arm", "left_leg", "right_leg"):
        a = [s for s in ref if s.limb == limb]
        b = [s for s in got if s.limb == limb]
        assert len(a) == len(b) and all(x.equals(y) for x, y in zip(a, b))
    la = [s for s in got if s.limb == "left_arm" and not s.provisional]
    assert la, "the left arm resumes after the gap"
    gap = SegmentParams().max_gap  # the first max_gap missing frames are bridged
    assert all(s.end_frame <= 60 + gap or s.start_frame >= 150 for s in la)
    assert any(s.start_frame >= 150 for s in la)
    idx = [s.seg_index for s in la]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)


def test_nan_torso_all_nan_and_short_gaps_never_crash():
    J, _ = _arm_clip(KEYS)
    J[30:33, 0] = np.nan  # pelvis → legs lose their frame? (legs use the hips; arms the spine)
    J[80:200, 2] = np.nan  # neck missing → arm frame undefined
    out = segment_clip(J, FPS)
    assert all(isinstance(s, LimbSegment) for s in out)
    gap = SegmentParams().max_gap
    assert not [s for s in out if s.limb == "left_arm" and s.start_frame < 200 and s.end_frame > 81 + gap]
    assert segment_clip(np.full((50, 16, 3), np.nan), FPS) == []
    assert segment_clip(J[:2], FPS) == []


def test_online_equals_offline_and_limb_equals_body():
    J, _ = _arm_clip(KEYS, np.random.default_rng(2), noise=0.003)
    J = J.astype(np.float32)  # as carried by Joints3D
    off = segment_clip(J, FPS)
    bs = BodySegmenter(FPS)
    on = []
    for t, j in enumerate(J):
        on += bs.update(t, int(round(t * 1e9 / FPS)), j)
    on += bs.flush()
    assert len(on) == len(off) and all(a.equals(b) for a, b in zip(on, off))
    ls = LimbSegmenter("left_arm", FPS)
    one = []
    for t, j in enumerate(J):
        one += ls.update(t, int(round(t * 1e9 / FPS)), j)
    one += ls.flush()
    body = [s for s in off if s.limb == "left_arm"]
    assert len(one) == len(body) and all(a.equals(b) for a, b in zip(one, body))


def test_seed_mode_plane_cuts_on_plane_changes():
    """cues = 1 (plane boundaries only): the sagittal → frontal change is found."""
    J, truth = _arm_clip([(0, 0, 10, 0, 0), (80, 0, 10, 1.0, 0.0), (80, 70, 10, 1.0, 0.5)])
    p = SegmentParams(cues=1)
    segs = [s for s in segment_clip(J, FPS, p) if s.limb == "left_arm"]
    cuts = _limb_bounds(segs, "left_arm", len(J))
    assert any(abs(c - truth[1]) <= 6 for c in cuts), (cuts, truth)


def test_synthetic_session_f1():
    motion = pytest.importorskip("streamer.synth.motion")
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from eval_segmentation import evaluate
    res = evaluate(SegmentParams(), [4242], noise_mm=3.0)
    assert motion is not None and res["f1"] > 0.8, res


def test_params_validation():
    from streamer.errors import ConfigError
    with pytest.raises(ConfigError):
        SegmentParams(lam=1.5)
    with pytest.raises(ConfigError):
        SegmentParams.from_dict({"nope": 1})
    with pytest.raises(ConfigError):
        SegmentParams(max_len=5000, history=1000)


def test_segment_node_inline_matches_library_and_masks_invalid():
    from nodes.segment import SegmentNode
    from streamer.messages import Joints3D
    from streamer.runtime.node import NodeContext, run_inline
    J, _ = _arm_clip(KEYS, np.random.default_rng(3), noise=0.002)
    J = J.astype(np.float32)
    valid = np.ones((len(J), 16), bool)
    valid[100:110, LIMBS[1].end] = False  # right hand marked invalid → treated as missing
    recs = [("joints", Joints3D(stamp_ns=int(t * 1e9 / FPS), frame_index=t, joints=J[t],
                                valid=valid[t], flags=np.zeros(16, np.uint8),
                                reproj_px=np.zeros(16, np.float32))) for t in range(len(J))]
    node = SegmentNode("seg", {"min_len": 5}, NodeContext.for_tests())
    out = run_inline(node, recs)
    Jm = J.copy()
    Jm[~valid] = np.nan
    bs = BodySegmenter(FPS, SegmentParams(min_len=5))
    ref = []
    for t, j in enumerate(Jm):
        ref += bs.update(t, int(t * 1e9 / FPS), j)
    ref += bs.flush()
    assert [o for o, _ in out] == ["segments"] * len(ref)
    assert all(a.equals(b) for (_, a), b in zip(out, ref))
    assert node.stats["segments"] == len(ref)
    # the segmenter's own counters (summed over the limbs) reach the node's stats, which heartbeats carry
    assert bs.stats["missing_frames"] > 0 and bs.stats["plane_cuts"] > 0
    assert all(node.stats[k] == v for k, v in bs.stats.items())


def test_numba_ar_kernels_match_numpy_reference():
    from streamer.segment.features import ar2_fit_ring, ar_features_theta
    rng = np.random.default_rng(7)
    H = 64
    theta, out = np.empty((4, 2)), np.empty(4)
    for trial in range(60):
        hx = rng.normal(size=(H, 2))
        if trial % 2:
            hx = hx.cumsum(axis=0)
        a = int(rng.integers(0, H))
        b = a + int(rng.integers(8, 50))  # wraps around the ring
        resid = ar2_fit_ring(hx, a, b, 1e-6, theta)
        x = hx[np.arange(a, b) % H]
        a1, a2, ref_resid = fit_ar2(x - x.mean(axis=0))
        np.testing.assert_allclose(theta[:2].T, a1, atol=1e-8)
        np.testing.assert_allclose(theta[2:].T, a2, atol=1e-8)
        assert abs(resid - ref_resid) < 1e-10
        ar_features_theta(theta, FPS, out)
        np.testing.assert_allclose(out, ar_features(a1, a2, FPS), rtol=1e-6, atol=1e-5)


def test_gap_filler_extrapolates_short_gaps_only():
    from streamer.segment.gapfill import GapFiller
    g = GapFiller(16, max_gap=2)
    traj = [np.full((16, 3), float(t)) for t in range(8)]
    out = [g.update(traj[0]), g.update(traj[1])]
    for t in range(2, 6):  # joint 3 missing for 4 frames
        j = traj[t].copy()
        j[3] = np.nan
        out.append(g.update(j))
    out.append(g.update(traj[6]))
    np.testing.assert_allclose(out[2][3], 2.0)  # constant velocity
    np.testing.assert_allclose(out[3][3], 3.0)
    assert np.isnan(out[4][3]).all() and np.isnan(out[5][3]).all()  # beyond max_gap
    np.testing.assert_allclose(out[6], traj[6])
    np.testing.assert_allclose(out[5][0], 5.0)  # other joints untouched


def test_long_run_is_stable_and_primitives_are_assigned():
    """20,000 frames (11 min) of moves and rests: finite features, RLS state bounded."""
    class Stub:
        def __init__(self):
            self.calls = []

        def assign(self, limb_name, plane, features, descriptor=None):
            self.calls.append((limb_name, np.asarray(plane).shape, np.asarray(features).shape))
            return 3

    J, _ = _arm_clip(KEYS, np.random.default_rng(8), noise=0.003)
    reps = 20000 // len(J) + 1
    Jl = np.concatenate([J] * reps)[:20000]
    stub = Stub()
    ls = LimbSegmenter("left_arm", FPS, primitives=stub)
    segs = []
    for t, j in enumerate(Jl):
        segs += ls.update(t, t, j)
    segs += ls.flush()
    assert len(segs) > 8 * reps  # ≈ 10 boundaries per repetition
    assert all(np.isfinite(s.features).all() and np.isfinite(s.plane).all() for s in segs)
    assert all(s.primitive == 3 for s in segs) and len(stub.calls) == len(segs)
    assert stub.calls[0] == ("left_arm", (4,), (4,))
    P = ls.state.P
    assert np.isfinite(P).all() and np.allclose(P, P.T)
    assert np.trace(P) <= ls.params.trace_max * (1 + 1e-9)


def test_segment_stamps_are_the_closing_frames_capture_time():
    """stamp_ns of a segment = capture time of the frame that closed it (also for cuts at gaps
    and forced cuts), so `now - stamp_ns` is a true latency downstream."""
    from streamer.synth.motion import generate_session, random_performer, random_script
    rng = np.random.default_rng(5)
    m = generate_session(random_script(rng, 6), random_performer(rng), rng)
    j = m.joints.copy()
    j[200:230, 4:7] = np.nan  # left arm unseen for 1 s: a cut at a missing-frame gap
    body = BodySegmenter(m.fps)
    t0, period = 10**18, int(1e9 / m.fps)
    segs = []
    for t in range(len(j)):
        segs += [(t, s) for s in body.update(t, t0 + t * period, j[t])]
    assert len(segs) > 10
    for t, s in segs:
        assert s.stamp_ns == t0 + t * period
        assert s.stamp_ns >= s.end_ns


def _segs(joints):
    seg = BodySegmenter(30.0)
    out = []
    for t, j in enumerate(joints):
        out += seg.update(t, t * 33_333_333, j)
    return [(s.limb, s.start_frame, s.end_frame) for s in out + seg.flush()]


def test_missing_pelvis_does_not_blank_the_legs():
    # the limb frames never use the pelvis (legs: hips + world up; arms: shoulders, chest → neck)
    from streamer.segment.segmenter import warm_joints
    js = np.array([np.asarray(j, np.float64) for j in warm_joints()])
    full = _segs(js)
    nop = js.copy()
    nop[:, 0] = np.nan
    assert any(l.endswith("leg") for l, *_ in full)
    assert _segs(nop) == full


def test_anchored_fill_follows_a_yawing_trunk():
    from streamer.segment.gapfill import AnchoredFill
    rng = np.random.default_rng(3)
    j = rng.normal(size=(16, 3))
    f = AnchoredFill(1, 2, 4, 7)
    f.observe(j)
    a = 0.7
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = j @ Rz.T + np.array([0.3, -0.2, 0.1])
    hidden = moved.copy()
    hidden[1] = np.nan
    f.observe(hidden)                       # an unseen chest teaches nothing
    np.testing.assert_allclose(f.fill(hidden)[1], moved[1], atol=1e-12)
    assert f.fill(moved) is moved           # a seen chest is left alone


def test_segment_node_restarts_when_the_frame_numbering_goes_back():
    """A producer whose frame numbering restarts without a process restart (a re-opened camera):
    main dropped every later frame as out of order, forever. Now it is a new stream."""
    from nodes.segment import SegmentNode
    from streamer.messages import Joints3D
    from streamer.runtime.node import NodeContext, run_inline
    J, _ = _arm_clip(KEYS, np.random.default_rng(3), noise=0.002)
    J = J.astype(np.float32)

    def recs():
        return [("joints", Joints3D(stamp_ns=int(t * 1e9 / FPS), frame_index=t, joints=J[t], valid=np.ones(16, bool),
                                    flags=np.zeros(16, np.uint8), reproj_px=np.zeros(16, np.float32)))
                for t in range(len(J))]
    once = run_inline(SegmentNode("seg", {}, NodeContext.for_tests()), recs())
    node = SegmentNode("seg", {}, NodeContext.for_tests())
    dup = recs()
    twice = run_inline(node, dup + dup[-1:] + recs())
    assert node.stats["frame_restart"] == 1 and node.stats["frame_out_of_order"] == 1
    assert len(twice) == 2 * len(once)
    key = [(s.limb, s.start_frame, s.end_frame) for _, s in once]
    assert [(s.limb, s.start_frame, s.end_frame) for _, s in twice[len(once):]] == key

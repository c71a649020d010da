"""IK correction: limb kernel geometry, bone lengths, one-view fill, and accuracy on a small session."""
from collections import Counter

import numpy as np
import pytest
from _kit import make_cams, motion, observe

from streamer.messages import FLAG_ONE_VIEW, FLAG_PREDICTED, FLAG_TRIANGULATED
from streamer.pose.bones import ANCHOR_ALPHA, AnchorRatios, BoneLengths, constraint_pairs, hinge_angles
from streamer.pose.estimator import PoseEstimator
from streamer.pose.ik import IKParams
from streamer.pose.limbik import solve_limb
from streamer.pose.oneview import init_one_view
from streamer.pose.triangulate import triangulate_pixels, undistort_views, view_rays
from streamer.skeleton import BONES
from streamer.skeleton import JOINT_INDEX as JI

L1, L2 = 0.30, 0.26
HMAX = np.radians(160.0)
NO_CONE = np.full(3, np.nan)


def limb(h, e):
    P = np.zeros((3, 3))
    P[1], P[2] = h, e
    return P


def lengths_angle(P):
    a, b = P[1] - P[0], P[2] - P[1]
    ang = np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    return np.linalg.norm(a), np.linalg.norm(b), ang


@pytest.mark.parametrize("chain", [True, False])
def test_consistent_limb_is_unchanged(chain):
    h = np.array([0.0, -0.05, -L1])
    h = h / np.linalg.norm(h) * L1
    e = h + L2 * np.array([0.0, -np.sin(1.0), -np.cos(1.0)])
    P = limb(h, e)
    solve_limb(P, 0, 1, 2, L1, L2, HMAX, np.pi, NO_CONE, h.copy(), chain)
    assert np.abs(P - limb(h, e)).max() < 1e-7


def test_circle_hinge_nearest_target_with_exact_lengths():
    rng = np.random.default_rng(0)
    for _ in range(50):
        e = rng.normal(size=3)
        e *= rng.uniform(0.25, 0.5) / np.linalg.norm(e)
        target = rng.normal(size=3) * 0.3
        P = limb(target, e)
        solve_limb(P, 0, 1, 2, L1, L2, HMAX, np.pi, NO_CONE, target, False)
        l1, l2, ang = lengths_angle(P)
        assert abs(l1 - L1) < 1e-9 and abs(l2 - L2) < 1e-9 and ang <= 160 + 1e-6
        # nearest point of the circle to the target: brute force over the circle
        u = P[2] / np.linalg.norm(P[2])
        a = P[1] @ u
        rho = np.linalg.norm(P[1] - a * u)
        b1 = np.cross(u, [1.0, 0, 0])
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(u, b1)
        phi = np.linspace(0, 2 * np.pi, 3601)
        circle = a * u + rho * (np.cos(phi)[:, None] * b1 + np.sin(phi)[:, None] * b2)
        assert np.linalg.norm(P[1] - target) <= np.linalg.norm(circle - target, axis=1).min() + 1e-6


def test_reach_is_clamped_to_the_limb_and_the_hinge_limit():
    target = np.array([0.0, -0.1, -0.2])
    P = limb(target, np.array([0.0, 0.0, -1.0]))           # too far: straight limb
    solve_limb(P, 0, 1, 2, L1, L2, HMAX, np.pi, NO_CONE, target, False)
    l1, l2, ang = lengths_angle(P)
    assert abs(l1 - L1) < 1e-9 and abs(l2 - L2) < 1e-9 and ang < 0.1
    assert np.abs(P[2] / np.linalg.norm(P[2]) - [0, 0, -1]).max() < 1e-9
    P = limb(target, np.array([0.0, 0.0, -0.01]))          # too close: folded to the 160° limit
    solve_limb(P, 0, 1, 2, L1, L2, HMAX, np.pi, NO_CONE, target, False)
    assert abs(lengths_angle(P)[2] - 160.0) < 1e-3


def test_chain_mode_limits_hinge_flexion():
    h = np.array([0.0, 0.0, -L1])
    e = h + L2 * np.array([0.0, np.sin(np.radians(175)), -np.cos(np.radians(175))])
    P = limb(h * 1.02, e)
    solve_limb(P, 0, 1, 2, L1, L2, HMAX, np.pi, NO_CONE, h, True)
    l1, l2, ang = lengths_angle(P)
    assert abs(l1 - L1) < 1e-9 and abs(l2 - L2) < 1e-9 and abs(ang - 160) < 1e-3
    assert np.abs(P[1] - h).max() < 1e-9                    # the measured upper limb direction is kept


def test_root_cone_rotates_the_limb_back():
    down = np.array([0.0, 0.0, -1.0])
    h = L1 * np.array([0.0, -np.sin(np.radians(150)), -np.cos(np.radians(150))])   # 150° from down
    e = h + L2 * h / L1
    P = limb(h, e)
    solve_limb(P, 0, 1, 2, L1, L2, HMAX, np.radians(120), down, h.copy(), True)
    up = P[1] / np.linalg.norm(P[1])
    assert abs(np.degrees(np.arccos(up @ down)) - 120) < 1e-6
    assert abs(np.linalg.norm(P[2] - P[1]) - L2) < 1e-9


def test_bone_lengths_median_is_robust_and_freezes():
    rng = np.random.default_rng(1)
    X0 = motion(rng, T=1)[0]
    pairs = constraint_pairs()
    true = np.array([np.linalg.norm(X0[b] - X0[a]) if a >= 0 else np.nan for a, b in pairs])
    bl = BoneLengths(pairs, n=21)
    good = np.ones(16, bool)
    for k in range(30):
        X = X0 + rng.normal(0, 0.003, X0.shape)
        if k % 5 == 0:
            X[JI["l_hand"]] += 0.3                           # gross outliers in 1 of 5 frames
        L = bl.update(X, good)
    assert bl.frozen and np.nanmax(np.abs(L - true)) < 0.004
    frozen = L.copy()
    bl.update(X0 + 1.0 * np.arange(16)[:, None], good)       # held fixed now
    assert np.array_equal(bl.lengths, frozen, equal_nan=True)
    bl.reset()
    assert np.isnan(bl.lengths).all() and not bl.frozen


def test_one_view_joint_is_placed_on_its_ray_at_bone_length():
    rng = np.random.default_rng(2)
    cams = make_cams(2)
    X = motion(rng, T=1)[0]
    xn = undistort_views(cams, observe(cams, X, rng, sigma=0.0))
    o, d = view_rays(cams, xn)
    pairs = constraint_pairs()
    lengths = np.array([np.linalg.norm(X[b] - X[a]) if a >= 0 else np.nan for a, b in pairs])
    j = JI["l_hand"]
    P = X.copy()
    P[j] = np.nan
    kind = np.zeros(16, np.int64)
    kind[j] = 1
    ray_o = np.tile(o[0], (16, 1))
    pred = X + 0.02                                          # a rough prediction picks the right cut
    init_one_view(P, kind, ray_o, d[0], lengths, pairs, pred, 0.005, 0.03)
    q = P[j] - o[0]
    assert np.linalg.norm(q - (q @ d[0, j]) * d[0, j]) < 1e-9             # on the ray
    elbow = X[JI["l_elbow"]]
    assert abs(np.linalg.norm(P[j] - elbow) - lengths[j]) < 2e-3          # bone length kept
    # the other cut of the ray with the elbow sphere is far; we are at the true one
    b = d[0, j] @ (o[0] - elbow)
    cuts = -b + np.array([-1, 1]) * np.sqrt(b * b - (np.sum((o[0] - elbow) ** 2) - lengths[j] ** 2))
    other = o[0] + cuts[np.argmax(np.abs(cuts - (X[j] - o[0]) @ d[0, j]))] * d[0, j]
    assert np.linalg.norm(P[j] - X[j]) < 5e-3 < 0.03 < np.linalg.norm(other - X[j])
    # no prediction and no neighbour with a known position: nothing fixes the depth → missing
    kind2 = np.zeros(16, np.int64)
    kind2[j], kind2[JI["l_elbow"]] = 1, 3
    P2 = X.copy()
    init_one_view(P2, kind2, ray_o, d[0], lengths, pairs, np.full((16, 3), np.nan), 0.005, 0.03)
    assert kind2[j] == 3


def _run(cams, X, uv, params=None, stats=None):
    pe = PoseEstimator(cams, params=params, stats=stats)
    return pe, [pe.update(uv[k], stamp_ns=k, frame_index=k) for k in range(len(X))]


@pytest.fixture(scope="module")
def session():
    rng = np.random.default_rng(3)
    cams = make_cams(2)
    X = motion(rng, T=90)
    return cams, X, rng


def test_ik_beats_raw_dlt_and_keeps_bones_and_hinges(session):
    cams, X, rng = session
    uv = observe(cams, X, rng, sigma=0.4)
    pe, out = _run(cams, X, uv)
    J = np.stack([o.joints for o in out]).astype(float)
    raw = np.stack([triangulate_pixels(cams, uv[k])[0] for k in range(len(X))])
    mpjpe_ik = np.linalg.norm(J - X, axis=2).mean()
    mpjpe_raw = np.linalg.norm(raw - X, axis=2).mean()
    assert mpjpe_ik < mpjpe_raw and mpjpe_ik < 0.010
    assert all(o.flags.max() == FLAG_TRIANGULATED and o.valid.all() for o in out)
    assert pe.bones.frozen
    after = J[pe.params.n_length_frames:]
    bone = np.stack([np.linalg.norm(after[:, c] - after[:, p], axis=1) for p, c in BONES], 1)
    assert bone.std(0).max() < 0.002
    ang = hinge_angles(J)
    assert np.all((ang >= 0) & (ang <= 160 + 1e-3))
    assert np.all(np.isfinite([o.reproj_px for o in out])) and np.median([o.reproj_px for o in out]) < 1.0


def test_dropouts_are_filled_and_flagged(session):
    cams, X, rng = session
    uv = observe(cams, X, rng, sigma=0.4, dropout=0.2)
    stats = Counter()                                       # a node passes its ctx.stats (the heartbeat's)
    pe, out = _run(cams, X, uv, stats=stats)
    J = np.stack([o.joints for o in out]).astype(float)
    valid = np.stack([o.valid for o in out])
    flags = np.stack([o.flags for o in out])
    assert pe.stats is stats and all(stats[f"flag_{k}"] == (flags == k).sum() for k in range(4))
    seen = np.isfinite(uv[..., 0]).sum(1)                   # (T, J) views per joint
    assert np.all(seen[flags == FLAG_ONE_VIEW] == 1) and np.all(flags[seen == 2] == FLAG_TRIANGULATED)
    # one-view joints are filled except when nothing fixes their depth (first frames only)
    assert np.all((flags[5:] == FLAG_ONE_VIEW) == (seen[5:] == 1))
    assert np.all(flags[(seen == 0) & valid] == FLAG_PREDICTED)
    assert valid.mean() >= 0.99
    err = np.linalg.norm(J - X, axis=2)
    assert np.nanmean(err[valid]) < 0.020
    ang = hinge_angles(J)
    assert np.all((ang[np.isfinite(ang)] >= 0) & (ang[np.isfinite(ang)] <= 160 + 1e-3))
    # one-view joints stay (near) their camera's ray
    xn = undistort_views(cams, uv[40])
    o, d = view_rays(cams, xn)
    for j in np.flatnonzero(flags[40] == FLAG_ONE_VIEW):
        v = int(np.flatnonzero(np.isfinite(xn[:, j, 0]))[0])
        q = J[40, j] - o[v]
        assert np.linalg.norm(q - (q @ d[v, j]) * d[v, j]) < 0.01


def test_long_unseen_joint_becomes_missing_and_reset_forgets(session):
    cams, X, rng = session
    uv = observe(cams, X[:40], rng, sigma=0.4)
    uv[10:, :, JI["r_hand"]] = np.nan
    pe, out = _run(cams, X[:40], uv, IKParams(max_predict=5))
    assert out[12].flags[JI["r_hand"]] == FLAG_PREDICTED and out[12].valid[JI["r_hand"]]
    assert not out[30].valid[JI["r_hand"]] and np.isnan(out[30].joints[JI["r_hand"]]).all()
    pe.reset()
    assert np.isnan(pe.bones.lengths).all() and np.isnan(pe.last).all()


def test_never_seen_pelvis_falls_back_to_its_anchor(session):
    cams, X, rng = session
    uv = observe(cams, X[:20], rng, sigma=0.3)
    uv[:, :, JI["pelvis"]] = np.nan
    _, out = _run(cams, X[:20], uv)
    mid = 0.5 * (X[:20, JI["l_hip"]] + X[:20, JI["r_hip"]])
    anchor = mid + ANCHOR_ALPHA[0] * (X[:20, JI["chest"]] - mid)      # never measured: default α
    P = np.stack([o.joints[JI["pelvis"]] for o in out])
    assert all(o.flags[JI["pelvis"]] == FLAG_PREDICTED and o.valid[JI["pelvis"]] for o in out)
    assert np.abs(P - anchor).max() < 0.01


def test_anchor_ratio_is_learned_when_measured():
    rng = np.random.default_rng(9)
    X = motion(rng, T=40)
    X[:, JI["pelvis"], 2] += 0.03            # a pelvis higher than the default proportion
    ar = AnchorRatios(n=10)
    for k in range(40):
        ar.update(X[k], np.ones(16, bool))
    mid = 0.5 * (X[:10, JI["l_hip"]] + X[:10, JI["r_hip"]])
    v = X[:10, JI["chest"]] - mid
    a = ((X[:10, JI["pelvis"]] - mid) * v).sum(1) / (v * v).sum(1)
    assert abs(ar.alpha[0] - np.median(a)) < 1e-9 and abs(ar.alpha[0] - ANCHOR_ALPHA[0]) > 0.01


def test_never_measured_bone_takes_weak_samples_and_everything_freezes():
    rng = np.random.default_rng(4)
    X0 = motion(rng, T=1)[0]
    bl = BoneLengths(constraint_pairs(), n=50, min_samples=3, max_frames=10)
    good = np.ones(16, bool)
    good[JI["pelvis"]] = False                                # the pelvis is never triangulated
    for _ in range(12):
        X = X0 + rng.normal(0, 0.002, X0.shape)
        bl.update(X, good)
        bl.update_weak(X0, np.ones(16, bool))                 # corrected (anchored) joints
    c = JI["chest"]                                           # bone pelvis → chest
    assert abs(bl.lengths[c] - np.linalg.norm(X0[c] - X0[0])) < 1e-9
    assert bl.frozen and bl.count[JI["l_hand"]] == 10         # closed at max_frames
    before = bl.lengths.copy()
    bl.update(X0 * 2, good)
    assert np.array_equal(before, bl.lengths, equal_nan=True)


def test_long_missing_hip_is_placed_beside_the_other_hip(session):
    cams, X, rng = session
    uv = observe(cams, X[:60], rng, sigma=0.3)
    uv[30:, :, JI["r_hip"]] = np.nan                         # gone for good after frame 30
    _, out = _run(cams, X[:60], uv, IKParams(max_predict=5))
    last = out[-1]
    assert last.flags[JI["r_hip"]] == FLAG_PREDICTED and last.valid[JI["r_hip"]]
    assert np.linalg.norm(last.joints[JI["r_hip"]] - X[59, JI["r_hip"]]) < 0.03


def test_proportion_prior_fills_unmeasured_bones():
    from streamer.pose.bones import nominal_ratios
    rng = np.random.default_rng(5)
    X0 = motion(rng, T=1)[0]
    pairs = constraint_pairs()
    good = np.zeros(16, bool)
    good[[JI[n] for n in ("l_elbow", "l_hand", "r_elbow", "r_hand", "l_knee", "l_foot")]] = True
    off, on = BoneLengths(pairs), BoneLengths(pairs, proportions=True)
    for _ in range(3):
        off.update(X0, good), on.update(X0, good)
    nom = nominal_ratios(pairs)
    known = np.isfinite(off.lengths)
    assert known.sum() == 3 and np.isnan(off.lengths[JI["l_elbow"]])
    height = np.median(off.lengths[known] / nom[known])
    assert np.allclose(on.lengths[~known & np.isfinite(nom)], height * nom[~known & np.isfinite(nom)])
    assert np.array_equal(on.lengths[known], off.lengths[known])

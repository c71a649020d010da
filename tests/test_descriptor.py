"""Segment descriptor (streamer.segment.descriptor) against closed-form values, inside the online
segmenter, and its use by the primitives (directions the seed's features cannot tell apart)."""
import numpy as np
import pytest

from streamer.recognise.primitives import fit_limb
from streamer.segment.descriptor import DIM, LAYOUT, describe, tls_plane
from streamer.segment.segmenter import LimbSegmenter, SegmentParams

FPS = 30.0


def _arc(a0, a1, n, hinge0, hinge1):
    """Upper limb (0.3 m) swinging in the y–z plane from angle a0 to a1 (about +x, from −z),
    forearm bent by a hinge angle ramping hinge0 → hinge1 in the same plane."""
    a = np.linspace(a0, a1, n)
    h = np.linspace(hinge0, hinge1, n)
    u = np.stack([np.zeros(n), np.sin(a), -np.cos(a)], 1)
    low = np.stack([np.zeros(n), np.sin(a + h), -np.cos(a + h)], 1)
    return u, low, 0.3 * u


def test_describe_matches_closed_form():
    u, low, p = _arc(0.2, 1.4, 31, 0.1, 0.9)
    d = describe(u, low, p, FPS)
    assert d.shape == (DIM,)
    # start/end directions: mean of the first/last EDGE = 3 frames, renormalised
    a = np.linspace(0.2, 1.4, 31)
    np.testing.assert_allclose(d[LAYOUT["u_start"]], [0, np.sin(a[1]), -np.cos(a[1])], atol=1e-3)
    np.testing.assert_allclose(d[LAYOUT["u_end"]], [0, np.sin(a[-2]), -np.cos(a[-2])], atol=1e-3)
    # Σ u(t−1) × u(t) = Σ sin(Δa) x̂ ≈ (a1 − a0) x̂ : signed rotation about the motion axis
    np.testing.assert_allclose(d[LAYOUT["rotation"]], [30 * np.sin(1.2 / 30), 0, 0], atol=1e-9)
    h = np.linspace(0.1, 0.9, 31)
    np.testing.assert_allclose(d[LAYOUT["hinge"]], [h[:3].mean(), h[-3:].mean()], atol=1e-9)
    assert d[LAYOUT["duration"]][0] == pytest.approx(31 / FPS)
    l0, l1 = low[:3].mean(0), low[-3:].mean(0)
    np.testing.assert_allclose(d[LAYOUT["l_start"]], l0 / np.linalg.norm(l0), atol=1e-12)
    np.testing.assert_allclose(d[LAYOUT["l_end"]], l1 / np.linalg.norm(l1), atol=1e-12)
    # TLS plane of the points: normal ±x through the root
    np.testing.assert_allclose(np.abs(d[LAYOUT["plane"]]), [1, 0, 0, 0], atol=1e-9)
    # the reverse motion has the opposite rotation vector
    r = describe(u[::-1], low[::-1], p[::-1], FPS)
    np.testing.assert_allclose(r[LAYOUT["rotation"]], -d[LAYOUT["rotation"]], atol=1e-12)


def test_tls_plane_oracle():
    rng = np.random.default_rng(0)
    n = np.array([1.0, 2.0, -3.0]) / np.sqrt(14.0)
    b1 = np.cross(n, [1.0, 0, 0])
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(n, b1)
    pts = rng.standard_normal((50, 1)) * b1 + rng.standard_normal((50, 1)) * b2 + 0.4 * n
    pl = tls_plane(pts)
    # the largest |component| (z) is made positive: the plane comes out as (−n, +0.4)
    np.testing.assert_allclose(pl, np.append(-n, 0.4), atol=1e-9)
    assert np.isnan(tls_plane(pts[:2])).all()


def test_segmenter_emits_descriptors_of_its_own_frames():
    """Left arm: rest, raise forward (flex about x), hold, lower; each closed segment's
    descriptor equals describe() of that segment's frames (computed independently)."""
    from test_segmenter import KEYS, _arm_clip
    J, _ = _arm_clip(KEYS)
    for params in (SegmentParams(), SegmentParams.seed()):
        ls = LimbSegmenter("left_arm", FPS, params)
        segs = []
        for t, j in enumerate(J):
            segs += ls.update(t, t, j)
        segs += ls.flush()
        assert segs and all(s.descriptor.shape == (DIM,) for s in segs)
        from streamer.skeleton import LIMBS, torso_frame
        lb = LIMBS[0]
        R = np.array([torso_frame(j) for j in J])
        up = np.einsum("tij,tj->ti", R, J[:, lb.hinge] - J[:, lb.root])
        lo = np.einsum("tij,tj->ti", R, J[:, lb.end] - J[:, lb.hinge])
        checked = 0
        for s in segs:
            a, b = s.start_frame, s.end_frame
            p = up[a:b]
            ref = describe(p / np.linalg.norm(p, axis=1, keepdims=True),
                           lo[a:b] / np.linalg.norm(lo[a:b], axis=1, keepdims=True), p, FPS)
            ok = np.isfinite(ref)
            ok[LAYOUT["plane"]] = False
            np.testing.assert_allclose(s.descriptor[ok], ref[ok], atol=2e-4)
            # the plane is defined (up to the n ↔ −n flip) only when the limb swept an arc
            if np.linalg.norm(ref[LAYOUT["rotation"]]) > 0.2:
                n0, n1 = s.descriptor[LAYOUT["plane"]][:3], ref[LAYOUT["plane"]][:3]
                assert abs(float(n0 @ n1)) == pytest.approx(1.0, abs=1e-3)
                checked += 1
        assert checked >= 3


def test_descriptor_primitives_separate_opposite_directions():
    """Same plane, same dynamics, opposite directions (e.g. bend vs bend_up): the seed's
    feature set cannot separate them, the descriptor set does."""
    rng = np.random.default_rng(3)
    planes, feats, descs, truth = [], [], [], []
    for k in range(60):
        sign = k % 2
        a0, a1 = (0.1, 1.3) if sign == 0 else (1.3, 0.1)
        u, low, p = _arc(a0 + 0.05 * rng.standard_normal(), a1 + 0.05 * rng.standard_normal(), 25, 0.2, 0.2)
        d = describe(u, low, p, FPS)
        planes.append(d[LAYOUT["plane"]] + 0.01 * rng.standard_normal(4))
        feats.append(np.array([1.0, 0.5, 2.0, 0.2]) + 0.1 * rng.standard_normal(4))
        descs.append(d)
        truth.append(sign)
    planes, feats, descs, truth = map(np.array, (planes, feats, descs, truth))
    seed = fit_limb(planes, feats, k=2, seed=0, feature_set="seed")
    desc = fit_limb(planes, feats, k=2, seed=0, descriptors=descs, feature_set="descriptor",
                    plane_fraction=0.3)

    def agreement(lp, use_desc):
        lab = np.array([lp.assign(pl, f, d if use_desc else None) for pl, f, d in zip(planes, feats, descs)])
        return max(np.mean(lab == truth), np.mean(lab != truth))
    assert agreement(desc, True) == 1.0
    assert agreement(seed, False) < 0.8
    # a descriptor model without a descriptor: no label rather than a wrong one
    assert desc.assign(planes[0], feats[0], None) == -1


def test_numba_ring_twin_matches_numpy_reference():
    from streamer.segment.descriptor import describe_ring, describe_ring_nb
    rng = np.random.default_rng(5)
    H = 64
    u = rng.standard_normal((H, 3))
    low = rng.standard_normal((H, 3))
    hu = np.concatenate([u / np.linalg.norm(u, axis=1, keepdims=True),
                         low / np.linalg.norm(low, axis=1, keepdims=True)], 1)
    hp = rng.standard_normal((H, 3))
    out = np.empty(DIM)
    for a, b in ((3, 20), (50, 80), (1, 2), (7, 9), (60, 64 + 33)):   # incl. ring wrap-around
        describe_ring_nb(hu, hp, a, b, FPS, out)
        np.testing.assert_allclose(out, describe_ring(hu, hp, a, b, FPS), atol=1e-12)

"""k-means and two-level motion primitives (seed §3.3)."""
import numpy as np
import pytest

from streamer.recognise.primitives import PrimitiveModel, fit_limb, kmeans, plane_embedding, split_counts


def blobs(rng, centres, n, sd):
    x = np.concatenate([c + sd * rng.standard_normal((n, len(c))) for c in centres])
    y = np.repeat(np.arange(len(centres)), n)
    return x, y


def purity(lab, y):
    return sum(np.bincount(y[lab == k]).max() for k in np.unique(lab)) / len(y)


def test_kmeans_recovers_separated_blobs_and_is_deterministic():
    rng = np.random.default_rng(0)
    centres = rng.uniform(-10, 10, (5, 3))
    x, y = blobs(rng, centres, 40, 0.3)
    c, lab, inertia = kmeans(x, 5, seed=3)
    assert purity(lab, y) == 1.0
    # the inertia equals the sum of squared distances to the centroids it returns
    assert inertia == pytest.approx(np.sum((x - c[lab]) ** 2))
    c2, _lab2, _ = kmeans(x, 5, seed=3)
    np.testing.assert_array_equal(c, c2)
    # k-means++ with restarts beats (or ties) a single restart
    assert inertia <= kmeans(x, 5, n_init=1, seed=11)[2] + 1e-9


def test_kmeans_more_clusters_than_points():
    c, lab, _ = kmeans(np.array([[0.0, 0], [0, 0], [1, 1]]), 5)
    assert len(c) == 2 and set(lab) == {0, 1}


def test_two_level_primitives_split_planes_then_dynamics():
    rng = np.random.default_rng(1)
    # two planes (normals x and z), inside each three dynamic regimes
    planes, feats, truth = [], [], []
    for p, n in enumerate([[1, 0, 0, 0.0], [0, 0, 1, 0.1]]):
        for r, f in enumerate([[1, 0.5, 2, 1.0], [5, 0.2, 6, 0.4], [0.5, 2, 0.5, 3]]):
            planes.append(np.array(n) + 0.02 * rng.standard_normal((30, 4)))
            feats.append(np.array(f) + 0.05 * rng.standard_normal((30, 4)))
            truth += [3 * p + r] * 30
    planes, feats, truth = np.concatenate(planes), np.concatenate(feats), np.array(truth)
    lp = fit_limb(planes, feats, k=6, seed=0)
    lp = fit_limb(planes, feats, k=6, seed=0, plane_fraction=1 / 3)
    assert lp.n_labels == 6 and len(lp.plane_centroids) == split_counts(6, 1 / 3) == 2
    lab = np.array([lp.assign(a, b) for a, b in zip(planes, feats)])
    assert purity(lab, truth) == 1.0 and len(set(lab)) == 6
    assert lp.assign(np.full(4, np.nan), feats[0]) == -1


def test_primitive_model_counts_per_limb():
    rng = np.random.default_rng(2)
    data = {name: (rng.standard_normal((60, 4)), rng.standard_normal((60, 4)))
            for name in ("left_arm", "right_arm", "left_leg", "right_leg")}
    pm = PrimitiveModel.fit(data, [10, 10, 7, 7])
    np.testing.assert_array_equal(pm.n_labels(), [10, 10, 7, 7])
    for name, (pl, ft) in data.items():
        labs = {pm.assign(name, a, b) for a, b in zip(pl, ft)}
        assert labs <= set(range(int(pm.limbs[name].n_labels)))


def test_derived_displacement_and_level2_layout():
    from streamer.recognise.primitives import derived, level_vectors, weight_vector
    from streamer.segment.descriptor import DIM, LAYOUT
    rng = np.random.default_rng(3)
    d = rng.standard_normal((6, DIM))
    # punch-like: both limb vectors start down (−z) and end forward (+x) → hand moves (+2, 0, +2)
    d[0, LAYOUT["u_start"]] = d[0, LAYOUT["l_start"]] = [0, 0, -1]
    d[0, LAYOUT["u_end"]] = d[0, LAYOUT["l_end"]] = [1, 0, 0]
    assert np.allclose(derived(d)[0], [2, 0, 2])
    assert np.allclose(derived(d[1]), d[1, 3:6] + d[1, 15:18] - d[1, 0:3] - d[1, 22:25])
    _planes, x2 = level_vectors(np.tile([0, 0, 1, 0.0], (6, 1)), rng.standard_normal((6, 4)), d, "descriptor")
    assert x2.shape[1] == len(weight_vector())
    i = x2.shape[1] - 4 - 9 - 3          # [stored groups | disp | ar (4) | plane embedding (9)]
    assert np.allclose(x2[:, i:i + 3], derived(d))
    assert np.allclose(weight_vector({"disp": 3.0})[i:i + 3], 3.0 / np.sqrt(3.0))


def test_assign_fast_path_equals_level_vectors():
    from streamer.recognise.primitives import level_vectors
    from streamer.segment.descriptor import DIM
    rng = np.random.default_rng(4)
    n = 60
    planes = np.tile([0, 0, 1, 0.0], (n, 1)) + 0.01 * rng.standard_normal((n, 4))
    feats, desc = rng.standard_normal((n, 4)), rng.standard_normal((n, DIM))
    lp = fit_limb(planes, feats, k=5, descriptors=desc, feature_set="descriptor")
    _, x2 = level_vectors(planes, feats, desc, "descriptor")
    z = lp.weights * (x2 - lp.feat_mean) / lp.feat_std
    for i in range(n):
        p = int(np.argmin(np.sum((lp.plane_centroids - plane_embedding(desc[i, 18:22])) ** 2, axis=1)))
        want = lp.offsets[p] + np.argmin(np.sum((lp.ar_centroids[p] - z[i]) ** 2, axis=1))
        assert lp.assign(planes[i], feats[i], desc[i]) == want

"""Motion primitives (seed §3.3): two-level k-means per limb, nearest-centroid labelling.

Level 1 (§3.3.1): k-means on the segment planes (a, b, c, d) (limb frame, sign-normalised),
compared through a sign-invariant embedding (:func:`plane_embedding`) → plane clusters.
Level 2 (§3.3.2): inside each plane cluster, k-means on the standardised damped-oscillation
features [β1 f1 β2 f2]. Every level-2 cluster is one primitive label.

Split of a limb's primitive count K between the levels (our choice; the seed only gives K):
``n_planes = round(K · plane_fraction)`` plane clusters (default 0.7: arms 10 → 7, legs
7 → 5; measured on synthetic data, where the segment planes carry far more class
information than the AR features — see tools/reports/seed_table.md), and the
remaining K − n_planes extra sub-clusters go one at a time to the plane cluster whose current
AR clustering would gain most in within-cluster sum of squares (greedy), every plane
cluster getting ≥ 1. Total = K exactly whenever there are at least K distinct segments.

Feature sets (``feature_set``): ``"seed"`` = the seed's method as written (level 1 on the
emitted plane, level 2 on [β1 f1 β2 f2]); ``"descriptor"`` (default) = level 1 on the plane
refitted on the segment's own frames (:mod:`streamer.segment.descriptor`), level 2 on the
standardised, group-weighted [descriptor kinematics | β1 f1 β2 f2] (:data:`DEFAULT_WEIGHTS`;
each group's weight is spread over its dimensions, w/√dim, so a 3-vector counts like a scalar;
the refitted plane's embedding is a level-2 group too, weight 0 by default — measured no gain).
Derived group ``disp`` (:func:`derived`, not stored in the descriptor): the end effector's
displacement start → end in the limb frame, (u_end + l_end) − (u_start + l_start); it
separates punch (forward) from uppercut (upward) — weight 1.5 chosen on validation seeds
1000/2000/3000 (protocol (a), mean of the 12 cells, with HMM symbol-noise channel ε = 0.05:
weight 0 → 93.34 %, 1 → 93.92 %, 1.5 → 93.86 %, 2 → 93.63 %; mean of the n = 20 cells
94.80 / 95.14 / 96.36 / 95.86 %).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from streamer.segment.descriptor import DIM, LAYOUT
from streamer.skeleton import LIMB_NAMES

#: share of a limb's primitive count given to plane clusters (measured, see module docstring)
PLANE_FRACTION = 0.7
#: the same with the descriptor feature set, whose level 2 separates what the planes cannot
#: (validation seed 1000, units given, mean of cells 10/10/7/7 n=20, 5/5/3/3 n=20, 7/7/5/5 n=5,
#: 15/15/10/10 n=10: 0.4 → 87.4 %, 0.3 → 89.3 %, 0.2 → 93.4 %, 0.1 → 94.3 %, 0 → 94.3 %): the
#: plane level is kept but gets round(0.1·K) ≥ 1 clusters (one for K < 15)
DESCRIPTOR_PLANE_FRACTION = 0.1


def default_plane_fraction(feature_set: str) -> float:
    return DESCRIPTOR_PLANE_FRACTION if feature_set == "descriptor" else PLANE_FRACTION


def _kmeanspp(x: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    c = [x[rng.integers(len(x))]]
    d2 = np.sum((x - c[0]) ** 2, axis=1)
    for _ in range(1, k):
        tot = d2.sum()
        i = rng.integers(len(x)) if tot <= 0 else rng.choice(len(x), p=d2 / tot)
        c.append(x[i])
        d2 = np.minimum(d2, np.sum((x - x[i]) ** 2, axis=1))
    return np.array(c)


def _assign(x: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.sum((x[:, None, :] - c[None, :, :]) ** 2, axis=2)
    lab = np.argmin(d, axis=1)
    return lab, d[np.arange(len(x)), lab]


def kmeans(x: np.ndarray, k: int, n_init: int = 8, n_iter: int = 100, seed: int = 0
           ) -> tuple[np.ndarray, np.ndarray, float]:
    """Lloyd's k-means with k-means++ seeding and ``n_init`` restarts (deterministic by seed).

    Parameters
    ----------
    x : (n, d) float; k : number of clusters (clipped to the number of distinct rows).

    Returns
    -------
    centroids (k', d), labels (n,), inertia (sum of squared distances).
    """
    x = np.asarray(x, np.float64)
    if len(x) == 0:
        raise ValueError("kmeans of no points")
    k = int(max(1, min(k, len(np.unique(x, axis=0)))))
    rng = np.random.default_rng(seed)
    best = (None, None, np.inf)
    for _ in range(max(1, n_init)):
        c = _kmeanspp(x, k, rng)
        lab = np.full(len(x), -1)
        for _ in range(n_iter):
            new, dist = _assign(x, c)
            if np.array_equal(new, lab):
                break
            lab = new
            for j in range(k):
                members = x[lab == j]
                if len(members):
                    c[j] = members.mean(axis=0)
                else:  # empty cluster: re-seed at the worst-fit point
                    c[j] = x[np.argmax(dist)]
        lab, dist = _assign(x, c)
        if dist.sum() < best[2]:
            best = (c.copy(), lab, float(dist.sum()))
    return best  # type: ignore[return-value]


def split_counts(k: int, plane_fraction: float = PLANE_FRACTION) -> int:
    """Number of plane clusters for a limb with ``k`` primitives (see module docstring)."""
    return max(1, min(k, int(round(k * plane_fraction))))


_IU0, _IU1 = np.triu_indices(3)


def plane_embedding(plane: np.ndarray) -> np.ndarray:
    """Sign-invariant embedding of planes (a, b, c, d), unit normal n: [n nᵀ (upper), d·n] (9,).

    n and −n (with d and −d) are one plane; the segmenter's sign normalisation can still flip
    near its tie, so clustering compares n nᵀ (the normal's axis) and d·n (the foot of the
    perpendicular from the limb root), both unchanged under the flip.
    """
    p = np.asarray(plane, np.float64)
    n = p[..., :3]
    outer = (n[..., :, None] * n[..., None, :])[..., _IU0, _IU1]
    return np.concatenate([outer, p[..., 3:4] * n], axis=-1)


#: level-2 groups (descriptor slices + the seed's AR features) and their default weights,
#: chosen on validation data, never on test data: the seed-table validation split
#: (tools/reproduce_seed_table.py --seed 1000) and, for hinge = 3 (was 1: punch and uppercut,
#: a straight vs a bent elbow, shared primitives), 16 continuous skeleton sessions of other seeds
#: × 6 training seeds: unit accuracy 0.946 → 0.997 (punch → uppercut errors 32 → 0)
GROUPS = ("u_start", "u_end", "u_mean", "hinge", "rotation", "duration", "l_end", "l_start", "disp", "ar",
          "plane")
DEFAULT_WEIGHTS = {"u_start": 1.0, "u_end": 1.0, "u_mean": 1.0, "hinge": 3.0, "rotation": 1.0,
                   "duration": 0.5, "l_end": 1.0, "l_start": 0.5, "disp": 1.5, "ar": 0.5, "plane": 0.0}
#: derived (not stored) groups, computed from the descriptor by :func:`derived`
DERIVED = ("disp",)
FEATURE_SETS = ("seed", "descriptor")


def _group_slices() -> list[tuple[str, slice]]:
    return [(g, LAYOUT[g]) for g in GROUPS if g not in ("ar", "plane") + DERIVED]


def derived(d: np.ndarray) -> np.ndarray:
    """Derived level-2 group "disp" (…, 3): the end effector's displacement start → end in
    the limb frame, in (equal) limb-segment lengths: (u_end + l_end) − (u_start + l_start)."""
    return (d[..., LAYOUT["u_end"]] + d[..., LAYOUT["l_end"]]
            - d[..., LAYOUT["u_start"]] - d[..., LAYOUT["l_start"]])


def weight_vector(weights: dict | None = None) -> np.ndarray:
    """Per-dimension level-2 weights (descriptor feature set), w_group/√dim."""
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    out = []
    for g, sl in _group_slices():
        d = sl.stop - sl.start
        out += [w[g] / np.sqrt(d)] * d
    out += [w["disp"] / np.sqrt(3.0)] * 3
    return np.array(out + [w["ar"] / 2.0] * 4 + [w["plane"] / 3.0] * 9)


def level_vectors(planes: np.ndarray, features: np.ndarray, descriptors: np.ndarray | None,
                  feature_set: str) -> tuple[np.ndarray, np.ndarray]:
    """(plane (n, 4) for level 1, raw level-2 vectors (n, d2)) of segments."""
    planes = np.atleast_2d(np.asarray(planes, np.float64))
    feats = np.atleast_2d(np.asarray(features, np.float64))
    if feature_set == "seed":
        return planes, feats
    if feature_set != "descriptor":
        raise ValueError(f"unknown feature set {feature_set!r} (one of {FEATURE_SETS})")
    d = np.asarray(descriptors, np.float64).reshape(len(planes), -1) if descriptors is not None else None
    if d is None or d.shape[1] < DIM:
        return planes, np.full((len(planes), len(weight_vector())), np.nan)
    pl = d[:, LAYOUT["plane"]]
    pl = np.where(np.all(np.isfinite(pl), 1, keepdims=True), pl, planes)
    x2 = np.concatenate([d[:, sl] for _, sl in _group_slices()] + [derived(d), feats, plane_embedding(pl)],
                        axis=1)
    return pl, x2


_PLANE = LAYOUT["plane"]
_L2_IDX = np.concatenate([np.arange(sl.start, sl.stop) for _, sl in _group_slices()])


@dataclass
class LimbPrimitives:
    """One limb's primitives: plane centroids and, per plane cluster, AR centroids."""

    plane_centroids: np.ndarray          # (P, 9) in plane_embedding space
    feat_mean: np.ndarray                # (4,)
    feat_std: np.ndarray                 # (4,)
    ar_centroids: list[np.ndarray]       # P arrays (k_p, 4), standardised feature space
    offsets: np.ndarray = field(default=None)  # (P,) first label of each plane cluster
    feature_set: str = "seed"
    weights: np.ndarray = field(default=None)  # (d2,) level-2 weights (applied after standardising)

    def __post_init__(self):
        if self.weights is None:
            self.weights = np.ones(len(self.feat_mean))
        if self.offsets is None:
            self.offsets = np.cumsum([0] + [len(a) for a in self.ar_centroids[:-1]]).astype(np.int64)

    @property
    def n_labels(self) -> int:
        return int(sum(len(a) for a in self.ar_centroids))

    def assign(self, plane: np.ndarray, features: np.ndarray, descriptor: np.ndarray | None = None) -> int:
        if self.feature_set == "descriptor":   # fast path of level_vectors for one segment
            if descriptor is None or len(descriptor) < DIM:
                return -1
            d = np.asarray(descriptor, np.float64)
            pl = d[_PLANE]
            if not np.isfinite(pl).all():
                pl = np.asarray(plane, np.float64)
            f = np.concatenate((d[_L2_IDX], derived(d), np.asarray(features, np.float64), plane_embedding(pl)))
            plane = pl
        else:
            plane, f = np.asarray(plane, np.float64), np.asarray(features, np.float64)
        if not (np.isfinite(plane).all() and np.isfinite(f).all()):
            return -1
        p = int(np.argmin(np.sum((self.plane_centroids - plane_embedding(plane)) ** 2, axis=1)))
        z = self.weights * (f - self.feat_mean) / self.feat_std
        a = self.ar_centroids[p]
        return int(self.offsets[p] + np.argmin(np.sum((a - z) ** 2, axis=1)))


def fit_limb(planes: np.ndarray, features: np.ndarray, k: int, seed: int = 0,
             plane_fraction: float = PLANE_FRACTION, descriptors: np.ndarray | None = None,
             feature_set: str = "seed", weights: dict | None = None) -> LimbPrimitives:
    """Two-level clustering of one limb's training segments (n, 4) planes, (n, 4) features
    and, for ``feature_set="descriptor"``, (n, DIM) descriptors."""
    planes, feats = level_vectors(planes, features, descriptors, feature_set)
    w = weight_vector(weights) if feature_set == "descriptor" else np.ones(feats.shape[1])
    ok = np.all(np.isfinite(planes), 1) & np.all(np.isfinite(feats), 1)
    planes, feats = planes[ok], feats[ok]
    if len(planes) == 0:
        raise ValueError("no finite training segments for this limb")
    mean = feats.mean(axis=0)
    std = feats.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    z = w * (feats - mean) / std
    pc, plab, _ = kmeans(plane_embedding(planes), split_counts(k, plane_fraction), seed=seed)
    groups = [z[plab == p] for p in range(len(pc))]
    counts = [1] * len(pc)
    fits = [kmeans(g, 1, seed=seed) for g in groups]
    # greedily hand out the remaining sub-clusters where they reduce the inertia most
    for _ in range(max(0, k - len(pc))):
        gains = []
        for p, g in enumerate(groups):
            if counts[p] >= len(np.unique(g, axis=0)):
                gains.append((-np.inf, None))
                continue
            cand = kmeans(g, counts[p] + 1, seed=seed + p)
            gains.append((fits[p][2] - cand[2], cand))
        p = int(np.argmax([g[0] for g in gains]))
        if gains[p][1] is None:
            break
        counts[p] += 1
        fits[p] = gains[p][1]
    return LimbPrimitives(pc, mean, std, [f[0] for f in fits], feature_set=feature_set, weights=w)


class PrimitiveModel:
    """Primitives of all four limbs; ``assign(limb, plane, features) -> label``."""

    def __init__(self, limbs: dict[str, LimbPrimitives]):
        self.limbs = dict(limbs)

    def assign(self, limb_name: str, plane: np.ndarray, features: np.ndarray,
               descriptor: np.ndarray | None = None) -> int:
        """Nearest-centroid primitive label of one segment (−1 if its features are not finite)."""
        return self.limbs[limb_name].assign(plane, features, descriptor)

    def n_labels(self) -> np.ndarray:
        """(4,) int64 label count per limb, in :data:`LIMB_NAMES` order."""
        return np.array([self.limbs[n].n_labels for n in LIMB_NAMES], np.int64)

    @classmethod
    def fit(cls, data: dict[str, tuple[np.ndarray, ...]], clusters: dict[str, int] | list[int],
            seed: int = 0, plane_fraction: float = PLANE_FRACTION, feature_set: str = "seed",
            weights: dict | None = None) -> PrimitiveModel:
        """``data[limb] = (planes (n,4), features (n,4)[, descriptors (n, DIM)])``; ``clusters``
        per limb (dict or LIMB_NAMES order)."""
        if not isinstance(clusters, dict):
            clusters = dict(zip(LIMB_NAMES, clusters))
        return cls({name: fit_limb(*data[name][:2], k=int(clusters[name]), seed=seed + i,
                                   plane_fraction=plane_fraction,
                                   descriptors=data[name][2] if len(data[name]) > 2 else None,
                                   feature_set=feature_set, weights=weights)
                    for i, name in enumerate(LIMB_NAMES)})

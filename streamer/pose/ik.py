"""IK correction of triangulated joints (seed 3.1, DESIGN §4.2).

Per frame, every joint is in one of four states (:mod:`streamer.messages` ``FLAG_*``):
triangulated (≥ 2 views), one view (a ray), predicted (unseen: constant velocity, decaying),
missing (unseen for too long). The correction, all kernels ``@njit``:

1. one-view joints start on their ray at the depth that best keeps the bones to known
   neighbours at their lengths, near the prediction (:func:`init_one_view`);
   the pelvis and the thorax are fitted as rigid bodies (:mod:`streamer.pose.ikfill`, called by
   :class:`streamer.pose.estimator.PoseEstimator` between step 1 and :func:`correct` with ``placed``);
   unseen torso joints not covered by that fall back to anchors (the pelvis from hips and
   chest without the fit, neck from shoulders and head, a long-missing hip beside the other
   one; :data:`streamer.pose.bones.ANCHORS`);
2. all bones (and the shoulder/hip girdles) are pulled to their lengths by Gauss-Seidel
   sweeps of weighted constraint projection (:func:`project_bones`):
   triangulated joints yield by their reprojection error, one-view joints slide along their
   ray and predicted ones move freely — a near least-squares fit to the measurements;
3. torso/head joints keep their bone lengths exactly (projected along the bone from the
   pelvis outward; a joint better measured than its parent is left where the sweeps put it);
4. per limb (:func:`solve_limb`): when the hinge was not triangulated, the reach root→end is
   clamped to [r_min, l1 + l2] (r_min from the hinge limit) and the hinge put on the circle
   where the spheres |h − root| = l1 and |h − end| = l2 meet, at the point nearest the
   one-view or predicted middle joint (the seed's step); a triangulated hinge keeps its
   measured bone directions at exact lengths instead (the circle is ill-conditioned near a
   straight limb). Then hinge flexion is limited to 0…hinge_max and the upper limb kept
   inside its root cone about the torso's down axis;
5. a torso joint no better measured than both of its neighbours (neck, a shoulder, a hip)
   goes on their two-sphere circle, so its two bones keep their lengths too.

Bone lengths come from a running median over the first ``n_length_frames`` good frames,
then are held fixed (:class:`streamer.pose.bones.BoneLengths`; ``reset()`` re-estimates). The
per-frame state (prediction, flags) lives in :class:`streamer.pose.estimator.PoseEstimator`.

The kernels of steps 1 and 4–5 live in :mod:`streamer.pose.oneview` and
:mod:`streamer.pose.limbik` (numba's cache is keyed by all kernel sources, see
:func:`streamer.configure_kernel_cache`, so a callee's edit recompiles :func:`correct`).
Joint states are the ``FLAG_*`` of :mod:`streamer.messages`, ordered by certainty
(triangulated < one view < predicted < missing): ``kind[a] <= kind[b]`` reads "a is at least
as well measured as b".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from streamer.config import dataclass_from_dict
from streamer.messages import FLAG_MISSING, FLAG_ONE_VIEW, FLAG_PREDICTED, FLAG_TRIANGULATED
from streamer.pose.limbik import on_circle, set_length, solve_limb, torso_down
from streamer.pose.oneview import init_one_view
from streamer.skeleton import LIMBS


@dataclass(frozen=True)
class IKParams:
    """Tunables of the correction (angles in degrees, lengths in metres)."""

    n_length_frames: int = 30       # good samples per bone for the length median, then frozen
    min_length_samples: int = 3     # a bone is constrained once it has this many samples
    length_max_frames: int = 90     # rarely measured bones stop collecting after this many frames
    proportion_prior: bool = False  # unmeasured bones get anthropometric lengths (more joints valid, rougher)
    max_reproj_px: float = 4.0      # triangulated joints above this RMS are outliers (→ predicted)
    hinge_max_deg: float = 160.0    # hinge flexion range 0 … hinge_max_deg
    arm_cone_deg: float = 180.0     # upper arm within this angle of the torso's down axis
    leg_cone_deg: float = 150.0     # thigh within this angle of the torso's down axis (hip flexion ≤ 150°)
    max_predict: int = 15           # frames a joint may be predicted before it is missing
    velocity_decay: float = 0.6     # predicted velocity factor per unseen frame
    iterations: int = 30            # constraint-projection sweeps
    predicted_mobility: float = 1000.0  # inverse weight of predicted joints in the sweeps
    one_view_mobility: float = 1000.0  # inverse weight of one-view joints (they slide on their ray)
    reproj_scale_px: float = 0.3     # triangulated joints: mobility 1 + (reproj / this)²
    one_view_bone_sd: float = 0.005   # m, bone-length term of the one-view depth fit
    one_view_pred_sd: float = 0.03    # m, prediction term of the one-view depth fit
    pelvis_fit: bool = True           # pelvis + hips as one rigid body (streamer.pose.ikfill)
    fit_min_constraints: int = 3      # a rigid body held by this many (point 3, ray 2, bone 1) keeps its
                                      # unseen joints valid and refreshes its velocity
    fitted_mobility: float = 1000.0   # inverse weight of fitted (unseen) torso joints in the sweeps
    thorax_fit: bool = True           # chest, neck, shoulders as one rigid body (streamer.pose.ikfill)
    fit_one_view: bool = True         # one-view joints of a fitted body go to their ray's point nearest the fit
    pelvis_follow_turn: float = 0.5   # predicted pelvis turns (about z) this share of the thorax's turn
    pelvis_follow_move: float = 0.5   # … and moves this share of the chest's displacement (the rest: own velocity)

    @classmethod
    def from_dict(cls, d: dict) -> IKParams:
        """From a config table (the pose node's ``ik``): unknown keys, wrong types and values out
        of range → ConfigError naming them."""
        return dataclass_from_dict(cls, d, "ik param", {
            "hinge_max_deg": (0, 180), "arm_cone_deg": (0, 180), "leg_cone_deg": (0, 180),
            "pelvis_follow_turn": (0, 1), "pelvis_follow_move": (0, 1), "velocity_decay": (0, 1),
            "n_length_frames": (1, 1e6), "min_length_samples": (1, 1e6), "iterations": (0, 10_000)})


@njit(cache=True)
def project_bones(P, kind, ray_d, lengths, pairs, iterations, w):
    """Gauss-Seidel sweeps pulling every length constraint (a, b) = pairs[c] to lengths[c], in place.

    Δa = w_a/(w_a + w_b)·(|d| − l)·d̂, Δb = −w_b/(w_a + w_b)·(|d| − l)·d̂ with d = b − a;
    w : (J,) mobility (inverse weight) of each joint; one-view joints move only along their
    ray (the correction projected onto it).
    """
    for _ in range(iterations):
        for k in range(pairs.shape[0]):
            p, c = pairs[k, 0], pairs[k, 1]
            if p < 0 or not np.isfinite(lengths[k]) or kind[c] == FLAG_MISSING or kind[p] == FLAG_MISSING:
                continue
            d = P[c] - P[p]
            n = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            if n < 1e-12:
                continue
            corr = (n - lengths[k]) / n * d
            wp, wc = w[p] / (w[p] + w[c]), w[c] / (w[p] + w[c])
            for j, sgn in ((p, wp), (c, -wc)):
                delta = sgn * corr
                if kind[j] == FLAG_ONE_VIEW:
                    r = ray_d[j]
                    delta = (delta[0] * r[0] + delta[1] * r[1] + delta[2] * r[2]) * r
                for i in range(3):
                    P[j, i] += delta[i]


@njit(cache=True)
def correct(P, kind, ray_o, ray_d, lengths, pairs, pred, limbs, cones, anchors, alpha, hinge_max, iterations,
            mobility, bone_sd, pred_sd, placed=False):
    """Full correction of one frame in place (steps 1–4 of the module docstring).

    pairs : (C, 2) length constraints, ``pairs[j] = (parent(j), j)`` for the J bones first;
    lengths : (C,); limbs : (L, 3) int root/hinge/end; cones : (L,) radians; mobility : (J,)
    inverse weights in the sweeps (see :func:`mobility`);
    anchors : (A, 6) int (joint, a, b, c, d, override), alpha : (A,): a joint not seen by any
    view goes to m + α (x_c − x_d), m = (x_a + x_b)/2, d = −1 meaning m (see
    :data:`streamer.pose.bones.ANCHORS`) and is flagged predicted — when it is missing (no
    prediction left) and a…d are at least predicted, or (``override``) when a…d are measured;
    placed: the one-view joints are already on their rays (:func:`init_one_view` was called).
    """
    J = P.shape[0]
    parents = pairs[:J, 0]
    if not placed:
        init_one_view(P, kind, ray_o, ray_d, lengths, pairs, pred, bone_sd, pred_sd)
    anchored = np.zeros(J, np.bool_)
    for i in range(anchors.shape[0]):
        j, a, b, c, d = anchors[i, 0], anchors[i, 1], anchors[i, 2], anchors[i, 3], anchors[i, 4]
        worst = max(max(kind[a], kind[b]), max(kind[c], kind[d] if d >= 0 else FLAG_TRIANGULATED))
        if ((kind[j] == FLAG_PREDICTED and anchors[i, 5] == 1 and worst <= FLAG_ONE_VIEW)
                or (kind[j] == FLAG_MISSING and worst <= FLAG_PREDICTED)):
            m = 0.5 * (P[a] + P[b])
            P[j] = m + alpha[i] * (P[c] - (m if d < 0 else P[d]))
            kind[j] = FLAG_PREDICTED
            anchored[j] = True
    w = mobility.copy()
    for j in range(J):
        if anchored[j]:      # anchored joints became predicted above
            w[j] = max(w[j], 1e3)
    project_bones(P, kind, ray_d, lengths, pairs, iterations, w)
    in_limb = np.zeros(J, np.bool_)
    for i in range(limbs.shape[0]):
        in_limb[limbs[i, 1]] = True
        in_limb[limbs[i, 2]] = True
    for j in range(J):
        p = parents[j]
        # exact length by moving the child, unless it is better measured than its parent
        if p >= 0 and not in_limb[j] and np.isfinite(lengths[j]) and kind[p] <= kind[j] < FLAG_MISSING:
            set_length(P, p, j, lengths[j])
    down = torso_down(P)
    for i in range(limbs.shape[0]):
        r, h, e = limbs[i, 0], limbs[i, 1], limbs[i, 2]
        l1, l2 = lengths[h], lengths[e]
        if not (np.isfinite(l1) and np.isfinite(l2)) or kind[r] == FLAG_MISSING:
            continue
        if kind[e] == FLAG_MISSING:
            if kind[h] != FLAG_MISSING:
                set_length(P, r, h, l1)
            continue
        target = P[h].copy() if kind[h] != FLAG_MISSING else pred[h].copy()
        solve_limb(P, r, h, e, l1, l2, hinge_max, cones[i], down, target, kind[h] == FLAG_TRIANGULATED,
                   kind[r] <= kind[h], kind[h] <= kind[e])
        if kind[h] == FLAG_MISSING:
            kind[h] = FLAG_PREDICTED
    # a joint no more certain than both of its neighbours (neck between chest and head, a shoulder
    # between chest and elbow, a hip between pelvis and knee) goes on their two-sphere circle
    for j in range(J):
        p = parents[j]
        if p < 0 or in_limb[j] or kind[j] in (FLAG_TRIANGULATED, FLAG_MISSING) or not np.isfinite(lengths[j]):
            continue
        c = -1
        for k in range(J):
            if parents[k] == j:
                c = k if c == -1 else -2
        if (c < 0 or kind[c] == FLAG_MISSING or kind[p] == FLAG_MISSING or max(kind[p], kind[c]) > kind[j]
                or not np.isfinite(lengths[c])):
            continue
        on_circle(P, p, j, c, lengths[j], lengths[c])


def mobility(kind: np.ndarray, reproj_px: np.ndarray, params: IKParams) -> np.ndarray:
    """Inverse weights (J,) of the joints in the bone-length sweeps.

    Triangulated: 1 + (reproj / reproj_scale)² — a joint whose views disagree (a marker partly
    covered by another card, a bad corner) yields to well-measured neighbours; one-view and
    predicted joints: ``one_view_mobility`` / ``predicted_mobility``.
    """
    r = np.nan_to_num(np.asarray(reproj_px, np.float64), nan=0.0)
    return np.where(kind == FLAG_TRIANGULATED, 1.0 + (r / params.reproj_scale_px) ** 2,
                    np.where(kind == FLAG_ONE_VIEW, params.one_view_mobility, params.predicted_mobility))


def limb_arrays(params: IKParams) -> tuple[np.ndarray, np.ndarray]:
    """(L, 3) int64 root/hinge/end indices and (L,) root-cone half-angles (rad)."""
    limbs = np.array([l.joints for l in LIMBS], np.int64)
    cones = np.radians([params.arm_cone_deg if "arm" in l.name else params.leg_cone_deg for l in LIMBS])
    return limbs, cones

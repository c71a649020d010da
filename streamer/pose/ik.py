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

All kernels stay in this one file on purpose: numba's on-disk cache of :func:`correct` does
not notice edits to kernels it calls from another module (a stale, silently wrong cache).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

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


@njit(cache=True)
def _ray_cost(o, d, s, nb, nl, n_nb, s_pred, w_bone, w_pred):
    """Cost Σ_k w_b (|o + s d − n_k| − l_k)² + w_p (s − s_pred)² and its Gauss-Newton step."""
    f, g, h = 0.0, 0.0, 0.0
    for k in range(n_nb):
        q = o + s * d - nb[k]
        n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
        r = n - nl[k]
        jac = (q[0] * d[0] + q[1] * d[1] + q[2] * d[2]) / max(n, 1e-12)
        f += w_bone * r * r
        g += w_bone * r * jac
        h += w_bone * jac * jac
    if np.isfinite(s_pred):
        f += w_pred * (s - s_pred) ** 2
        g += w_pred * (s - s_pred)
        h += w_pred
    return f, (-g / h if h > 1e-300 else 0.0)


@njit(cache=True)
def init_one_view(P, kind, ray_o, ray_d, lengths, pairs, pred, bone_sd, pred_sd):
    """Place one-view joints (kind 1) on their rays, in place (parents before children).

    The depth s along the ray minimises Σ_k ((|x(s) − n_k| − l_k)/bone_sd)² + ((s − s_pred)/pred_sd)²
    over the known neighbours n_k (the other ends of its length constraints: triangulated or
    already placed) with lengths l_k, started from the best sphere intersection and refined by Gauss-Newton: the
    bone-length constraint decides where the ray cuts the sphere steeply, the prediction where
    it grazes it (and which of the two cuts).

    P : (J, 3) positions (NaN unknown); kind : (J,) 0 tri, 1 one-view, 2 predicted, 3 missing
    (set to 3 when nothing fixes the depth); ray_o, ray_d : (J, 3) ray origin and unit
    direction (a joint with no prediction whose only neighbour leaves two cuts > 4 cm apart is
    set to 3 too); pairs : (C, 2) joint pairs with a fixed distance (bones first; a < 0 = unused);
    lengths : (C,) their lengths (NaN unknown); pred : (J, 3).
    """
    J = P.shape[0]
    nb = np.empty((pairs.shape[0], 3))
    nl = np.empty(pairs.shape[0])
    placed = kind == 0
    w_bone, w_pred = 1.0 / (bone_sd * bone_sd), 1.0 / (pred_sd * pred_sd)
    for j in range(J):
        if kind[j] != 1:
            continue
        o, d = ray_o[j], ray_d[j]
        s_pred = np.nan
        if np.isfinite(pred[j, 0]):
            s_pred = (pred[j, 0] - o[0]) * d[0] + (pred[j, 1] - o[1]) * d[1] + (pred[j, 2] - o[2]) * d[2]
        n_nb = 0
        for c in range(pairs.shape[0]):
            a, b = pairs[c, 0], pairs[c, 1]
            other = b if a == j else (a if b == j else -1)
            if a >= 0 and other >= 0 and placed[other] and np.isfinite(lengths[c]) and np.isfinite(P[other, 0]):
                nb[n_nb], nl[n_nb] = P[other], lengths[c]
                n_nb += 1
        if n_nb == 0 and not np.isfinite(s_pred):
            kind[j] = 3
            continue
        if n_nb == 1 and not np.isfinite(s_pred):
            # one neighbour and no history: the ray cuts its sphere twice; guessing one of two
            # cuts far apart is worse than admitting the joint is missing
            oc = o - nb[0]
            b = d[0] * oc[0] + d[1] * oc[1] + d[2] * oc[2]
            disc = b * b - (oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - nl[0] * nl[0])
            if disc > 0.02 * 0.02:
                kind[j] = 3
                continue
        # candidates: the prediction and both sphere cuts (or the closest approach) per neighbour
        best_s, best_f = s_pred, np.inf
        if np.isfinite(s_pred):
            best_f = _ray_cost(o, d, s_pred, nb, nl, n_nb, s_pred, w_bone, w_pred)[0]
        for k in range(n_nb):
            oc = o - nb[k]
            b = d[0] * oc[0] + d[1] * oc[1] + d[2] * oc[2]
            disc = b * b - (oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - nl[k] * nl[k])
            r = np.sqrt(disc) if disc > 0 else 0.0
            for s in (-b - r, -b + r):
                f = _ray_cost(o, d, s, nb, nl, n_nb, s_pred, w_bone, w_pred)[0]
                if f < best_f:
                    best_s, best_f = s, f
        s = best_s
        for _ in range(6):
            s += _ray_cost(o, d, s, nb, nl, n_nb, s_pred, w_bone, w_pred)[1]
        for k in range(3):
            P[j, k] = o[k] + s * d[k]
        placed[j] = True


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
            if p < 0 or not np.isfinite(lengths[k]) or kind[c] == 3 or kind[p] == 3:
                continue
            d = P[c] - P[p]
            n = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            if n < 1e-12:
                continue
            corr = (n - lengths[k]) / n * d
            wp, wc = w[p] / (w[p] + w[c]), w[c] / (w[p] + w[c])
            for j, sgn in ((p, wp), (c, -wc)):
                delta = sgn * corr
                if kind[j] == 1:
                    r = ray_d[j]
                    delta = (delta[0] * r[0] + delta[1] * r[1] + delta[2] * r[2]) * r
                for i in range(3):
                    P[j, i] += delta[i]


@njit(cache=True)
def _set_length(P, a, b, l):
    """Move b along a→b so that |b − a| = l (no-op when degenerate)."""
    dx, dy, dz = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    if n > 1e-12:
        P[b, 0], P[b, 1], P[b, 2] = P[a, 0] + l * dx / n, P[a, 1] + l * dy / n, P[a, 2] + l * dz / n


@njit(cache=True)
def _torso_down(P):
    """Unit −z axis of the torso frame (neck → pelvis; joints 2 and 0 of JOINT_NAMES); NaN if unknown."""
    d = P[0] - P[2]
    n = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return d / n if n > 1e-9 else np.full(3, np.nan)


@njit(cache=True)
def _unit(v):
    n = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return v / n if n > 1e-12 else np.full(3, np.nan)


@njit(cache=True)
def solve_limb(P, root, hinge, end, l1, l2, hinge_max, cone, down, target, chain, move_h=True, move_e=True):
    """Seed IK for one limb, in place: hinge placement, hinge range, root cone.

    ``chain`` (the hinge was triangulated): keep the measured directions, h = root + l1·û₁,
    e = h + l2·û₂, and rotate the lower limb in the limb plane back to ``hinge_max`` if it
    flexes further; ``move_h`` / ``move_e`` False keep the hinge / end where they are (a less
    certain root or hinge must not drag a better-measured joint; the bone-length sweeps
    already brought them close). Otherwise (hinge seen by one view or predicted) the seed's
    construction:
    clamp the reach |e − root| to [r_min, l1 + l2] and put the hinge on the circle where the
    spheres |h − root| = l1 and |h − e| = l2 meet, at the point nearest ``target`` (3,) (the
    one-view or predicted middle joint). Near a straight limb that circle moves a lot for a
    small reach error, hence chain mode for measured hinges.
    hinge_max, cone : radians; down : (3,) unit cone axis (NaN = no cone).
    """
    R = P[root].copy()
    if chain:
        u1 = _unit(P[hinge] - R)
        if not np.isfinite(u1[0]):
            return
        H = R + l1 * u1 if move_h else P[hinge].copy()
        u2 = _unit(P[end] - H)
        if not np.isfinite(u2[0]):
            u2 = u1
        lo = l2
        if not move_e:
            q = P[end] - H
            lo = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
        c = min(max(u1[0] * u2[0] + u1[1] * u2[1] + u1[2] * u2[2], -1.0), 1.0)
        if np.arccos(c) > hinge_max:
            # hinge angle θ = ∠(u1, u2) > θ_max: u2 ← cos θ_max u1 + sin θ_max w, w ⊥ u1 in the plane
            w = _unit(u2 - c * u1)
            if np.isfinite(w[0]):
                lim = hinge_max * (1.0 - 1e-7)
                u2 = np.cos(lim) * u1 + np.sin(lim) * w
        E = H + lo * u2
    else:
        E = P[end].copy()
        u = E - R
        dist = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        if dist < 1e-9:
            u = target - R
            dist = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            if dist < 1e-9:
                return
        u = u / dist
        # reach limits: straight limb l1 + l2; θ ≤ θ_max ⇔ r ≥ √(l1² + l2² + 2 l1 l2 cos θ_max)
        r_max = (l1 + l2) * (1.0 - 1e-7)
        r_min = np.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * np.cos(hinge_max)) * (1.0 + 1e-7)
        r = min(max(dist, r_min), r_max)
        E = R + r * u
        # circle of the two spheres: centre R + a u, radius ρ
        a = (l1 * l1 - l2 * l2 + r * r) / (2.0 * r)
        rho = np.sqrt(max(l1 * l1 - a * a, 0.0))
        v = target - R
        v = v - (v[0] * u[0] + v[1] * u[1] + v[2] * u[2]) * u
        nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if nv < 1e-12 or not np.isfinite(nv):
            # no direction from the target: any perpendicular
            v = np.array([u[1], -u[0], 0.0]) if abs(u[2]) < 0.9 else np.array([0.0, u[2], -u[1]])
            nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        H = R + a * u + rho * v / nv
    # root cone: rotate hinge and end about the root so the upper limb is within `cone` of `down`
    if np.isfinite(down[0]) and cone < np.pi:
        up = (H - R) / l1
        c = min(max(up[0] * down[0] + up[1] * down[1] + up[2] * down[2], -1.0), 1.0)
        ang = np.arccos(c)
        if ang > cone:
            ax = np.cross(down, up)
            na = np.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
            if na > 1e-12:
                ax = ax / na
                phi = cone - ang          # rotate back by (ang − cone), Rodrigues' formula
                cs, sn = np.cos(phi), np.sin(phi)
                for X in (H, E):
                    q = X - R
                    X[:] = R + q * cs + np.cross(ax, q) * sn + ax * (ax[0] * q[0] + ax[1] * q[1] + ax[2] * q[2]) * (1 - cs)
    P[hinge] = H
    P[end] = E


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
        worst = max(max(kind[a], kind[b]), max(kind[c], kind[d] if d >= 0 else 0))
        if (kind[j] == 2 and anchors[i, 5] == 1 and worst <= 1) or (kind[j] == 3 and worst <= 2):
            m = 0.5 * (P[a] + P[b])
            P[j] = m + alpha[i] * (P[c] - (m if d < 0 else P[d]))
            kind[j] = 2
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
        if p >= 0 and not in_limb[j] and np.isfinite(lengths[j]) and kind[p] <= kind[j] < 3:
            _set_length(P, p, j, lengths[j])
    down = _torso_down(P)
    for i in range(limbs.shape[0]):
        r, h, e = limbs[i, 0], limbs[i, 1], limbs[i, 2]
        l1, l2 = lengths[h], lengths[e]
        if not (np.isfinite(l1) and np.isfinite(l2)) or kind[r] == 3:
            continue
        if kind[e] == 3:
            if kind[h] != 3:
                _set_length(P, r, h, l1)
            continue
        target = P[h].copy() if kind[h] != 3 else pred[h].copy()
        solve_limb(P, r, h, e, l1, l2, hinge_max, cones[i], down, target, kind[h] == 0,
                   kind[r] <= kind[h], kind[h] <= kind[e])
        kind[h] = kind[h] if kind[h] != 3 else 2
    # a joint no more certain than both of its neighbours (neck between chest and head, a shoulder
    # between chest and elbow, a hip between pelvis and knee) goes on their two-sphere circle
    for j in range(J):
        p = parents[j]
        if p < 0 or in_limb[j] or kind[j] == 0 or kind[j] == 3 or not np.isfinite(lengths[j]):
            continue
        c = -1
        for k in range(J):
            if parents[k] == j:
                c = k if c == -1 else -2
        if c < 0 or kind[c] == 3 or kind[p] == 3 or max(kind[p], kind[c]) > kind[j] or not np.isfinite(lengths[c]):
            continue
        _on_circle(P, p, j, c, lengths[j], lengths[c])


@njit(cache=True)
def _on_circle(P, a, j, b, la, lb):
    """Put joint j at |j − a| = la, |j − b| = lb, nearest its current position (in place).

    When the spheres do not meet, j goes on the segment a–b (or beyond b) at distance la from a.
    """
    u = P[b] - P[a]
    d = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    if d < 1e-9:
        return
    u = u / d
    if d >= la + lb or d <= abs(la - lb):
        s = la if d >= la + lb or la >= lb else -la
        P[j] = P[a] + s * u
        return
    a_ = (la * la - lb * lb + d * d) / (2.0 * d)
    rho = np.sqrt(max(la * la - a_ * a_, 0.0))
    v = P[j] - P[a]
    v = v - (v[0] * u[0] + v[1] * u[1] + v[2] * u[2]) * u
    nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if nv < 1e-12:
        return
    P[j] = P[a] + a_ * u + rho * v / nv


def mobility(kind: np.ndarray, reproj_px: np.ndarray, params: IKParams) -> np.ndarray:
    """Inverse weights (J,) of the joints in the bone-length sweeps.

    Triangulated: 1 + (reproj / reproj_scale)² — a joint whose views disagree (a marker partly
    covered by another card, a bad corner) yields to well-measured neighbours; one-view and
    predicted joints: ``one_view_mobility`` / ``predicted_mobility``.
    """
    r = np.nan_to_num(np.asarray(reproj_px, np.float64), nan=0.0)
    return np.where(kind == 0, 1.0 + (r / params.reproj_scale_px) ** 2,
                    np.where(kind == 1, params.one_view_mobility, params.predicted_mobility))


def limb_arrays(params: IKParams) -> tuple[np.ndarray, np.ndarray]:
    """(L, 3) int64 root/hinge/end indices and (L,) root-cone half-angles (rad)."""
    limbs = np.array([l.joints for l in LIMBS], np.int64)
    cones = np.radians([params.arm_cone_deg if "arm" in l.name else params.leg_cone_deg for l in LIMBS])
    return limbs, cones

"""One-view joints onto their rays (step 1 of :mod:`streamer.pose.ik`): the depth along the
ray that best keeps the bones to already placed neighbours at their lengths, near the
prediction."""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.messages import FLAG_MISSING, FLAG_ONE_VIEW, FLAG_TRIANGULATED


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
    """Place one-view joints (FLAG_ONE_VIEW) on their rays, in place (parents before children).

    The depth s along the ray minimises Σ_k ((|x(s) − n_k| − l_k)/bone_sd)² + ((s − s_pred)/pred_sd)²
    over the known neighbours n_k (the other ends of its length constraints: triangulated or
    already placed) with lengths l_k, started from the best sphere intersection and refined by Gauss-Newton: the
    bone-length constraint decides where the ray cuts the sphere steeply, the prediction where
    it grazes it (and which of the two cuts).

    P : (J, 3) positions (NaN unknown); kind : (J,) int FLAG_* (:mod:`streamer.messages`)
    (set to FLAG_MISSING when nothing fixes the depth); ray_o, ray_d : (J, 3) ray origin and unit
    direction (a joint with no prediction whose only neighbour leaves two cuts > 4 cm apart is
    set to FLAG_MISSING too); pairs : (C, 2) joint pairs with a fixed distance (bones first; a < 0 = unused);
    lengths : (C,) their lengths (NaN unknown); pred : (J, 3).
    """
    J = P.shape[0]
    nb = np.empty((pairs.shape[0], 3))
    nl = np.empty(pairs.shape[0])
    placed = kind == FLAG_TRIANGULATED
    w_bone, w_pred = 1.0 / (bone_sd * bone_sd), 1.0 / (pred_sd * pred_sd)
    for j in range(J):
        if kind[j] != FLAG_ONE_VIEW:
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
            kind[j] = FLAG_MISSING
            continue
        if n_nb == 1 and not np.isfinite(s_pred):
            # one neighbour and no history: the ray cuts its sphere twice; guessing one of two
            # cuts far apart is worse than admitting the joint is missing
            oc = o - nb[0]
            b = d[0] * oc[0] + d[1] * oc[1] + d[2] * oc[2]
            disc = b * b - (oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - nl[0] * nl[0])
            if disc > 0.02 * 0.02:
                kind[j] = FLAG_MISSING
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


"""The torso as two rigid bodies, each fitted to all the evidence there is (DESIGN §4.2).

The pelvis joint wears no marker (``compact`` layout) and the hip markers are often hidden in
one or both views (a squat hides both for up to ~1 s); the chest marker is hidden in bends.
Predicting each joint on its own by constant velocity leaves it where it was while the body
moves (hips 0.5 m off at the bottom of a squat). Two near-rigid bodies instead:

- **pelvis**: pelvis, l_hip, r_hip; template from the bone lengths (hips at (±w/2, 0, 0), the
  pelvis at (0, 0, h), h from the pelvis–hip length); neighbours chest (lower spine), knees (thighs);
- **thorax**: chest, neck, l_shoulder, r_shoulder; template = median body coordinates over the
  first frames with all four triangulated; neighbours pelvis (lower spine), head, elbows.

Body axes: x from the right hip (shoulder) to the left one, z towards the pelvis (neck), y = z × x.
:class:`RigidBody` fits the body's pose — rotation R, translation t of the template — by
Gauss-Newton on the 6 pose increments (:func:`fit_rigid`) to

- triangulated joints: the point (σ ``sd_point``),
- one-view joints: their ray (the distance of the point from the ray, σ ``sd_ray``),
- triangulated or one-view neighbours: the bone length |x − n| = l (σ ``sd_bone`` /
  ``sd_bone_one_view``),
- the prediction: R close to the last rotation (σ ``sd_rot`` per frame; the pelvis's turned by
  part of the thorax's turn about z), t close to the last translation plus a blend of its own
  decaying velocity and the chest's displacement (σ ``sd_trans`` per frame), and, for the pelvis,
  a pull of its z axis to world up (σ ``sd_up`` rad: the rotation about the hip axis is seen by
  nothing else).

:class:`streamer.pose.estimator.PoseEstimator` fits the thorax, then the pelvis (the fitted chest as a
neighbour), then the thorax again with the fitted pelvis as a neighbour when a thorax joint is
unseen. Triangulated joints stay, one-view ones go to their ray's point nearest the fit,
unseen ones take the fit (the pelvis joint always: a pelvis consistent with its hips).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from streamer.skeleton import JOINT_INDEX as _J
from streamer.skeleton import N_JOINTS

#: the rigid body's joints, in template order, and the neighbour joint each is held at a bone length from
BODY = np.array([_J["pelvis"], _J["l_hip"], _J["r_hip"]], np.int64)
NEIGHBOUR = np.array([_J["chest"], _J["l_knee"], _J["r_knee"]], np.int64)


@dataclass(frozen=True)
class RigidFitParams:
    """Standard deviations of the fit's terms (metres, radians per frame)."""

    sd_point: float = 0.003          # triangulated joint
    sd_ray: float = 0.003            # one-view joint: distance from its ray
    sd_bone: float = 0.006           # bone length to a triangulated neighbour (thigh, lower spine, …)
    sd_bone_one_view: float = 0.02   # … to a one-view (placed on its ray) neighbour
    sd_rot: float = 0.03             # rad per frame, rotation prior
    sd_trans: float = 0.03           # m per frame, translation prior (about the predicted one)
    sd_up: float = 0.1               # rad, body z axis to world up (pelvis only)
    iterations: int = 8


@njit(cache=True)
def _rodrigues(w):
    th = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / (th * th) * (K @ K)


@njit(cache=True)
def _add(H, g, Jr, r, wgt):
    """H += wgt JᵀJ, g += wgt Jᵀr for residual rows Jr (k, 6), r (k,)."""
    for a in range(Jr.shape[0]):
        for i in range(6):
            g[i] += wgt * Jr[a, i] * r[a]
            for k in range(6):
                H[i, k] += wgt * Jr[a, i] * Jr[a, k]


@njit(cache=True)
def fit_rigid(tmpl, R0, t0, t_pred, pts, pt_w, ray_o, ray_d, ray_w, nb, nb_len, nb_w, w_rot, w_trans, w_up,
              iterations):
    """Gauss-Newton fit of a rigid point set x_i = R b_i + t to point, ray and distance evidence.

    tmpl : (N, 3) body coordinates b_i; R0 (3, 3), t0 (3,): start and rotation prior (R0 is the
    predicted rotation); t_pred (3,): translation prior; pts (N, 3) measured points with weights
    pt_w (N,) (0 = none); ray_o, ray_d (N, 3) rays (unit d) with weights ray_w (N,) on the squared
    distance of x_i from its ray; nb (N, 3), nb_len (N,), nb_w (N,): (|x_i − nb_i| − nb_len_i)²;
    w_rot, w_trans: weights of |ω|² (rotation vector of R R0ᵀ) and |t − t_pred|²; w_up: weight of
    |R e_z − e_z|² (world up). Returns R (3, 3), t (3,).
    """
    N = tmpl.shape[0]
    R, t = R0.copy(), t0.copy()
    omega = np.zeros(3)
    ez = np.array([0.0, 0.0, 1.0])
    for _ in range(iterations):
        H = np.zeros((6, 6))
        g = np.zeros(6)
        for i in range(N):
            q = R @ tmpl[i]
            x = q + t
            # dx/d(δω, δt) = [−[q]×, I]
            Jx = np.zeros((3, 6))
            Jx[0, 1], Jx[0, 2] = q[2], -q[1]
            Jx[1, 0], Jx[1, 2] = -q[2], q[0]
            Jx[2, 0], Jx[2, 1] = q[1], -q[0]
            Jx[0, 3], Jx[1, 4], Jx[2, 5] = 1.0, 1.0, 1.0
            if pt_w[i] > 0:
                _add(H, g, Jx, x - pts[i], pt_w[i])
            if ray_w[i] > 0:
                d = ray_d[i]
                M = np.eye(3) - np.outer(d, d)
                _add(H, g, M @ Jx, M @ (x - ray_o[i]), ray_w[i])
            if nb_w[i] > 0:
                u = x - nb[i]
                n = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
                if n > 1e-9:
                    u = u / n
                    Jr = np.zeros((1, 6))
                    Jr[0] = u @ Jx
                    _add(H, g, Jr, np.array([n - nb_len[i]]), nb_w[i])
        for i in range(3):
            H[i, i] += w_rot
            g[i] += w_rot * omega[i]
            H[3 + i, 3 + i] += w_trans
            g[3 + i] += w_trans * (t[i] - t_pred[i])
        if w_up > 0:
            z = R[:, 2]
            Jz = np.zeros((3, 6))    # d(R e_z)/dδω = −[z]×
            Jz[0, 1], Jz[0, 2] = z[2], -z[1]
            Jz[1, 0], Jz[1, 2] = -z[2], z[0]
            Jz[2, 0], Jz[2, 1] = z[1], -z[0]
            _add(H, g, Jz, z - ez, w_up)
        step = np.linalg.solve(H, -g)
        dR = _rodrigues(step[:3])
        R = dR @ R
        t = t + step[3:]
        omega = omega + step[:3]
        if np.abs(step).max() < 1e-7:
            break
    return R, t


def body_frame(P: np.ndarray, joints: np.ndarray, pelvis: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """(R, t) of a body from joints P (J, 3): R columns = body x, y, z axes in the world, t = origin.

    pelvis: joints = (pelvis, l_hip, r_hip), x from the right hip to the left, z towards the pelvis
    (world up when unknown), origin the hip centre. Thorax: joints = (chest, neck, l_shoulder,
    r_shoulder), x from the right shoulder to the left, z towards the neck, origin the chest.
    """
    if pelvis:
        a, b, top, org = P[joints[1]], P[joints[2]], P[joints[0]], 0.5 * (P[joints[1]] + P[joints[2]])
    else:
        a, b, top, org = P[joints[2]], P[joints[3]], P[joints[1]], P[joints[0]]
    if not (np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(org).all()):
        return None
    x = a - b
    nx = np.linalg.norm(x)
    if nx < 1e-6:
        return None
    x = x / nx
    up = top - org if np.isfinite(top).all() else np.array([0.0, 0.0, 1.0])
    z = up - (up @ x) * x
    if np.linalg.norm(z) < 1e-6:
        z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    z = z / np.linalg.norm(z)
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]])   # z × x
    return np.stack([x, y, z], axis=1), org


class RigidBody:
    """Tracks one rigid body between frames and fits it each frame (module docstring).

    joints : (N,) joint indices; neighbours : (N,) joint held at a bone length from each (−1 =
    none) and bone : (N,) the index of that length in the constraint lengths; pelvis : the pelvis
    body (template from the bone lengths, world-up prior) or else the thorax (template = median
    body coordinates over the first ``n_template`` frames with all its joints triangulated).
    """

    def __init__(self, joints, neighbours, bone, pelvis: bool, params: RigidFitParams | None = None,
                 velocity_decay: float = 0.6, n_template: int = 30):
        self.joints = np.asarray(joints, np.int64)
        self.neighbours = np.asarray(neighbours, np.int64)
        self.bone = np.asarray(bone, np.int64)
        self.is_pelvis = bool(pelvis)
        self.p = params or RigidFitParams()
        self.decay = float(velocity_decay)
        self.n_template = int(n_template)
        self.reset()

    def reset(self, template: bool = True) -> None:
        """Forget the pose and velocity and (``template``) the learned template."""
        self.R: np.ndarray | None = None
        self.t = np.full(3, np.nan)
        self.v = np.zeros(3)
        if template:
            self.samples: list[np.ndarray] = []
            self.shape: np.ndarray | None = None

    def learn(self, X: np.ndarray, good: np.ndarray) -> None:
        """Collect a template sample from triangulated joints (thorax only)."""
        if self.is_pelvis or len(self.samples) >= self.n_template or not good[self.joints].all():
            return
        f = body_frame(X, self.joints, False)
        if f is not None:
            R, t = f
            self.samples.append((X[self.joints] - t) @ R)
            if len(self.samples) >= 3:
                self.shape = np.median(np.stack(self.samples), axis=0)

    def template(self, lengths: np.ndarray) -> np.ndarray | None:
        """(N, 3) body coordinates of the joints, None if unknown."""
        if not self.is_pelvis:
            return self.shape
        w = lengths[N_JOINTS + 1]                       # l_hip–r_hip (bones.EXTRA_PAIRS[1])
        lp = np.nanmean(lengths[self.joints[1:]]) if np.isfinite(lengths[self.joints[1:]]).any() else np.nan
        if not (np.isfinite(w) and np.isfinite(lp)):
            return None
        h = np.sqrt(max(lp * lp - 0.25 * w * w, 0.0))
        return np.array([[0.0, 0.0, h], [0.5 * w, 0.0, 0.0], [-0.5 * w, 0.0, 0.0]])

    def fit(self, P, kind, ray_o, ray_d, lengths, turn: float = 0.0, move=None, follow: float = 0.0):
        """Fitted (N, 3) positions and the number of strong constraints, or (None, 0) when there is
        no template or no start pose. P (J, 3) joints (triangulated, placed on their rays, predicted),
        kind (J,) their states, ray_o / ray_d (J, 3) rays of one-view joints, lengths (C,);
        turn : rad about world z added to the predicted rotation (the body turning with another);
        move : (3,) m, another body's displacement since the last frame: the predicted translation
        is the last one + ``follow`` · move + (1 − ``follow``) · velocity."""
        tmpl = self.template(lengths)
        if tmpl is None:
            return None, 0
        p = self.p
        if self.R is None:
            f = body_frame(np.where((kind == 0)[:, None], P, np.nan), self.joints, self.is_pelvis)
            if f is None:
                return None, 0
            R0, t0 = f
            t_pred = t0
        else:
            R0, t0 = self.R, self.t
            t_pred = self.t + (self.v if move is None else follow * move + (1.0 - follow) * self.v)
            if turn != 0.0:
                R0 = _rodrigues(np.array([0.0, 0.0, turn])) @ R0
        n = len(self.joints)
        pts, pt_w = np.zeros((n, 3)), np.zeros(n)
        ro, rd, ray_w = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
        nb, nb_len, nb_w = np.zeros((n, 3)), np.zeros(n), np.zeros(n)
        strong = 0
        for i, (j, k, c) in enumerate(zip(self.joints, self.neighbours, self.bone)):
            if kind[j] == 0:
                pts[i], pt_w[i] = P[j], 1.0 / p.sd_point ** 2
                strong += 3
            elif kind[j] == 1:
                ro[i], rd[i], ray_w[i] = ray_o[j], ray_d[j], 1.0 / p.sd_ray ** 2
                strong += 2
            if k >= 0 and kind[k] <= 1 and np.isfinite(lengths[c]) and np.isfinite(P[k]).all():
                nb[i], nb_len[i] = P[k], lengths[c]
                nb_w[i] = 1.0 / (p.sd_bone if kind[k] == 0 else p.sd_bone_one_view) ** 2
                strong += 1
        w_up = 1.0 / p.sd_up ** 2 if p.sd_up > 0 and self.is_pelvis else 0.0
        R, t = fit_rigid(tmpl, np.ascontiguousarray(R0), np.asarray(t0, np.float64), np.asarray(t_pred, np.float64),
                         pts, pt_w, ro, rd, ray_w, nb, nb_len, nb_w, 1.0 / p.sd_rot ** 2, 1.0 / p.sd_trans ** 2,
                         w_up, p.iterations)
        return tmpl @ R.T + t, strong

    def update(self, P: np.ndarray, good: bool) -> None:
        """Take the final joints P (J, 3) of this frame as the new pose; ``good`` = well measured
        (refresh the velocity; otherwise it decays)."""
        f = body_frame(P, self.joints, self.is_pelvis)
        if f is None:
            return
        R, t = f
        if self.R is not None and good:
            self.v = 0.5 * self.v + 0.5 * (t - self.t)
        else:
            self.v = self.decay * self.v
        self.R, self.t = R, t


def pelvis_body(params: RigidFitParams | None = None, velocity_decay: float = 0.6) -> RigidBody:
    """Pelvis, l_hip, r_hip; neighbours chest (lower spine), l_knee, r_knee (thighs)."""
    return RigidBody(BODY, NEIGHBOUR, NEIGHBOUR, True, params, velocity_decay)


THORAX = np.array([_J["chest"], _J["neck"], _J["l_shoulder"], _J["r_shoulder"]], np.int64)


#: the thorax turns fast (a bend: ~0.05 rad per frame) and its markers pin its rotation well
THORAX_FIT = RigidFitParams(sd_rot=0.3, sd_bone=0.003)


def thorax_body(params: RigidFitParams | None = None, velocity_decay: float = 0.6) -> RigidBody:
    """Chest, neck, l_shoulder, r_shoulder; neighbours pelvis (lower spine; only once the pelvis is
    fitted), head (neck), l_elbow, r_elbow (upper arms)."""
    nb = np.array([_J["pelvis"], _J["head"], _J["l_elbow"], _J["r_elbow"]], np.int64)
    bone = np.array([_J["chest"], _J["head"], _J["l_elbow"], _J["r_elbow"]], np.int64)
    return RigidBody(THORAX, nb, bone, False, params or THORAX_FIT, velocity_decay)

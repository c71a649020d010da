"""The pose stage: camera images (or 2D detections) in, one corrected 3D stick figure out.

:class:`PoseEstimator` chains :mod:`streamer.pose.markers` (2D joints), :mod:`streamer.pose.triangulate`
(undistort + DLT), :mod:`streamer.pose.ikfill` (the pelvis and the thorax as rigid bodies fitted to
points, rays and bone lengths: unseen torso joints) and :mod:`streamer.pose.ik` (bone lengths,
prediction, IK correction) and keeps the state between frames (per joint: previous position,
velocity, frames unseen; per rigid body: its last pose and velocity).
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

from streamer.errors import ConfigError
from streamer.geometry.camera import Camera
from streamer.messages import FLAG_MISSING, FLAG_ONE_VIEW, FLAG_PREDICTED, FLAG_TRIANGULATED, Joints3D
from streamer.pose.bones import ANCHORS, AnchorRatios, BoneLengths, constraint_pairs
from streamer.pose.ik import IKParams, correct, limb_arrays, mobility
from streamer.pose.ikfill import BODY, THORAX, RigidFitParams, body_frame, pelvis_body, thorax_body
from streamer.pose.markers import ArucoJointDetector, JointDetector, joints_from_detections, marker_lookup
from streamer.pose.oneview import init_one_view
from streamer.pose.triangulate import camera_arrays, triangulate, undistort_views, view_rays
from streamer.skeleton import DEFAULT_MARKER_IDS, N_JOINTS


class PoseEstimator:
    """Stateful pose stage.

    Parameters
    ----------
    cams : V ≥ 2 calibrated cameras (order = order of the images given to :meth:`update`).
    marker_ids : marker id of each joint (JOINT_NAMES order).
    params : IK tunables.
    detector : a :class:`~streamer.pose.markers.JointDetector` (default ArUco DICT_4X4_50).
    stats : the counter to increment (a node passes its ``ctx.stats``, which heartbeats carry):
        ``unknown_marker``, ``duplicate_marker``, ``outlier_joint``, ``flag_0`` … ``flag_3``
        (joints per FLAG_* state, summed over frames); a fresh Counter if None.
    """

    def __init__(self, cams: Sequence[Camera], marker_ids: Sequence[int] = DEFAULT_MARKER_IDS,
                 params: IKParams | None = None, detector: JointDetector | None = None, *,
                 stats: Counter | None = None):
        if len(cams) < 2:
            raise ConfigError(f"the pose stage needs ≥ 2 calibrated cameras, got {len(cams)}",
                              "add the second camera to the calibration file")
        self.cams = list(cams)
        self.params = params or IKParams()
        self.lookup = marker_lookup(marker_ids, N_JOINTS)
        self.detector = detector or ArucoJointDetector()
        self.Rt, self.f = camera_arrays(self.cams)
        self.pairs = constraint_pairs()
        self.anchors = AnchorRatios(n=self.params.n_length_frames)
        self.limbs, self.cones = limb_arrays(self.params)
        self.pelvis = pelvis_body(RigidFitParams(), self.params.velocity_decay)
        self.thorax = thorax_body(None, self.params.velocity_decay)
        self.no_pelvis_anchor = self.anchors.anchors[:, 0] != BODY[0]
        self.stats = stats if stats is not None else Counter()
        self.bones = BoneLengths(self.pairs, self.params.n_length_frames, self.params.min_length_samples,
                                 self.params.length_max_frames, self.params.proportion_prior)
        self.reset()

    def reset(self, bones: bool = True) -> None:
        """Forget the motion history and (``bones``) re-estimate the bone lengths."""
        if bones:
            self.bones.reset()
            self.anchors.reset()
        self.pelvis.reset(bones)
        self.thorax.reset(bones)
        self.last = np.full((N_JOINTS, 3), np.nan)
        self.vel = np.zeros((N_JOINTS, 3))
        self.unseen = np.full(N_JOINTS, 1 << 30, np.int64)

    def detect(self, images: Sequence[np.ndarray | None]) -> np.ndarray:
        """Grey images (None = camera delivered nothing) → (V, J, 2) px, NaN = unseen."""
        uv = np.full((len(self.cams), N_JOINTS, 2), np.nan)
        for v, img in enumerate(images):
            if img is None:
                continue
            ids, centres, _ = self.detector.detect(img)
            uv[v], n_unknown, n_dup = joints_from_detections(ids, centres, self.lookup, N_JOINTS)
            self.stats["unknown_marker"] += n_unknown
            self.stats["duplicate_marker"] += n_dup
        return uv

    def update(self, inputs: Sequence[np.ndarray | None] | np.ndarray, stamp_ns: int = 0,
               frame_index: int = 0) -> Joints3D:
        """One frame set → :class:`~streamer.messages.Joints3D`.

        inputs : V grey images (uint8 (H, W), None = missing) or detections (V, J, 2) px (NaN = unseen).
        """
        if isinstance(inputs, np.ndarray) and inputs.ndim == 3 and inputs.shape[1:] == (N_JOINTS, 2):
            uv = np.asarray(inputs, np.float64)
        else:
            uv = self.detect(inputs)
        if uv.shape[0] != len(self.cams):
            raise ValueError(f"got {uv.shape[0]} views for {len(self.cams)} cameras")
        xn = np.ascontiguousarray(undistort_views(self.cams, uv))
        X, reproj, n_views = triangulate(xn, self.Rt, self.f)
        return self.correct(X, reproj, n_views, xn, stamp_ns, frame_index)

    def correct(self, X, reproj, n_views, xn, stamp_ns: int, frame_index: int) -> Joints3D:
        """IK step on triangulated points X (J, 3) with their reprojection RMS and view counts."""
        p = self.params
        kind = np.where(n_views >= 2, FLAG_TRIANGULATED, np.where(n_views == 1, FLAG_ONE_VIEW, FLAG_PREDICTED)).astype(np.int64)
        outlier = (kind == FLAG_TRIANGULATED) & ~(reproj <= p.max_reproj_px)
        if outlier.any():
            self.stats["outlier_joint"] += int(outlier.sum())
            kind[outlier] = FLAG_PREDICTED
        pred = self.last + self.vel
        kind[(kind == FLAG_PREDICTED) & ((self.unseen >= p.max_predict) | ~np.isfinite(pred).all(axis=1))] = FLAG_MISSING
        lengths = self.bones.update(X, kind == FLAG_TRIANGULATED).copy()
        # a weak length (from corrected, never-measured joints) never pulls two measured joints
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        lengths[self.bones.weak_only & (a >= 0) & (kind[np.maximum(a, 0)] == FLAG_TRIANGULATED) & (kind[b] == FLAG_TRIANGULATED)] = np.nan
        alpha = self.anchors.update(X, kind == FLAG_TRIANGULATED).copy()
        origins, dirs = view_rays(self.cams, xn)
        ray_o = np.full((N_JOINTS, 3), np.nan)
        ray_d = np.full((N_JOINTS, 3), np.nan)
        for j in np.flatnonzero(kind == FLAG_ONE_VIEW):
            v = int(np.flatnonzero(np.isfinite(xn[:, j, 0]))[0])
            ray_o[j], ray_d[j] = origins[v], dirs[v, j]
        P = np.where((kind == FLAG_TRIANGULATED)[:, None], X, np.nan)
        P[kind == FLAG_PREDICTED] = pred[kind == FLAG_PREDICTED]
        init_one_view(P, kind, ray_o, ray_d, lengths, self.pairs, pred, p.one_view_bone_sd, p.one_view_pred_sd)
        mob = mobility(kind, reproj, p)
        anchors, alpha = self.anchors.anchors, alpha
        strong_t = strong = -1
        ev = kind.copy()
        turn, move = 0.0, None
        if p.thorax_fit:
            self.thorax.learn(X, kind == FLAG_TRIANGULATED)
            strong_t = self._fit_body(self.thorax, P, kind, ev, ray_o, ray_d, lengths, mob)
            if strong_t >= p.fit_min_constraints:
                turn = p.pelvis_follow_turn * self._thorax_turn(P)
                if self.thorax.R is not None:
                    move = P[THORAX[0]] - self.thorax.t       # the chest's displacement
                ev[THORAX] = np.minimum(ev[THORAX], FLAG_ONE_VIEW)    # a fitted chest is as good as a one-view one
        if p.pelvis_fit:
            strong = self._fit_body(self.pelvis, P, kind, ev, ray_o, ray_d, lengths, mob, turn, move)
            if p.thorax_fit and strong >= p.fit_min_constraints and (kind[THORAX] >= FLAG_PREDICTED).any():
                ev[BODY[0]] = FLAG_TRIANGULATED   # second thorax pass: the chest also held at the lower spine from the pelvis
                ev[THORAX] = kind[THORAX]
                strong_t = self._fit_body(self.thorax, P, kind, ev, ray_o, ray_d, lengths, mob)
        if strong >= 0:
            anchors, alpha = anchors[self.no_pelvis_anchor], alpha[self.no_pelvis_anchor]
            self._knee_targets(P, kind, pred)
        correct(P, kind, ray_o, ray_d, lengths, self.pairs, pred, self.limbs, self.cones, anchors, alpha,
                np.radians(p.hinge_max_deg), p.iterations, mob, p.one_view_bone_sd, p.one_view_pred_sd, True)
        kind[~np.isfinite(P).all(axis=1)] = FLAG_MISSING
        P[kind == FLAG_MISSING] = np.nan
        self.bones.update_weak(P, kind <= FLAG_PREDICTED)
        self._advance(P, kind)
        if p.pelvis_fit:
            self.pelvis.update(P, strong >= p.fit_min_constraints)
        if p.thorax_fit:
            self.thorax.update(P, strong_t >= p.fit_min_constraints)
        self.stats.update({f"flag_{k}": int((kind == k).sum()) for k in range(4)})
        return Joints3D(stamp_ns=int(stamp_ns), frame_index=int(frame_index), joints=P.astype(np.float32),
                        valid=kind != FLAG_MISSING, flags=kind.astype(np.uint8),
                        reproj_px=np.where(kind == FLAG_TRIANGULATED, reproj, np.nan).astype(np.float32))

    def _knee_targets(self, P, kind, pred) -> None:
        """A missing knee with no prediction left goes in front of its hip–foot line (knees point
        forward: −y of the pelvis body), not on an arbitrary point of its circle (in place on pred)."""
        f = None
        for r, h, e in self.limbs[2:]:
            if kind[h] == FLAG_MISSING and not np.isfinite(pred[h]).all() and kind[r] <= FLAG_PREDICTED and kind[e] <= FLAG_PREDICTED:
                f = f or body_frame(P, BODY, True) or (self.pelvis.R, None)
                if f[0] is not None:
                    pred[h] = 0.5 * (P[r] + P[e]) - 0.2 * f[0][:, 1]

    def _thorax_turn(self, P) -> float:
        """Rotation (rad) of the thorax about world z since the last frame (0 if unknown)."""
        f = body_frame(P, THORAX, False)
        if f is None or self.thorax.R is None:
            return 0.0
        a, b = f[0][:2, 0], self.thorax.R[:2, 0]            # its x axis (shoulder line) in the floor plane
        return float(np.arctan2(b[0] * a[1] - b[1] * a[0], b @ a))

    def _fit_body(self, body, P, kind, ev, ray_o, ray_d, lengths, mob, turn=0.0, move=None) -> int:
        """Joints of a rigid body from its fit (:mod:`streamer.pose.ikfill`), in place: one-view ones
        (``fit_one_view``) to their ray's point nearest the fit, predicted ones (and missing ones,
        when ≥ ``fit_min_constraints`` constraints hold the body or, for the pelvis body, one of
        its joints is known) to the fit. → number of strong constraints (−1: no fit)."""
        X, strong = body.fit(P, ev, ray_o, ray_d, lengths, turn, move, self.params.pelvis_follow_move)
        if X is None:
            return -1
        ok = strong >= self.params.fit_min_constraints
        for i, j in reversed(list(enumerate(body.joints))):      # the pelvis (first) after its hips
            if kind[j] == FLAG_ONE_VIEW:
                if self.params.fit_one_view:
                    o, d = ray_o[j], ray_d[j]
                    P[j] = o + ((X[i] - o) @ d) * d
            elif kind[j] == FLAG_PREDICTED or (
                    kind[j] == FLAG_MISSING and (ok or (body.is_pelvis and (kind[BODY] <= FLAG_PREDICTED).any()))):
                P[j], kind[j] = X[i], FLAG_PREDICTED
                mob[j] = self.params.fitted_mobility
        return strong

    def _advance(self, P: np.ndarray, kind: np.ndarray) -> None:
        """Update the prediction state.

        Only triangulated joints refresh their velocity (v ← ½ v + ½ (x_t − x_{t−1})); one-view
        and predicted joints decay it (v ← decay · v): a one-view depth grazing its bone sphere
        moves fast along the ray, and extrapolating that motion carries it onto the wrong cut.
        """
        tri = kind == FLAG_TRIANGULATED
        had = np.isfinite(self.last).all(axis=1)
        step = np.where((tri & had)[:, None], P - self.last, 0.0)
        self.vel = np.where(tri[:, None], np.where(had[:, None], 0.5 * self.vel + 0.5 * step, 0.0),
                            self.params.velocity_decay * self.vel)
        self.unseen = np.where(kind <= FLAG_ONE_VIEW, 0, self.unseen + 1)
        self.last = np.where((kind != FLAG_MISSING)[:, None], P, self.last)
        gone = (kind == FLAG_MISSING) & (self.unseen >= self.params.max_predict)
        self.last[gone] = np.nan


def warm_up() -> None:
    """Compile/load every numba kernel of the pose stage (call from a node's ``open()``)."""
    from streamer.pose.ikfill import _rodrigues, fit_rigid
    from streamer.pose.triangulate import warm_up as tri_warm

    tri_warm()
    J = N_JOINTS
    P = np.zeros((J, 3)) + np.arange(J)[:, None] * 0.1
    kind = np.zeros(J, np.int64)
    kind[1], kind[2] = 1, 2
    ray = np.tile([0.0, 0.0, 1.0], (J, 1))
    limbs, cones = limb_arrays(IKParams())
    pairs = constraint_pairs()
    for placed in (False, True):   # PoseEstimator.correct passes placed=True: its own specialisation
        correct(P, kind, np.zeros((J, 3)), ray, np.full(len(pairs), 0.3), pairs, P.copy(), limbs, cones,
                np.array(ANCHORS, np.int64).reshape(-1, 6), np.full(len(ANCHORS), 0.1), 2.8, 2, np.ones(J), 0.005,
                0.03, placed)
    init_one_view(P, kind, np.zeros((J, 3)), ray, np.full(len(pairs), 0.3), pairs, P.copy(), 0.005, 0.03)
    n, z3 = 3, np.zeros((3, 3))      # RigidBody.fit's kernels, with the types it passes
    fit_rigid(np.eye(3), np.eye(3), np.zeros(3), np.zeros(3), z3, np.ones(n), z3, ray[:n], np.zeros(n), z3,
              np.zeros(n), np.zeros(n), 1.0, 1.0, 1.0, 2)
    _rodrigues(np.array([0.0, 0.0, 0.1]))   # a body turning with the other (fit's turn != 0)

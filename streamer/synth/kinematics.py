"""Forward kinematics of the 16-joint stick figure, vectorised over frames.

Body frame (internal): f = the performer's forward, l = the performer's left, u = up.
World frame (output): right-handed, metres, z up. ``facing_deg = 0`` puts the performer's
left along world +x and their back along world +y (so :func:`streamer.skeleton.torso_frame`
of an upright rest pose is the identity; the performer faces world −y); positive
``facing_deg`` turns the performer counter-clockwise seen from above.

Feet: the lower foot (ankle joint) stays on the floor (``ankle`` height above z = position[2])
and the supporting foot does not slide: the pelvis moves so that the stance-weighted foot
velocity is zero (weights from the feet's relative heights). Steps therefore progress.
"""
from __future__ import annotations

import numpy as np

from streamer.geometry.rotation import axis_rotation as _rot
from streamer.skeleton import JOINT_INDEX, LIMBS, N_JOINTS
from streamer.synth.performer import GROUP_OFFSET, Performer

_J = JOINT_INDEX


def _trunk_rot(pitch: np.ndarray, roll: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    # pitch about l moves u towards f; roll (lean left) moves u towards l; yaw turns f towards l
    return _rot(2, yaw) @ _rot(0, -roll) @ _rot(1, pitch)


def body_fk(perf: Performer, q_deg: np.ndarray) -> np.ndarray:
    """Joint positions in the body frame with the pelvis at the origin.

    Parameters
    ----------
    perf : Performer (segment dimensions).
    q_deg : (T, 20) float, degrees, :data:`streamer.synth.performer.CHANNELS` order.

    Returns
    -------
    (T, 16, 3) float64 metres, (f, l, u) coordinates.
    """
    q = np.radians(np.asarray(q_deg, np.float64))
    T = q.shape[0]
    d = perf.dims
    J = np.zeros((T, N_JOINTS, 3))
    pitch, roll, yaw, head = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    # the spine bends in two segments: lumbar (60 % of pitch/roll, half the yaw), thoracic (rest)
    R1 = _trunk_rot(0.6 * pitch, 0.6 * roll, 0.5 * yaw)
    R2 = R1 @ _trunk_rot(0.4 * pitch, 0.4 * roll, 0.5 * yaw)
    J[:, _J["chest"]] = R1 @ np.array([0.0, 0.0, d["spine_lower"]])
    J[:, _J["neck"]] = J[:, _J["chest"]] + R2 @ np.array([0.0, 0.0, d["spine_upper"]])
    J[:, _J["head"]] = J[:, _J["neck"]] + (R2 @ _rot(1, head)) @ np.array([0.0, 0.0, d["neck_head"]])
    eye = np.broadcast_to(np.eye(3), (T, 3, 3))
    for limb in LIMBS:
        side = 1.0 if limb.name.startswith("left") else -1.0
        arm = limb.name.endswith("arm")
        o = GROUP_OFFSET[limb.name]
        flex, abd, twist, hinge = q[:, o], q[:, o + 1], q[:, o + 2], q[:, o + 3]
        if arm:
            parent_R = R2
            root = J[:, _J["chest"]] + R2 @ np.array([0.0, side * d["shoulder_half"], d["shoulder_up"]])
            l1, l2, hs = d["upper_arm"], d["forearm"], 1.0      # elbow folds the forearm forward
        else:
            parent_R = eye
            root = np.broadcast_to(np.array([0.0, side * d["hip_half"], -d["hip_down"]]), (T, 3))
            l1, l2, hs = d["thigh"], d["shank"], -1.0           # knee folds the shank backward
        # 3-DOF root: flexion about l, abduction about f (mirrored), internal twist about the limb
        R = parent_R @ _rot(1, -flex) @ _rot(0, side * abd) @ _rot(2, -side * twist)
        mid = root + R @ np.array([0.0, 0.0, -l1])
        lower = np.stack([hs * np.sin(hinge), np.zeros(T), -np.cos(hinge)], axis=-1) * l2
        J[:, limb.root] = root
        J[:, limb.hinge] = mid
        J[:, limb.end] = mid + np.einsum("tij,tj->ti", R, lower)
    return J


def place(J_body: np.ndarray, perf: Performer, facing_deg: float | np.ndarray = 0.0,
          position: tuple[float, float, float] = (0.0, 0.0, 0.0), contact_m: float = 0.01) -> np.ndarray:
    """Put body-frame joints on the floor, turn them into the world, anchor the stance foot.

    Parameters
    ----------
    J_body : (T, 16, 3) metres, body frame, pelvis at the origin (from :func:`body_fk`).
    facing_deg : heading, degrees (see the module docstring); scalar or (T,) for turning.
    position : (x, y, z) metres — where the midpoint of the feet is at frame 0; z = floor height.
    contact_m : height difference (m) over which support shifts from one foot to the other.

    Returns
    -------
    (T, 16, 3) float64 metres, world frame.
    """
    J = np.array(J_body, dtype=np.float64, copy=True)
    T = J.shape[0]
    lf, rf = _J["l_foot"], _J["r_foot"]
    zl, zr = J[:, lf, 2], J[:, rf, 2]
    J[..., 2] += perf.dims["ankle"] - np.minimum(zl, zr)[:, None]
    # body (f, l, u) → world: at facing 0, f = −y, l = +x; then the heading about z
    a = np.radians(np.broadcast_to(np.asarray(facing_deg, np.float64), (T,)))
    M = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # columns: f, l, u in world
    W = _rot(2, a) @ M
    J = np.einsum("tij,tkj->tki", W, J)
    # stance weights (left foot lower → left supports); pelvis velocity cancels the support foot's
    w = 0.5 * (1.0 + np.tanh((zr - zl) / (2.0 * contact_m)))
    feet = J[:, [lf, rf], :2]
    dfeet = np.diff(feet, axis=0)
    wm = 0.5 * (w[1:] + w[:-1])
    dp = -(wm[:, None] * dfeet[:, 0] + (1.0 - wm[:, None]) * dfeet[:, 1])
    pel = np.concatenate([np.zeros((1, 2)), np.cumsum(dp, axis=0)]) - feet[0].mean(axis=0)
    J[..., :2] += pel[:, None, :]
    return J + np.asarray(position, np.float64)

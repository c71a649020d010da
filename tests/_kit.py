"""The tests' shared kit: cameras looking at a point, rotations, bone lengths, and for the pose
stage a two-camera rig, a moving stick figure of our own, its 2D observations and rendered
ArUco markers.

Kept independent of streamer.synth so the triangulation/IK tests do not depend on it.
"""
from __future__ import annotations

import numpy as np

from streamer.geometry.camera import Camera
from streamer.skeleton import BONES, N_JOINTS
from streamer.skeleton import JOINT_INDEX as JI

REST = np.zeros((N_JOINTS, 3))
for _n, _p in {"pelvis": (0, 0, 1.0), "chest": (0, 0, 1.25), "neck": (0, 0, 1.5), "head": (0, 0, 1.66),
               "l_shoulder": (0.19, 0, 1.45), "l_elbow": (0.19, 0, 1.16), "l_hand": (0.19, 0, 0.90),
               "r_shoulder": (-0.19, 0, 1.45), "r_elbow": (-0.19, 0, 1.16), "r_hand": (-0.19, 0, 0.90),
               "l_hip": (0.1, 0, 0.95), "l_knee": (0.1, 0, 0.52), "l_foot": (0.1, 0, 0.1),
               "r_hip": (-0.1, 0, 0.95), "r_knee": (-0.1, 0, 0.52), "r_foot": (-0.1, 0, 0.1)}.items():
    REST[JI[_n]] = _p


def look_at(name, centre, target, f=600.0, size=(640, 480), dist=(-0.05, 0.02, 0.0, 0.0, 0.0),
            pp_offset=(0.0, 0.0), aspect=1.0) -> Camera:
    """A camera at ``centre`` (m) looking at ``target`` (x right, y down, image up = world z);
    focal ``f`` px (fy = aspect·f), principal point at the image centre + ``pp_offset`` px."""
    c = np.asarray(centre, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[f, 0, (size[0] - 1) / 2 + pp_offset[0]], [0, f * aspect, (size[1] - 1) / 2 + pp_offset[1]], [0, 0, 1]])
    return Camera(name=name, size=size, K=K, dist=np.array(dist), R=R, t=-R @ c)


def make_cams(n: int = 2, distance: float = 3.0, spread_deg: float = 70.0, height: float = 1.2) -> list[Camera]:
    """``n`` cameras on an arc ``distance`` m from the performer, facing it (performer faces −y)."""
    angs = np.radians(np.linspace(-spread_deg / 2, spread_deg / 2, n))
    return [look_at(f"cam{i}", (distance * np.sin(a), -distance * np.cos(a), height), (0, 0, 0.95))
            for i, a in enumerate(angs)]


def rot(axis, angle) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` rad about the vector ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def bone_lengths(j: np.ndarray) -> np.ndarray:
    """(T, 16, 3) joints → (T, 15) lengths of the skeleton's bones (``streamer.skeleton.BONES``)."""
    return np.stack([np.linalg.norm(j[:, c] - j[:, p], axis=-1) for p, c in BONES], axis=1)


def motion(rng: np.random.Generator, T: int = 60, fps: float = 30.0, scale: float = 1.0) -> np.ndarray:
    """(T, 16, 3) smooth random motion: limbs swing, elbows/knees flex, body turns and drifts."""
    s = rng.uniform(0.9, 1.1) * scale
    rest = REST * s
    t = np.arange(T) / fps
    out = np.empty((T, N_JOINTS, 3))
    ph = rng.uniform(0, 2 * np.pi, 20)
    fr = rng.uniform(0.3, 1.2, 20)

    def w(i, amp):
        return amp * np.sin(2 * np.pi * fr[i] * t + ph[i])

    yaw = w(0, 0.5)
    lean = w(1, 0.2)
    drift = np.stack([w(2, 0.3), w(3, 0.3), np.zeros(T)], 1)
    limbs = [("l_shoulder", "l_elbow", "l_hand", -1), ("r_shoulder", "r_elbow", "r_hand", -1),
             ("l_hip", "l_knee", "l_foot", +1), ("r_hip", "r_knee", "r_foot", +1)]
    for k in range(T):
        J = rest.copy()
        Rl = rot([1, 0, 0], lean[k])
        for n in ("chest", "neck", "head", "l_shoulder", "r_shoulder"):
            J[JI[n]] = J[JI["pelvis"]] + Rl @ (J[JI[n]] - J[JI["pelvis"]])
        for i, (a, b, c, bend) in enumerate(limbs):
            arm = bend < 0
            pitch = w(4 + i, 1.0 if arm else 0.6)[k] + (0.4 if arm else 0.1)
            roll = w(8 + i, 0.5 if arm else 0.15)[k] * (1 if i % 2 == 0 else -1) + (0.3 if arm else 0.0) * (1 if i == 0 else -1)
            flex = (0.5 + 0.5 * np.sin(2 * np.pi * fr[12 + i] * t[k] + ph[12 + i])) * (2.2 if arm else 1.6) + 0.05
            Rlimb = (Rl if arm else np.eye(3)) @ rot([1, 0, 0], -pitch) @ rot([0, 1, 0], roll)
            l1 = np.linalg.norm(rest[JI[b]] - rest[JI[a]])
            l2 = np.linalg.norm(rest[JI[c]] - rest[JI[b]])
            up = Rlimb @ np.array([0, 0, -1.0])
            J[JI[b]] = J[JI[a]] + l1 * up
            # hinge axis = the limb's own x axis: elbows bend forward (−y), knees backward (+y)
            axis = Rlimb @ np.array([1.0, 0, 0])
            lo = rot(axis, flex * (1 if arm else -1)) @ up
            J[JI[c]] = J[JI[b]] + l2 * lo
        Ry = rot([0, 0, 1], yaw[k])
        out[k] = (J - rest[JI["pelvis"]]) @ Ry.T + rest[JI["pelvis"]] + drift[k]
    return out


def observe(cams: list[Camera], X: np.ndarray, rng: np.random.Generator, sigma: float = 0.4,
            dropout: float = 0.0) -> np.ndarray:
    """Project (…, J, 3) through every camera → (…, V, J, 2) px with noise and random dropouts."""
    X = np.asarray(X, float)
    lead = X.shape[:-2]
    flat = X.reshape(-1, 3)
    uv = np.stack([c.project(flat) for c in cams])             # (V, N, 2)
    uv = uv + rng.normal(0, sigma, uv.shape)
    if dropout > 0:
        uv[rng.random(uv.shape[:2]) < dropout] = np.nan
    uv = uv.reshape((len(cams),) + lead + (X.shape[-2], 2))
    return np.moveaxis(uv, 0, -3)


def render_markers(centres: np.ndarray, ids, side_px: float = 32.0, size=(640, 480), rng=None,
                   tilt_deg: float = 0.0, noise: float = 4.0, blur: float = 0.8,
                   dictionary: str = "DICT_4X4_50") -> tuple[np.ndarray, np.ndarray]:
    """Grey image with one ArUco marker (white quiet zone) per centre → (image uint8, true centres).

    Each marker is a square of ``side_px`` (black part) foreshortened by ``tilt_deg`` about a random
    in-plane axis through a homography; the true centre is the homography image of the square's centre.
    """
    import cv2
    rng = rng or np.random.default_rng(0)
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    img = np.full((size[1], size[0]), 128.0)
    true = []
    S = 60  # canonical marker side incl. black border; quiet zone of S/4 each side
    for c, i in zip(np.asarray(centres, float), ids):
        m = cv2.aruco.generateImageMarker(d, int(i), S)
        tile = np.full((S + S // 2, S + S // 2), 255, np.uint8)
        tile[S // 4:S // 4 + S, S // 4:S // 4 + S] = m
        h = tile.shape[0]
        src = np.array([[0, 0], [h, 0], [h, h], [0, h]], np.float32) - 0.5  # pixel centres at integers
        half = side_px * h / S / 2
        sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * half
        a = rng.uniform(0, np.pi)
        Rr = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        sq = sq @ Rr.T
        # foreshorten along direction a, with a mild perspective (near edge bigger)
        u = np.array([np.cos(a), np.sin(a)])
        along = sq @ u
        k = np.cos(np.radians(tilt_deg))
        persp = 1 + 0.15 * np.sin(np.radians(tilt_deg)) * along / half
        sq = (sq - np.outer(along, u) * (1 - k)) * persp[:, None]
        dst = (sq + c).astype(np.float32)
        H = cv2.getPerspectiveTransform(src, dst)
        x0, y0 = np.maximum(np.floor(dst.min(0)).astype(int) - 2, 0)
        x1, y1 = np.minimum(np.ceil(dst.max(0)).astype(int) + 3, size)
        if x1 > x0 and y1 > y0:  # warp into the bounding box only
            Hb = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]]) @ H
            bs = (int(x1 - x0), int(y1 - y0))
            warped = cv2.warpPerspective(tile, Hb, bs, flags=cv2.INTER_LINEAR, borderValue=0)
            al = cv2.warpPerspective(np.full_like(tile, 255), Hb, bs, flags=cv2.INTER_LINEAR, borderValue=0) / 255.0
            img[y0:y1, x0:x1] = img[y0:y1, x0:x1] * (1 - al) + warped * al
        ctr = H @ np.array([(h - 1) / 2, (h - 1) / 2, 1.0])
        true.append(ctr[:2] / ctr[2])
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    img = img + rng.normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), np.array(true).reshape(-1, 2)

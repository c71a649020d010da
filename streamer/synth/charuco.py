"""Synthetic calibration sessions: a ChArUco board seen by virtual cameras.

The board image (``cv2.aruco.CharucoBoard.generateImage``, with a white paper margin) is
warped into each camera through the full camera model, distortion included: for every pixel
of a 2× supersampled output grid, the *undistorted* normalised ray (``Camera.undistort``,
cached per camera) is intersected with the board plane through the inverse of the
plane-to-image homography H = [r1 r2 t] (x_n ∝ H [X Y 1]ᵀ), and the board image is sampled
there with ``cv2.remap``; the result is area-averaged down to the camera's size, blurred
(σ = ``blur`` px) and given Gaussian noise (σ = ``noise`` grey levels).

Board poses are board → world: ``X_world = R @ X_board + t`` for board-frame points
(OpenCV's board frame: origin at the top-left corner, x along columns, y down the rows,
z into the board, metres).

Size the board like a real rig would: at 3 m with f ≈ 600 px a 12 cm marker is ≈ 24 px,
near the limit of reliable detection at tilt (DESIGN §8); the default board is a
0.8 m × 1.12 m poster (5 × 7 squares of 16 cm, 12 cm markers).
"""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from streamer.calib.board import BoardSpec
from streamer.geometry.camera import Camera

#: a poster-sized board for room-scale rigs (5 × 7 squares of 16 cm, 12 cm DICT_4X4_50 markers)
DEFAULT_BOARD = BoardSpec(kind="charuco", columns=5, rows=7, square_m=0.16, marker_m=0.12, dictionary="DICT_4X4_50")

_SS = 2                      # supersampling factor
_BG = 110                    # background grey level
_ray_cache: dict[bytes, np.ndarray] = {}


def _rays(cam: Camera) -> np.ndarray:
    """(H·SS, W·SS, 2) float64 undistorted normalised coordinates of the supersampled grid."""
    key = cam.K.tobytes() + cam.dist.tobytes() + np.array(cam.size).tobytes()
    r = _ray_cache.get(key)
    if r is None:
        w, h = cam.size
        u = (np.arange(w * _SS) + 0.5) / _SS - 0.5   # sub-pixel centres in camera pixel coords
        v = (np.arange(h * _SS) + 0.5) / _SS - 0.5
        uu, vv = np.meshgrid(u, v)
        r = cam.undistort(np.stack([uu.ravel(), vv.ravel()], axis=1)).reshape(h * _SS, w * _SS, 2)
        if len(_ray_cache) > 16:
            _ray_cache.clear()
        _ray_cache[key] = r
    return r


def _look_target(cams: Sequence[Camera]) -> np.ndarray:
    """Least-squares point nearest all optical axes (world, m)."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for c in cams:
        d = c.R[2]                      # optical axis in world
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c.center
    if len(cams) == 1:
        return cams[0].center + 2.5 * cams[0].R[2]
    return np.linalg.solve(A, b)


def _visible(cams: Sequence[Camera], spec: BoardSpec, R: np.ndarray, t: np.ndarray, margin_px: float) -> bool:
    X = spec.corners_m() @ R.T + t
    w, h = spec.size_m
    outline = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]]) @ R.T + t
    face = -R[:, 2]                     # outward normal of the printed face
    centre = outline.mean(0)
    for c in cams:
        to_cam = c.center - centre
        if face @ to_cam < np.cos(np.radians(65)) * np.linalg.norm(to_cam):
            return False
        pts = np.vstack([X, outline])
        if np.any(c.depth(pts) < 0.2):
            return False
        uv = c.project(pts)
        if np.any(uv < margin_px) or np.any(uv[:, 0] > c.size[0] - 1 - margin_px) or \
                np.any(uv[:, 1] > c.size[1] - 1 - margin_px):
            return False
    return True


def random_board_poses(cams: Sequence[Camera], n: int, rng: np.random.Generator, spec: BoardSpec = DEFAULT_BOARD,
                       max_tilt_deg: float = 40.0, margin_px: float = 8.0, max_tries: int = 20000
                       ) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (R (3, 3), t (3,)) board → world with the whole board in view of every
    camera and its face towards all of them, at varied distance, tilt (≤ ``max_tilt_deg``) and
    in-plane turn. Raises ValueError if the cameras share too little view to place the board."""
    target = _look_target(cams)
    centres = np.array([c.center for c in cams])
    towards = centres.mean(0) - target
    D = float(np.mean(np.linalg.norm(centres - target, axis=1)))
    v = towards / np.linalg.norm(towards) if np.linalg.norm(towards) > 1e-9 else -cams[0].R[2]
    up = -np.mean([c.R[1] for c in cams], axis=0)             # cameras' "up" in world
    z = -v                                                      # board z points away from the cameras
    x = np.cross(up, z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.cross([0, 0, 1.0], z) / np.linalg.norm(np.cross([0, 0, 1.0], z))
    y = np.cross(z, x)
    if y @ up > 0:
        x, y = -x, -y
    base = np.stack([x, y, z], axis=1)                          # columns = board axes in world
    half = np.array([spec.size_m[0] / 2, spec.size_m[1] / 2, 0.0])
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(max_tries):
        if len(out) == n:
            break
        axis = base @ np.array([*rng.normal(size=2), 0.0])
        axis /= np.linalg.norm(axis)
        tilt = np.radians(rng.uniform(0, max_tilt_deg))
        spin = np.radians(rng.uniform(-25, 25))
        R = cv2.Rodrigues(axis * tilt)[0] @ base @ cv2.Rodrigues(np.array([0, 0, spin]))[0]
        lateral = base @ np.array([*rng.uniform(-0.35 * D, 0.35 * D, size=2), 0.0])
        c = target + v * rng.uniform(-0.1 * D, 0.5 * D) + lateral
        t = c - R @ half
        if _visible(cams, spec, R, t, margin_px):
            out.append((R, t))
    if len(out) < n:
        raise ValueError(f"placed only {len(out)} of {n} board poses in view of all cameras; "
                         "use a smaller board or cameras that share more of their view")
    return out


def camera_board_poses(cam: Camera, n: int, rng: np.random.Generator, spec: BoardSpec = DEFAULT_BOARD,
                       depth_m: tuple[float, float] = (1.2, 3.0), max_tilt_deg: float = 45.0,
                       margin_px: float = 8.0, max_tries: int = 20000) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (board → world) fully in view of one camera, spread over its whole
    image (centre drawn uniformly in the image, depth in ``depth_m``): the views an intrinsic
    calibration needs to pin down distortion and the principal point."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    half = np.array([spec.size_m[0] / 2, spec.size_m[1] / 2, 0.0])
    w, h = cam.size
    for _ in range(max_tries):
        if len(out) == n:
            break
        uv = np.array([[rng.uniform(0, w - 1), rng.uniform(0, h - 1)]])
        ray = np.append(cam.undistort(uv)[0], 1.0)
        centre_c = ray * rng.uniform(*depth_m)
        axis = np.array([*rng.normal(size=2), 0.0])
        axis /= np.linalg.norm(axis)
        Rc = cv2.Rodrigues(axis * np.radians(rng.uniform(0, max_tilt_deg)))[0] @ \
            cv2.Rodrigues(np.array([0, 0, np.radians(rng.uniform(-30, 30))]))[0]     # board → camera
        R = cam.R.T @ Rc
        t = cam.R.T @ (centre_c - Rc @ half - cam.t)
        if _visible([cam], spec, R, t, margin_px):
            out.append((R, t))
    if len(out) < n:
        raise ValueError(f"placed only {len(out)} of {n} board poses in view of camera {cam.name!r}")
    return out


def render_view(cam: Camera, spec: BoardSpec, R: np.ndarray, t: np.ndarray, board_img: np.ndarray,
                scale: float, margin_px: int) -> np.ndarray:
    """Noise-free float32 image (H, W) of the board at pose (R, t) board → world."""
    Rcb = cam.R @ R
    tcb = cam.R @ t + cam.t
    H = np.column_stack([Rcb[:, 0], Rcb[:, 1], tcb])            # board (X, Y, 1) → normalised (x, y, 1)
    rays = _rays(cam)
    Hi = np.linalg.inv(H)
    xyz = rays[..., 0, None] * Hi[:, 0] + rays[..., 1, None] * Hi[:, 1] + Hi[:, 2]
    w = xyz[..., 2]
    ok = w > 1e-12
    w = np.where(ok, w, 1.0)
    # board metres → board image pixel coordinates (pixel centres at integers)
    mx = np.where(ok, xyz[..., 0] / w * scale + margin_px - 0.5, -1e6).astype(np.float32)
    my = np.where(ok, xyz[..., 1] / w * scale + margin_px - 0.5, -1e6).astype(np.float32)
    hi = cv2.remap(board_img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=_BG)
    return cv2.resize(hi, cam.size, interpolation=cv2.INTER_AREA)


def render_charuco_views(cams: Sequence[Camera], board_spec: BoardSpec, poses: Sequence[tuple[np.ndarray, np.ndarray]],
                         rng: np.random.Generator, noise: float = 2.0, blur: float = 0.5,
                         square_px: int = 160) -> list[list[np.ndarray]]:
    """Per pose, one grey uint8 image per camera of the board at that pose.

    Parameters
    ----------
    board_spec : the board (ChArUco or chessboard; ``inverted`` prints white on black).
    poses : board → world (R, t) per view, e.g. from :func:`random_board_poses`.
    noise : Gaussian noise σ (grey levels); blur : Gaussian blur σ (px, 0 = none).
    square_px : resolution of the board texture (px per square).
    """
    margin = square_px // 2
    img, scale = board_spec.image(square_px / board_spec.square_m, margin_px=margin)
    img = img.astype(np.float32)
    out = []
    for R, t in poses:
        views = []
        for cam in cams:
            f = render_view(cam, board_spec, np.asarray(R, float), np.asarray(t, float), img, scale, margin)
            if blur > 0:
                f = cv2.GaussianBlur(f, (0, 0), blur)
            if noise > 0:
                f = f + rng.normal(0, noise, f.shape).astype(np.float32)
            views.append(np.clip(np.rint(f), 0, 255).astype(np.uint8))
        out.append(views)
    return out

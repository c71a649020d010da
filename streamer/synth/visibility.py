"""Marker geometry and simple visibility for the synthetic renderer (pure functions on arrays).

Markers face their camera (± tilt, roll about the normal). Visibility: a marker is not drawn if
it faces away more than ``max_view_deg``, lies behind the torso (centre inside the projected
torso quad and farther along its ray than the torso plane), or its centre lies inside the card
of a nearer drawn marker; a drawn marker is PARTIAL if its black square meets a nearer card or
leaves the image (it may or may not be detected).
"""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from streamer.geometry.rotation import rodrigues
from streamer.skeleton import JOINT_INDEX, N_JOINTS

#: marker states (RenderResult.state). VISIBLE: drawn, unobstructed, inside the image (should be
#: detected); PARTIAL: drawn but its black square is overlapped by a nearer card or an occluder,
#: or leaves the image; UNDER_OCCLUDER: drawn, centre covered by an occluder; the rest: not drawn.
VISIBLE, PARTIAL, UNDER_OCCLUDER, DROPPED, FACING_AWAY, BEHIND_MARKER, BEHIND_TORSO, OUTSIDE, NO_MARKER = range(9)
DRAWN_STATES = (VISIBLE, PARTIAL, UNDER_OCCLUDER)
STATE_NAMES = ("visible", "partial", "under_occluder", "dropped", "facing_away", "behind_marker", "behind_torso",
               "outside", "no_marker")
#: torso quad corners (l_shoulder, r_shoulder, r_hip, l_hip) and the joints on the torso itself
TORSO_QUAD = tuple(JOINT_INDEX[n] for n in ("l_shoulder", "r_shoulder", "r_hip", "l_hip"))
TORSO_JOINTS = tuple(JOINT_INDEX[n] for n in ("pelvis", "chest", "neck", "l_shoulder", "r_shoulder", "l_hip", "r_hip"))


def marker_axes(centres: np.ndarray, cam_centre: np.ndarray, tilt: np.ndarray | None = None,
                roll: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orientation of markers facing a camera.

    Parameters
    ----------
    centres : (N, 3) marker centres (m, world).
    cam_centre : (3,) camera centre (m, world).
    tilt : (N, 2) rad, rotation about the marker's own right / down axes (|tilt| = angle of the
        normal away from the camera ray); None = face-on.
    roll : (N,) rad, rotation about the normal; None = upright.

    Returns
    -------
    u, v, n : (N, 3) each: marker image right, down and normal (towards the viewer), world.
    """
    c = np.asarray(centres, float).reshape(-1, 3)
    n0 = cam_centre[None, :] - c
    n0 /= np.maximum(np.linalg.norm(n0, axis=1, keepdims=True), 1e-12)
    down = np.array([0.0, 0.0, -1.0])
    v0 = down - (n0 @ down)[:, None] * n0
    bad = np.linalg.norm(v0, axis=1) < 1e-6
    v0[bad] = np.array([1.0, 0.0, 0.0]) - n0[bad, :1] * n0[bad]
    v0 /= np.linalg.norm(v0, axis=1, keepdims=True)
    u0 = np.cross(n0, v0)
    rv = np.zeros_like(c)
    if roll is not None:
        rv = np.asarray(roll, float).reshape(-1, 1) * n0
    R = rodrigues(rv)
    if tilt is not None:
        t = np.asarray(tilt, float).reshape(-1, 2)
        R = rodrigues(t[:, :1] * u0 + t[:, 1:] * v0) @ R
    uvn = R @ np.stack([u0, v0, n0], axis=-1)  # (N, 3, 3): columns are the rotated u, v, n
    return uvn[..., 0], uvn[..., 1], uvn[..., 2]


def inside_convex(pts: np.ndarray, polys: np.ndarray) -> np.ndarray:
    """Points (N, 2) inside convex polygons (M, K, 2) of either winding → (N, M) bool."""
    polys = np.asarray(polys, float).reshape(-1, np.shape(polys)[-2], 2)
    # vertex axis first: numpy reduces fast over a leading axis, slowly over a short trailing one
    V = polys.transpose(1, 0, 2)  # (K, M, 2)
    e = V[np.r_[1:len(V), 0]] - V
    dx = pts[None, :, None, 0] - V[:, None, :, 0]  # (K, N, M)
    dy = pts[None, :, None, 1] - V[:, None, :, 1]
    cr = np.ascontiguousarray(e[:, None, :, 0] * dy - e[:, None, :, 1] * dx)  # z of edge × (point − vertex)
    return (cr >= 0).all(axis=0) | (cr <= 0).all(axis=0)


def quads_overlap(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Pairwise overlap of convex polygons A (N, K, 2) and B (M, L, 2) → (N, M) bool (separating axes)."""
    def sep(P: np.ndarray, Q: np.ndarray) -> np.ndarray:  # (N, M): an edge normal of P separates
        V, W = P.transpose(1, 0, 2), Q.transpose(1, 0, 2)  # (K, N, 2), (L, M, 2)
        e = V[np.r_[1:len(V), 0]] - V
        ax, ay = -e[..., 1], e[..., 0]  # (K axes, N) edge normals
        pp = ax[None] * V[:, None, :, 0] + ay[None] * V[:, None, :, 1]  # (K pts, K axes, N)
        qq = np.ascontiguousarray(ax[None, :, :, None] * W[:, None, None, :, 0]
                                  + ay[None, :, :, None] * W[:, None, None, :, 1])  # C order: fast reductions
        lo, hi = pp.min(0)[..., None], pp.max(0)[..., None]  # (K axes, N, 1)
        return ((qq.max(0) < lo) | (qq.min(0) > hi)).any(0)  # qq: (L pts, K axes, N, M)
    A, B = np.asarray(A, float), np.asarray(B, float)
    return ~(sep(A, B) | sep(B, A).T)


def occlusion_state(uv: np.ndarray, cam_pts: np.ndarray, normals_cam: np.ndarray, cards: np.ndarray,
                    squares: np.ndarray, torso_cam: np.ndarray, torso_uv: np.ndarray, size: tuple[int, int], *,
                    candidate: np.ndarray, max_view_deg: float = 80.0, torso_margin_m: float = 0.05,
                    torso_joints: Sequence[int] = TORSO_JOINTS) -> np.ndarray:
    """Which markers a camera sees (pure geometry; DROPPED/NO_MARKER are decided by the caller).

    Parameters
    ----------
    uv : (N, 2) px, projected marker centres.     cam_pts : (N, 3) m, centres in camera coords.
    normals_cam : (N, 3) marker normals in camera coords.
    cards, squares : (N, 4, 2) px, corners of the white cards and of the black squares.
    torso_cam : (4, 3) m and torso_uv : (4, 2) px: l_shoulder, r_shoulder, r_hip, l_hip.
    size : (width, height) px.   candidate : (N,) bool, markers to consider (others: NO_MARKER).

    Returns
    -------
    (N,) int8 states (VISIBLE, PARTIAL, FACING_AWAY, BEHIND_MARKER, BEHIND_TORSO, OUTSIDE, NO_MARKER).
    """
    n = len(uv)
    st = np.full(n, NO_MARKER, np.int8)
    w, h = size
    fin = candidate & np.isfinite(uv).all(1) & np.isfinite(cam_pts).all(1)
    st[candidate] = OUTSIDE
    ok = fin & (cam_pts[:, 2] > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    ray = -cam_pts / np.maximum(np.linalg.norm(cam_pts, axis=1, keepdims=True), 1e-12)
    cos_view = (np.nan_to_num(normals_cam) * ray).sum(1)
    facing = cos_view >= np.cos(np.deg2rad(max_view_deg))
    st[ok & ~facing] = FACING_AWAY
    ok &= facing
    # torso plane through the four torso joints (normal from the diagonals); ray-plane depth
    if np.isfinite(torso_cam).all() and np.isfinite(torso_uv).all():
        nrm = np.cross(torso_cam[0] - torso_cam[2], torso_cam[1] - torso_cam[3])
        p0 = torso_cam.mean(0)
        d = cam_pts / np.maximum(np.linalg.norm(cam_pts, axis=1, keepdims=True), 1e-12)
        den = d @ nrm
        s = np.where(np.abs(den) > 1e-9, (p0 @ nrm) / np.where(np.abs(den) > 1e-9, den, 1.0), np.inf)
        behind = (inside_convex(np.nan_to_num(uv), torso_uv[None])[:, 0] & (s > 0)
                  & (np.linalg.norm(cam_pts, axis=1) > s + torso_margin_m))
        behind[list(torso_joints)] = False
        st[ok & behind] = BEHIND_TORSO
        ok &= ~behind
    order = np.argsort(np.where(ok, cam_pts[:, 2], np.inf))  # near → far
    safe = np.nan_to_num(cards)
    covers = inside_convex(np.nan_to_num(uv), safe)  # [i, j]: centre i inside card j
    overlaps = quads_overlap(np.nan_to_num(squares), safe)  # [i, j]: black square i meets card j
    off = ~((squares >= 0) & (squares <= np.array([w - 1, h - 1]))).all((1, 2))
    drawn = np.zeros(n, bool)
    for i in order:
        if not ok[i]:
            break
        if (covers[i] & drawn).any():
            st[i] = BEHIND_MARKER
            continue
        st[i] = PARTIAL if (overlaps[i] & drawn).any() or off[i] else VISIBLE
        drawn[i] = True
    return st


def smooth_orientations(rng: np.random.Generator, n_frames: int, fps: float, max_tilt_deg: float,
                        max_roll_deg: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Slowly varying marker tilt (T, 16, 2) rad (norm ≤ max_tilt) and roll (T, 16) rad.

    Roll stays within ±``max_roll_deg`` (+ ~8° sway): markers are worn roughly upright.
    """
    t = np.arange(n_frames) / fps
    mt = np.radians(max_tilt_deg)
    base = rng.uniform(-0.5, 0.5, (N_JOINTS, 2)) * mt
    amp = rng.uniform(0.1, 0.5, (N_JOINTS, 2)) * mt
    f = rng.uniform(0.1, 0.6, (N_JOINTS, 2))
    ph = rng.uniform(0, 2 * np.pi, (N_JOINTS, 2))
    tilt = base + amp * np.sin(2 * np.pi * f * t[:, None, None] + ph)
    norm = np.linalg.norm(tilt, axis=-1, keepdims=True)
    tilt *= np.minimum(1.0, mt / np.maximum(norm, 1e-12))
    roll = np.radians(rng.uniform(-max_roll_deg, max_roll_deg, N_JOINTS)) + 0.15 * np.sin(
        2 * np.pi * rng.uniform(0.05, 0.3, N_JOINTS) * t[:, None] + rng.uniform(0, 6.3, N_JOINTS))
    return tilt, roll


def occluder_track(rng: np.random.Generator, n_frames: int, fps: float, size: tuple[int, int],
                   rate_hz: float) -> list[list[tuple[np.ndarray, int]]]:
    """Random objects crossing the view: per frame, a list of (convex polygon (K, 2) px, grey level)."""
    out: list[list[tuple[np.ndarray, int]]] = [[] for _ in range(n_frames)]
    if rate_hz <= 0:
        return out
    w, h = size
    for _ in range(rng.poisson(rate_hz * n_frames / fps)):
        start = int(rng.integers(0, n_frames))
        dur = max(2, int(rng.uniform(0.4, 1.2) * fps))
        axes = (int(rng.uniform(0.05, 0.15) * w), int(rng.uniform(0.05, 0.2) * h))
        y0, y1 = rng.uniform(0.2, 0.8, 2) * h
        x0, x1 = (-axes[0], w + axes[0]) if rng.random() < 0.5 else (w + axes[0], -axes[0])
        level, angle = int(rng.uniform(40, 200)), int(rng.uniform(0, 180))
        for k in range(start, min(n_frames, start + dur)):
            a = (k - start) / (dur - 1)
            c = (int(x0 + a * (x1 - x0)), int(y0 + a * (y1 - y0)))
            out[k].append((cv2.ellipse2Poly(c, axes, angle, 0, 360, 20).astype(float), level))
    return out

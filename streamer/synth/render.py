"""Render one camera's image of a marker-wearing performer.

Each joint wears one ArUco marker (``cv2.aruco.DICT_4X4_50``, id = joint index by default,
:data:`streamer.skeleton.DEFAULT_MARKER_IDS`): a planar square whose *black square* is
``marker_m`` metres wide (OpenCV's ``markerLength``), printed on a white card with one cell of
quiet zone around it, centred on the joint.

**Marker size.** ``DEFAULT_MARKER_M = 0.14`` m: at 3 m from a 640×480 webcam (f ≈ 600 px) the
black square is ≈ 28 px, which ArUco finds ~100 % of the time face-on and ~96 % at 60° tilt
(DESIGN §8). At 1280×720 (f ≈ 1000 px) 8 cm markers give the same pixel size. Smaller markers
or larger distances lose detections quickly (16 px: 94 % face-on, 6 % at 60°) — size real
markers the same way. On the torso, full-size cards of neighbouring joints overlap (pelvis and
hips are ~10 cm apart), so those markers are often partly hidden; the ``"compact"`` layout of
:func:`marker_sizes` shrinks them (hips 9 cm, neck 8 cm, chest 10 cm) and leaves the pelvis
without a marker (a pelvis card covers the hip markers; derive the pelvis from the hips).

A marker's normal faces its camera, tilted by up to ``max_tilt`` (session-supplied tilt
angles) and rolled about the normal. Visibility is simple: markers facing away more than
``max_view_deg``, behind the torso (centre inside the projected torso quad and farther than
the torso plane) or whose centre lies inside a nearer drawn marker's card are not drawn;
markers covered by an occluder are drawn under it. Geometry is projected with the camera's
full distortion (``cv2.projectPoints``); each card is drawn by ``cv2.warpPerspective`` of the
marker texture into its bounding box only (≈ 2.5–4 ms CPU per 640×480 image).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from streamer.geometry.camera import Camera
from streamer.skeleton import DEFAULT_MARKER_IDS, JOINT_INDEX, N_JOINTS
from streamer.synth.visibility import (
    DROPPED,
    PARTIAL,
    TORSO_QUAD,
    UNDER_OCCLUDER,
    VISIBLE,
    inside_convex,
    marker_axes,
    occlusion_state,
    quads_overlap,
)

ARUCO_DICT = cv2.aruco.DICT_4X4_50
DEFAULT_MARKER_M = 0.14
MARGIN_CELLS = 1  # white quiet zone around the black square, in marker cells
#: marker size layouts, as fractions of the base size (0 = the joint wears no marker). "compact"
#: shrinks the crowded torso markers (pelvis and hips are ~10 cm apart, neck and shoulders ~17 cm:
#: full-size cards overlap there) and drops the pelvis marker, whose card would cover the hips'
#: (derive the pelvis from the hips). Measured with tools/bench_render.py --detect at 3 m,
#: 640×480: hips found 71–86 % of images instead of 30–72 %, all markers 80–86 % instead of 68–77 %.
#: Larger hip markers do not pay although the pelvis card is gone: hips at 0.75 (10.5 cm) are found
#: 1–7 points less often (0.85: 4–15 points less) and
#: sessions 101–103 get hip errors 3.2/3.5 instead of 2.6/2.8 mm; 0.55 (7.7 cm) is a wash (+0–4
#: points found, hip errors 2.5/2.7 mm, pelvis 4.4 instead of 3.7 mm). Measured with bench_render
#: --detect (seeds 0–2, 400 frames) and the pose stage on re-rendered sessions.
MARKER_LAYOUTS: dict[str, dict[str, float]] = {
    "uniform": {},
    "compact": {"pelvis": 0.0, "neck": 0.57, "l_hip": 0.64, "r_hip": 0.64, "chest": 0.71},
}


def marker_sizes(base_m: float = DEFAULT_MARKER_M, layout: str = "uniform") -> np.ndarray:
    """Per-joint black-square sizes (16,) m for a named layout (:data:`MARKER_LAYOUTS`)."""
    if layout not in MARKER_LAYOUTS:
        from streamer.errors import ConfigError
        raise ConfigError(f"unknown marker layout {layout!r}", f"use one of {', '.join(MARKER_LAYOUTS)}")
    out = np.full(N_JOINTS, float(base_m))
    for name, f in MARKER_LAYOUTS[layout].items():
        out[JOINT_INDEX[name]] *= f
    return out


#: body drawing: (joint a, joint b, radius m)
_LIMBS = tuple((JOINT_INDEX[a], JOINT_INDEX[b], r) for a, b, r in (
    ("l_hip", "l_knee", 0.07), ("l_knee", "l_foot", 0.055), ("r_hip", "r_knee", 0.07), ("r_knee", "r_foot", 0.055),
    ("l_shoulder", "l_elbow", 0.05), ("l_elbow", "l_hand", 0.04), ("r_shoulder", "r_elbow", 0.05),
    ("r_elbow", "r_hand", 0.04), ("neck", "head", 0.06), ("pelvis", "chest", 0.14)))


@dataclass
class RenderResult:
    """One rendered image and what it shows.

    image : (H, W) uint8 grey.  uv : (16, 2) px, true (distorted) projections of the joints.
    corners : (16, 4, 2) px, projected black-square corners in ArUco order (TL, TR, BR, BL).
    state : (16,) int8 marker states (VISIBLE, PARTIAL, DROPPED, …; see the module constants).
    """

    image: np.ndarray
    uv: np.ndarray
    corners: np.ndarray
    state: np.ndarray

    @property
    def visible(self) -> np.ndarray:
        """(16,) bool: markers drawn unobstructed inside the image (they should be detected)."""
        return self.state == VISIBLE


class MarkerTextures:
    """Marker card textures (black square + white quiet zone) at a few scales, per marker id."""

    CELLS = (3, 5, 8, 12, 20)  # px per marker cell

    def __init__(self, ids: Sequence[int], black: int = 28, white: int = 225, dictionary: int = ARUCO_DICT):
        d = cv2.aruco.getPredefinedDictionary(dictionary)
        bits = d.markerSize + 2
        self.cells = bits + 2 * MARGIN_CELLS
        self._tex: dict[int, list[np.ndarray]] = {}
        for i in {int(x) for x in ids if x >= 0}:
            levels = []
            for c in self.CELLS:
                m = cv2.aruco.generateImageMarker(d, i, bits * c, borderBits=1)
                m = cv2.copyMakeBorder(m, c * MARGIN_CELLS, c * MARGIN_CELLS, c * MARGIN_CELLS, c * MARGIN_CELLS,
                                       cv2.BORDER_CONSTANT, value=255)
                levels.append(np.where(m > 127, white, black).astype(np.uint8))
            self._tex[i] = levels

    def get(self, marker_id: int, card_px: float) -> np.ndarray:
        """Smallest texture (S, S) uint8 at least ``card_px`` wide."""
        levels = self._tex[int(marker_id)]
        for t in levels:
            if t.shape[0] >= card_px:
                return t
        return levels[-1]


def draw_card(img: np.ndarray, tex: np.ndarray, quad: np.ndarray, shade: float = 1.0) -> None:
    """Warp a (S, S) uint8 texture onto the quad (4, 2) px (TL, TR, BR, BL) of ``img``, in place.

    Only the quad's bounding box is touched (``BORDER_TRANSPARENT``: pixels outside the card keep
    the scene, so card edges are hard; the camera blur softens them).
    """
    h, w = img.shape[:2]
    x0, y0 = np.floor(quad.min(0)).astype(int) - 1
    x1, y1 = np.ceil(quad.max(0)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return
    s = tex.shape[0] - 0.5
    src = np.float32([[-0.5, -0.5], [s, -0.5], [s, s], [-0.5, s]])
    H = cv2.getPerspectiveTransform(src, (quad - (x0, y0)).astype(np.float32))
    if shade != 1.0:
        tex = cv2.convertScaleAbs(tex, alpha=shade)
    roi = img[y0:y1, x0:x1]
    roi[:] = cv2.warpPerspective(tex, H, (x1 - x0, y1 - y0), dst=roi.copy(), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_TRANSPARENT)


def make_background(rng: np.random.Generator, size: tuple[int, int], level: float | None = None) -> np.ndarray:
    """Plain grey wall/floor with mild low-frequency texture: (H, W) uint8."""
    w, h = size
    level = float(rng.uniform(115, 165)) if level is None else level
    coarse = rng.normal(0, 9, (6, 8)).astype(np.float32)
    fine = rng.normal(0, 3, (h // 8 + 1, w // 8 + 1)).astype(np.float32)
    bg = level + cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC) + \
        cv2.resize(fine, (w, h), interpolation=cv2.INTER_LINEAR)
    floor = int(h * rng.uniform(0.6, 0.8))
    bg[floor:] -= rng.uniform(10, 25)
    bg += np.linspace(-6, 6, h, dtype=np.float32)[:, None]
    return np.clip(bg, 0, 255).astype(np.uint8)


class CameraRenderer:
    """Renders frames of one camera: fixed background, body style, marker textures, noise bank.

    Parameters
    ----------
    cam : the camera.  rng : generator for the background, body grey levels and noise bank.
    marker_m : black-square side (m), scalar or (16,) per joint (0 = no marker) — see the module
        docstring for sizing.
    marker_ids : (16,) marker id per joint (−1 = joint wears no marker).
    draw_body : draw the stick figure as limbs under the markers.
    noise : image noise σ (grey levels).  max_view_deg : markers turned further away are not drawn.
    """

    def __init__(self, cam: Camera, rng: np.random.Generator, *, marker_m: float | Sequence[float] = DEFAULT_MARKER_M,
                 marker_ids: Sequence[int] = DEFAULT_MARKER_IDS, draw_body: bool = True, noise: float = 4.0,
                 max_view_deg: float = 80.0, textures: MarkerTextures | None = None):
        self.cam = cam
        self.marker_m = np.broadcast_to(np.asarray(marker_m, float), (N_JOINTS,)).copy()
        self.ids = np.asarray(marker_ids, int)
        self.draw_body = draw_body
        self.max_view_deg = max_view_deg
        self.textures = textures or MarkerTextures(self.ids)
        self.background = make_background(rng, cam.size)
        self.body_levels = rng.uniform(60, 110, 3)  # torso, limbs, head
        self._rvec = cv2.Rodrigues(cam.R)[0]
        self._centre = cam.center
        w, h = cam.size
        self.noise = float(noise)
        bank = rng.normal(0, self.noise, (2, h + 32, w + 32)) if self.noise > 0 else np.zeros((2, h + 32, w + 32))
        self._pos = np.clip(np.rint(bank), 0, 255).astype(np.uint8)
        self._neg = np.clip(np.rint(-bank), 0, 255).astype(np.uint8)

    def render(self, joints: np.ndarray, rng: np.random.Generator, *, tilt: np.ndarray | None = None,
               roll: np.ndarray | None = None, dropout: float = 0.0, blur: float = 0.8, gain: float = 1.0,
               bias: float = 0.0, occluders: Sequence[tuple[np.ndarray, int]] = ()) -> RenderResult:
        """Render joints (16, 3) m (NaN = absent). ``tilt`` (16, 2) rad and ``roll`` (16,) rad orient
        the markers (see :func:`marker_axes`); ``dropout`` = probability a marker is missing;
        ``blur`` = Gaussian σ (px); ``gain``/``bias`` = brightness; ``occluders`` = (polygon (K, 2)
        px, grey level) drawn on top."""
        cam = self.cam
        J = np.asarray(joints, float).reshape(N_JOINTS, 3)
        n = N_JOINTS
        half = self.marker_m[:, None, None] / 2
        card_half = half * (1 + 2 * MARGIN_CELLS / (self.textures.cells - 2 * MARGIN_CELLS))
        u, v, nrm = marker_axes(np.nan_to_num(J), self._centre, tilt, roll)
        sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)  # TL TR BR BL
        black = J[:, None, :] + half * (sq[None, :, :1] * u[:, None] + sq[None, :, 1:] * v[:, None])
        card = J[:, None, :] + card_half * (sq[None, :, :1] * u[:, None] + sq[None, :, 1:] * v[:, None])
        pts = np.concatenate([J, black.reshape(-1, 3), card.reshape(-1, 3)])
        fin = np.isfinite(pts).all(1)
        proj = np.full((len(pts), 2), np.nan)
        if fin.any():
            proj[fin] = cv2.projectPoints(pts[fin], self._rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
        uv, corners, cards = proj[:n], proj[n:5 * n].reshape(n, 4, 2), proj[5 * n:].reshape(n, 4, 2)
        cam_pts = J @ cam.R.T + cam.t
        has = (self.ids >= 0) & (self.marker_m > 0) & np.isfinite(J).all(1) & np.isfinite(cards).all((1, 2))
        dropped = has & (rng.random(n) < dropout) if dropout > 0 else np.zeros(n, bool)
        torso = list(TORSO_QUAD)
        st = occlusion_state(uv, cam_pts, nrm @ cam.R.T, cards, corners, cam_pts[torso], uv[torso], cam.size,
                             candidate=has & ~dropped, max_view_deg=self.max_view_deg)
        st[dropped] = DROPPED
        img = self.background.copy()
        if self.draw_body:
            self._draw_body(img, uv, cam_pts[:, 2])
        vis = np.flatnonzero((st == VISIBLE) | (st == PARTIAL))
        ray = -cam_pts / np.linalg.norm(cam_pts, axis=1, keepdims=True)
        cosv = np.clip(((nrm @ cam.R.T) * ray).sum(1), 0, 1)
        for i in vis[np.argsort(-cam_pts[vis, 2])]:  # far → near
            q = cards[i]
            px = max(np.linalg.norm(q[1] - q[0]), np.linalg.norm(q[3] - q[0]), np.linalg.norm(q[2] - q[1]))
            draw_card(img, self.textures.get(self.ids[i], px), q, shade=0.8 + 0.2 * cosv[i])
        for poly, level in occluders:
            cv2.fillPoly(img, [np.round(np.asarray(poly) * 16).astype(np.int32)], int(level), cv2.LINE_AA, 4)
            pl = np.asarray(poly, float)[None]
            drawn = np.isin(st, (VISIBLE, PARTIAL))
            hit = drawn & inside_convex(np.nan_to_num(uv), pl)[:, 0]
            st[hit] = UNDER_OCCLUDER
            st[drawn & ~hit & quads_overlap(np.nan_to_num(corners), pl)[:, 0]] = PARTIAL
        if blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        if gain != 1.0 or bias != 0.0:
            img = cv2.convertScaleAbs(img, alpha=gain, beta=bias)
        if self.noise > 0:
            w, h = cam.size
            (a, b), (c, d) = rng.integers(0, 33, (2, 2))
            img = cv2.subtract(cv2.add(img, self._pos[0 if a % 2 else 1, a:a + h, b:b + w]),
                               self._neg[1 if c % 2 else 0, c:c + h, d:d + w])
        return RenderResult(img, uv, corners, st)

    def _draw_body(self, img: np.ndarray, uv: np.ndarray, depth: np.ndarray) -> None:
        f = float(self.cam.K[0, 0])
        tl, ll, hl = (int(x) for x in self.body_levels)
        torso = uv[list(TORSO_QUAD)]
        parts = []
        if np.isfinite(torso).all() and (depth[list(TORSO_QUAD)] > 0.1).all():
            parts.append((float(depth[list(TORSO_QUAD)].mean()), "poly", torso, 0, tl))
        for a, b, r in _LIMBS:
            if np.isfinite(uv[[a, b]]).all() and depth[a] > 0.1 and depth[b] > 0.1:
                th = max(1, int(round(2 * r * f / ((depth[a] + depth[b]) / 2))))
                parts.append((float(depth[a] + depth[b]) / 2, "line", uv[[a, b]], th, ll))
        hd = JOINT_INDEX["head"]
        if np.isfinite(uv[hd]).all() and depth[hd] > 0.1:
            parts.append((float(depth[hd]), "head", uv[hd:hd + 1], max(2, int(round(0.1 * f / depth[hd]))), hl))
        for _, kind, p, th, level in sorted(parts, key=lambda x: -x[0]):
            q = np.round(p * 16).astype(np.int32)
            if kind == "poly":
                cv2.fillPoly(img, [q], level, cv2.LINE_AA, 4)
            elif kind == "line":
                cv2.line(img, tuple(q[0]), tuple(q[1]), level, th, cv2.LINE_AA, 4)
            else:
                cv2.circle(img, tuple(q[0]), th * 16, level, -1, cv2.LINE_AA, 4)

"""Virtual camera rigs and per-camera capture clocks for synthetic sessions.

World frame: right-handed, metres, z up. Cameras stand on a circle around the performer's
volume (``target``), at a height, and look at the target; OpenCV camera axes (x right,
y down, z forward). The rig is centred on the azimuth ``facing_deg`` (direction from the
target towards the cameras; the default −90° puts the cameras on the −y side, i.e. in front of
a performer whose back points along +y as in :func:`streamer.skeleton.torso_frame`).

Unsynchronised webcams are modelled by :class:`CameraClock`: camera *i* captures frame *k* at
``start_ns + k·period + offset_i + jitter_ik`` on the shared host clock (V4L2 stamps are
``CLOCK_MONOTONIC``), and reports exactly that time as its stamp; the image shows the
performer at that instant.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from streamer.errors import ConfigError
from streamer.geometry.camera import Camera

Range = float | tuple[float, float]


def _draw(rng: np.random.Generator, v: Range, what: str) -> float:
    """A scalar, or uniform in a (low, high) range."""
    if isinstance(v, (tuple, list)):
        lo, hi = float(v[0]), float(v[1])
        if hi < lo:
            raise ConfigError(f"rig: {what} range {v!r} has high < low", "give (low, high)")
        return float(rng.uniform(lo, hi)) if hi > lo else lo
    return float(v)


def look_at(center: np.ndarray, target: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """World → camera rotation (3, 3) of a camera at ``center`` (3,) m looking at ``target`` (3,) m.

    Rows are the camera axes in world coordinates: x right, y down (towards world −z), z forward.
    """
    z = np.asarray(target, float) - np.asarray(center, float)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError("rig: a camera looks straight up or down", "lower or raise the camera")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    roll = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return roll @ R


def make_rig(rng: np.random.Generator, n_cams: int = 2, *, distance_m: Range = (2.5, 4.0),
             separation_deg: Range = (30.0, 90.0), resolution: tuple[int, int] = (640, 480),
             hfov_deg: Range | None = None, focal_px: float | None = None,
             height_m: Range = (1.2, 1.8), target: Sequence[float] = (0.0, 0.0, 0.9),
             target_jitter_m: float = 0.1, facing_deg: Range = -90.0, roll_deg: Range = (-2.0, 2.0),
             distortion: bool = True, names: Sequence[str] | None = None) -> list[Camera]:
    """Random calibrated cameras around a performer.

    Parameters
    ----------
    rng : random generator (all randomness comes from it).
    n_cams : number of cameras (≥ 1).
    distance_m : horizontal distance of each camera from ``target`` (m), scalar or range.
    separation_deg : azimuth between consecutive cameras (degrees), scalar or range.
    resolution : (width, height) px.
    hfov_deg : horizontal field of view (degrees); ignored when ``focal_px`` is given. Default:
        52–60° for 4:3 images (f ≈ 555–655 px at 640×480), 62–70° for wider ones
        (f ≈ 915–1065 px at 1280×720) — typical webcams.
    focal_px : focal length (px), overrides ``hfov_deg``.
    height_m : camera height above the floor (m), scalar or range.
    target : (3,) m, centre of the performer's volume the cameras look at (jittered by
        ``target_jitter_m`` per camera so optical axes do not meet exactly); see
        :func:`performer_target`.
    facing_deg : azimuth (degrees, from +x towards +y) of the rig's centre as seen from the target.
    roll_deg : camera roll about its optical axis (degrees).
    distortion : draw mild webcam distortion (k1, k2, p1, p2, k3); False = none (zeros).
    names : camera names (default ``cam_0 … cam_{n-1}``).

    Returns
    -------
    list of :class:`streamer.geometry.camera.Camera`.
    """
    if n_cams < 1:
        raise ConfigError(f"rig: n_cams must be ≥ 1, got {n_cams}")
    w, h = int(resolution[0]), int(resolution[1])
    if w <= 0 or h <= 0:
        raise ConfigError(f"rig: resolution must be positive, got {resolution!r}", "e.g. 640x480")
    names = list(names) if names is not None else [f"cam_{i}" for i in range(n_cams)]
    if hfov_deg is None:
        hfov_deg = (52.0, 60.0) if w / h < 1.5 else (62.0, 70.0)
    if len(names) != n_cams:
        raise ConfigError(f"rig: {len(names)} names for {n_cams} cameras")
    seps = [_draw(rng, separation_deg, "separation_deg") for _ in range(n_cams - 1)]
    az = np.concatenate([[0.0], np.cumsum(seps)]) if n_cams > 1 else np.zeros(1)
    az = np.deg2rad(az - az[-1] / 2 + _draw(rng, facing_deg, "facing_deg"))
    target = np.asarray(target, float)
    cams = []
    for i in range(n_cams):
        d = _draw(rng, distance_m, "distance_m")
        hz = _draw(rng, height_m, "height_m")
        center = np.array([target[0] + d * math.cos(az[i]), target[1] + d * math.sin(az[i]), hz])
        aim = target + rng.uniform(-target_jitter_m, target_jitter_m, 3) * np.array([1.0, 1.0, 0.5])
        R = look_at(center, aim, math.radians(_draw(rng, roll_deg, "roll_deg")))
        f = float(focal_px) if focal_px else (w / 2) / math.tan(math.radians(_draw(rng, hfov_deg, "hfov_deg")) / 2)
        fx = f * rng.uniform(0.995, 1.005)
        fy = f * rng.uniform(0.995, 1.005)
        cx = (w - 1) / 2 + rng.uniform(-0.02, 0.02) * w
        cy = (h - 1) / 2 + rng.uniform(-0.02, 0.02) * h
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        if distortion:
            dist = np.array([rng.uniform(-0.15, 0.05), rng.uniform(-0.05, 0.1), rng.normal(0, 5e-4),
                             rng.normal(0, 5e-4), 0.0])
        else:
            dist = np.zeros(5)
        cams.append(Camera(name=names[i], size=(w, h), K=K, dist=dist, R=R, t=-R @ center))
    return cams


def performer_target(joints: np.ndarray) -> np.ndarray:
    """Where a rig should look for a motion (T, 16, 3) m: the mean pelvis position horizontally,
    halfway between the lowest and highest joint vertically (so head and feet fit the view)."""
    J = np.asarray(joints, float).reshape(-1, 16, 3)
    pel = J[:, 0]
    z = J[..., 2]
    return np.array([np.nanmean(pel[:, 0]), np.nanmean(pel[:, 1]), 0.5 * (np.nanmin(z) + np.nanmax(z))])


@dataclass(frozen=True)
class CameraClock:
    """Capture clock of one free-running camera.

    Attributes
    ----------
    period_ns : nominal frame period (ns).
    offset_ns : phase of this camera's frames relative to the reference time base (ns).
    jitter_ns : standard deviation of each capture time around its nominal slot (ns);
        clipped to ±period/3 so frame order is kept.
    drop : probability that a frame is lost (never delivered).
    """

    period_ns: int
    offset_ns: int = 0
    jitter_ns: float = 0.0
    drop: float = 0.0

    def capture_times(self, n: int, rng: np.random.Generator, start_ns: int = 0) -> np.ndarray:
        """Capture stamps (n,) int64 ns of frames 0 … n−1 on the host clock."""
        k = np.arange(n, dtype=np.int64)
        t = start_ns + k * self.period_ns + self.offset_ns
        if self.jitter_ns > 0:
            lim = self.period_ns / 3
            t = t + np.clip(rng.normal(0.0, self.jitter_ns, n), -lim, lim).round().astype(np.int64)
        return t.astype(np.int64)

    def dropped(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Which of n frames are lost: (n,) bool."""
        return rng.random(n) < self.drop if self.drop > 0 else np.zeros(n, bool)


def make_clocks(n_cams: int, fps: float, *, offset_ms: float | Sequence[float] = 0.0,
                jitter_ms: float = 0.0, drop: float = 0.0) -> list[CameraClock]:
    """Clocks for ``n_cams`` cameras at ``fps``.

    ``offset_ms`` scalar → camera *i* is offset by ``i × offset_ms`` (camera 0 = the reference);
    a sequence gives each camera's offset explicitly. ``jitter_ms`` applies to every camera.
    """
    if fps <= 0:
        raise ConfigError(f"clock: fps must be > 0, got {fps}")
    period = int(round(1e9 / fps))
    if isinstance(offset_ms, (int, float)):
        offs = [i * float(offset_ms) for i in range(n_cams)]
    else:
        offs = [float(o) for o in offset_ms]
        if len(offs) != n_cams:
            raise ConfigError(f"clock: {len(offs)} offsets for {n_cams} cameras")
    if jitter_ms < 0 or not 0 <= drop < 1:
        raise ConfigError(f"clock: jitter_ms must be ≥ 0 and drop in [0, 1), got {jitter_ms}, {drop}")
    return [CameraClock(period, int(round(o * 1e6)), jitter_ms * 1e6, drop) for o in offs]

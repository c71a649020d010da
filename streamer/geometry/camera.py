"""Camera calibration model and its TOML file (aniposelib layout).

File layout (interoperates with anipose / Pose2Sim)::

    [cam_0]
    name = "left"
    size = [640, 480]                       # width, height (px)
    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortions = [k1, k2, p1, p2, k3]      # OpenCV model (4, 5, 8, 12 or 14 coefficients)
    rotation = [rx, ry, rz]                 # Rodrigues vector, world → camera
    translation = [tx, ty, tz]              # metres, world → camera: x_c = R x_w + t
    rms_px = 0.21                           # optional: calibration reprojection RMS

    [metadata]
    ...

World frame: right-handed, metres, z up.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from streamer.errors import ConfigError

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


@dataclass
class Camera:
    """One calibrated camera.

    Attributes
    ----------
    K : (3, 3) float64 intrinsic matrix (px).
    dist : (n,) float64 OpenCV distortion coefficients, n in {4, 5, 8, 12, 14}.
    R : (3, 3) float64 rotation world → camera.
    t : (3,) float64 translation world → camera (metres).
    size : (width, height) px.
    """

    name: str
    size: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rms_px: float | None = None

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64)
        self.dist = np.asarray(self.dist, dtype=np.float64).ravel()
        self.R = np.asarray(self.R, dtype=np.float64)
        if self.R.shape == (3,) or self.R.shape == (3, 1):
            self.R = cv2.Rodrigues(self.R.reshape(3, 1))[0]
        self.t = np.asarray(self.t, dtype=np.float64).ravel()
        self.size = (int(self.size[0]), int(self.size[1]))
        validate_camera(self)

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix K [R | t] (for *undistorted* pixel coordinates)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def Rt(self) -> np.ndarray:
        """(3, 4) extrinsic matrix [R | t] (for normalised coordinates)."""
        return np.hstack([self.R, self.t[:, None]])

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates (metres)."""
        return -self.R.T @ self.t

    def project(self, X: np.ndarray) -> np.ndarray:
        """World points (N, 3) m → distorted pixel coordinates (N, 2). NaN in → NaN out."""
        X = np.asarray(X, dtype=np.float64).reshape(-1, 3)
        out = np.full((len(X), 2), np.nan)
        ok = np.isfinite(X).all(axis=1)
        if ok.any():
            rvec = cv2.Rodrigues(self.R)[0]
            p, _ = cv2.projectPoints(X[ok], rvec, self.t, self.K, self.dist)
            out[ok] = p.reshape(-1, 2)
        return out

    def depth(self, X: np.ndarray) -> np.ndarray:
        """Depth (N,) along the optical axis of world points (N, 3) (metres)."""
        return (np.asarray(X, dtype=np.float64).reshape(-1, 3) @ self.R.T + self.t)[:, 2]

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) → normalised image coordinates (N, 2). NaN in → NaN out."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        out = np.full_like(uv, np.nan)
        ok = np.isfinite(uv).all(axis=1)
        if ok.any():
            out[ok] = cv2.undistortPoints(uv[ok].reshape(-1, 1, 2), self.K, self.dist, None, None, None,
                                          _UNDISTORT_CRITERIA).reshape(-1, 2)
        return out

    def to_toml_table(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name, "size": list(self.size), "matrix": self.K.tolist(),
            "distortions": self.dist.tolist(),
            "rotation": cv2.Rodrigues(self.R)[0].ravel().tolist(), "translation": self.t.tolist()}
        if self.rms_px is not None:
            d["rms_px"] = float(self.rms_px)
        return d


def validate_camera(cam: Camera) -> None:
    """Raise ConfigError naming the camera and the bad field."""
    n = cam.name
    if cam.K.shape != (3, 3) or not np.isfinite(cam.K).all():
        raise ConfigError(f"camera {n!r}: matrix must be a finite 3×3 matrix, got shape {cam.K.shape}",
                          "re-run `streamer calibrate`")
    if cam.K[0, 0] <= 0 or cam.K[1, 1] <= 0 or abs(cam.K[2, 2] - 1) > 1e-9 or np.any(cam.K[2, :2] != 0):
        raise ConfigError(f"camera {n!r}: matrix is not an intrinsic matrix "
                          "(fx, fy > 0, last row [0, 0, 1])", "re-run `streamer calibrate`")
    if cam.dist.size not in (0, 4, 5, 8, 12, 14) or not np.isfinite(cam.dist).all():
        raise ConfigError(f"camera {n!r}: distortions must have 4, 5, 8, 12 or 14 finite coefficients, "
                          f"got {cam.dist.size}", "use the OpenCV distortion model")
    if cam.R.shape != (3, 3) or not np.isfinite(cam.R).all() or \
            np.abs(cam.R @ cam.R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(cam.R) < 0.999:
        raise ConfigError(f"camera {n!r}: rotation is not a rotation matrix (R Rᵀ ≠ I or det ≠ 1)",
                          "store rotation as a Rodrigues vector or a proper 3×3 rotation")
    if cam.t.shape != (3,) or not np.isfinite(cam.t).all():
        raise ConfigError(f"camera {n!r}: translation must be 3 finite numbers (metres)")
    if cam.size[0] <= 0 or cam.size[1] <= 0:
        raise ConfigError(f"camera {n!r}: size must be [width, height] > 0, got {list(cam.size)}")


def load_calibration(path: str | Path) -> list[Camera]:
    """Read an aniposelib-style calibration TOML → cameras in ``cam_0, cam_1, …`` order."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"calibration file {str(path)!r} not found",
                          "run `streamer calibrate` or point the config at an existing file")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"calibration {path}: invalid TOML: {e}",
                          "fix the file, or make it again with `streamer calibrate` (docs/session-guide.md)") from None
    return cameras_from_dict(raw, str(path))


def calibration_world(path: str | Path, data: bytes | None = None) -> str | None:
    """The world frame a ``streamer calibrate`` file (or its ``data``, e.g. a recording's
    attachment) records in its ``[metadata]`` (``camera0``, ``camera0-level``, ``board:F``, …), or
    None when it records none or cannot be read."""
    try:
        meta = tomllib.loads(Path(path).read_text() if data is None else data.decode()).get("metadata", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    world = meta.get("world") if isinstance(meta, dict) else None
    return world if isinstance(world, str) else None


def cameras_from_dict(raw: dict[str, Any], where: str = "calibration") -> list[Camera]:
    keys = sorted((k for k in raw if k.startswith("cam_")), key=lambda k: int(k[4:]) if k[4:].isdigit() else 1 << 30)
    if not keys:
        raise ConfigError(f"{where}: no [cam_0] … tables", "write the aniposelib layout (see streamer/geometry/camera.py)")
    cams = []
    for k in keys:
        c = raw[k]
        missing = [f for f in ("size", "matrix", "distortions", "rotation", "translation") if f not in c]
        if missing:
            raise ConfigError(f"{where}: [{k}] lacks {', '.join(missing)}")
        try:
            cams.append(Camera(name=str(c.get("name", k)), size=tuple(c["size"]), K=np.array(c["matrix"], float),
                               dist=np.array(c["distortions"], float), R=np.array(c["rotation"], float),
                               t=np.array(c["translation"], float), rms_px=c.get("rms_px")))
        except (ValueError, TypeError) as e:
            raise ConfigError(f"{where}: [{k}] has malformed numbers: {e}") from None
    return cams


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return repr(f) if math.isfinite(f) else ("nan" if math.isnan(f) else ("inf" if f > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_tables(tables: dict[str, dict[str, Any]]) -> str:
    """Write a TOML document of flat tables (values: numbers, strings, nested lists)."""
    out = []
    for name, tab in tables.items():
        out.append(f"[{name}]")
        out.extend(f"{k} = {toml_value(v)}" for k, v in tab.items())
        out.append("")
    return "\n".join(out)


def dumps_calibration(cams: list[Camera], metadata: dict[str, Any] | None = None) -> str:
    tables = {f"cam_{i}": c.to_toml_table() for i, c in enumerate(cams)}
    if metadata:
        tables["metadata"] = metadata
    return dumps_tables(tables)


def save_calibration(path: str | Path, cams: list[Camera], metadata: dict[str, Any] | None = None) -> None:
    from streamer.io.atomic import atomic_write
    atomic_write(path, dumps_calibration(cams, metadata))

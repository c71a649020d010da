"""Joints → marker files: TRC (OpenSim, Pose2Sim) and C3D (biomechanics).

One marker per joint, named as in :data:`streamer.skeleton.JOINT_NAMES`, one row per frame at
the session's rate (frames a recording lacks are rows of missing markers).

TRC: OpenSim's tab-separated layout as Pose2Sim writes it (``PathFileType 4 (X/Y/Z)``, the
``DataRate … OrigNumFrames`` header, ``Frame#`` from 1, ``Time`` in s from the session start).
Axes are turned Y-up the way Pose2Sim does (``zup2yup``): X_trc = world y, Y_trc = world z
(up), Z_trc = world x — a rotation, so handedness is kept. Units ``m`` (default) or ``mm``.
A missing joint is written ``NaN`` (OpenSim's reader and pandas/Pose2Sim read it as missing, a
gap OpenSim's IK skips; empty fields, which some writers use, break OpenSim's reader when the
last marker of a row is missing).

C3D: through the ``c3d`` package, float points in millimetres (``POINT:UNITS mm``), the world
frame as is (Z up, as in most labs), ``POINT:RATE`` = fps, ``POINT:LABELS`` = joint names. A
missing joint has residual −1, the C3D mark of an invalid point (readers show NaN or 0 with
residual −1).
"""
from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from streamer.errors import ConfigError
from streamer.skeleton import JOINT_NAMES

#: world (x, y, z), z up → TRC (y, z, x), y up (Pose2Sim's zup2yup)
TRC_FROM_WORLD = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
TRC_UNITS = {"m": 1.0, "mm": 1000.0}


def stated_fps(fps: float) -> float:
    """A rate estimated from stamps as the files state it: 6 significant digits
    (30.000000300000004 → 30.0), the TRC header's, C3D's and the annotations JSON's."""
    return float(f"{fps:.6g}")


def trc_text(joints: np.ndarray, fps: float, name: str = "session.trc", units: str = "m") -> str:
    """The TRC file of ``joints`` (F, 16, 3) metres, world frame z-up, NaN = missing.

    Values have 6 decimals in metres (1 µm) or 3 in millimetres.
    """
    if units not in TRC_UNITS:
        raise ConfigError(f"TRC units {units!r}", f"use one of {', '.join(TRC_UNITS)}")
    X = np.asarray(joints, np.float64) @ TRC_FROM_WORLD.T * TRC_UNITS[units]
    F, M = X.shape[0], X.shape[1]
    dec = 6 if units == "m" else 3
    out = io.StringIO()
    out.write(f"PathFileType\t4\t(X/Y/Z)\t{Path(name).name}\n")
    out.write("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n")
    r = f"{stated_fps(fps):g}"
    out.write(f"{r}\t{r}\t{F}\t{M}\t{units}\t{r}\t1\t{F}\n")
    out.write("Frame#\tTime\t" + "\t\t\t".join(JOINT_NAMES) + "\t\t\n")
    out.write("\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(M)) + "\n")
    out.write("\n")
    for f in range(F):
        vals = ["NaN" if not np.isfinite(v) else f"{v:.{dec}f}" for v in X[f].ravel()]
        out.write(f"{f + 1}\t{f / fps:.6f}\t" + "\t".join(vals) + "\n")
    return out.getvalue()


def c3d_bytes(joints: np.ndarray, fps: float) -> bytes:
    """The C3D file of ``joints`` (F, 16, 3) metres, world frame z-up, NaN = missing.

    Points are float32 millimetres; residual 0 for a measured point, −1 for a missing one.
    """
    import c3d
    X = np.asarray(joints, np.float64) * 1000.0
    if len(X) == 0:
        raise ConfigError("C3D: no frames to write", "export a session with joints")
    w = c3d.Writer(point_rate=stated_fps(fps), analog_rate=0.0, point_scale=-1.0, point_units="mm  ")
    w.set_point_labels([n.ljust(16) for n in JOINT_NAMES])
    ok = np.isfinite(X).all(-1)
    pts = np.zeros((len(X), X.shape[1], 5), np.float32)
    pts[..., :3] = np.where(ok[..., None], X, 0.0)
    pts[..., 3] = np.where(ok, 0.0, -1.0)
    empty = np.zeros((0, 0), np.float32)
    w.add_frames([(p, empty) for p in pts])
    buf = io.BytesIO()
    with warnings.catch_warnings():       # the c3d package warns that a marker file has no analog data
        warnings.filterwarnings("ignore", message="No analog data", category=UserWarning)
        w.write(buf)
    return buf.getvalue()

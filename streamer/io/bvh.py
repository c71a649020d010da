"""BVH (Biovision hierarchy) motion files → clips in the 16-joint skeleton.

A joint's global rotation is R_parent · R_local, R_local = the product of its rotation channels in
the order listed (``Zrotation Xrotation Yrotation`` → Rz·Rx·Ry); its origin is the parent's
origin + R_parent · t, t = its position channels if it has any (they replace the OFFSET, as
Blender's importer and exporter treat them), else its OFFSET; :mod:`streamer.export.bvh` writes
files this reads back exactly. Joint names are matched case-insensitively after stripping a
``namespace:`` prefix, against the common CMU-BVH / Mixamo / Poser / MotionBuilder names
(:data:`NAMES`), or a user map.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from streamer.errors import SchemaError
from streamer.geometry.rotation import axis_rotation
from streamer.io.clips import Clip
from streamer.skeleton import JOINT_INDEX, N_JOINTS

#: our joint -> candidate BVH joint names (first found wins)
NAMES: dict[str, tuple[str, ...]] = {
    "pelvis": ("hips", "hip", "pelvis", "root"),
    "chest": ("spine1", "chest", "spine2", "spine"),
    "neck": ("neck", "neck1"),
    "head": ("head",),
    "l_shoulder": ("leftarm", "lshldr", "leftupperarm", "l_upperarm"),
    "l_elbow": ("leftforearm", "lforearm", "leftlowerarm", "l_forearm"),
    "l_hand": ("lefthand", "lhand", "l_hand"),
    "r_shoulder": ("rightarm", "rshldr", "rightupperarm", "r_upperarm"),
    "r_elbow": ("rightforearm", "rforearm", "rightlowerarm", "r_forearm"),
    "r_hand": ("righthand", "rhand", "r_hand"),
    "l_hip": ("leftupleg", "lthigh", "leftupperleg", "l_thigh"),
    "l_knee": ("leftleg", "lshin", "leftlowerleg", "l_calf"),
    "l_foot": ("leftfoot", "lfoot", "l_foot"),
    "r_hip": ("rightupleg", "rthigh", "rightupperleg", "r_thigh"),
    "r_knee": ("rightleg", "rshin", "rightlowerleg", "r_calf"),
    "r_foot": ("rightfoot", "rfoot", "r_foot"),
}
_UP = {"y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), "z": np.eye(3)}


def read_bvh(path: str | Path) -> tuple[list[dict], np.ndarray, float]:
    """Parse → (joints [{name, parent, offset (3,), channels [str], col, end (3,) or None}],
    motion (F, C) float64, frame time s)."""
    path = str(path)
    try:
        tok = Path(path).read_text(encoding="latin-1").split()
    except OSError as e:
        raise SchemaError(f"BVH {path}: cannot read ({e})") from None
    joints: list[dict] = []
    stack: list[int] = []
    i, col, last = 0, 0, -1
    try:
        if tok[0].upper() != "HIERARCHY":
            raise SchemaError(f"BVH {path}: does not start with HIERARCHY")
        i = 1
        while tok[i].upper() != "MOTION":
            t = tok[i].upper()
            if t in ("ROOT", "JOINT"):
                joints.append({"name": tok[i + 1], "parent": stack[-1] if stack else -1, "offset": np.zeros(3),
                               "channels": [], "col": col, "end": None})
                last = len(joints) - 1
                i += 2
            elif t == "END":                      # End Site { OFFSET x y z }
                j = stack[-1]
                joints[j]["end"] = np.array([float(x) for x in tok[i + 4:i + 7]])
                i += 8
            elif t == "{":
                stack.append(last)
                i += 1
            elif t == "}":
                stack.pop()
                i += 1
            elif t == "OFFSET":
                joints[stack[-1]]["offset"] = np.array([float(x) for x in tok[i + 1:i + 4]])
                i += 4
            elif t == "CHANNELS":
                n = int(tok[i + 1])
                joints[stack[-1]]["channels"] = [c.lower() for c in tok[i + 2:i + 2 + n]]
                joints[stack[-1]]["col"] = col
                col += n
                i += 2 + n
            else:
                raise SchemaError(f"BVH {path}: unexpected token {tok[i]!r} in HIERARCHY")
        n_frames = int(tok[i + 2])
        frame_time = float(tok[i + 5])
        vals = np.array(tok[i + 6:i + 6 + n_frames * col], dtype=np.float64)
    except (IndexError, ValueError) as e:
        raise SchemaError(f"BVH {path}: malformed ({e})") from None
    if vals.size != n_frames * col or not joints:
        raise SchemaError(f"BVH {path}: expected {n_frames} frames × {col} channels, got {vals.size} values")
    return joints, vals.reshape(n_frames, col), frame_time


def bvh_positions(joints: list[dict], motion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics → joint origins (F, J, 3) in file units/axes and global rotations
    (F, J, 3, 3)."""
    F = motion.shape[0]
    P = np.zeros((F, len(joints), 3))
    R = np.zeros((F, len(joints), 3, 3))
    for k, j in enumerate(joints):
        Rl = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        local = np.broadcast_to(j["offset"], (F, 3)).copy()
        if any(ch.endswith("position") for ch in j["channels"]):
            local[:] = 0.0                      # position channels replace the OFFSET (as Blender reads them)
        for c, ch in enumerate(j["channels"]):
            v = motion[:, j["col"] + c]
            if ch.endswith("rotation"):
                Rl = Rl @ axis_rotation(ch[0], np.radians(v))
            elif ch.endswith("position"):
                local[:, "xyz".index(ch[0])] = v
        if j["parent"] < 0:
            P[:, k] = local
            R[:, k] = Rl
        else:
            p = j["parent"]
            P[:, k] = P[:, p] + np.einsum("fij,fj->fi", R[:, p], local)
            R[:, k] = R[:, p] @ Rl
    return P, R


def load_bvh(path: str | Path, scale: float | str = "auto", up: str = "y",
             names: dict[str, str] | None = None, label: str = "", fps: float | None = None) -> Clip:
    """A BVH file → Clip (world frame, metres, z up).

    Parameters
    ----------
    scale : metres per file unit, or "auto" (standing height from the first frame: metres,
        centimetres or millimetres; anything else must be given).
    up : the file's up axis, "y" (usual) or "z".
    names : our joint -> BVH joint name, overriding :data:`NAMES`.
    label : the clip label (default: the file stem).  fps : decimate to this rate (integer factor).
    """
    if up not in _UP:
        raise SchemaError(f"BVH up axis {up!r}", "use 'y' or 'z'")
    bj, motion, frame_time = read_bvh(path)
    index = {j["name"].split(":")[-1].lower(): k for k, j in enumerate(bj)}
    P, R = bvh_positions(bj, motion)
    out = np.empty((len(motion), N_JOINTS, 3))
    for ours, cands in NAMES.items():
        want = [names[ours]] if names and ours in names else cands
        k = next((index[c.split(":")[-1].lower()] for c in want if c.split(":")[-1].lower() in index), None)
        if k is None:
            raise SchemaError(f"BVH {path}: no joint for {ours!r} (tried {', '.join(want)})",
                              "pass names={'" + ours + "': '<bvh joint>'}")
        out[:, JOINT_INDEX[ours]] = P[:, k]
        if ours == "head" and bj[k]["end"] is not None:          # head centre, not the neck top
            out[:, JOINT_INDEX[ours]] += 0.5 * (R[:, k] @ bj[k]["end"])
    out = out @ _UP[up].T
    if scale == "auto":
        h = float(np.ptp(out[0, :, 2]))
        for s, (lo, hi) in ((1.0, (0.8, 2.6)), (0.01, (80.0, 260.0)), (0.001, (800.0, 2600.0))):
            if lo <= h <= hi:
                scale = s
                break
        else:
            raise SchemaError(f"BVH {path}: cannot infer units from a standing height of {h:.3g}",
                              "pass --scale (metres per file unit: 0.01 for centimetres, …)")
    out *= float(scale)
    src_fps = 1.0 / frame_time if frame_time > 0 else 30.0
    step = 1
    if fps is not None:
        r = src_fps / fps
        if r < 1 or abs(r - round(r)) > 1e-3:
            raise SchemaError(f"BVH {path}: cannot decimate {src_fps:.4g} fps to {fps} fps",
                              "use an integer divisor of the source rate, or fps=None")
        step = int(round(r))
    out = out[::step]
    out[..., :2] -= np.median(out[:, JOINT_INDEX["pelvis"], :2], axis=0)
    return Clip(joints=out.astype(np.float32), fps=src_fps / step, label=label or Path(path).stem,
                path=str(path), extra={"dataset": "bvh", "scale": float(scale)})

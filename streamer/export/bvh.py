"""Joints → BVH (Biovision hierarchy): the 16-joint skeleton with the session's bone lengths.

Hierarchy (CMU/Mixamo names, so :mod:`streamer.io.bvh` and Blender's importer recognise them)::

    Hips (pelvis, 6 channels) ─ Spine (chest) ─ Neck ─ Head
      │                          ├ LeftShoulder ─ LeftArm (l_shoulder) ─ LeftForeArm (l_elbow) ─ LeftHand
      │                          └ RightShoulder ─ RightArm ─ RightForeArm ─ RightHand
      ├ LHipJoint ─ LeftUpLeg (l_hip) ─ LeftLeg (l_knee) ─ LeftFoot (l_foot)
      └ RHipJoint ─ RightUpLeg ─ RightLeg ─ RightFoot

``LeftShoulder``/``RightShoulder`` (clavicles) and ``L/RHipJoint`` have zero offsets: they sit on
the chest and the pelvis and carry the rotation of the bone to the shoulder/hip, so every bone
has its own joint. Offsets: the session's bone lengths (:func:`bone_lengths`) along a T-pose
facing +Z. Rotations: the pelvis and chest frames from the spine and the hip/shoulder lines;
every other joint the shortest-arc (swing, no twist) rotation that aims its bone, relative to
its parent. End joints (head, hands, feet) keep their parent's rotation; their End Site has
zero length (:mod:`streamer.io.bvh` takes the head at the joint, not half-way up the End Site).

Stretch (default): every joint with an offset also gets position channels holding that offset
stretched to the frame's bone length (position channels replace the OFFSET, as Blender reads
and writes them), so the joints are reproduced exactly even though a pose stage's bone lengths
vary by millimetres. ``stretch=False``: rotations only (rigid bones), for readers that refuse
position channels on joints; positions then deviate by the bone-length variation.

File axes and units: Y up, X = world x, Z = −world y (a rotation of the z-up world; Blender's
default BVH import, forward −Z / up Y, brings it back to Blender's z-up scene unchanged);
``scale`` file units per metre (1 = metres, Blender's default import scale; 100 = centimetres).
Channels ``Zrotation Xrotation Yrotation`` (R = Rz·Rx·Ry), angles unwrapped across frames.

Missing joints (NaN): a joint whose bone cannot be aimed in a frame (either end missing) keeps
its previous local rotation (the T-pose before its first good frame); a missing pelvis holds the
previous root position. The pelvis and chest frames, aimed along the spine and twisted by the
hip / shoulder line, take the other line's twist while theirs is missing, and the shortest arc
from their last frame when neither is seen (their bone still lands). :func:`solve_bvh` returns
those masks (``held``, ``filled``) so callers can report them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from streamer.geometry.rotation import rodrigues
from streamer.skeleton import JOINT_INDEX, N_JOINTS

J = JOINT_INDEX
_X, _Y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
#: world (x, y, z), z up → file (x, z, −y), y up
TO_FILE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

#: (BVH name, our joint at its origin, parent BVH name, rest direction of its offset or None = zero)
HIERARCHY: tuple[tuple[str, int, str | None, np.ndarray | None], ...] = (
    ("Hips", J["pelvis"], None, None),
    ("Spine", J["chest"], "Hips", _Y),
    ("Neck", J["neck"], "Spine", _Y),
    ("Head", J["head"], "Neck", _Y),
    ("LeftShoulder", J["chest"], "Spine", None),
    ("LeftArm", J["l_shoulder"], "LeftShoulder", _X),
    ("LeftForeArm", J["l_elbow"], "LeftArm", _X),
    ("LeftHand", J["l_hand"], "LeftForeArm", _X),
    ("RightShoulder", J["chest"], "Spine", None),
    ("RightArm", J["r_shoulder"], "RightShoulder", -_X),
    ("RightForeArm", J["r_elbow"], "RightArm", -_X),
    ("RightHand", J["r_hand"], "RightForeArm", -_X),
    ("LHipJoint", J["pelvis"], "Hips", None),
    ("LeftUpLeg", J["l_hip"], "LHipJoint", _X),
    ("LeftLeg", J["l_knee"], "LeftUpLeg", -_Y),
    ("LeftFoot", J["l_foot"], "LeftLeg", -_Y),
    ("RHipJoint", J["pelvis"], "Hips", None),
    ("RightUpLeg", J["r_hip"], "RHipJoint", -_X),
    ("RightLeg", J["r_knee"], "RightUpLeg", -_Y),
    ("RightFoot", J["r_foot"], "RightLeg", -_Y),
)
NAMES = tuple(h[0] for h in HIERARCHY)
PARENT = tuple(-1 if h[2] is None else NAMES.index(h[2]) for h in HIERARCHY)
#: frame-defining joints: BVH name → (aim child, (a, b) joints whose a − b sets the twist, rest twist)
FRAMES = {"Hips": ("Spine", (J["l_hip"], J["r_hip"]), _X),
          "Spine": ("Neck", (J["l_shoulder"], J["r_shoulder"]), _X)}
CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
POSITION = ("Xposition", "Yposition", "Zposition")
ROOT_CHANNELS = POSITION + CHANNELS


def joint_channels(k: int, stretch: bool) -> tuple[str, ...]:
    """Channels of BVH joint ``k``: the root and (with ``stretch``) every joint with an offset
    get positions before the rotations."""
    return ROOT_CHANNELS if PARENT[k] < 0 or (stretch and HIERARCHY[k][3] is not None) else CHANNELS


@dataclass
class BvhMotion:
    """A solved BVH: ``offsets`` (K, 3) file units, ``motion`` (F, 6 + 3 (K − 1)) channel values
    (root position in file units, angles in degrees), ``held`` (F, K) bool (rotation held over
    missing joints; column 0 also when the root position is held), ``filled`` (F, 16) bool: our
    joint's BVH position depends on a held value (it is not a measurement), ``frame_time`` s."""

    offsets: np.ndarray
    motion: np.ndarray
    held: np.ndarray
    filled: np.ndarray
    frame_time: float
    stretch: bool = False


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-9, v / n, np.nan)


def _basis(d: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(…, 3, 3) columns: d, t orthogonalised against d, their cross product (NaN if degenerate)."""
    e1 = _unit(d)
    e2 = _unit(t - (t * e1).sum(-1, keepdims=True) * e1)
    return np.stack([e1, e2, np.cross(e1, e2)], -1)


def _swing(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(F, 3, 3) shortest-arc rotations taking unit u (F, 3) to unit v (F, 3) (NaN rows stay NaN)."""
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis, axis=-1), (u * v).sum(-1)
    ang = np.arctan2(s, c)
    # opposite directions: any axis perpendicular to u
    perp = np.cross(u, np.where(np.abs(u[:, :1]) < 0.9, _X, _Y))
    ax = np.where((s < 1e-9)[:, None], perp, axis)
    R = rodrigues(_unit(ax) * ang[:, None])
    ok = np.isfinite(u).all(-1) & np.isfinite(v).all(-1)
    return np.where(ok[:, None, None], R, np.nan)


def _fill(local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward-fill NaN frames of (F, 3, 3) rotations (identity before the first); → (filled, held)."""
    bad = ~np.isfinite(local).all((-1, -2))
    idx = np.where(~bad, np.arange(len(local)), -1)
    idx = np.maximum.accumulate(idx)
    out = np.where((idx >= 0)[:, None, None], local[np.maximum(idx, 0)], np.eye(3))
    return out, bad


def _frame(X: np.ndarray, name: str, aim: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """(F, 3, 3) global frame of the pelvis or chest: its bone ``aim`` (F, 3) with the twist of
    its own line (hips / shoulders), else of the other one's; where neither is seen but the bone
    is, the shortest arc from the last frame's (so the bone, and all below it, still land)."""
    out, rest_frame = np.full((len(X), 3, 3), np.nan), _basis(rest, FRAMES[name][2])
    for other in (name, *(n for n in FRAMES if n != name)):
        a, b = FRAMES[other][1]
        R = _basis(aim, X[:, a] - X[:, b]) @ rest_frame.T
        out = np.where(np.isfinite(out).all((-1, -2))[:, None, None], out, R)
    held, bad = _fill(out)
    swing = _swing(held @ _unit(rest), _unit(aim)) @ held
    return np.where((bad & np.isfinite(aim).all(-1))[:, None, None], swing, out)


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """(16,) metres: length of the bone parent(j) → j (NaN for the root): the median over every
    frame with both ends finite, like the pose stage's :class:`streamer.pose.bones.BoneLengths`
    but over the whole session; bones never seen get the body proportions of
    :data:`streamer.pose.bones.NOMINAL_RATIO` scaled to the measured ones."""
    from streamer.pose.bones import constraint_pairs, nominal_ratios
    X = np.asarray(joints, np.float64)
    pairs = constraint_pairs()[:N_JOINTS]
    out = np.full(N_JOINTS, np.nan)
    for j, (a, b) in enumerate(pairs):
        if a >= 0:
            d = np.linalg.norm(X[:, b] - X[:, a], axis=-1)
            d = d[np.isfinite(d)]
            out[j] = np.median(d) if len(d) else np.nan
    nominal = nominal_ratios(pairs)
    known = np.isfinite(out) & np.isfinite(nominal)
    todo = ~np.isfinite(out) & np.isfinite(nominal)
    if known.sum() >= 3 and todo.any():
        out[todo] = float(np.median(out[known] / nominal[known])) * nominal[todo]
    return out


def _length(lengths: np.ndarray, joint: int, name: str) -> float:
    v = float(lengths[joint])
    if not np.isfinite(v):
        from streamer.errors import SchemaError
        raise SchemaError(f"BVH: no length for the bone to {name} (its joints are never seen together)",
                          "export a session in which the whole body is visible at least once, or leave out bvh")
    return v


def solve_bvh(joints: np.ndarray, fps: float, scale: float = 1.0, lengths: np.ndarray | None = None,
              stretch: bool = True) -> BvhMotion:
    """Per-frame rotations that reproduce ``joints`` on the fixed-offset hierarchy.

    Parameters
    ----------
    joints : (F, 16, 3) float, metres, world frame z-up, NaN = missing.
    fps : frame rate, Hz.   scale : file units per metre.
    lengths : (16,) bone lengths (default :func:`bone_lengths`).
    stretch : give every bone's child joint position channels holding the frame's deviation from
        the bone length, along the bone (exact positions even where the lengths vary); False =
        rotations only (rigid bones: what retargeting tools expect; positions then deviate by
        the length variation).
    """
    X = np.asarray(joints, np.float64) @ TO_FILE.T * scale          # (F, 16, 3) file frame
    F = len(X)
    L = (bone_lengths(joints) if lengths is None else np.asarray(lengths, np.float64)) * scale
    K = len(HIERARCHY)
    offsets = np.zeros((K, 3))
    for k, (name, j, _parent, rest) in enumerate(HIERARCHY):
        if rest is not None:
            offsets[k] = rest * _length(L, j, name)
    children = {k: [c for c in range(K) if PARENT[c] == k] for k in range(K)}
    glob = np.zeros((K, F, 3, 3))
    local = np.zeros((K, F, 3, 3))
    held = np.zeros((F, K), bool)
    for k, (name, j, _parent, _rest) in enumerate(HIERARCHY):
        p = PARENT[k]
        Rp = np.broadcast_to(np.eye(3), (F, 3, 3)) if p < 0 else glob[p]
        if name in FRAMES:
            c = NAMES.index(FRAMES[name][0])
            lk = np.swapaxes(Rp, -1, -2) @ _frame(X, name, X[:, HIERARCHY[c][1]] - X[:, j], offsets[c])
        elif children[k]:
            c = next(c for c in children[k] if HIERARCHY[c][3] is not None)
            u = Rp @ _unit(offsets[c])
            v = _unit(X[:, HIERARCHY[c][1]] - X[:, j])
            lk = np.swapaxes(Rp, -1, -2) @ _swing(u, v) @ Rp
        else:
            lk = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        local[k], held[:, k] = _fill(lk)
        glob[k] = Rp @ local[k]
    root = X[:, J["pelvis"]].copy()
    bad = ~np.isfinite(root).all(-1)
    idx = np.maximum.accumulate(np.where(~bad, np.arange(F), -1))
    first = int(np.argmax(~bad)) if (~bad).any() else 0
    root = np.where((idx >= 0)[:, None], root[np.maximum(idx, 0)], root[first] if (~bad).any() else 0.0)
    held[:, 0] |= bad
    from scipy.spatial.transform import Rotation
    cols = []
    for k in range(K):
        if PARENT[k] < 0:
            cols.append(root)
        elif stretch and HIERARCHY[k][3] is not None:
            d = np.linalg.norm(X[:, HIERARCHY[k][1]] - X[:, HIERARCHY[PARENT[k]][1]], axis=-1)
            d = np.where(np.isfinite(d), d, np.linalg.norm(offsets[k]))
            cols.append(d[:, None] * HIERARCHY[k][3])           # the offset, stretched to the frame's length
        e = Rotation.from_matrix(local[k]).as_euler("ZXY", degrees=True)   # intrinsic: Rz·Rx·Ry
        cols.append(np.unwrap(e, period=360.0, axis=0))
    above = np.zeros((F, K), bool)          # a strict ancestor's rotation (or the root position) is held
    for k in range(1, K):
        above[:, k] = above[:, PARENT[k]] | held[:, PARENT[k]]
    filled = np.zeros((F, N_JOINTS), bool)
    for k, (_n, j, _p, rest) in enumerate(HIERARCHY):
        if rest is not None or PARENT[k] < 0:
            filled[:, j] = above[:, k] | (bad if PARENT[k] < 0 else False)
    return BvhMotion(offsets, np.concatenate(cols, 1), held, filled, 1.0 / float(fps), stretch)


def format_bvh(m: BvhMotion) -> str:
    """The BVH text of a solved motion (6 decimals: µm in metres, 1e-6 degrees)."""
    lines = ["HIERARCHY"]
    K = len(HIERARCHY)

    def emit(k: int, depth: int) -> None:
        ind = "\t" * depth
        kind = "ROOT" if PARENT[k] < 0 else "JOINT"
        chans = joint_channels(k, m.stretch)
        lines.append(f"{ind}{kind} {NAMES[k]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {' '.join(f'{v:.6f}' for v in m.offsets[k])}")
        lines.append(f"{ind}\tCHANNELS {len(chans)} {' '.join(chans)}")
        kids = [c for c in range(K) if PARENT[c] == k]
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET 0.000000 0.000000 0.000000",
                          f"{ind}\t}}"])
        lines.append(f"{ind}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {len(m.motion)}", f"Frame Time: {m.frame_time:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in m.motion]
    return "\n".join(lines) + "\n"


def bvh_joint_positions(m: BvhMotion, scale: float = 1.0) -> np.ndarray:
    """Forward kinematics of a solved motion with :mod:`streamer.io.bvh` → (F, 16, 3) metres,
    world frame z-up (the check an export reports)."""
    from streamer.io.bvh import bvh_positions
    col, joints = 0, []
    for k in range(len(HIERARCHY)):
        chans = [c.lower() for c in joint_channels(k, m.stretch)]
        joints.append({"name": NAMES[k], "parent": PARENT[k], "offset": m.offsets[k], "channels": chans, "col": col})
        col += len(chans)
    P, _ = bvh_positions(joints, m.motion)
    out = np.empty((len(m.motion), N_JOINTS, 3))
    for k, (_n, j, _p, rest) in enumerate(HIERARCHY):
        if rest is not None or PARENT[k] < 0:
            out[:, j] = P[:, k]
    return out @ TO_FILE / scale

"""Acclaim ASF/AMC motion capture (e.g. HDM05, CMU): parser and forward kinematics.

ASF gives the skeleton (bone direction and length in the rest pose, a local axis frame C with its
Euler order, the DOFs), AMC gives per-frame DOF values in degrees. Forward kinematics follows the
Acclaim convention (as in the CMU motion-capture player): a bone's global rotation is
R = R_parent · C · M · C⁻¹ with M = Rz·Ry·Rx of its DOF angles, and its end point is
start + R · direction · length. Units: ``:units length L`` means file lengths are inches / L
(CMU/HDM05 write L = 0.45), so metres = value · 0.0254 / L. The ASF frame is y up.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from streamer.errors import SchemaError
from streamer.geometry.rotation import axis_rotation

_AX = {"x": 0, "y": 1, "z": 2}


@dataclass
class AsfBone:
    name: str
    direction: np.ndarray            # (3,) unit, ASF global rest frame
    length: float                    # file units
    axis: np.ndarray                 # (3,) degrees
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()        # e.g. ("rx", "ry", "rz")
    children: list[str] = field(default_factory=list)


@dataclass
class AsfSkeleton:
    bones: dict[str, AsfBone]
    root_order: tuple[str, ...]
    root_axis_order: str
    length_unit: float               # ":units length" value
    angle_deg: bool = True

    @property
    def metres_per_unit(self) -> float:
        return 0.0254 / self.length_unit


def _euler(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., 3, 3) rotation applying the axes of ``order`` (e.g. "XYZ": X first) about fixed axes.

    ``angles_deg`` (..., 3) are indexed by axis (x, y, z), not by order position."""
    a = np.radians(np.asarray(angles_deg, np.float64))
    R = np.broadcast_to(np.eye(3), a.shape[:-1] + (3, 3)).copy()
    for ch in order.upper():
        i = _AX[ch.lower()]
        R = axis_rotation(i, a[..., i]) @ R
    return R


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF file; SchemaError names the file and the problem."""
    path = str(path)
    try:
        lines = Path(path).read_text(encoding="latin-1").splitlines()
    except OSError as e:
        raise SchemaError(f"ASF {path}: cannot read ({e})") from None
    bones: dict[str, AsfBone] = {"root": AsfBone("root", np.zeros(3), 0.0, np.zeros(3))}
    section, cur, length_unit, angle_deg = "", None, 1.0, True
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis = "XYZ"
    for raw in lines:
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        if line.startswith(":"):
            section = tok[0][1:].lower()
            continue
        key = tok[0].lower()
        if section == "units":
            if key == "length":
                length_unit = float(tok[1])
            elif key == "angle":
                angle_deg = tok[1].lower().startswith("deg")
        elif section == "root":
            if key == "order":
                root_order = tuple(t.lower() for t in tok[1:])
            elif key == "axis":
                root_axis = tok[1].upper()
        elif section == "bonedata":
            if key == "begin":
                cur = {}
            elif key == "end" and cur is not None:
                try:
                    b = AsfBone(cur["name"], np.array(cur["direction"], float), float(cur["length"]),
                                np.array(cur.get("axis", [0, 0, 0]), float), cur.get("axis_order", "XYZ"),
                                tuple(cur.get("dof", ())))
                except KeyError as e:
                    raise SchemaError(f"ASF {path}: bone without {e}") from None
                n = np.linalg.norm(b.direction)
                b.direction = b.direction / n if n > 0 else b.direction
                bones[b.name] = b
                cur = None
            elif cur is not None:
                if key in ("name", "id"):
                    cur[key] = tok[1]
                elif key == "direction":
                    cur["direction"] = [float(x) for x in tok[1:4]]
                elif key == "length":
                    cur["length"] = tok[1]
                elif key == "axis":
                    cur["axis"] = [float(x) for x in tok[1:4]]
                    cur["axis_order"] = tok[4].upper() if len(tok) > 4 else "XYZ"
                elif key == "dof":
                    cur["dof"] = [t.lower() for t in tok[1:]]
        elif section == "hierarchy" and key not in ("begin", "end"):
            if tok[0] not in bones or any(c not in bones for c in tok[1:]):
                raise SchemaError(f"ASF {path}: hierarchy names an unknown bone in {line!r}")
            bones[tok[0]].children.extend(tok[1:])
    if len(bones) < 2:
        raise SchemaError(f"ASF {path}: no bones found", "is this an Acclaim skeleton file?")
    return AsfSkeleton(bones, root_order, root_axis, length_unit, angle_deg)


def read_amc(path: str | Path) -> dict[str, np.ndarray]:
    """Parse an AMC file → bone name -> (F, n_values) float64 (values in file order)."""
    path = str(path)
    try:
        text = Path(path).read_text(encoding="latin-1")
    except OSError as e:
        raise SchemaError(f"AMC {path}: cannot read ({e})") from None
    frames: list[dict[str, list[float]]] = []
    for line in text.splitlines():
        line = line.strip()
        if not line or line[0] in "#:":
            continue
        tok = line.split()
        if len(tok) == 1 and tok[0].isdigit():
            frames.append({})
        elif frames:
            frames[-1][tok[0]] = [float(x) for x in tok[1:]]
    if not frames:
        raise SchemaError(f"AMC {path}: no frames", "is this an Acclaim motion file?")
    names = frames[0].keys()
    try:
        return {n: np.array([f[n] for f in frames], np.float64) for n in names}
    except KeyError as e:
        raise SchemaError(f"AMC {path}: bone {e} missing in some frames") from None


def forward_kinematics(skel: AsfSkeleton, motion: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Bone start and end points per frame.

    Returns
    -------
    bone name -> (start (F, 3), end (F, 3)) in metres, ASF frame (y up); root -> (pos, pos).
    """
    root = motion.get("root")
    if root is None:
        raise SchemaError("AMC: no 'root' line")
    F = root.shape[0]
    vals = dict(zip(skel.root_order, root.T))
    pos = np.stack([vals.get(k, np.zeros(F)) for k in ("tx", "ty", "tz")], -1) * skel.metres_per_unit
    rot = np.stack([vals.get(k, np.zeros(F)) for k in ("rx", "ry", "rz")], -1)
    R_root = _euler(rot, skel.root_axis_order)
    out = {"root": (pos, pos)}

    def visit(name: str, R_parent: np.ndarray, start: np.ndarray) -> None:
        for c in skel.bones[name].children:
            b = skel.bones[c]
            C = _euler(b.axis, b.axis_order)
            ang = np.zeros((F, 3))
            if b.dof:
                v = motion.get(c)
                if v is None or v.shape[1] < len(b.dof):
                    raise SchemaError(f"AMC: bone {c!r} has {0 if v is None else v.shape[1]} values for dof {b.dof}")
                for i, d in enumerate(b.dof):
                    if d in ("rx", "ry", "rz"):
                        ang[:, _AX[d[1]]] = v[:, i]
            R = R_parent @ C @ _euler(ang, "XYZ") @ C.T
            end = start + (R @ (b.direction * b.length * skel.metres_per_unit))
            out[c] = (start, end)
            visit(c, R, end)

    visit("root", R_root, pos)
    return out

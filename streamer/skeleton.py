"""The 16-joint stick figure of the seed (fig. 2) and its four limbs (substructures).

World frame everywhere: right-handed, metres, z up. Left/right are the performer's own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "chest", "neck", "head",
    "l_shoulder", "l_elbow", "l_hand",
    "r_shoulder", "r_elbow", "r_hand",
    "l_hip", "l_knee", "l_foot",
    "r_hip", "r_knee", "r_foot",
)
N_JOINTS = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}

#: joint indices as module constants, for numba kernels (they freeze module globals: names cost nothing)
PELVIS, CHEST, NECK, HEAD = (JOINT_INDEX[n] for n in ("pelvis", "chest", "neck", "head"))
L_SHOULDER, L_ELBOW, L_HAND = (JOINT_INDEX[n] for n in ("l_shoulder", "l_elbow", "l_hand"))
R_SHOULDER, R_ELBOW, R_HAND = (JOINT_INDEX[n] for n in ("r_shoulder", "r_elbow", "r_hand"))
L_HIP, L_KNEE, L_FOOT = (JOINT_INDEX[n] for n in ("l_hip", "l_knee", "l_foot"))
R_HIP, R_KNEE, R_FOOT = (JOINT_INDEX[n] for n in ("r_hip", "r_knee", "r_foot"))

#: parent of each joint (-1 for the root), in JOINT_NAMES order
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 1, 4, 5, 1, 7, 8, 0, 10, 11, 0, 13, 14)

#: (parent, child) bones
BONES: tuple[tuple[int, int], ...] = tuple((p, c) for c, p in enumerate(PARENTS) if p >= 0)


@dataclass(frozen=True)
class Limb:
    """A substructure: 3-DOF root joint, 1-DOF hinge, end effector (indices into JOINT_NAMES)."""

    name: str
    root: int
    hinge: int
    end: int

    @property
    def joints(self) -> tuple[int, int, int]:
        return (self.root, self.hinge, self.end)


LIMBS: tuple[Limb, ...] = (
    Limb("left_arm", JOINT_INDEX["l_shoulder"], JOINT_INDEX["l_elbow"], JOINT_INDEX["l_hand"]),
    Limb("right_arm", JOINT_INDEX["r_shoulder"], JOINT_INDEX["r_elbow"], JOINT_INDEX["r_hand"]),
    Limb("left_leg", JOINT_INDEX["l_hip"], JOINT_INDEX["l_knee"], JOINT_INDEX["l_foot"]),
    Limb("right_leg", JOINT_INDEX["r_hip"], JOINT_INDEX["r_knee"], JOINT_INDEX["r_foot"]),
)
LIMB_NAMES: tuple[str, ...] = tuple(l.name for l in LIMBS)
LIMB_INDEX: dict[str, int] = {l.name: i for i, l in enumerate(LIMBS)}

#: default ArUco marker id per joint (DICT_4X4_50); a skeleton config may override it
DEFAULT_MARKER_IDS: tuple[int, ...] = tuple(range(N_JOINTS))


def torso_frame(joints: np.ndarray) -> np.ndarray:
    """Body-fixed axes from the torso.

    Parameters
    ----------
    joints : (16, 3) float, metres, world frame.

    Returns
    -------
    (3, 3) float64 rotation whose rows are the body axes in world coordinates:
    x across the body from the performer's right to left (r_shoulder/r_hip → l_*),
    z up the spine (pelvis → neck), y = z × x (right-handed; points out of the performer's
    back), x re-orthogonalised against z. NaN if the torso joints are missing.
    """
    j = np.asarray(joints, dtype=np.float64)
    across = (j[JOINT_INDEX["l_shoulder"]] - j[JOINT_INDEX["r_shoulder"]]) + (
        j[JOINT_INDEX["l_hip"]] - j[JOINT_INDEX["r_hip"]])
    up = j[JOINT_INDEX["neck"]] - j[JOINT_INDEX["pelvis"]]
    nz = np.linalg.norm(up)
    if not np.isfinite(nz) or nz < 1e-9:
        return np.full((3, 3), np.nan)
    z = up / nz
    x = across - np.dot(across, z) * z
    nx = np.linalg.norm(x)
    if not np.isfinite(nx) or nx < 1e-9:
        return np.full((3, 3), np.nan)
    x = x / nx
    y = np.cross(z, x)
    return np.stack([x, y, z])


#: joint index → its mirror image's index (left ↔ right)
MIRROR = tuple(JOINT_INDEX[n.replace("l_", "r_", 1) if n.startswith("l_") else
                           n.replace("r_", "l_", 1) if n.startswith("r_") else n] for n in JOINT_NAMES)


def mirrored(joints: np.ndarray) -> np.ndarray:
    """The mirror-image performance of ``joints`` (..., 16, 3) [m]: left and right joints swapped
    and the world x axis negated (a vertical mirror plane; height, size and path length are kept)."""
    out = joints[..., list(MIRROR), :].copy()
    out[..., 0] *= -1
    return out


def rescaled(joints: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``joints`` (T, 16, 3) [m] with each bone kept in its direction and its length × ``scale``
    (16,; per child joint, the pelvis's unused), rebuilt from the pelvis outwards: the same motion
    by a performer of other proportions (e.g. a child's)."""
    j = np.asarray(joints, np.float64)
    out = j.copy()
    for c, p in enumerate(PARENTS):
        if p >= 0:
            out[:, c] = out[:, p] + scale[c] * (j[:, c] - j[:, p])
    return out

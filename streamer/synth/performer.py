"""Synthetic performers: body dimensions from height, pose channels, rest posture.

A pose is 20 joint-angle channels in degrees (:data:`CHANNELS`), grouped as ``trunk``
(pitch = forward bend, roll = lean to the performer's left, yaw = turn to the left, head = nod
forward) and one group per limb (flex = swing forward, abd = away from the midline, twist =
internal axial rotation, hinge = elbow/knee flexion, 0 = straight). Left/right are the
performer's own; the limb channels are mirrored, so a pose means the same on either side.

Segment lengths follow Winter's (Drillis & Contini) proportions of the height H, each scaled
by an independent factor in ±6 % per performer (same factor left and right).
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from streamer.skeleton import BONES, JOINT_INDEX, LIMB_NAMES

GROUPS: tuple[str, ...] = ("trunk",) + LIMB_NAMES
TRUNK_CHANNELS: tuple[str, ...] = ("pitch", "roll", "yaw", "head")
LIMB_CHANNELS: tuple[str, ...] = ("flex", "abd", "twist", "hinge")
GROUP_CHANNELS: dict[str, tuple[str, ...]] = {g: (TRUNK_CHANNELS if g == "trunk" else LIMB_CHANNELS) for g in GROUPS}
#: flat channel names, (20,)
CHANNELS: tuple[str, ...] = tuple(f"{g}_{c}" for g in GROUPS for c in GROUP_CHANNELS[g])
#: first channel of each group in the flat vector
GROUP_OFFSET: dict[str, int] = {g: 4 * i for i, g in enumerate(GROUPS)}

#: nominal standing rest pose (degrees), arms relaxed, per group
NOMINAL_REST: dict[str, tuple[float, ...]] = {
    "trunk": (3.0, 0.0, 0.0, 0.0),
    "left_arm": (5.0, 8.0, 0.0, 12.0), "right_arm": (5.0, 8.0, 0.0, 12.0),
    "left_leg": (1.0, 4.0, 0.0, 4.0), "right_leg": (1.0, 4.0, 0.0, 4.0),
}
#: channel limits (degrees) enforced on every keyframe and after noise
LIMITS: dict[str, tuple[tuple[float, float], ...]] = {
    "trunk": ((-30.0, 110.0), (-30.0, 30.0), (-45.0, 45.0), (-45.0, 45.0)),
    "arm": ((-60.0, 175.0), (-20.0, 120.0), (-60.0, 90.0), (0.0, 150.0)),
    "leg": ((-35.0, 130.0), (-15.0, 60.0), (-45.0, 45.0), (0.0, 150.0)),
}

#: segment dimensions as fractions of the height (Winter 2009, table 4.1; joint centres)
RATIOS: dict[str, float] = {
    "spine_lower": 0.150,    # pelvis → chest (mid-back)
    "spine_upper": 0.115,    # chest → neck (base of the neck, ~0.825 H)
    "neck_head": 0.100,      # neck → head centre (~0.925 H)
    "shoulder_half": 0.105,  # half the shoulder joint-centre width (shoulders ~0.21 H apart)
    "shoulder_up": 0.100,    # chest → shoulder height (shoulders at ~0.818 H)
    "hip_half": 0.055,       # half the hip joint-centre width
    "hip_down": 0.030,       # pelvis centre above the hip joint centres
    "upper_arm": 0.186,      # shoulder → elbow
    "forearm": 0.186,        # elbow → hand marker (forearm 0.146 H + back of the hand)
    "thigh": 0.245,          # hip → knee
    "shank": 0.246,          # knee → ankle
    "ankle": 0.039,          # ankle height above the floor
}


@dataclass(frozen=True, eq=False)
class Performer:
    """A synthetic person.

    Attributes
    ----------
    name : str
    height : float, metres.
    dims : dict str -> float, metres — segment dimensions (keys of :data:`RATIOS`).
    rest : (20,) float64, degrees — personal standing rest pose (:data:`CHANNELS` order).
    tempo : float — personal duration factor (>1 slower).
    vigor : float — personal amplitude factor.
    dominant : ``"right"`` or ``"left"`` — preferred side for one-sided actions.
    habit_seed : int — seeds the personal, repeatable keyframe offsets (:meth:`habit`).
    """

    name: str
    height: float
    dims: dict
    rest: np.ndarray = field(repr=False)
    tempo: float = 1.0
    vigor: float = 1.0
    dominant: str = "right"
    habit_seed: int = 0

    @property
    def bone_lengths(self) -> np.ndarray:
        """(15,) float64 metres, one per :data:`streamer.skeleton.BONES` entry."""
        d = self.dims
        by_child = {
            "chest": d["spine_lower"], "neck": d["spine_upper"], "head": d["neck_head"],
            "shoulder": float(np.hypot(d["shoulder_half"], d["shoulder_up"])),
            "elbow": d["upper_arm"], "hand": d["forearm"],
            "hip": float(np.hypot(d["hip_half"], d["hip_down"])), "knee": d["thigh"], "foot": d["shank"],
        }
        names = {v: k for k, v in JOINT_INDEX.items()}
        return np.array([by_child[names[c].split("_")[-1]] for _, c in BONES])

    def rest_group(self, group: str) -> np.ndarray:
        o = GROUP_OFFSET[group]
        return self.rest[o:o + 4].copy()

    def habit(self, action: str, key: str) -> float:
        """Repeatable standard-normal offset of this performer for (action, key)."""
        return _habit(self.habit_seed, f"{action}/{key}")


@lru_cache(maxsize=65536)
def _habit(seed: int, key: str) -> float:
    return float(np.random.default_rng([seed, zlib.crc32(key.encode())]).standard_normal())


def channel_limits(group: str) -> tuple[tuple[float, float], ...]:
    return LIMITS["trunk" if group == "trunk" else group.split("_")[1]]


def nominal_rest_vector() -> np.ndarray:
    """(20,) float64 degrees."""
    return np.concatenate([np.asarray(NOMINAL_REST[g], float) for g in GROUPS])


def random_performer(rng: np.random.Generator, height: float | None = None, name: str | None = None,
                     proportion_sd: float = 0.06) -> Performer:
    """Draw a performer.

    Parameters
    ----------
    rng : numpy Generator (the only source of randomness; same state → same performer).
    height : metres, or None for uniform in [1.50, 1.95].
    name : or None for ``"P<6 digits>"``.
    proportion_sd : half-width of the uniform per-segment scale factor (0.06 = ±6 %).
    """
    h = float(rng.uniform(1.50, 1.95)) if height is None else float(height)
    scale = rng.uniform(1.0 - proportion_sd, 1.0 + proportion_sd, size=len(RATIOS))
    dims = {k: float(r * h * s) for (k, r), s in zip(RATIOS.items(), scale)}
    rest = nominal_rest_vector()
    posture = rng.normal(0.0, 1.0, size=rest.shape) * np.tile([2.5, 1.0, 1.0, 3.0], len(GROUPS))
    # mirror-symmetric habits with a little asymmetry
    for a, b in (("left_arm", "right_arm"), ("left_leg", "right_leg")):
        oa, ob = GROUP_OFFSET[a], GROUP_OFFSET[b]
        posture[ob:ob + 4] = 0.7 * posture[oa:oa + 4] + 0.3 * posture[ob:ob + 4]
    rest = rest + posture
    hinges = [GROUP_OFFSET[g] + 3 for g in LIMB_NAMES]
    rest[hinges] = np.clip(rest[hinges], 1.0, 25.0)
    if name is None:
        name = f"P{int(rng.integers(0, 1_000_000)):06d}"
    return Performer(name=name, height=h, dims=dims, rest=rest,
                     tempo=float(np.exp(rng.normal(0.0, 0.1))), vigor=float(np.exp(rng.normal(0.0, 0.06))),
                     dominant="left" if rng.random() < 0.12 else "right",
                     habit_seed=int(rng.integers(0, 2**31 - 1)))

"""Skeleton-level synthetic motion: single action units and continuous sessions.

>>> rng = np.random.default_rng(0)
>>> perf = random_performer(rng)
>>> m = generate_action("kick", perf, rng)            # Motion: joints (T, 16, 3) m, world, z up
>>> s = generate_session(random_script(rng, 15), perf, rng)

Everything is deterministic given the generator state. Joint trajectories come from keyframed
joint angles (:mod:`.actions`, :mod:`.keyframes`) through forward kinematics
(:mod:`.kinematics`), so bone lengths are exactly the performer's.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from streamer.errors import ConfigError
from streamer.io.clips import Clip
from streamer.skeleton import LIMB_INDEX
from streamer.synth.actions import ACTIONS, PLANNERS, POST, PRE, Style
from streamer.synth.keyframes import Timeline, interpolate, physiological_noise
from streamer.synth.kinematics import body_fk, place
from streamer.synth.noise import corrupt
from streamer.synth.performer import CHANNELS, Performer, random_performer

__all__ = [
    "ACTIONS",
    "CHANNELS",
    "Motion",
    "Performer",
    "corrupt",
    "generate_action",
    "generate_session",
    "random_performer",
    "random_script",
    "random_variation",
]

STARTERS: tuple[str, ...] = ("bend", "squat", "kick", "punch", "uppercut", "march")
_FOLLOW = {"bend": "bend_up", "squat": "squat_up"}


@dataclass
class Motion:
    """Generated motion with ground truth.

    Attributes
    ----------
    joints : (T, 16, 3) float64 metres, world frame, z up.
    fps : frames per second.
    label : the action (single unit) or None (session).
    units : list of (start, end, label), frames [start, end) — the action units (rest excluded).
    primitive_bounds : limb name -> sorted int64 frames where that limb's primitive changes.
    angles : (T, 20) float64 degrees, :data:`CHANNELS` order (noise-free keyframed pose + noise).
    subject : performer name.
    """

    joints: np.ndarray
    fps: float
    label: str | None
    units: list[tuple[int, int, str]]
    primitive_bounds: dict[str, np.ndarray]
    angles: np.ndarray = field(repr=False)
    subject: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.joints.shape[0])

    def bounds_rows(self) -> np.ndarray:
        """(M, 2) int64 rows (limb index, frame), sorted by limb then frame."""
        rows = [(LIMB_INDEX[k], int(f)) for k, v in self.primitive_bounds.items() for f in v]
        return np.array(sorted(rows), dtype=np.int64).reshape(-1, 2)

    def to_clip(self) -> Clip:
        c = Clip(joints=self.joints.astype(np.float32), fps=float(self.fps), subject=self.subject,
                 primitive_bounds=self.bounds_rows())
        if self.label is not None:
            c.label = self.label
        else:
            c.segments = np.array([(s, e) for s, e, _ in self.units], np.int64).reshape(-1, 2)
            c.segment_labels = tuple(lab for _, _, lab in self.units)
        return c


def random_variation(rng: np.random.Generator) -> tuple[float, float]:
    """(speed, amplitude) of one repetition: duration ×U(0.7, 1.4), amplitude ×U(0.8, 1.15)."""
    return 1.0 / float(rng.uniform(0.7, 1.4)), float(rng.uniform(0.8, 1.15))


def _check_action(name: str) -> None:
    if name not in PLANNERS:
        raise ConfigError(f"unknown action {name!r}", f"use one of {', '.join(ACTIONS)} (or 'rest' in scripts)")


def _render(tl: Timeline, perf: Performer, rng: np.random.Generator, fps: float, t_end: float,
            units_s: list[tuple[float, float, str]], label: str | None, position,
            facing_deg: float | np.ndarray, tremor: float) -> Motion:
    if not (fps > 0):
        raise ConfigError(f"fps = {fps} must be > 0", "use 30 or 60")
    n = int(np.rint(t_end * fps)) + 1
    t = np.arange(n) / fps
    q = physiological_noise(tl.render(t), fps, rng, tremor)
    joints = place(body_fk(perf, q), perf, facing_deg, position)
    units = []
    for a, b, lab in units_s:
        s, e = int(np.rint(a * fps)), min(int(np.rint(b * fps)), n)
        units.append((s, max(e, s + 1), lab))
    return Motion(joints=joints, fps=float(fps), label=label, units=units,
                  primitive_bounds=tl.bounds(fps, n), angles=q, subject=perf.name)


def _run_unit(tl: Timeline, action: str, perf: Performer, rng: np.random.Generator, speed: float,
              amplitude: float, style: dict | None) -> tuple[float, float, dict]:
    tl.mark()
    t0 = tl.t
    st = Style(perf, action, rng, speed, amplitude, style)
    tl.blend = st.blend
    PLANNERS[action](tl, st)
    tl.blend = 0.0
    a = tl.first_move if tl.first_move is not None else t0
    b = tl.last_move if tl.last_move is not None else tl.t
    return a, b, st.o


def _start_pose(action: str, perf: Performer, rng: np.random.Generator, amplitude: float,
                style: dict | None) -> np.ndarray:
    """Standing rest, or the posture a bend/squat leaves for the *_up actions."""
    if PRE[action] == "stand":
        return perf.rest.copy()
    pre = {"bent": "bend", "squat": "squat"}[PRE[action]]
    tl = Timeline(perf.rest)
    PLANNERS[pre](tl, Style(perf, pre, rng, 1.0, amplitude, style))
    return tl.pose()


def generate_action(action: str, perf: Performer, rng: np.random.Generator, fps: float = 30.0,
                    speed: float = 1.0, amplitude: float = 1.0, style: dict | None = None,
                    rest_before_s: float = 0.0, rest_after_s: float = 0.0,
                    position: tuple[float, float, float] = (0.0, 0.0, 0.0), facing_deg: float = 0.0,
                    tremor: float = 1.0) -> Motion:
    """One action unit.

    Parameters
    ----------
    action : one of :data:`ACTIONS`.
    perf : the performer.  rng : all randomness (style, noise).
    fps : frame rate.  speed : >1 faster.  amplitude : excursion scale (≈0.8–1.15 realistic).
    style : overrides for :class:`~streamer.synth.actions.Style` (e.g. ``{"side": "left"}``).
    rest_before_s, rest_after_s : still time (holding the start/end pose) around the unit.
    position : (x, y, floor z) metres of the feet at frame 0.  facing_deg : heading (see
        :mod:`.kinematics`; 0 = facing world −y).
    tremor : physiological noise scale (0 = none).

    Returns
    -------
    Motion with ``label = action`` and one unit.
    """
    _check_action(action)
    tl = Timeline(_start_pose(action, perf, rng, amplitude, style))
    tl.hold(rest_before_s)
    a, b, _ = _run_unit(tl, action, perf, rng, speed, amplitude, style)
    tl.hold(rest_after_s)
    return _render(tl, perf, rng, fps, tl.t, [(a, b, action)], action, position, facing_deg, tremor)


def _still(tl: Timeline, perf: Performer, rng: np.random.Generator, dur: float, fidget: float) -> None:
    """Hold still for ``dur`` s; with chance ``fidget`` (if ≥ 0.6 s) one arm makes a small
    adjusting movement and back — real limb primitives that belong to no action unit."""
    if fidget <= 0 or dur < 0.6 or rng.random() >= fidget:
        tl.hold(dur)
        return
    arm = ("left_arm", "right_arm")[int(rng.integers(2))]
    pose = tl.group(arm)
    d1, d2 = rng.uniform(0.2, 0.35), rng.uniform(0.2, 0.35)
    lead = rng.uniform(0.0, dur - d1 - d2) if dur > d1 + d2 else 0.0
    tl.hold(lead)
    tl.move(d1, {arm: {"flex": pose[0] + rng.uniform(8, 20), "abd": pose[1] + rng.uniform(-5, 8),
                       "hinge": pose[3] + rng.uniform(10, 30)}})
    tl.move(d2, {arm: dict(zip(("flex", "abd", "twist", "hinge"), pose))})
    tl.hold(max(0.0, dur - lead - d1 - d2))


def check_script(script: list[str] | tuple[str, ...]) -> None:
    """Raise ConfigError unless every action starts from the posture the previous one left
    (bend → bend_up, squat → squat_up; 'rest' holds the current posture)."""
    posture = "stand"
    for i, a in enumerate(script):
        if a == "rest":
            continue
        _check_action(a)
        if PRE[a] != posture:
            raise ConfigError(f"script item {i} {a!r} needs posture {PRE[a]!r} but the performer is {posture!r}",
                              "follow bend with bend_up and squat with squat_up")
        posture = POST[a]


def generate_session(script: list[str] | tuple[str, ...], perf: Performer, rng: np.random.Generator,
                     fps: float = 30.0, vary: bool = True, gap_s: tuple[float, float] = (0.0, 0.4),
                     rest_s: tuple[float, float] = (0.5, 1.5), rest_before_s: float = 0.3,
                     rest_after_s: float = 0.3, position: tuple[float, float, float] = (0.0, 0.0, 0.0),
                     facing_deg: float = 0.0, tremor: float = 1.0, styles: list[dict | None] | None = None,
                     max_forward_steps: int = 3, fidget: float = 0.0, turn_deg: float = 0.0) -> Motion:
    """A continuous performance of ``script`` (a list of action names and ``"rest"``).

    Consecutive units are joined without jumps: each starts from the pose the previous one left
    (after a still gap drawn from ``gap_s`` seconds; ``"rest"`` holds for ``rest_s``). With
    ``vary`` each unit gets its own speed and amplitude (:func:`random_variation`). Marches
    advance the performer (~0.2 m a step) until ``max_forward_steps`` were taken, then march on
    the spot, so a long session stays within about a metre of ``position``. ``fidget`` is the
    chance that a still gap or rest of ≥ 0.6 s contains a small arm movement (no unit). With
    ``turn_deg`` > 0 the performer may turn on the spot between standing units (half of the gaps,
    0.6–1.0 s, heading kept within ±``turn_deg`` of ``facing_deg``).

    Returns
    -------
    Motion with ``label = None`` and ``units`` in script order (rest excluded).
    """
    check_script(script)
    if not (fps > 0):
        raise ConfigError(f"fps = {fps} must be > 0", "use 30 or 60")
    if styles is not None and len(styles) != len(script):
        raise ConfigError(f"styles has {len(styles)} entries for {len(script)} script items", "give one per item")
    tl = Timeline(perf.rest)
    tl.hold(rest_before_s)
    units: list[tuple[float, float, str]] = []
    forward_steps = 0
    heading: list[tuple[float, float]] = [(0.0, 0.0)]      # (t s, degrees from facing_deg)
    for i, a in enumerate(script):
        if a == "rest":
            _still(tl, perf, rng, rng.uniform(*rest_s), fidget)
            continue
        if units:
            _still(tl, perf, rng, rng.uniform(*gap_s), fidget)
            if turn_deg > 0 and PRE[a] == "stand" and rng.random() < 0.5:
                t0, d = tl.t, rng.uniform(0.6, 1.0)
                heading += [(t0, heading[-1][1]),
                            (t0 + d, float(np.clip(heading[-1][1] + rng.uniform(-turn_deg, turn_deg),
                                                   -turn_deg, turn_deg)))]
                tl.hold(d)
        sp, amp = random_variation(rng) if vary else (1.0, 1.0)
        style = dict(styles[i] or {}) if styles else {}
        if a == "march":                                     # stay inside the capture volume
            if max_forward_steps - forward_steps < 2:
                style.setdefault("variant", "in_place")
            style["_max_forward"] = max_forward_steps - forward_steps
        s0, s1, info = _run_unit(tl, a, perf, rng, sp, amp, style)
        forward_steps += int(info.get("_forward_steps", 0))
        units.append((s0, s1, a))
    tl.hold(rest_after_s)
    if len(heading) > 1:
        hk = np.array(heading)
        n = int(np.rint(tl.t * fps)) + 1
        facing = facing_deg + interpolate(hk[:, 0], hk[:, 1:], np.arange(n) / fps)[:, 0]
    else:
        facing = facing_deg
    m = _render(tl, perf, rng, fps, tl.t, units, None, position, facing, tremor)
    # consecutive units may share a keyframe instant; keep [start, end) ordered and disjoint
    fixed = []
    for s, e, lab in m.units:
        if fixed and s < fixed[-1][1]:
            s = fixed[-1][1]
        fixed.append((s, max(e, s + 1), lab))
    m.units = fixed
    return m


def random_script(rng: np.random.Generator, n_units: int = 15, rest_prob: float = 0.0) -> list[str]:
    """A valid script of exactly ``n_units`` action units: uniform over the six standing actions;
    bend is always followed by bend_up and squat by squat_up (each pair is two units). With
    ``rest_prob`` a ``"rest"`` (not a unit) follows a unit that ends standing, with that chance."""
    if n_units < 1:
        raise ConfigError(f"n_units = {n_units} must be >= 1")
    out: list[str] = []
    n = 0
    while n < n_units:
        choices = STARTERS if n_units - n >= 2 else tuple(a for a in STARTERS if a not in _FOLLOW)
        a = str(choices[int(rng.integers(len(choices)))])
        out.append(a)
        n += 1
        if a in _FOLLOW:
            out.append(_FOLLOW[a])
            n += 1
        if rest_prob > 0 and n < n_units and rng.random() < rest_prob:
            out.append("rest")
    return out

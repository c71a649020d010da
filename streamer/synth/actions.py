"""The seed's eight body action units (section 4) as keyframed phase plans.

Each planner appends phases to a :class:`~streamer.synth.keyframes.Timeline` starting from its
current pose. Angles are the nominal values of a right-handed, average performer; a
:class:`Style` turns them into one repetition: amplitude about the rest pose, a personal
(repeatable per performer) and a per-repetition offset (together within ±10°), per-phase
duration jitter, side choice, optional holds and variants.
"""
from __future__ import annotations

import numpy as np

from streamer.errors import ConfigError
from streamer.synth.keyframes import Timeline
from streamer.synth.performer import GROUP_CHANNELS, NOMINAL_REST, Performer

ACTIONS: tuple[str, ...] = ("bend", "bend_up", "squat", "squat_up", "kick", "punch", "uppercut", "march")
#: posture each action starts from and leaves (rest = standing)
PRE: dict[str, str] = dict.fromkeys(ACTIONS, "stand") | {"bend_up": "bent", "squat_up": "squat"}
POST: dict[str, str] = dict.fromkeys(ACTIONS, "stand") | {"bend": "bent", "squat": "squat"}
ARMS, LEGS = ("left_arm", "right_arm"), ("left_leg", "right_leg")


class Style:
    """Per-repetition variation of one action.

    Parameters
    ----------
    perf : the performer (personal habits, tempo, vigor, rest pose, dominant side).
    action : action name (keys the personal habits).
    rng : per-repetition randomness.
    speed : >1 faster (durations ÷ speed).  amplitude : scales excursions from rest.
    overrides : optional dict — ``side`` ("left"/"right"), ``offset_deg`` (max |offset|,
        default 10), ``blend`` (co-articulation, default U(0, 0.35)), ``variant``
        (bend: soft/stiff, kick: snap/swing, march: forward/in_place), ``steps`` (march),
        ``punches`` (punch). Planners may leave results in ``o`` under keys starting with ``_``.
    """

    def __init__(self, perf: Performer, action: str, rng: np.random.Generator, speed: float = 1.0,
                 amplitude: float = 1.0, overrides: dict | None = None):
        self.perf, self.action, self.rng = perf, action, rng
        self.speed = float(speed)
        self.amp = float(amplitude) * perf.vigor
        self.o = dict(overrides or {})
        self.max_off = float(self.o.get("offset_deg", 10.0))
        #: co-articulation: a directly following movement starts this fraction of the previous early
        self.blend = float(self.o.get("blend", rng.uniform(0.0, 0.35)))

    def ang(self, group: str, ch: str, base: float, key: str = "", sd: float = 3.0, personal: float = 4.0) -> float:
        """One keyframe angle (degrees): rest + amplitude·(base − rest) + offsets."""
        neutral = NOMINAL_REST[group][GROUP_CHANNELS[group].index(ch)]
        off = personal * self.perf.habit(self.action, f"{key}/{group.split('_')[-1]}/{ch}") + self.rng.normal(0, sd)
        return neutral + self.amp * (base - neutral) + min(max(float(off), -self.max_off), self.max_off)

    def pose(self, group: str, key: str, **base: float) -> dict[str, float]:
        return {ch: self.ang(group, ch, v, key) for ch, v in base.items()}

    def rest(self, group: str, sd: float = 1.0) -> dict[str, float]:
        r = self.perf.rest_group(group) + self.rng.normal(0, sd, size=4)
        return dict(zip(GROUP_CHANNELS[group], r))

    def dur(self, base: float, sd: float = 0.08) -> float:
        """Seconds: base / speed · tempo · lognormal jitter."""
        return max(0.08, base / self.speed * self.perf.tempo * float(np.exp(self.rng.normal(0, sd))))

    def maybe_hold(self, tl: Timeline, p: float, lo: float, hi: float) -> None:
        if self.rng.random() < p:
            tl.hold(self.rng.uniform(lo, hi))

    def variant(self, first: str, second: str, p_first: float) -> str:
        """The ``variant`` override (checked), else ``first`` with probability ``p_first``."""
        u = self.rng.random()
        if "variant" in self.o:
            if self.o["variant"] not in (first, second):
                raise ConfigError(f"{self.action}: style variant {self.o['variant']!r}", f"use {first!r} or {second!r}")
            return str(self.o["variant"])
        return first if u < p_first else second

    def side(self) -> str:
        if "side" in self.o:
            if self.o["side"] not in ("left", "right"):
                raise ConfigError(f"style side {self.o['side']!r}", "use 'left' or 'right'")
            return str(self.o["side"])
        dom = self.perf.dominant
        return dom if self.rng.random() < 0.75 else ("left" if dom == "right" else "right")

    def lag(self, a: tuple[float, float] = (0.0, 0.2), b: tuple[float, float] = (0.85, 1.0)) -> tuple[float, float]:
        return float(self.rng.uniform(*a)), float(self.rng.uniform(*b))


def _other(side: str) -> str:
    return "left" if side == "right" else "right"


def _rest_all(st: Style, groups=("trunk",) + ARMS + LEGS) -> dict[str, dict[str, float]]:
    return {g: st.rest(g) for g in groups}


def plan_bend(tl: Timeline, st: Style) -> None:
    pitch = st.ang("trunk", "pitch", 95.0, "down")
    hang = pitch * st.rng.uniform(0.8, 1.0)
    tgt = {"trunk": {"pitch": pitch, "head": st.ang("trunk", "head", -25.0, "down"),
                     "roll": st.ang("trunk", "roll", 0.0, "down", sd=1.5, personal=1.5)}}
    for g in ARMS:
        tgt[g] = {"flex": hang + st.rng.normal(0, 3), **st.pose(g, "down", abd=6.0, twist=5.0, hinge=15.0)}
    soft = st.variant("soft", "stiff", 0.5) == "soft"           # knees give, or stay straight
    for g in LEGS:
        tgt[g] = st.pose(g, "down", flex=38.0, hinge=55.0) if soft else st.pose(g, "down", flex=14.0, hinge=10.0)
    spans = {g: st.lag((0.05, 0.3)) for g in ARMS} | {g: st.lag((0.0, 0.15)) for g in LEGS}
    tl.move(st.dur(1.2), tgt, spans)


def plan_bend_up(tl: Timeline, st: Style) -> None:
    spans = {"trunk": (0.0, 1.0)} | {g: st.lag((0.0, 0.3), (0.8, 1.0)) for g in ARMS + LEGS}
    tl.move(st.dur(1.0), _rest_all(st), spans)


def plan_squat(tl: Timeline, st: Style) -> None:
    hip, knee = st.ang("left_leg", "flex", 100.0, "down"), st.ang("left_leg", "hinge", 118.0, "down")
    tgt = {"trunk": st.pose("trunk", "down", pitch=35.0, head=-15.0)}
    for g in LEGS:
        tgt[g] = {"flex": hip + st.rng.normal(0, 1.5), "hinge": knee + st.rng.normal(0, 1.5),
                  **st.pose(g, "down", abd=14.0, twist=-8.0)}
    for g in ARMS:
        tgt[g] = st.pose(g, "down", flex=85.0, abd=8.0, twist=0.0, hinge=15.0)
    spans = {"trunk": st.lag((0.0, 0.15), (0.8, 1.0))} | {g: st.lag((0.0, 0.1), (0.5, 0.8)) for g in ARMS}
    tl.move(st.dur(0.95), tgt, spans)


def plan_squat_up(tl: Timeline, st: Style) -> None:
    spans = {"trunk": st.lag((0.0, 0.1), (0.8, 0.95))} | {g: st.lag((0.3, 0.5), (0.9, 1.0)) for g in ARMS}
    tl.move(st.dur(0.9), _rest_all(st), spans)


def plan_kick(tl: Timeline, st: Style) -> None:
    s = st.side()
    K, S = f"{s}_leg", f"{_other(s)}_leg"
    if st.rng.random() < 0.65:    # arms out for balance, or kept low
        arms_out = {g: st.pose(g, "bal", flex=20.0, abd=25.0, hinge=50.0) for g in ARMS}
    else:
        arms_out = {g: st.pose(g, "low", flex=8.0, abd=14.0, hinge=25.0) for g in ARMS}
    if st.variant("snap", "swing", 0.7) == "snap":
        tl.move(st.dur(0.4), {K: st.pose(K, "chamber", flex=65.0, hinge=95.0, abd=3.0),
                               S: st.pose(S, "stance", hinge=12.0, flex=3.0),
                               "trunk": st.pose("trunk", "chamber", pitch=-6.0)} | arms_out,
                {g: st.lag((0.0, 0.2), (0.6, 1.0)) for g in ARMS})
        tl.move(st.dur(0.22), {K: st.pose(K, "extend", flex=85.0, hinge=8.0),
                               "trunk": st.pose("trunk", "extend", pitch=-18.0)})
        st.maybe_hold(tl, 0.4, 0.1, 0.2)
        tl.move(st.dur(0.22), {K: st.pose(K, "recoil", flex=62.0, hinge=90.0),
                               "trunk": st.pose("trunk", "recoil", pitch=-6.0)})
    else:   # straight-leg swing kick
        tl.move(st.dur(0.45), {K: st.pose(K, "swing", flex=80.0, hinge=12.0, abd=3.0),
                               S: st.pose(S, "stance", hinge=10.0, flex=3.0),
                               "trunk": st.pose("trunk", "swing", pitch=-15.0)} | arms_out,
                {g: st.lag((0.0, 0.2), (0.6, 1.0)) for g in ARMS})
        st.maybe_hold(tl, 0.4, 0.1, 0.2)
    tl.move(st.dur(0.45), _rest_all(st), {g: st.lag((0.1, 0.3), (0.85, 1.0)) for g in ARMS})


def _guard(st: Style, legs: bool) -> dict[str, dict[str, float]]:
    tgt = {g: st.pose(g, "guard", flex=45.0, abd=16.0, twist=18.0, hinge=120.0) for g in ARMS}
    tgt["trunk"] = st.pose("trunk", "guard", pitch=8.0)
    if legs:
        tgt |= {g: st.pose(g, "guard", flex=6.0, hinge=14.0) for g in LEGS}
    return tgt


def plan_punch(tl: Timeline, st: Style) -> None:
    s = st.side()
    A, ys = f"{s}_arm", (1.0 if s == "right" else -1.0)
    legs = st.rng.random() < 0.6
    guard = _guard(st, legs)
    tl.move(st.dur(0.45), guard, {g: st.lag((0.0, 0.15), (0.75, 1.0)) for g in ARMS})
    for _i in range(int(st.o.get("punches", 1 if st.rng.random() < 0.75 else 2))):
        tl.move(st.dur(0.22), {A: st.pose(A, "extend", flex=95.0, abd=5.0, twist=5.0, hinge=8.0),
                               "trunk": {"yaw": ys * st.ang("trunk", "yaw", 18.0, "extend")}})
        st.maybe_hold(tl, 0.3, 0.1, 0.2)
        tl.move(st.dur(0.22), {A: guard[A], "trunk": guard["trunk"]})
    st.maybe_hold(tl, 0.3, 0.1, 0.25)
    tl.move(st.dur(0.45), _rest_all(st, ("trunk",) + ARMS + (LEGS if legs else ())),
            {g: st.lag((0.0, 0.2), (0.8, 1.0)) for g in ARMS})


def plan_uppercut(tl: Timeline, st: Style) -> None:
    s = st.side()
    A, ys = f"{s}_arm", (1.0 if s == "right" else -1.0)
    guard = _guard(st, True)
    tl.move(st.dur(0.45), guard, {g: st.lag((0.0, 0.15), (0.75, 1.0)) for g in ARMS})
    tl.move(st.dur(0.2), {A: st.pose(A, "load", flex=15.0, abd=12.0, twist=-15.0, hinge=95.0),
                          "trunk": {"pitch": st.ang("trunk", "pitch", 14.0, "load"),
                                    "yaw": -ys * st.ang("trunk", "yaw", 10.0, "load")}}
            | {g: st.pose(g, "load", flex=12.0, hinge=28.0) for g in LEGS})
    tl.move(st.dur(0.28), {A: st.pose(A, "drive", flex=85.0, abd=8.0, twist=5.0, hinge=88.0),
                          "trunk": {"pitch": st.ang("trunk", "pitch", -2.0, "drive"),
                                    "yaw": ys * st.ang("trunk", "yaw", 15.0, "drive")}}
            | {g: st.pose(g, "drive", flex=3.0, hinge=6.0) for g in LEGS})
    st.maybe_hold(tl, 0.35, 0.1, 0.18)
    tl.move(st.dur(0.3), guard)
    tl.move(st.dur(0.45), _rest_all(st), {g: st.lag((0.0, 0.2), (0.8, 1.0)) for g in ARMS})


def plan_march(tl: Timeline, st: Style) -> None:
    """Goose step: straight-leg raises with the opposite arm swung forward, 2–4 steps, either
    advancing (variant ``forward``, ~0.2 m a step) or on the spot (``in_place``)."""
    lead = st.side()
    n = int(st.o.get("steps", st.rng.integers(2, 5)))
    forward = st.variant("forward", "in_place", 0.5) == "forward"
    plant, push = (13.0, -12.0) if forward else (2.0, -1.0)
    if forward and "_max_forward" in st.o:
        n = max(2, min(n, int(st.o["_max_forward"])))
    st.o["_forward_steps"] = n if forward else 0
    s = _other(lead)
    for i in range(n):
        s = _other(s)
        L, O = f"{s}_leg", f"{_other(s)}_leg"
        fwd, back = f"{_other(s)}_arm", f"{s}_arm"
        k = f"step{min(i, 1)}"
        tl.move(st.dur(0.5), {L: st.pose(L, k + "up", flex=70.0, hinge=5.0, abd=3.0),
                              O: st.pose(O, k + "push", flex=push, hinge=3.0),
                              fwd: st.pose(fwd, k + "fwd", flex=50.0, abd=8.0, hinge=8.0),
                              back: st.pose(back, k + "back", flex=-25.0, abd=6.0, hinge=6.0),
                              "trunk": st.pose("trunk", k, pitch=-2.0)},
                {fwd: st.lag((0.0, 0.1), (0.8, 1.0)), back: st.lag((0.0, 0.1), (0.8, 1.0))})
        tl.move(st.dur(0.35), {L: st.pose(L, k + "plant", flex=plant, hinge=3.0),
                              fwd: st.pose(fwd, k + "mid", flex=10.0, hinge=10.0),
                              back: st.pose(back, k + "mid", flex=0.0, hinge=8.0)})
    tl.move(st.dur(0.45), _rest_all(st))


PLANNERS = {"bend": plan_bend, "bend_up": plan_bend_up, "squat": plan_squat, "squat_up": plan_squat_up,
            "kick": plan_kick, "punch": plan_punch, "uppercut": plan_uppercut, "march": plan_march}

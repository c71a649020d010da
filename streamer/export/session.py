"""What an export reads: a session's joints and its annotations, from any source.

Sources: an MCAP recording (joints from a ``Joints3D`` topic such as ``pose/joints``, else a
``TruthJoints`` topic such as ``truth/joints``; ``LimbSegment``, ``ActionLabel``, ``BehaviourLabel``
and ``TruthUnit`` records if present), a ``streamer label`` output (``.jsonl`` or ``.mcap``), a clip
(``.npz``, DESIGN §5) or a ``streamer behaviours label`` output of one session. Several sources
merge: joints come from the first that has them, each annotation level from the last that has it.

Time base: frame 0 is the first joints frame; ``t0_ns`` its capture time (``stamp_ns``).
Frames missing from a recording (dropped) become NaN rows, so frame ``f`` is at ``f / fps``
seconds. Joints a pose stage marked not ``valid`` are NaN too (the segmenter ignores them
the same way). Interval times come from the records' ``start_ns``/``end_ns`` and their frames
from those times. Without joints, frame 0 is placed so that the records' own frame numbers
stay (time = frame / fps).
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from streamer.errors import SchemaError
from streamer.export.timebase import joints_array
from streamer.recognise.labels import KEY, add_final_label
from streamer.skeleton import LIMB_NAMES

log = logging.getLogger(__name__)

#: annotation levels, in the order exports list them
LEVELS = ("truth_unit", "action_unit", "behaviour_unit", "primitive")


@dataclass
class Interval:
    """One annotation: frames ``[start_frame, end_frame)``, seconds ``[start_s, end_s)``.

    ``tier``: the limb for primitives, else the level. ``posterior``: class → probability
    (action units; empty otherwise). ``label``: the class, or the primitive number as text.
    """

    level: str
    tier: str
    index: int
    start_frame: int
    end_frame: int
    start_s: float
    end_s: float
    label: str
    posterior: dict[str, float] = field(default_factory=dict)

    @property
    def score(self) -> float | None:
        """Posterior of the label (None without posteriors)."""
        return self.posterior.get(self.label) if self.posterior else None


@dataclass
class Session:
    """Joints (T, 16, 3) float64 metres, world frame z-up, NaN = missing (or None), their rate,
    and the annotations (:class:`Interval`, any order)."""

    source: str
    fps: float
    joints: np.ndarray | None = None
    t0_ns: int = 0
    joints_topic: str = ""
    intervals: list[Interval] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return 0 if self.joints is None else int(self.joints.shape[0])

    def levels(self) -> list[str]:
        have = {i.level for i in self.intervals}
        return [lv for lv in LEVELS if lv in have]

    def level(self, name: str) -> list[Interval]:
        return sorted((i for i in self.intervals if i.level == name),
                      key=lambda i: (LIMB_NAMES.index(i.tier) if i.tier in LIMB_NAMES else -1, i.start_frame))


# ---------------------------------------------------------------- raw records → Session

@dataclass
class _Raw:
    """Records of one source, by kind (plain dicts with the record fields)."""

    source: str
    joints: list[dict] = field(default_factory=list)      # frame_index, stamp_ns, joints, valid
    joints_topic: str = ""
    labels: list[dict] = field(default_factory=list)
    segments: list[dict] = field(default_factory=list)
    truth: list[dict] = field(default_factory=list)
    behaviours: list[dict] = field(default_factory=list)    # final BehaviourLabels

    def intervals(self) -> list[dict]:
        return self.labels + self.segments + self.truth + self.behaviours

    def finals(self, record_type: str) -> list[dict]:
        return self.labels if record_type == "ActionLabel" else self.behaviours


class RecordCollector:
    """Collects the records an export uses from ``(topic, record)`` pairs (a recording being
    read, or the outputs of ``streamer label`` as they are made); :meth:`session` → Session."""

    def __init__(self, source: str, joints_topic: str | None = None):
        self.raw = _Raw(source)
        self.joints_topic = joints_topic
        self.by_topic: dict[str, list[dict]] = {}
        self.kind: dict[str, str] = {}
        self.last_label: dict = {}      # (record type, topic) → its last final label's index

    def add(self, topic: str, r) -> None:
        t = r.TYPE
        if t in ("Joints3D", "TruthJoints"):
            d = {"frame_index": r.frame_index, "stamp_ns": r.stamp_ns, "joints": r.joints,
                 "valid": getattr(r, "valid", None)}
            self.by_topic.setdefault(topic, []).append(d)
            self.kind[topic] = t
        elif t in KEY and r.final:                  # final labels, revisions applied
            add_final_label(self.raw.finals(t), self.last_label, (t, topic), {**r.to_dict(), "topic": topic}, KEY[t])
        elif t == "LimbSegment":
            self.raw.segments.append(r.to_dict())
        elif t == "TruthUnit":
            self.raw.truth.append(r.to_dict())

    def finish(self) -> _Raw:
        raw, by_topic = self.raw, self.by_topic
        if self.joints_topic is not None and by_topic and self.joints_topic not in by_topic:
            raise SchemaError(f"--joints {self.joints_topic!r} is not a joints topic of {raw.source}",
                              f"it has joints on: {', '.join(sorted(by_topic))}")
        if by_topic:   # measured joints before ground truth; pose/joints before other Joints3D topics
            raw.joints_topic = self.joints_topic or min(
                by_topic, key=lambda t: (self.kind[t] != "Joints3D", t != "pose/joints", t))
            raw.joints = by_topic[raw.joints_topic]
        return raw

    def session(self) -> Session:
        return _merge([self.finish()], self.raw.source)


def _from_mcap(path: str, joints_topic: str | None) -> _Raw:
    from streamer.io.recording import RecordingReader
    col = RecordCollector(path, joints_topic)
    for m in RecordingReader(path):         # a cut file: one warning, the messages before the cut exported
        col.add(m.topic, m.record)
    return col.finish()


def _from_jsonl(path: str) -> _Raw:
    raw, last = _Raw(path), {}
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as e:
        raise SchemaError(f"{path}: cannot read ({e.strerror})", "check the path") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
            t = d.get("type")
        except (ValueError, AttributeError):
            raise SchemaError(f"{path} line {n}: not a JSON record",
                              "pass the output of `streamer label --out FILE.jsonl`") from None
        if t in KEY and d.get("final"):
            add_final_label(raw.finals(t), last, (t, d.get("topic", "")), d, KEY[t])
        elif t == "LimbSegment":
            raw.segments.append(d)
        elif t == "TruthUnit":
            raw.truth.append(d)
        elif t in ("Joints3D", "TruthJoints"):
            raw.joints_topic = raw.joints_topic or d.get("topic", t)
            j = np.array([[np.nan if v is None else v for v in row] for row in d["joints"]], np.float64)
            raw.joints.append({"frame_index": d["frame_index"], "stamp_ns": d["stamp_ns"], "joints": j,
                               "valid": d.get("valid")})
    if len(srcs := sorted({str(d["source"]) for d in raw.behaviours if "source" in d})) > 1:
        raise SchemaError(f"{path} holds the behaviours of {len(srcs)} sessions ({', '.join(srcs[:3])}"
                          f"{', …' if len(srcs) > 3 else ''}): an export is of one session",
                          "export each session with its own: `streamer behaviours label ITS_LABELS --out B.jsonl`")
    return raw


def _from_clip(path: str) -> Session:
    from streamer.io.clips import load_clip
    clip = load_clip(path)
    s = Session(source=path, fps=float(clip.fps), joints=np.asarray(clip.joints, np.float64), joints_topic="clip")
    if clip.is_continuous:
        units = list(zip(clip.segments.tolist(), clip.segment_labels))
    else:
        units = [((0, clip.n_frames), str(clip.label))]
    for k, ((a, b), lab) in enumerate(units):
        s.intervals.append(Interval("truth_unit", "truth_unit", k, int(a), int(b), a / clip.fps, b / clip.fps, lab))
    return s


def _interval_fps(raw: _Raw) -> float | None:
    rates = [1e9 * (d["end_frame"] - d["start_frame"]) / (d["end_ns"] - d["start_ns"])
             for d in raw.intervals() if d["end_ns"] > d["start_ns"] and d["end_frame"] > d["start_frame"]]
    return float(np.median(rates)) if rates else None


def _intervals(raw: _Raw, t0_ns: int, fps: float) -> dict[str, list[Interval]]:
    """Intervals timed by their records' capture times; frames from the same times (so every
    stage's numbering, whatever its base, lands on the session's frames)."""
    def sec(ns: int) -> float:
        return (int(ns) - t0_ns) / 1e9

    def fr(ns: int) -> int:
        return int(round(sec(ns) * fps))

    out: dict[str, list[Interval]] = {}
    for k, d in enumerate(sorted(raw.labels, key=lambda d: d["start_frame"])):
        pv = d.get("posterior")
        post = {str(c): float(p) for c, p in zip(d.get("classes") or (), () if pv is None else pv)
                if p is not None and np.isfinite(p)}
        out.setdefault("action_unit", []).append(Interval(
            "action_unit", "action_unit", int(d.get("unit_index", k)), fr(d["start_ns"]),
            fr(d["end_ns"]), sec(d["start_ns"]), sec(d["end_ns"]), str(d["label"]), post))
    closed: dict[tuple[str, int], dict] = {}
    for d in raw.segments:          # provisional records are superseded by the closed one
        if not d.get("provisional"):
            closed[(d["limb"], int(d["seg_index"]))] = d
    for (limb, idx), d in sorted(closed.items()):
        out.setdefault("primitive", []).append(Interval(
            "primitive", limb, idx, fr(d["start_ns"]), fr(d["end_ns"]), sec(d["start_ns"]),
            sec(d["end_ns"]), str(int(d["primitive"]))))
    for d in sorted(raw.behaviours, key=lambda d: d["start_ns"]):     # score = the final's probability
        out.setdefault("behaviour_unit", []).append(Interval("behaviour_unit", "behaviour_unit", int(d["occurrence"]),
            fr(d["start_ns"]), fr(d["end_ns"]), sec(d["start_ns"]), sec(d["end_ns"]), str(d["name"]),
            {str(d["name"]): float(d["probability"])}))
    for k, d in enumerate(sorted(raw.truth, key=lambda d: d["start_frame"])):
        out.setdefault("truth_unit", []).append(Interval(
            "truth_unit", "truth_unit", k, fr(d["start_ns"]), fr(d["end_ns"]), sec(d["start_ns"]),
            sec(d["end_ns"]), str(d["label"])))
    return out


def load_session(sources: list[str], joints_topic: str | None = None, labels_topic: str | None = None) -> Session:
    """Read and merge ``sources`` (see the module docstring); SchemaError names a bad file.
    ``labels_topic``: the ActionLabel topic to take (default: a source's only one)."""
    raws: list[_Raw | Session] = []
    for src in sources:
        p = Path(src)
        if not p.is_file():
            raise SchemaError(f"export source {src!r} not found", "pass a .mcap recording, a .jsonl label output or a .npz clip")
        suffix = p.suffix.lower()
        read = {".npz": _from_clip, ".jsonl": _from_jsonl, ".mcap": lambda s: _from_mcap(s, joints_topic)}.get(suffix)
        if read is None:
            raise SchemaError(f"export source {src!r}: unknown kind {suffix or '(no suffix)'}",
                              "pass a .mcap recording, a .jsonl label output or a .npz clip")
        raws.append(read(src))
    _one_labels_topic([r for r in raws if isinstance(r, _Raw)], labels_topic)
    return _merge(raws, sources[0])


def _one_labels_topic(raws: list[_Raw], chosen: str | None) -> None:
    """Keep the final labels of one ActionLabel topic (one tier cannot hold two recognisers')."""
    have = [sorted({str(d.get("topic", "")) for d in r.labels}) for r in raws]
    for r, topics in zip(raws, have):
        if chosen is None and len(topics) > 1:
            raise SchemaError(f"{r.source}: final labels on several ActionLabel topics ({', '.join(topics)})",
                              "choose one with --labels TOPIC")
        if chosen is not None:
            r.labels = [d for d in r.labels if d.get("topic") == chosen]
    if chosen is not None and not any(chosen in t for t in have):
        raise SchemaError(f"--labels {chosen!r}: no final ActionLabels on it",
                          f"the sources have them on: {', '.join(sorted({t for ts in have for t in ts})) or '(none)'}")


def _merge(raws: list[_Raw | Session], source: str) -> Session:
    base = next((r for r in raws if (r.joints is not None and len(r.joints) > 0 if isinstance(r, Session)
                                     else bool(r.joints))), None)
    if isinstance(base, Session):
        session = Session(base.source, base.fps, base.joints, 0, base.joints_topic)
    elif base is not None:
        j, fps, t0, _ = joints_array(base.joints)
        session = Session(base.source, fps, j, t0, base.joints_topic)
    else:
        session = Session(source, 30.0)
        first = next((r for r in raws if isinstance(r, _Raw) and r.intervals()), None)
        if first is not None:
            session.fps = _interval_fps(first) or 30.0
            d = min(first.intervals(), key=lambda d: d["start_ns"])
            session.t0_ns = int(d["start_ns"] - round(d["start_frame"] * 1e9 / session.fps))
    levels: dict[str, list[Interval]] = {}
    for r in raws:
        got = ({lv: r.level(lv) for lv in r.levels()} if isinstance(r, Session)
               else _intervals(r, session.t0_ns, session.fps))
        levels.update(got)                     # the last source with a level wins
    session.intervals = [i for lv in LEVELS for i in levels.get(lv, [])]
    return session

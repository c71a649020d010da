"""Action-unit timelines: what behaviours are mined from and scored on.

Sources (:func:`load_timelines`, one timeline per file):

- **clip files** (``.npz``, :mod:`streamer.io.clips`): the true units ``segments`` +
  ``segment_labels`` of a continuous clip (a single-action clip is a timeline of one unit);
  times = frames / fps, from frame 0.
- **recordings** (``.mcap``): the *final* ``ActionLabel`` records of a topic (default: the
  recording's one ActionLabel topic, e.g. ``recognise/labels``) or, when it holds none or
  ``topic`` says so, the ``TruthUnit`` records (``truth/units``); times from the first unit's start.
- **``streamer label`` outputs** (``.jsonl``): the same records as JSON lines.

A unit keeps its recogniser posterior (``classes`` / ``posterior``) when the source has one, so
the live tracker can be replayed offline on exactly what it would see.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from streamer.errors import ConfigError, SchemaError
from streamer.io.clips import expand_paths, load_clip

SUFFIXES = (".npz", ".mcap", ".jsonl")
TRUTH_TOPIC = "truth/units"


@dataclass(frozen=True)
class Unit:
    """One action unit: ``label``, span ``[start_s, end_s)`` seconds (and frames, −1 = unknown),
    ``index`` (the recogniser's unit_index, −1 = none) and, for recognised units, the posterior
    over ``classes``."""

    label: str
    start_s: float
    end_s: float
    start_frame: int = -1
    end_frame: int = -1
    index: int = -1
    classes: tuple[str, ...] = ()
    posterior: tuple[float, ...] = ()
    start_ns: int = -1
    end_ns: int = -1

    @property
    def confidence(self) -> float:
        """The posterior of the unit's own label (1 for true units)."""
        if not self.classes:
            return 1.0
        return float(self.posterior[self.classes.index(self.label)]) if self.label in self.classes else 0.0


@dataclass
class Timeline:
    """The units of one source in time order; ``name`` = the file's stem."""

    name: str
    units: list[Unit] = field(default_factory=list)
    source: str = ""
    origin_s: float = 0.0          # time that occurrence reports count from

    def labels(self) -> list[str]:
        return [u.label for u in self.units]


def _unit_from(d: dict) -> Unit:
    """A Unit from an ActionLabel/TruthUnit as a dict (record.to_dict() or a JSON line)."""
    post = d.get("posterior")
    return Unit(label=str(d["label"]), start_s=d["start_ns"] / 1e9, end_s=d["end_ns"] / 1e9,
                start_frame=int(d["start_frame"]), end_frame=int(d["end_frame"]), index=int(d.get("unit_index", -1)),
                classes=tuple(d.get("classes", ())),
                posterior=tuple(0.0 if x is None else float(x) for x in post) if post is not None else (),
                start_ns=int(d["start_ns"]), end_ns=int(d["end_ns"]))


def _settled(units: list[Unit]) -> list[Unit]:
    """Revisions applied (:mod:`streamer.recognise.labels`): a final ActionLabel with the
    ``unit_index`` and start of the one before it moves that unit's end instead of adding a unit."""
    out: list[Unit] = []
    for u in units:
        if out and u.index >= 0 and (u.index, u.start_ns) == (out[-1].index, out[-1].start_ns):
            out[-1] = dataclasses.replace(out[-1], end_s=u.end_s, end_frame=u.end_frame, end_ns=u.end_ns)
        else:
            out.append(u)
    return out


def _pick_topic(path: str, by_type: dict[str, list[str]], topic: str | None) -> str:
    """The topic to read: ``topic`` if given, else the one ActionLabel topic, else truth units."""
    every = sorted(t for ts in by_type.values() for t in ts)
    if topic is not None:
        if topic not in every:
            raise SchemaError(f"{path}: no topic {topic!r}", f"it holds: {', '.join(every) or '(nothing)'}")
        return topic
    labels = by_type.get("ActionLabel", [])
    if len(labels) > 1:
        raise ConfigError(f"{path}: several ActionLabel topics ({', '.join(sorted(labels))})",
                          "choose one with --topic")
    if labels:
        return labels[0]
    truth = by_type.get("TruthUnit", [])
    if truth:
        return TRUTH_TOPIC if TRUTH_TOPIC in truth else sorted(truth)[0]
    raise SchemaError(f"{path}: no action units (no ActionLabel or TruthUnit topic)",
                      f"label it first (`streamer label {path} --config CONFIG --out labels.mcap`)")


def _from_recording(path: str, topic: str | None) -> tuple[list[Unit], str]:
    from streamer.io.recording import RecordingReader
    from streamer.io.replay import recording_channels
    by_type: dict[str, list[str]] = {}
    for t, typ in recording_channels(path).items():
        by_type.setdefault(typ, []).append(t)
    chosen = _pick_topic(path, by_type, topic)
    units = [_unit_from(m.record.to_dict()) for m in RecordingReader(path, topics={chosen})
             if m.topic == chosen and getattr(m.record, "final", True)]
    return _settled(units), chosen


def _from_jsonl(path: str, topic: str | None) -> tuple[list[Unit], str]:
    rows = []
    with open(path) as f:
        for i, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
            except json.JSONDecodeError as e:
                raise SchemaError(f"{path}:{i}: not a JSON line ({e.msg})", "pass `streamer label --out X.jsonl` output") from None
            if isinstance(d, dict) and d.get("type") in ("ActionLabel", "TruthUnit"):
                rows.append(d)
    by_type: dict[str, list[str]] = {}
    for d in rows:
        ts = by_type.setdefault(d["type"], [])
        if d.get("topic", "") not in ts:
            ts.append(d.get("topic", ""))
    if not rows:
        raise SchemaError(f"{path}: no ActionLabel or TruthUnit lines", "pass `streamer label --out X.jsonl` output")
    chosen = _pick_topic(path, by_type, topic)
    try:
        units = [_unit_from(d) for d in rows if d.get("topic", "") == chosen and d.get("final", True)]
    except (KeyError, TypeError, ValueError) as e:
        raise SchemaError(f"{path}: a {chosen} line lacks a field or has a bad value ({e})") from None
    return _settled(units), chosen


def _from_clip(path: str) -> list[Unit]:
    c = load_clip(path)
    if c.segments is None:
        return [Unit(str(c.label), 0.0, c.n_frames / c.fps, 0, c.n_frames, start_ns=0,
                     end_ns=round(c.n_frames * 1e9 / c.fps))]
    return [Unit(lab, s / c.fps, e / c.fps, int(s), int(e), start_ns=round(s * 1e9 / c.fps), end_ns=round(e * 1e9 / c.fps))
            for (s, e), lab in zip(c.segments, c.segment_labels)]


def unit_of(label) -> Unit:
    """The Unit of an ActionLabel record (as the live tracker sees it)."""
    return _unit_from(label.to_dict())


def load_timeline(path: str | Path, topic: str | None = None) -> Timeline:
    """One source file → its timeline (see the module docstring); an empty one is an error."""
    p = str(path)
    suffix = Path(p).suffix.lower()
    if suffix == ".npz":
        units, what = _from_clip(p), "true units"
    elif suffix == ".mcap":
        units, what = _from_recording(p, topic)
    elif suffix == ".jsonl":
        units, what = _from_jsonl(p, topic)
    else:
        raise ConfigError(f"{p}: unknown source type {suffix or '(no suffix)'!r}",
                          "pass clip files (.npz), recordings (.mcap) or `streamer label` outputs (.jsonl)")
    if not units:
        raise SchemaError(f"{p}: empty timeline (no final action units on {what})",
                          "label the session first, or pass a source that holds action units")
    bad = next((u for u in units if not (math.isfinite(u.start_s) and u.end_s >= u.start_s)), None)
    if bad is not None:
        raise SchemaError(f"{p}: unit {bad.label!r} has a bad span {bad.start_s}..{bad.end_s} s")
    units.sort(key=lambda u: (u.start_s, u.end_s))
    origin = 0.0 if suffix == ".npz" else units[0].start_s
    return Timeline(Path(p).stem, units, f"{p}" if suffix == ".npz" else f"{p}:{what}", origin)


def load_timelines(sources: list[str], topic: str | None = None) -> list[Timeline]:
    """Files, directories (searched recursively for .npz/.mcap/.jsonl) and globs → timelines."""
    found: set[str] = set()
    for s in sources:
        for pattern in ([f"*{suf}" for suf in SUFFIXES] if Path(s).is_dir() else ["*"]):
            found |= expand_paths([s], pattern, lambda x: ConfigError(
                f"source {x!r} does not exist", "pass clip files, recordings, label outputs, directories or globs"))
    files = sorted(f for f in found if Path(f).is_file())
    if not files:
        raise ConfigError(f"no timelines in {', '.join(sources)}",
                          "pass clip files (.npz), recordings (.mcap) or `streamer label` outputs (.jsonl)")
    tls = [load_timeline(f, topic) for f in files]
    for key in (lambda f: Path(f).name, str):     # same stem twice: the file name, else the path
        names = [t.name for t in tls]
        for t, f in zip(tls, files):
            if names.count(t.name) > 1:
                t.name = key(f)
    return tls


def clean(tl: Timeline, min_confidence: float = 0.0, merge_repeats: bool = False,
          min_duration_s: float = 0.0) -> Timeline:
    """A copy without units whose own posterior is below ``min_confidence`` or that last less
    than ``min_duration_s`` (fragments), and, with ``merge_repeats``, with each run of
    consecutive same-label units fused into one unit."""
    out: list[Unit] = []
    for u in tl.units:
        if u.confidence < min_confidence or u.end_s - u.start_s < min_duration_s:
            continue
        if merge_repeats and out and out[-1].label == u.label:
            a = out[-1]
            out[-1] = dataclasses.replace(a, end_s=max(a.end_s, u.end_s), end_frame=max(a.end_frame, u.end_frame),
                                          end_ns=max(a.end_ns, u.end_ns))
            continue
        out.append(u)
    return Timeline(tl.name, out, tl.source, tl.origin_s)

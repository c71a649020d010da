"""Replaying recordings: which topics a recording holds, how they map to a replayer's
outputs, and pacing by ``log_time`` (×1, ×N, as fast as possible).

Stand-in rule (see ``nodes/replayer.py``): recorded topic ``"<src>/<out>"`` is republished as
output ``<out>`` of the replayer (``rename = {"<src>/<out>" = "name"}`` overrides), so a
replayer whose id is the recorded producer's id (``id = "camera"``) stands in for it and
consumers keep their ``camera/frames`` inputs unchanged.
"""
from __future__ import annotations

import dataclasses
import re
import struct
import time
import tomllib
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Schema
from mcap.stream_reader import StreamReader

from streamer.errors import ConfigError
from streamer.geometry.camera import Camera, cameras_from_dict
from streamer.messages import RECORD_TYPES, Record

_OUTPUT_RE = re.compile(r"^[a-z0-9_-]+$")
_READ_ERRORS = (McapError, EOFError, ValueError, IndexError, KeyError, OSError, struct.error)


def recording_channels(path: str | Path) -> dict[str, str]:
    """Topic → record type name of every channel in an MCAP recording.

    Uses the summary section when the file was closed properly, else scans the records up to
    the end (or the truncation point) without decoding message bodies and without logging.
    """
    out: dict[str, str] = {}
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except _READ_ERRORS:
            summary = None
        if summary is not None:
            for ch in summary.channels.values():
                out[ch.topic] = summary.schemas[ch.schema_id].name
            return out
        f.seek(0)
        schemas: dict[int, str] = {}
        try:
            for r in StreamReader(f, record_size_limit=1 << 30).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r.name
                elif isinstance(r, Channel) and r.schema_id in schemas:
                    out[r.topic] = schemas[r.schema_id]
        except _READ_ERRORS:
            pass
    return out


def recording_message_count(path: str | Path) -> int | None:
    """Messages in a recording by its summary statistics (None for a file without a summary,
    e.g. cut short by a crash)."""
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except _READ_ERRORS:
            return None
    st = summary.statistics if summary is not None else None
    return int(st.message_count) if st is not None else None


def recording_attachment(path: str | Path, name: str) -> bytes | None:
    """The data of attachment ``name`` of a recording (None if absent), via the summary index
    when the file was closed properly, else by scanning (a truncated file)."""
    with open(path, "rb") as f:
        try:
            return next((bytes(a.data) for a in make_reader(f).iter_attachments() if a.name == name), None)
        except _READ_ERRORS:
            pass
        f.seek(0)
        try:
            for r in StreamReader(f, record_size_limit=1 << 30).records:
                if isinstance(r, Attachment) and r.name == name:
                    return bytes(r.data)
        except _READ_ERRORS:
            pass
    return None


def recording_calibration(path: str | Path, name: str = "calibration.toml") -> list[Camera]:
    """Cameras of the calibration attachment of a recording (as ``streamer synth`` and the
    recorder node write it), in ``cam_0, cam_1, …`` order. Raises ConfigError naming the
    file and the remedy when the file, the attachment or its TOML is missing or bad."""
    if not Path(path).is_file():
        raise ConfigError(f"recording {str(path)!r} not found", "check the path of the .mcap file")
    data = recording_attachment(path, name)
    if data is None:
        raise ConfigError(f"recording {str(path)!r} has no {name} attachment", "give param 'calibration'")
    try:
        raw = tomllib.loads(data.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: {name} attachment is not valid TOML: {e}",
                          "give param 'calibration' (a calibration TOML file) instead") from None
    return cameras_from_dict(raw, f"{path}:{name}")


def replay_outputs(path: str | Path, topics: list, rename: dict) -> dict[str, tuple[str, type[Record]]]:
    """Replayer output name → (recorded topic, record class). Raises ConfigError naming the param.

    ``topics`` empty = every recorded topic except heartbeats.
    """
    channels = recording_channels(path)
    if not all(isinstance(t, str) for t in topics):
        raise ConfigError("param 'topics' must be a list of topic strings", "e.g. topics = [\"camera/frames\"]")
    for t in list(topics) + list(rename):
        if t not in channels:
            raise ConfigError(f"topic {t!r} is not in recording {str(path)!r}",
                              f"it holds: {', '.join(sorted(channels)) or '(nothing)'}")
    chosen = list(topics) if topics else sorted(t for t in channels if not t.endswith("/heartbeat"))
    out: dict[str, tuple[str, type[Record]]] = {}
    for t in chosen:
        name = rename.get(t, t.rpartition("/")[2])
        if not isinstance(name, str) or not _OUTPUT_RE.match(name) or name == "heartbeat":
            raise ConfigError(f"param 'rename': output name {name!r} for {t!r} is not usable",
                              "use lower-case letters, digits, _ and - (and not 'heartbeat')")
        if name in out:
            raise ConfigError(f"recorded topics {out[name][0]!r} and {t!r} would both be output {name!r}",
                              f"add rename = {{\"{t}\" = \"<other name>\"}} or narrow 'topics'")
        cls = RECORD_TYPES.get(channels[t])
        if cls is None:
            raise ConfigError(f"recorded topic {t!r} has unknown record type {channels[t]!r}",
                              "replay it with the streamer version that recorded it, or leave it out of 'topics'")
        out[name] = (t, cls)
    return out


class Pacer:
    """Wall-clock pacing of recorded ``log_time`` stamps at ``speed`` × real time.

    ``wait(log_time_ns)`` returns the seconds still to wait (0 = publish now); callers sleep in
    short slices so they stay responsive. ``speed <= 0`` never waits. ``reset()`` re-bases
    the clock (a new loop pass).
    """

    def __init__(self, speed: float, clock=time.monotonic):
        self.speed = float(speed)
        self.clock = clock
        self.reset()

    def reset(self) -> None:
        self._t0: float | None = None
        self._log0 = 0

    def wait(self, log_time_ns: int) -> float:
        if self.speed <= 0:
            return 0.0
        now = self.clock()
        if self._t0 is None:
            self._t0, self._log0 = now, int(log_time_ns)
            return 0.0
        due = self._t0 + (int(log_time_ns) - self._log0) / 1e9 / self.speed
        return max(0.0, due - now)


_FRAME_FIELDS = ("frame_index", "start_frame", "end_frame")
_NS_FIELDS = ("stamp_ns", "start_ns", "end_ns")


class LoopShift:
    """Continue frame numbers and stamps across the loops of a looping replay, so stateful
    consumers (IK, segmenter, recogniser) see one stream instead of time going back.

    :meth:`observe` every record of the first pass; then :meth:`apply` (record, loop k) adds
    k × the recording's span to ``frame_index``/``start_frame``/``end_frame`` and to
    ``stamp_ns``/``start_ns``/``end_ns``/``stamps_ns``.
    """

    def __init__(self) -> None:
        self.lo_f = self.hi_f = self.lo_ns = self.hi_ns = None

    def observe(self, rec: Record) -> None:
        d = rec.__dict__
        for k in _FRAME_FIELDS:
            if isinstance(d.get(k), int):
                self.lo_f = d[k] if self.lo_f is None else min(self.lo_f, d[k])
                self.hi_f = d[k] if self.hi_f is None else max(self.hi_f, d[k])
        if isinstance(d.get("stamp_ns"), int):
            self.lo_ns = d["stamp_ns"] if self.lo_ns is None else min(self.lo_ns, d["stamp_ns"])
            self.hi_ns = d["stamp_ns"] if self.hi_ns is None else max(self.hi_ns, d["stamp_ns"])

    def span(self) -> tuple[int, int]:
        """(frames, ns) one loop advances: the frame range + 1, at the recording's frame period."""
        if self.lo_f is None:
            return 0, (self.hi_ns - self.lo_ns + 1) if self.lo_ns is not None else 0
        frames = self.hi_f - self.lo_f + 1
        period = (self.hi_ns - self.lo_ns) / max(frames - 1, 1) if self.lo_ns is not None else 1e9 / 30
        return frames, int(round(frames * max(period, 1.0)))

    def apply(self, rec: Record, loop: int) -> Record:
        if loop == 0:
            return rec
        frames, ns = self.span()
        d = rec.__dict__
        change = {k: d[k] + loop * frames for k in _FRAME_FIELDS if isinstance(d.get(k), int)}
        change.update({k: d[k] + loop * ns for k in _NS_FIELDS if isinstance(d.get(k), int)})
        if isinstance(d.get("stamps_ns"), np.ndarray):
            change["stamps_ns"] = d["stamps_ns"] + np.int64(loop * ns)
        return dataclasses.replace(rec, **change) if change else rec

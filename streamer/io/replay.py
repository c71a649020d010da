"""Replaying recordings: which topics a recording holds, how they map to a replayer's
outputs, and pacing by ``log_time`` (×1, ×N, as fast as possible).

Stand-in rule (see ``nodes/replayer.py``): recorded topic ``"<src>/<out>"`` is republished as
output ``<out>`` of the replayer (``rename = {"<src>/<out>" = "name"}`` overrides), so a
replayer whose id is the recorded producer's id (``id = "camera"``) stands in for it and
consumers keep their ``camera/frames`` inputs unchanged.
"""
from __future__ import annotations

import re
import struct
import time
import tomllib
from pathlib import Path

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

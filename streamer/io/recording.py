"""MCAP recordings of records (``message_encoding = "msgpack"``, one channel per topic).

Each channel's schema is named after the record type (``Joints3D``) with encoding
``streamer-record`` and data = JSON ``{"type", "version", "fields"}``; each message's data is
the record's msgpack body (:func:`streamer.codec.encode_body`), ``sequence`` the per-topic
seq, ``publish_time`` the producer's send time and ``log_time`` the record's ``stamp_ns``
(capture time), so tools like Foxglove show the session on its capture timeline.

The pipeline config, calibration and any other files are attachments; free-form key/values
are metadata records named ``streamer``. Writing is unchunked and flushed often, so a crash
loses at most the last unflushed messages; :class:`RecordingReader` reads a truncated file up
to the last complete message and reports the truncation (``reader.truncated``).
"""
from __future__ import annotations

import contextlib
import json
import logging
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from streamer.codec import DecodeError, decode_body, encode_body
from streamer.errors import CaptureError, SchemaError
from streamer.messages import RECORD_TYPES, Record

log = logging.getLogger(__name__)
SCHEMA_ENCODING = "streamer-record"
MESSAGE_ENCODING = "msgpack"


def _checked_body(topic: Any, record: Any) -> bytes:
    """``record``'s msgpack body, read back as the reader will (SchemaError naming the field)."""
    if not isinstance(topic, str) or not topic:
        raise SchemaError(f"recording topic {topic!r} is not a topic", 'name it "<node id>/<output>", e.g. "pose/joints"')
    if not isinstance(record, Record):
        raise SchemaError(f"recording {topic!r}: {type(record).__name__} is not a record",
                          "write records of streamer.messages (Joints3D, ActionLabel, ...)")
    remedy = "build the record with the dtypes and shapes of its fields (streamer/messages.py)"
    try:
        body = encode_body(record)
    except (TypeError, ValueError, OverflowError) as e:
        raise SchemaError(f"recording {topic!r}: {record.TYPE} cannot be encoded ({e})", remedy) from None
    try:
        decode_body(record.TYPE, record.VERSION, body)
    except DecodeError as e:
        raise SchemaError(f"recording {topic!r}: {record.TYPE} would not be read back ({e.problem})", remedy) from None
    return body


class RecordingWriter:
    """Append records to a new MCAP file.

    Parameters
    ----------
    path : output file (overwritten; with ``exclusive``, FileExistsError if it exists).
    flush_every : flush the OS file buffer after this many messages (1 = every message).
    """

    def __init__(self, path: str | Path, flush_every: int = 1, profile: str = "streamer", exclusive: bool = False):
        self.path = Path(path)
        self._f: IO[bytes] = open(self.path, "xb" if exclusive else "wb")
        self._w = Writer(self._f, use_chunking=False, use_summary_offsets=True)
        self._w.start(profile=profile, library="streamer")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._types: dict[str, type[Record]] = {}
        self._seq: dict[str, int] = {}
        self._n = 0
        self._flush_every = max(1, int(flush_every))
        self.closed = False

    def _channel(self, topic: str, cls: type[Record]) -> int:
        cid = self._channels.get(topic)
        if cid is not None and self._types[topic] is not cls:
            raise SchemaError(f"recording {topic!r}: a {cls.TYPE} on a topic of {self._types[topic].TYPE} records",
                              "write each record type on its own topic")
        if cid is None:
            self._types[topic] = cls
            sid = self._schemas.get(cls.TYPE)
            if sid is None:
                data = json.dumps({"type": cls.TYPE, "version": cls.VERSION,
                                   "fields": [[s.name, s.describe()] for s in cls.specs()]}).encode()
                sid = self._w.register_schema(cls.TYPE, SCHEMA_ENCODING, data)
                self._schemas[cls.TYPE] = sid
            cid = self._w.register_channel(topic, MESSAGE_ENCODING, sid, {"record_version": str(cls.VERSION)})
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, record: Record, seq: int | None = None, sent_ns: int | None = None,
              body: bytes | None = None) -> None:
        """Append one record (``body``: its already-encoded msgpack body, to avoid re-encoding).

        A record :class:`RecordingReader` could not read back (not a record, a field of the
        wrong type, dtype or shape, another type than the topic's) raises SchemaError and
        writes nothing; it used to be written and dropped when read, counted in ``errors``."""
        if body is None:
            body = _checked_body(topic, record)
        elif not isinstance(record, Record):
            raise SchemaError(f"recording {topic!r}: {type(record).__name__} is not a record",
                              "write records of streamer.messages (Joints3D, ActionLabel, ...)")
        cid = self._channel(topic, type(record))
        s = self._seq.get(topic, 0) if seq is None else seq
        self._seq[topic] = s + 1
        # MCAP times are uint64: a (bogus) negative stamp is logged at 0, the record keeps its own
        self._w.add_message(cid, log_time=max(0, int(record.stamp_ns)), publish_time=max(0, sent_ns or time.time_ns()),
                            data=body, sequence=s & 0xFFFFFFFF)
        self._n += 1
        if self._n % self._flush_every == 0:
            self._f.flush()

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        now = time.time_ns()
        self._w.add_attachment(create_time=now, log_time=now, name=name, media_type=media_type, data=data)
        self._f.flush()

    def metadata(self, values: dict[str, str], name: str = "streamer") -> None:
        self._w.add_metadata(name, {k: str(v) for k, v in values.items()})
        self._f.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._w.finish()
            self._f.close()

    def abandon(self, remove: bool = False) -> bool:
        """Close after a failed write (a full disk) without the summary: the file is then read
        like one cut by a crash, up to its last complete message; with ``remove`` (it holds
        none) it is deleted → whether it was. Never raises."""
        self.closed = True
        with contextlib.suppress(OSError):
            self._f.close()          # a last try at what is buffered; the file is closed either way
        with contextlib.suppress(OSError):
            if remove:
                self.path.unlink(missing_ok=True)
                return True
        return False

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class RecordedMessage:
    topic: str
    record: Record
    seq: int
    log_time: int
    publish_time: int


class RecordingReader:
    """Iterate the records of an MCAP recording in file order, tolerating truncation.

    After iteration, ``truncated`` is True if the file ended mid-record (a crash) and
    ``errors`` counts messages that did not decode (unknown type/version). Attachments and
    metadata seen so far are in ``attachments`` (name → bytes) and ``meta`` (dict). With
    ``topics`` (a set, or one topic as a string), messages on other topics are skipped without
    decoding them, and a topic the file does not hold is one warning at the end. A truncation is
    logged as one warning unless ``warn`` is False (a first look at a file read again later).
    """

    def __init__(self, path: str | Path, topics: set[str] | str | None = None, warn: bool = True):
        self.path = Path(path)
        self.warn = warn
        self.only = {topics} if isinstance(topics, str) else set(topics) if topics is not None else None
        if not self.path.is_file():
            raise CaptureError(f"recording {str(self.path)!r} not found", "check the path")
        self.truncated = False
        self.truncation_detail = ""
        self.errors = 0
        self.attachments: dict[str, bytes] = {}
        self.meta: dict[str, dict[str, str]] = {}
        self.count = 0

    def __iter__(self) -> Iterator[RecordedMessage]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        with open(self.path, "rb") as f:
            head = f.read(8)
            if head[:5] != b"\x89MCAP":
                raise CaptureError(f"{self.path} is not an MCAP file (bad magic)",
                                   "record sessions with `streamer synth` or the recorder node")
            f.seek(0)
            it = StreamReader(f, record_size_limit=1 << 30).records
            while True:
                try:
                    r = next(it)
                except StopIteration:
                    break
                except (McapError, EOFError, ValueError, IndexError, KeyError, OSError, struct.error) as e:
                    self.truncated = True
                    self.truncation_detail = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
                    cut = isinstance(e, (EOFError, EndOfFile, struct.error))   # the file ends mid-record
                    if self.warn:
                        log.warning("recording %s is truncated after %d messages: %s; the messages before the cut "
                                    "are read", self.path, self.count, "it ends without its summary (the recorder "
                                    "was killed, its disk was full, or it is still writing)" if cut else f"a damaged record ({e!r})")
                    break
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Attachment):
                    self.attachments[r.name] = bytes(r.data)
                elif isinstance(r, Metadata):
                    self.meta[r.name] = dict(r.metadata)
                elif isinstance(r, Message):
                    ch = channels.get(r.channel_id)
                    sc = schemas.get(ch.schema_id) if ch else None
                    if ch is None or sc is None:
                        self.errors += 1
                        continue
                    if self.only is not None and ch.topic not in self.only:
                        continue
                    try:
                        ver = json.loads(sc.data)["version"] if sc.encoding == SCHEMA_ENCODING else -1
                        rec = decode_body(sc.name, ver, bytes(r.data))
                    except (DecodeError, ValueError, KeyError):
                        self.errors += 1
                        continue
                    self.count += 1
                    yield RecordedMessage(ch.topic, rec, r.sequence, r.log_time, r.publish_time)
        missing = sorted(self.only - {c.topic for c in channels.values()}) if self.only and not self.truncated else []
        if missing and self.warn:
            log.warning("recording %s has no topic %s (its topics: %s): nothing read from it", self.path,
                        ", ".join(missing), ", ".join(sorted({c.topic for c in channels.values()})) or "none")

    def topics(self) -> dict[str, str]:
        """Topic → record type name, by scanning the file."""
        out: dict[str, str] = {}
        for m in self:
            out.setdefault(m.topic, m.record.TYPE)
        return out


def read_all(path: str | Path) -> tuple[list[RecordedMessage], RecordingReader]:
    r = RecordingReader(path)
    return list(r), r


__all__ = ["RECORD_TYPES", "RecordedMessage", "RecordingReader", "RecordingWriter", "read_all"]

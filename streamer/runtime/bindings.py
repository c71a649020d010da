"""What a consumer subscribes: :class:`Binding` (one input), :class:`Upstream` (one producer's
last heartbeat), and the topic names of heartbeats and of the lossy copies ``latest`` inputs read."""
from __future__ import annotations

from dataclasses import dataclass, field

from streamer.messages import Record

HEARTBEAT = "heartbeat"
LATEST_PREFIX = "~"


def latest_topic(topic: str) -> str:
    """The lossy copy of a lossless topic that its ``latest`` consumers read instead (see
    :mod:`.wiring`); a consumer that reads only such copies from a producer reads the copy of
    its heartbeats too, so that it never holds back a ``done`` meant for the lossless ones."""
    return LATEST_PREFIX + topic


@dataclass(frozen=True)
class Binding:
    """One subscribed input: ``name`` (input name), exact ``topic``, policy, expected type
    (None = any), the producing node id ``upstream`` and the ``wire`` topic subscribed
    (default ``topic``; a ``latest`` input of a lossless topic reads its lossy copy
    :func:`.wiring.latest_topic`)."""

    name: str
    topic: str
    policy: str
    record: type[Record] | None
    upstream: str
    wire: str = ""

    @property
    def wire_topic(self) -> str:
        return self.wire or self.topic


@dataclass
class Upstream:
    id: str
    endpoint: str
    pid: int | None = None
    state: str = "unknown"
    stats: dict[str, int] = field(default_factory=dict)
    last_seen: float = 0.0
    done: bool = False
    pid_reset: bool = False

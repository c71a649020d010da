"""What a consumer subscribes: :class:`Binding` (one input), :class:`Upstream` (one producer's
last heartbeat), and the wire names a pipeline uses besides the public topics.

* ``"<id>/<output>"`` (public): what anyone may subscribe — always lossy, so no subscriber
  outside the pipeline (a user's program, ``streamer echo``) can slow its producer;
* ``"=<id>/<output>"`` (:func:`lossless_topic`): the same messages, lossless, for the
  in-pipeline consumers that read the topic with policy ``all`` (only they subscribe it);
* ``"\\0<consumer id>\\0<topic>"`` (:func:`ready_topic`): a subscription that matches no
  message, made by an in-pipeline consumer after its data subscriptions: a producer waits for
  its declared consumers by these, so an outside subscriber never counts as one.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from streamer.messages import Record

HEARTBEAT = "heartbeat"
LOSSLESS_PREFIX = "="
READY_PREFIX = "\0"


def lossless_topic(topic: str) -> str:
    """The wire topic of ``topic``'s lossless delivery to in-pipeline ``all`` consumers."""
    return LOSSLESS_PREFIX + topic


def ready_topic(topic: str, consumer: str) -> str:
    """The ready marker in-pipeline consumer ``consumer`` subscribes for its input ``topic``."""
    return f"{READY_PREFIX}{consumer}{READY_PREFIX}{topic}"


@dataclass(frozen=True)
class Binding:
    """One subscribed input: ``name`` (input name), exact ``topic``, policy, expected type
    (None = any), the producing node id ``upstream``, the ``wire`` topic subscribed (default
    ``topic``; an ``all`` input of a pipeline node reads :func:`lossless_topic`) and, for policy
    ``fresh``, the freshness budget ``max_lag_ms``."""

    name: str
    topic: str
    policy: str
    record: type[Record] | None
    upstream: str
    wire: str = ""
    max_lag_ms: float = 0.0

    @property
    def wire_topic(self) -> str:
        return self.wire or self.topic

    @property
    def is_heartbeat(self) -> bool:
        return self.topic == f"{self.upstream}/{HEARTBEAT}"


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

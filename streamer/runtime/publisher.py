"""The output side of a node: one XPUB, per-topic sequence numbers, lossless or lossy sends.

Delivery rules (DESIGN §3, names in :mod:`.bindings`):

* a topic with an ``all`` consumer in the pipeline is *lossless* for those consumers: it goes out
  on its private wire name ``=<topic>``, which only they subscribe, on an XPUB_NODROP socket
  with a large SNDHWM; a send that meets a full pipe is retried (1 ms steps) until it goes
  through — backpressure, counted ``send_blocked`` — while the caller's ``idle`` callback keeps
  heartbeats and signal handling alive. The same message then goes out on the public
  ``<topic>``, lossily (``dropped_public_<output>`` when a reader's pipe is full), for
  ``latest``/``fresh`` consumers and for anyone outside the pipeline: none of them can slow
  the producer. Heartbeats go out the same way (``=<id>/heartbeat``: ``done`` is lossless);
* every other topic is lossy: on a NODROP socket a full pipe drops the message (counted
  ``dropped_send_<output>``); on a plain socket (no lossless topic at all) zmq drops per
  subscriber at a small HWM.

A socket with private topics runs in XPUB_MANUAL mode: each subscription is applied by
:meth:`Publisher.service`, as asked except that a prefix of a private name (``""``, ``"="``:
a program subscribing to everything) is applied as the public topics it covers, and a ready
marker (:func:`.bindings.ready_topic`) is not applied at all (it is only counted). So a
private topic reaches only a subscriber that names it exactly: the pipeline's own consumers.

XPUB_VERBOSER lets us count exact subscriptions (``subscribers(topic)``), which is how a node
waits for its in-pipeline consumers' ready markers before producing (no slow-joiner loss, and
an outside subscriber never stands in for one) and how it knows they have left after "done".
"""
from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Iterable

import zmq

from streamer.codec import DEFAULT_LIMITS, encode_body, encode_header
from streamer.messages import Record
from streamer.runtime.bindings import READY_PREFIX, lossless_topic
from streamer.runtime.ratelog import RateLimitedLog


def _nothing() -> None:
    return None


_send = zmq.backend.Socket.send  # pyzmq's C-level send, without the sugar layer's Python frame
_MORE = zmq.SNDMORE | zmq.NOBLOCK
_ZERO_COPY_BYTES = 65536  # pyzmq's copy threshold: smaller frames are copied anyway
_SERVICE_S = 0.02         # sends read pending subscriptions at least this often (manual mode)


def _never() -> bool:
    return False


class Publisher:
    """Wraps a bound XPUB socket (see :func:`.transport.bind_xpub`).

    Parameters
    ----------
    sock : zmq.Socket
        The bound XPUB (NODROP iff ``nodrop``, XPUB_MANUAL iff ``private`` is not empty).
    lossless_topics : set of str
        Topics whose sends must never be dropped (for their ``all`` consumers).
    stats : Counter
        Where ``sent_<out>``, ``send_blocked``, ``dropped_send_<out>``, ``dropped_public_<out>``
        are counted.
    max_body : int
        Bodies longer than this (the consumers' decode limit) are not sent but counted
        ``dropped_oversize_<out>`` (libzmq would cut the consumers' connections).
    private : set of str
        Topics that also go out on their private wire name :func:`.bindings.lossless_topic`
        (the lossless topics and, with them, the heartbeat topic); empty = no manual mode.
    public : iterable of str
        Every public topic this publisher sends (outputs, heartbeat): what a prefix
        subscription covering a private name is applied as.
    """

    def __init__(self, sock: zmq.Socket, *, nodrop: bool, lossless_topics: set[str] = frozenset(),
                 stats: Counter | None = None, log: logging.Logger | None = None,
                 max_body: int = DEFAULT_LIMITS.max_message_bytes, private: set[str] = frozenset(),
                 public: Iterable[str] = ()):
        self.sock = sock
        self.nodrop = nodrop
        self.lossless_topics = set(lossless_topics)
        self.stats = stats if stats is not None else Counter()
        self.log = log or logging.getLogger("streamer.publisher")
        self._rlog = RateLimitedLog(self.log)
        self.max_body = max_body
        self.private = {t: lossless_topic(t).encode() for t in private}
        self._private_wire = {w.decode() for w in self.private.values()}
        self._public = sorted(set(public) | set(private))
        self.manual = bool(self.private)
        self.seq: Counter = Counter()
        self.subs: Counter = Counter()
        self._names: dict[str, str] = {}
        self._sent: dict[str, str] = {}
        self._topics: dict[str, list] = {}  # topic → [public bytes, lossless, "sent_<out>", private bytes | None]
        self._next_service = 0.0
        self._poller = zmq.Poller()
        self._poller.register(sock, zmq.POLLIN)

    def _name(self, topic: str) -> str:
        n = self._names.get(topic)
        if n is None:
            n = self._names[topic] = topic.rpartition("/")[2]
        return n

    # ---- subscriptions ---------------------------------------------------------------------
    def service(self) -> None:
        """Read pending (un)subscription messages (and apply them, in manual mode)."""
        self._next_service = time.monotonic() + _SERVICE_S
        while self.sock.get(zmq.EVENTS) & zmq.POLLIN:  # cheaper than meeting zmq.Again
            try:
                msg = self.sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return
            if not msg or msg[0] > 1:
                continue
            try:
                topic = msg[1:].decode()
            except UnicodeDecodeError:
                topic = None
            if self.manual:   # before the next recv: it applies to the pipe this one came from
                self._apply(msg[0] == 1, msg[1:], topic)
            if topic is None:
                continue
            if msg[0] == 1:
                self.subs[topic] += 1
            elif self.subs[topic] > 0:
                self.subs[topic] -= 1

    def _apply(self, subscribe: bool, raw: bytes, topic: str | None) -> None:
        """Manual mode: apply one subscription to the pipe it came from (module docstring)."""
        if raw.startswith(READY_PREFIX.encode()):
            return
        opt = zmq.SUBSCRIBE if subscribe else zmq.UNSUBSCRIBE
        if topic is None or topic in self._private_wire or not any(w.startswith(topic) for w in self._private_wire):
            self.sock.setsockopt(opt, raw)
            return
        for t in self._public:   # a prefix of a private name: only the public topics it covers
            if t.startswith(topic):
                self.sock.setsockopt(opt, t.encode())

    def subscribers(self, topic: str) -> int:
        return self.subs[topic]

    def wait_for(self, expected: dict[str, int], timeout_s: float,
                 idle: Callable[[], None] = _nothing, abort: Callable[[], bool] = _never) -> list[str]:
        """Wait until ``subscribers(t) >= n`` for every ``t: n``; returns the topics still short."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.service()
            short = [t for t, n in expected.items() if self.subs[t] < n]
            if not short or abort() or time.monotonic() >= deadline:
                return short
            idle()
            self._poller.poll(50)

    # ---- sending ---------------------------------------------------------------------------
    def send(self, topic: str, record: Record, *, lossless: bool | None = None,
             idle: Callable[[], None] = _nothing, abort: Callable[[], bool] = _never) -> bool:
        """Encode and publish ``record`` on ``topic``; False if it was dropped or aborted.

        ``lossless`` defaults to ``topic in lossless_topics``. A lossless send blocks (calling
        ``idle`` between 1 ms retries) until it is accepted or ``abort()`` turns true; a topic
        with a private wire name goes out there first, then lossily on its public name.
        """
        t = self._topics.get(topic)
        if t is None:
            t = self._topics[topic] = [topic.encode(), topic in self.lossless_topics, f"sent_{self._name(topic)}",
                                       self.private.get(topic)]
        if self.manual and time.monotonic() >= self._next_service:   # late subscribers get applied
            self.service()
        seq = self.seq[topic]
        header = encode_header(record, seq)
        body = encode_body(record)
        if len(body) > self.max_body:
            return self._oversize(topic, len(body))
        self.seq[topic] = seq + 1      # only a message that goes out takes a seq (no false gap)
        blocking = self.nodrop and (t[1] if lossless is None else lossless)
        if not self._put(t[3] or t[0], header, body, blocking, topic, idle, abort):
            if not blocking:
                self.stats[f"dropped_send_{self._name(topic)}"] += 1
            return False
        self.stats[t[2]] += 1
        if t[3] is not None and not self._put(t[0], header, body, False, topic, idle, abort):
            self.stats[f"dropped_public_{self._name(topic)}"] += 1   # a lossy reader's pipe is full
        return True

    def _put(self, wire: bytes, header: bytes, body: bytes, blocking: bool, topic: str,
             idle: Callable[[], None], abort: Callable[[], bool]) -> bool:
        sock = self.sock
        try:  # a multipart message is accepted or refused as a whole at its first frame
            _send(sock, wire, _MORE)
        except zmq.Again:
            return blocking and self._send_blocking(topic, [wire, header, body], idle, abort)
        _send(sock, header, zmq.SNDMORE)
        _send(sock, body, 0, len(body) < _ZERO_COPY_BYTES)  # big bodies: no copy (zmq keeps a reference)
        return True

    def _oversize(self, topic: str, n: int) -> bool:
        """A record over the consumers' decode limit: libzmq would cut every consumer's connection
        (MAXMSGSIZE), so it is not sent; counted ``dropped_oversize_<out>`` and logged."""
        self.stats[f"dropped_oversize_{self._name(topic)}"] += 1
        self._rlog.warning(f"oversize:{topic}", "not sending a %d-byte message on %s: over the %d-byte message "
                           "limit of its consumers (make the records smaller, e.g. JPEG frames or a lower "
                           "resolution)", n, topic, self.max_body)
        return False

    def _send_blocking(self, topic: str, frames: list[bytes], idle: Callable[[], None],
                       abort: Callable[[], bool]) -> bool:
        self.stats["send_blocked"] += 1
        t0 = last_log = time.monotonic()
        while True:
            idle()
            if abort():
                self.stats["send_aborted"] += 1
                return False
            self._poller.poll(1)
            self.service()
            try:
                self.sock.send_multipart(frames, zmq.NOBLOCK)
            except zmq.Again:
                now = time.monotonic()
                if now - last_log >= 5.0:
                    last_log = now
                    self.log.warning("blocked %.1f s sending %s: a consumer is not reading "
                                     "(lossless topic, waiting)", now - t0, topic)
                continue
            self.stats["send_blocked_ms"] += int((time.monotonic() - t0) * 1000)
            return True

    def close(self, linger_ms: int = 200) -> None:
        self.sock.close(linger_ms)

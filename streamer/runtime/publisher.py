"""The output side of a node: one XPUB, per-topic sequence numbers, lossless or lossy sends.

Delivery rules (DESIGN §3):

* topics with an ``all`` consumer in the pipeline are *lossless*: the socket is XPUB_NODROP with
  a large SNDHWM, and a send that meets a full subscriber pipe is retried (1 ms steps) until it
  goes through — backpressure, counted as ``send_blocked`` — while the caller's ``idle``
  callback keeps heartbeats and signal handling alive;
* other topics are *lossy*: on a NODROP socket a full pipe drops the message (counted
  ``dropped_send_<output>``); on a plain socket (no lossless topic at all) zmq drops per
  subscriber at a small HWM. Either way a slow ``latest`` consumer never slows the producer;
* a lossless topic that ``latest`` consumers read too is sent again, lossily, on its copy
  ``~<topic>`` that they subscribe instead (a NODROP send waits for every subscribed pipe).

XPUB_VERBOSER lets us count exact-topic subscribers (``subscribers(topic)``), which is how a
node waits for its in-pipeline consumers before producing (no slow-joiner loss) and how it knows
its consumers have left after "done".
"""
from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable

import zmq

from streamer.codec import DEFAULT_LIMITS, encode_body, encode_header
from streamer.messages import Record
from streamer.runtime.ratelog import RateLimitedLog

_nothing: Callable[[], None] = lambda: None  # noqa: E731
_send = zmq.backend.Socket.send  # pyzmq's C-level send, without the sugar layer's Python frame
_MORE = zmq.SNDMORE | zmq.NOBLOCK
_ZERO_COPY_BYTES = 65536  # pyzmq's copy threshold: smaller frames are copied anyway
_never: Callable[[], bool] = lambda: False  # noqa: E731


class Publisher:
    """Wraps a bound XPUB socket (see :func:`.transport.bind_xpub`).

    Parameters
    ----------
    sock : zmq.Socket
        The bound XPUB (NODROP iff ``nodrop``).
    lossless_topics : set of str
        Topics whose sends must never be dropped.
    stats : Counter
        Where ``sent_<out>``, ``send_blocked``, ``dropped_send_<out>`` are counted.
    max_body : int
        Bodies longer than this (the consumers' decode limit) are not sent but counted
        ``dropped_oversize_<out>`` (libzmq would cut the consumers' connections).
    latest_topics : dict of str to str
        Lossless topics that ``latest`` consumers read too → the topic of their lossy copy
        (:func:`.wiring.latest_topic`): sent after each lossless message, dropped (counted
        ``dropped_latest_<out>``) when a ``latest`` consumer's pipe is full.
    """

    def __init__(self, sock: zmq.Socket, *, nodrop: bool, lossless_topics: set[str] = frozenset(),
                 stats: Counter | None = None, log: logging.Logger | None = None,
                 max_body: int = DEFAULT_LIMITS.max_message_bytes, latest_topics: dict[str, str] | None = None):
        self.sock = sock
        self.nodrop = nodrop
        self.lossless_topics = set(lossless_topics)
        self.stats = stats if stats is not None else Counter()
        self.log = log or logging.getLogger("streamer.publisher")
        self._rlog = RateLimitedLog(self.log)
        self.max_body = max_body
        self.latest_topics = {t: w.encode() for t, w in (latest_topics or {}).items()}
        self.seq: Counter = Counter()
        self.subs: Counter = Counter()
        self._names: dict[str, str] = {}
        self._sent: dict[str, str] = {}
        self._topics: dict[str, list] = {}  # topic → [topic bytes, lossless, "sent_<out>"]
        self._poller = zmq.Poller()
        self._poller.register(sock, zmq.POLLIN)

    def _name(self, topic: str) -> str:
        n = self._names.get(topic)
        if n is None:
            n = self._names[topic] = topic.rpartition("/")[2]
        return n

    # ---- subscriptions ---------------------------------------------------------------------
    def service(self) -> None:
        """Read pending (un)subscription messages."""
        while self.sock.get(zmq.EVENTS) & zmq.POLLIN:  # cheaper than meeting zmq.Again
            try:
                msg = self.sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return
            if not msg:
                continue
            try:
                topic = msg[1:].decode()
            except UnicodeDecodeError:
                continue
            if msg[0] == 1:
                self.subs[topic] += 1
            elif msg[0] == 0 and self.subs[topic] > 0:
                self.subs[topic] -= 1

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
        ``idle`` between 1 ms retries) until it is accepted or ``abort()`` turns true.
        """
        t = self._topics.get(topic)
        if t is None:
            t = self._topics[topic] = [topic.encode(), topic in self.lossless_topics, f"sent_{self._name(topic)}",
                                       self.latest_topics.get(topic)]
        seq = self.seq[topic]
        header = encode_header(record, seq)
        body = encode_body(record)
        if len(body) > self.max_body:
            return self._oversize(topic, len(body))
        self.seq[topic] = seq + 1      # only a message that goes out takes a seq (no false gap)
        sock = self.sock
        try:  # a multipart message is accepted or refused as a whole at its first frame
            _send(sock, t[0], _MORE)
        except zmq.Again:
            if not self.nodrop or not (t[1] if lossless is None else lossless):
                self.stats[f"dropped_send_{self._name(topic)}"] += 1
                return False
            if not self._send_blocking(topic, [t[0], header, body], idle, abort):
                return False
        else:
            _send(sock, header, zmq.SNDMORE)
            _send(sock, body, 0, len(body) < _ZERO_COPY_BYTES)  # big bodies: no copy (zmq keeps a reference)
        self.stats[t[2]] += 1
        if t[3] is not None:   # the lossy copy for `latest` consumers: never waits
            try:
                _send(sock, t[3], _MORE)
            except zmq.Again:
                self.stats[f"dropped_latest_{self._name(topic)}"] += 1
            else:
                _send(sock, header, zmq.SNDMORE)
                _send(sock, body, 0, len(body) < _ZERO_COPY_BYTES)
        return True

    def send_frames(self, topic: str, frames: list[bytes], *, lossless: bool,
                    idle: Callable[[], None] = _nothing, abort: Callable[[], bool] = _never) -> bool:
        """Publish pre-encoded ``[topic, header, body]`` frames (see :meth:`send`)."""
        if any(len(f) > self.max_body for f in frames):
            return self._oversize(topic, max(len(f) for f in frames))
        try:
            self.sock.send_multipart(frames, zmq.NOBLOCK)
        except zmq.Again:
            if not (self.nodrop and lossless):
                self.stats[f"dropped_send_{self._name(topic)}"] += 1
                return False
            if not self._send_blocking(topic, frames, idle, abort):
                return False
        key = self._sent.get(topic)
        if key is None:
            key = self._sent[topic] = f"sent_{self._name(topic)}"
        self.stats[key] += 1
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

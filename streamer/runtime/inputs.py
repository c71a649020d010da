"""The input side of a node: one SUB per upstream endpoint, exact topics, per-input policy.

* ``all`` inputs: every message in arrival order; seq gaps counted (``gap_<input>``).
* ``latest`` inputs: the socket is drained, only the newest message per input is decoded and
  delivered; lost messages (superseded here or dropped upstream) are counted from the seq
  numbers (``dropped_<input>``).
* ``fresh`` inputs: every message in order through a :class:`.fresh.FreshQueue`, one per poll,
  except those that waited longer than the input's ``max_lag_ms`` (``dropped_stale_<input>``);
  messages lost before they arrived (seq gaps) or to a full queue count ``dropped_<input>``.
* ``all`` inputs of a pipeline node read the lossless wire copy (``=<topic>``) and its
  producer's ``=<id>/heartbeat``; after its data subscriptions a pipeline node subscribes one
  ready marker per input (:func:`.bindings.ready_topic`), which its producer waits for.
* Upstream heartbeats (``<up>/heartbeat``) are always subscribed: they give upstream state
  (``done`` ends the stream) and pid; a pid change or a seq going back means the upstream
  restarted → a restart event for each affected input (``restart_<input>``).
* Malformed messages are counted ``bad_<reason>`` (codec reasons, ``wrongtype`` for a valid
  record of the wrong type) and logged at most once a second; they never raise.
"""
from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import zmq

from streamer.codec import DEFAULT_LIMITS, DecodeError, Limits, decode_body, decode_header
from streamer.messages import Heartbeat, Record
from streamer.runtime import transport
from streamer.runtime.bindings import HEARTBEAT, LOSSLESS_PREFIX, Binding, Upstream, lossless_topic, ready_topic
from streamer.runtime.fresh import FreshQueue
from streamer.runtime.linkwatch import LinkWatch
from streamer.runtime.ratelog import RateLimitedLog
from streamer.runtime.upstreams import UpstreamBook

_BIG_BODY = 65536  # bodies of at least this size are received without a copy


class InputSet(UpstreamBook):
    """SUB sockets of one consumer. :meth:`poll` returns ``[(binding, header, record)]``.

    ``endpoints`` maps upstream node id → endpoint to connect; ``secure`` is the set of
    upstream ids that are CURVE servers (None: those whose endpoint is not loopback).
    ``consumer``: this pipeline node's id (its ready markers); None for a subscriber from
    outside the pipeline. ``hwm_fresh``: queue length of ``fresh`` inputs; ``clock_ns``: the
    wall clock their ages are taken on (tests pass their own).
    """

    def __init__(self, ctx: zmq.Context, bindings: list[Binding], endpoints: dict[str, str], *,
                 stats: Counter | None = None, log: logging.Logger | None = None,
                 limits: Limits = DEFAULT_LIMITS, hwm_all: int = 1000, hwm_latest: int = 4,
                 curve: transport.CurveSettings | None = None, server_public: bytes | None = None,
                 client_public: bytes | None = None, client_secret: bytes | None = None,
                 secure: set[str] | None = None, consumer: str | None = None, hwm_fresh: int = 64,
                 clock_ns: Callable[[], int] = time.time_ns):
        self.bindings = list(bindings)
        self.consumer, self._clock = consumer, clock_ns
        self.stats = stats if stats is not None else Counter()
        self._fresh = {b.name: FreshQueue(b.name, b.max_lag_ms, hwm_fresh, self.stats)
                       for b in bindings if b.policy == "fresh"}
        self.log = log or logging.getLogger("streamer.inputs")
        self.rlog = RateLimitedLog(self.log)
        self.limits = limits
        self.upstreams: dict[str, Upstream] = {}
        self._by_topic: dict[bytes, list[Binding]] = {}
        self._hb: dict[bytes, Upstream] = {}
        self._last: dict[str, int] = {b.name: -1 for b in bindings}
        self._recv_key = {b.name: f"recv_{b.name}" for b in bindings}
        self.restarts: list[str] = []
        self._socks: list[tuple[zmq.Socket, int, bool]] = []
        self._sock_of: dict[str, zmq.Socket] = {}
        self._caps: dict[zmq.Socket, tuple[int, bool]] = {}
        self._all_only: set[zmq.Socket] = set()
        self._big: set[bytes] = set()  # topics whose last body was ≥ _BIG_BODY bytes
        self.watches: list[LinkWatch] = []
        self._next_watch = 0.0
        self._poller = zmq.Poller()
        for b in bindings:
            self._by_topic.setdefault(b.wire_topic.encode(), []).append(b)
        for up_id in dict.fromkeys(b.upstream for b in bindings):
            ep = endpoints[up_id]
            mine = [b for b in bindings if b.upstream == up_id]
            lossless = any(b.policy == "all" for b in mine)
            fresh = any(b.policy == "fresh" for b in mine)
            sock = transport.connect_sub(
                ctx, ep, hwm=hwm_all if lossless else hwm_fresh if fresh else hwm_latest,
                max_msg_bytes=limits.max_message_bytes, curve=curve, server_public=server_public,
                client_public=client_public, client_secret=client_secret,
                secure=None if secure is None else up_id in secure)
            up = self.upstreams[up_id] = Upstream(up_id, ep)
            hb = f"{up_id}/{HEARTBEAT}"
            if any(b.wire_topic.startswith(LOSSLESS_PREFIX) for b in mine if not b.is_heartbeat):
                hb = lossless_topic(hb)   # a lossless reader: the heartbeats whose `done` never drops
            self._hb[hb.encode()] = up
            sock.setsockopt(zmq.SUBSCRIBE, hb.encode())
            # a socket of latest inputs only spins ≤ 2 ms per poll to reach the newest message
            spin = not lossless and not fresh
            self._socks.append((sock, 256 if lossless else 8192, spin))
            self._caps[sock] = self._socks[-1][1:]
            if all(b.policy == "all" for b in mine):
                self._all_only.add(sock)
            self._sock_of[up_id] = sock
            self.watches.append(LinkWatch(sock, ep, up_id, self.stats, self.log, limits.max_message_bytes))
            self._poller.register(sock, zmq.POLLIN)
        self._rcvtimeo = -1
        self._data_subscribed = False

    def subscribe_data(self) -> None:
        """Subscribe the data topics (heartbeats are subscribed from the start)."""
        if self._data_subscribed:
            return
        self._data_subscribed = True
        for b in self.bindings:
            if not b.is_heartbeat or b.wire_topic.encode() not in self._hb:
                self._sock_of[b.upstream].setsockopt(zmq.SUBSCRIBE, b.wire_topic.encode())
        if self.consumer is not None:   # after the data: the producer sees them in this order
            for b in self.bindings:
                if not b.is_heartbeat:
                    self._sock_of[b.upstream].setsockopt(zmq.SUBSCRIBE, ready_topic(b.topic, self.consumer).encode())

    def all_done(self) -> bool:
        """True when every upstream has reported state ``done`` (and no ``fresh`` message waits)."""
        return bool(self.upstreams) and all(u.done for u in self.upstreams.values()) and not any(self._fresh.values())

    # ---- receiving -------------------------------------------------------------------------
    # Per message: the topic frame is read first (a whole multipart message is in the pipe once
    # its first frame is), foreign topics are skipped undecoded, the body frame is taken without
    # a copy (msgpack decodes straight from zmq's buffer). One upstream socket (the usual case)
    # blocks in recv with RCVTIMEO instead of a zmq.Poller; a socket without ``latest`` bindings
    # returns after its first message (the next poll picks up the rest) so nothing waits behind
    # a queue check.
    def poll(self, timeout_ms: int) -> list[tuple[Binding, dict[str, Any], Record]]:
        out: list[tuple[Binding, dict[str, Any], Record]] = []
        pending: dict[str, tuple[Binding, dict[str, Any], Any]] = {}
        timeout_ms = 0 if any(self._fresh.values()) else max(0, int(timeout_ms))
        if (now := time.monotonic()) >= self._next_watch:   # connections cut by libzmq (linkwatch)
            self._next_watch = now + 0.05
            for w in self.watches:
                w.check()
        if len(self._socks) == 1:
            sock, cap, latest_only = self._socks[0]
            if timeout_ms != self._rcvtimeo:
                sock.setsockopt(zmq.RCVTIMEO, timeout_ms)
                self._rcvtimeo = timeout_ms
            try:
                topic = sock.recv()
            except zmq.Again:
                topic = None
            if topic is not None:
                self._take(sock, topic, out, pending)
                if sock not in self._all_only:
                    self._drain(sock, cap - 1, latest_only, out, pending)
        else:
            for sock, _ in self._poller.poll(timeout_ms):
                cap, latest_only = self._caps[sock]
                self._drain(sock, cap, latest_only, out, pending)
        for b, header, body in pending.values():
            rec = self._decode_body(b.topic, header, body)
            if rec is not None and self._typed(b, rec):
                self._account(b, header["seq"], "dropped_")
                self.stats[self._recv_key[b.name]] += 1
                out.append((b, header, rec))
        for name, q in self._fresh.items():   # one per poll: its age is checked when its turn comes
            if q and (item := q.pop(self._clock())) is not None:
                b, header, body = item
                rec = self._decode_body(b.topic, header, body)
                if rec is not None and self._typed(b, rec):
                    self.stats[self._recv_key[name]] += 1
                    out.append((b, header, rec))
        return out

    def _drain(self, sock: zmq.Socket, cap: int, latest_only: bool, out: list, pending: dict) -> None:
        # A latest-only socket has tiny HWMs, so the backlog sits in kernel buffers and zmq
        # refills our pipe only after we read it: keep reading (≤ 2 ms of 1 ms waits) until a
        # wait brings nothing, so that we really end at the newest message.
        # ZMQ_EVENTS tells whether another message is queued without the cost of a zmq.Again.
        t_end = time.monotonic() + 0.002 if latest_only else 0.0
        for _ in range(cap):
            if not sock.get(zmq.EVENTS) & zmq.POLLIN and (
                    not latest_only or time.monotonic() > t_end or not sock.poll(1)):
                return
            try:
                topic = sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return
            self._take(sock, topic, out, pending)

    def _take(self, sock: zmq.Socket, topic: bytes, out: list, pending: dict) -> None:
        """Read the rest of the message whose first frame ``topic`` was just received."""
        bs = self._by_topic.get(topic)
        up = self._hb.get(topic)
        if bs is None and up is None:  # a longer topic matching our prefix subscription
            while sock.get(zmq.RCVMORE):
                sock.recv(zmq.NOBLOCK, copy=False)
            return
        n = 1
        header = body = None
        if sock.get(zmq.RCVMORE):
            header, n = sock.recv(zmq.NOBLOCK), 2
            if sock.get(zmq.RCVMORE):
                big = topic in self._big  # this topic's last body was big: take it without a copy
                body, n = sock.recv(zmq.NOBLOCK, copy=not big), 3
                if big:
                    if len(body) < _BIG_BODY:
                        self._big.discard(topic)
                    more = body.more
                elif len(body) >= _BIG_BODY:
                    self._big.add(topic)
                    more = sock.get(zmq.RCVMORE)
                else:
                    more = sock.get(zmq.RCVMORE)
                while more:
                    body, n = sock.recv(zmq.NOBLOCK, copy=False), n + 1
                    more = body.more
        if n != 3:
            self._bad(topic, "frames", f"{n} frames, expected 3")
            return
        try:
            h = decode_header(header, self.limits)
        except DecodeError as e:
            self._bad(topic, e.reason, str(e.problem))
            return
        if up is not None or len(bs) != 1 or bs[0].policy != "all":
            self._handle(topic, bs, up, h, body, out, pending)
            return
        b = bs[0]  # the common case: one "all" binding
        try:
            rec = decode_body(h["type"], h["tv"], body, self.limits)
        except DecodeError as e:
            self._bad(topic, e.reason, str(e.problem))
            return
        if b.record is not None and type(rec) is not b.record:
            self._typed(b, rec)
            return
        seq, last = h["seq"], self._last[b.name]
        self._last[b.name] = seq
        if last >= 0 and seq != last + 1:
            self._seq_jump(b, last, seq, "gap_")
        self.stats[self._recv_key[b.name]] += 1
        out.append((b, h, rec))

    def _bad(self, topic: bytes, reason: str, detail: str) -> None:
        self.stats[f"bad_{reason}"] += 1
        self.rlog.warning("bad", "dropped a bad message on %r (%s): %s", topic[:80], reason, detail[:200])

    def _decode_body(self, topic: Any, header: dict[str, Any], body: bytes) -> Record | None:
        try:
            return decode_body(header["type"], header["tv"], body, self.limits)
        except DecodeError as e:
            self._bad(topic if isinstance(topic, bytes) else str(topic).encode(), e.reason, str(e.problem))
            return None

    def _typed(self, b: Binding, rec: Record) -> bool:
        if b.record is None or type(rec) is b.record:
            return True
        self._bad(b.topic.encode(), "wrongtype", f"{rec.TYPE} on input {b.name!r} (expects {b.record.TYPE})")
        return False

    def _handle(self, topic: bytes, bs: list[Binding] | None, up: Upstream | None, header: dict[str, Any],
                body: Any, out: list, pending: dict) -> None:
        rec: Record | None = None
        if up is not None:
            rec = self._decode_body(topic, header, body)
            if rec is None:
                return
            if type(rec) is not Heartbeat:
                self._bad(topic, "wrongtype", f"{rec.TYPE} on a heartbeat topic")
                return
            self._on_heartbeat(up, rec)
        for b in bs or ():
            if b.policy == "fresh":   # lost before arriving: counted now, from the seq numbers
                self._account(b, header["seq"], "dropped_")
                self._fresh[b.name].push(max(0, header["sent_ns"]), (b, header, body))
                continue
            if b.policy == "latest":
                if b.name in pending:
                    self.stats[f"superseded_{b.name}"] += 1
                pending[b.name] = (b, header, body)
                continue
            if rec is None:
                rec = self._decode_body(topic, header, body)
                if rec is None:
                    return
            if self._typed(b, rec):
                self._account(b, header["seq"], "gap_")
                self.stats[self._recv_key[b.name]] += 1
                out.append((b, header, rec))

    def close(self) -> None:
        for w in self.watches:
            w.close()
        self.watches = []
        for sock, _, _ in self._socks:
            sock.close(0)
        self._socks = []

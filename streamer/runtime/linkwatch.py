"""Keep a consumer's SUB connected whatever its producer sends (issue 10 case 1).

libzmq drops a connection on a ZMTP protocol error — above all a message frame over the
socket's ``MAXMSGSIZE`` (our decode limit, so that a bad peer cannot make us allocate more) —
and, unlike a peer that went away, never reconnects it: the consumer would be cut off for good,
with no counter and no log line. :class:`LinkWatch` reads the socket's monitor events: a
``DISCONNECTED`` that libzmq does not follow with its own reconnect attempt within
:data:`GRACE_S` is such a drop, and the watch reconnects (``disconnect`` + ``connect``; the
subscriptions are sent again). What the producer had queued behind the cut message is lost with
the connection; the consumer's seq accounting counts it. A CURVE handshake the producer refuses
(our client key is not authorised) is reported too: it would otherwise look like silence.
"""
from __future__ import annotations

import contextlib
import logging
import time
from collections import Counter

import zmq
from zmq.utils.monitor import parse_monitor_message

#: seconds after a DISCONNECTED without libzmq's own reconnect before we reconnect ourselves
#: (libzmq retries after RECONNECT_IVL = 0.1 s; a loaded machine may take longer)
GRACE_S = 1.0
_EVENTS = (zmq.EVENT_CONNECTED | zmq.EVENT_CONNECT_DELAYED | zmq.EVENT_CONNECT_RETRIED | zmq.EVENT_DISCONNECTED
           | zmq.EVENT_HANDSHAKE_SUCCEEDED | zmq.EVENT_HANDSHAKE_FAILED_AUTH
           | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)
_ALIVE = zmq.EVENT_CONNECTED | zmq.EVENT_CONNECT_DELAYED | zmq.EVENT_CONNECT_RETRIED | zmq.EVENT_HANDSHAKE_SUCCEEDED


class LinkWatch:
    """Watch the connection of ``sock`` (a SUB connected to ``endpoint`` of upstream ``name``).

    Call :meth:`check` now and then (it costs one socket-option read when nothing happened).
    Counts ``bad_cut_oversize`` per reconnect after a cut and ``refused_<name>`` per refused
    handshake in ``stats``.
    """

    def __init__(self, sock: zmq.Socket, endpoint: str, name: str, stats: Counter, log: logging.Logger,
                 max_msg_bytes: int):
        self.sock, self.endpoint, self.name = sock, endpoint, name
        self.stats, self.log, self.max_msg_bytes = stats, log, max_msg_bytes
        self.mon = sock.get_monitor_socket(_EVENTS)
        self.cut_at: float | None = None
        self.down_since: float | None = None   # disconnected, and not connected again since (the peer is gone)
        self.reconnects = 0
        self._last_refused_log = -1e9

    def check(self) -> bool:
        """Read pending events; reconnect after a cut. True when it reconnected now."""
        mon = self.mon
        while mon.get(zmq.EVENTS) & zmq.POLLIN:
            try:
                ev = parse_monitor_message(mon.recv_multipart(zmq.NOBLOCK))["event"]
            except (zmq.Again, ValueError, KeyError):
                break
            if ev & zmq.EVENT_DISCONNECTED:
                self.cut_at = time.monotonic()
                self.down_since = self.down_since or self.cut_at
            elif ev & _ALIVE:
                self.cut_at = None
                if ev & (zmq.EVENT_CONNECTED | zmq.EVENT_HANDSHAKE_SUCCEEDED):
                    self.down_since = None
            elif ev & (zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                       | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL):
                self._refused()
        if self.cut_at is None or time.monotonic() - self.cut_at < GRACE_S:
            return False
        if self.sock.get(zmq.EVENTS) & zmq.POLLIN:
            return False   # still messages to read: take them first (nothing is thrown away)
        self.cut_at = None
        with contextlib.suppress(zmq.ZMQError):   # already gone
            self.sock.disconnect(self.endpoint)
        self.sock.connect(self.endpoint)
        self.reconnects += 1
        self.stats["bad_cut_oversize"] += 1
        self.log.warning("the connection to %r (%s) was cut by libzmq: a message over the %d-byte limit "
                         "(or another protocol error); reconnected, messages queued behind it are lost "
                         "(counted as seq gaps)", self.name, self.endpoint, self.max_msg_bytes)
        return True

    def _refused(self) -> None:
        self.stats[f"refused_{self.name}"] += 1
        now = time.monotonic()
        if now - self._last_refused_log >= 5.0:
            self._last_refused_log = now
            self.log.error("%r (%s) refused our connection (CurveZMQ handshake failed): nothing will arrive "
                           "from it; check [pipeline.security] curve_client_secret_key_file and that its public "
                           "key is in the server's curve_authorized_dir", self.name, self.endpoint)

    def close(self) -> None:
        with contextlib.suppress(zmq.ZMQError):
            self.sock.disable_monitor()
        self.mon.close(0)

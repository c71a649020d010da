"""The live view's web server: static page + one websocket per open page, keep-latest per page.

Runs an asyncio event loop (``websockets``) in a daemon thread of the view node: the node's
runner keeps the main thread and ZeroMQ; this server is the node's output device, fed through
three thread-safe calls that only hand immutable payloads to the loop
(:meth:`ViewServer.publish_state`, :meth:`~ViewServer.publish_events`,
:meth:`~ViewServer.publish_image`).

Flow control, per page: a ``state`` is sent only while fewer than ``window`` sent states are
unacknowledged (the page acknowledges a state after drawing it); newer states replace the one
waiting, so a slow page gets the newest state, never a backlog — skipped states are counted
(``states_skipped``). Images likewise, one in flight. Timeline events are not skipped: they are
queued per page (``max_events``; past that the page is resynchronised with a snapshot,
counted ``resyncs``). Protocol (JSON text messages; images are binary: 4-byte big-endian header
length, JSON header, then the images' bytes back to back):

* server → page: ``hello`` (skeleton, history of events, the newest state), ``state`` (with
  ``seq``), ``events`` (list), ``end`` (the stream ended: the page keeps the last picture);
* page → server: ``{"t": "ack", "seq": n, "recv_ms": …, "drawn_ms": …}`` after drawing state
  ``n`` (``drawn_ms`` = the page's clock, ms since the epoch) and ``{"t": "image_ack"}``.
"""
from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import socket
import ssl as _ssl
import struct
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from streamer.errors import ConfigError
from streamer.view.state import static_info
from streamer.view.web import Gate

log = logging.getLogger("streamer.view")
#: counters in :attr:`ViewServer.stats` (fixed keys: the node copies them into its heartbeat stats)
STAT_KEYS = ("clients", "pages_opened", "pages_refused", "http_requests", "http_refused", "states_sent",
             "states_skipped", "states_drawn", "images_sent", "images_skipped", "events_sent", "resyncs",
             "view_latency_us_p50", "view_latency_us_p95")
class _Page:
    """One open page: its connection, flow-control counters and queued events."""

    def __init__(self, ws: ServerConnection):
        self.ws = ws
        self.inflight = 0
        self.sent_seq = 0
        self.image_busy = False
        self.image_seq = 0
        self.events: list[dict[str, Any]] = []
        self.resync = False
        self.end_sent = False
        self.wake = asyncio.Event()


class ViewServer:
    """HTTP + websocket server of the live view (see the module docstring).

    Parameters
    ----------
    sock : a bound listening socket (:func:`streamer.view.web.bind`).
    token : str or None
        When set, every request must carry it (see :class:`streamer.view.web.Gate`).
    tls : ssl.SSLContext or None
        Serve https/wss.
    window : int
        Unacknowledged states allowed per page (≥ 1).
    max_pages, max_events : int
        Pages open at once (more are refused); events queued per page before a resync.

    A new page starts with the timeline events of the last ``history_s`` seconds.
    """

    def __init__(self, sock: socket.socket, *, token: str | None = None, tls: _ssl.SSLContext | None = None,
                 window: int = 2, max_pages: int = 8, max_events: int = 5000):
        self.sock, self.tls = sock, tls
        self.window, self.max_pages, self.max_events = max(1, int(window)), int(max_pages), int(max_events)
        self.host, self.port = sock.getsockname()[:2]
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        self.gate = Gate(self.host, self.port, token=token, tls=tls is not None, stats=self.stats)
        self.pages: set[_Page] = set()
        self.history: dict[tuple, dict[str, Any]] = {}   # timeline events a new page starts with
        self.history_s = 120.0
        self.state: dict[str, Any] | None = None
        self.seq = 0
        self.image: tuple[int, bytes] | None = None
        self.image_n = 0
        self.ended = False
        self._lat: deque[float] = deque(maxlen=300)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Future | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="view-server", daemon=True)
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        return self.gate.url

    # ---- lifecycle ---------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> str:
        self._thread.start()
        if not self._ready.wait(timeout_s) or self._error is not None:
            raise ConfigError(f"view: the web server did not start ({self._error or 'timeout'})",
                              "run with -v for details")
        return self.url

    def stop(self, timeout_s: float = 3.0) -> None:
        """Close every page (after its last state and ``end`` went out, ≤ 1 s) and the server."""
        if self._loop is not None and self._stop is not None and self._thread.is_alive():
            with contextlib.suppress(RuntimeError):
                asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop)
            self._thread.join(timeout_s)
        self.sock.close()

    async def _shutdown(self, grace_s: float = 1.0) -> None:
        deadline = self._loop.time() + grace_s
        while self.ended and any(not p.end_sent for p in self.pages) and self._loop.time() < deadline:
            await asyncio.sleep(0.01)
        if not self._stop.done():
            self._stop.set_result(None)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as e:   # reported by start(); the thread must not die silently
            self._error = e
            log.exception("view server stopped")
            self._ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = self._loop.create_future()
        async with serve(self._page, sock=self.sock, ssl=self.tls, process_request=self.gate.respond,
                         origins=self.gate.origins(), compression=None, max_size=1 << 16, ping_interval=20,
                         logger=logging.getLogger("streamer.view.ws")) as server:
            self._ready.set()
            await self._stop
            server.close()

    # ---- thread-safe feeding (called from the node's thread) ---------------------------------
    def _call(self, fn: Callable, *args: Any) -> None:
        if self._loop is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):   # loop closing: the page keeps what it has
                self._loop.call_soon_threadsafe(fn, *args)

    def publish_state(self, state: dict[str, Any]) -> None:
        self._call(self._set_state, state)

    def publish_events(self, events: list[dict[str, Any]]) -> None:
        if events:
            self._call(self._add_events, list(events))

    def publish_image(self, header: dict[str, Any], blobs: list[bytes]) -> None:
        head = json.dumps(header, separators=(",", ":")).encode()
        self._call(self._set_image, struct.pack(">I", len(head)) + head + b"".join(blobs))

    def publish_end(self) -> None:
        self._call(self._set_end)

    # ---- loop side ---------------------------------------------------------------------------
    def _wake_all(self) -> None:
        for p in self.pages:
            p.wake.set()

    def _set_state(self, state: dict[str, Any]) -> None:
        self.seq += 1
        self.state = dict(state, seq=self.seq)
        self._wake_all()

    def _set_image(self, data: bytes) -> None:
        self.image_n += 1
        self.image = (self.image_n, data)
        self._wake_all()

    def _set_end(self) -> None:
        self.ended = True
        self._wake_all()

    def _add_events(self, events: list[dict[str, Any]]) -> None:
        for e in events:
            if e["k"] == "reset":
                self.history.clear()
                continue
            key = (e["k"], e.get("limb"), e["i"])
            self.history.pop(key, None)   # a segment's later record replaces its provisional one
            self.history[key] = e
        newest = max((e.get("t1", 0.0) for e in events), default=0.0)
        while self.history:
            k, first = next(iter(self.history.items()))
            if first.get("t1", 0.0) >= newest - self.history_s:
                break
            del self.history[k]
        for p in self.pages:
            if len(p.events) + len(events) > self.max_events:
                p.events, p.resync = [], True
                self.stats["resyncs"] += 1
            else:
                p.events.extend(events)
            p.wake.set()

    def _hello(self) -> str:
        return json.dumps({"t": "hello", "skeleton": static_info(), "events": list(self.history.values()),
                           "ended": self.ended}, separators=(",", ":"))

    async def _page(self, ws: ServerConnection) -> None:
        if len(self.pages) >= self.max_pages:
            self.stats["pages_refused"] += 1
            await ws.close(1013, f"too many pages open (max {self.max_pages})")
            return
        page = _Page(ws)
        self.pages.add(page)
        self.stats["pages_opened"] += 1
        self.stats["clients"] = len(self.pages)
        sender = asyncio.create_task(self._send_loop(page))
        try:
            async for msg in ws:
                self._on_reply(page, msg)
        except ConnectionClosed:
            pass
        finally:
            self.pages.discard(page)
            self.stats["clients"] = len(self.pages)
            sender.cancel()

    def _on_reply(self, page: _Page, msg: str | bytes) -> None:
        try:
            m = json.loads(msg)
            kind = m["t"]
        except (ValueError, KeyError, TypeError):
            return
        if kind == "ack":
            page.inflight = max(0, page.inflight - 1)
            self.stats["states_drawn"] += 1
            with contextlib.suppress(KeyError, TypeError, ValueError):
                self._lat.append(float(m["drawn_ms"]) - float(m["recv_ms"]))
            if len(self._lat) >= 5 and self.stats["states_drawn"] % 10 == 0:
                s = sorted(self._lat)
                self.stats["view_latency_us_p50"] = int(1000 * s[len(s) // 2])
                self.stats["view_latency_us_p95"] = int(1000 * s[int(0.95 * (len(s) - 1))])
        elif kind == "image_ack":
            page.image_busy = False
        page.wake.set()

    async def _send_loop(self, page: _Page) -> None:
        ws = page.ws
        try:
            await ws.send(self._hello())
            while True:
                await page.wake.wait()
                page.wake.clear()
                if page.resync:
                    page.resync = False
                    await ws.send(self._hello())
                if page.events:
                    evs, page.events = page.events, []
                    await ws.send(json.dumps({"t": "events", "events": evs}, separators=(",", ":")))
                    self.stats["events_sent"] += len(evs)
                st = self.state
                if st is not None and st["seq"] > page.sent_seq and page.inflight < self.window:
                    if page.sent_seq:
                        self.stats["states_skipped"] += st["seq"] - page.sent_seq - 1
                    page.sent_seq, page.inflight = st["seq"], page.inflight + 1
                    await ws.send(json.dumps(st, separators=(",", ":")))
                    self.stats["states_sent"] += 1
                img = self.image
                if img is not None and img[0] > page.image_seq and not page.image_busy:
                    if page.image_seq:
                        self.stats["images_skipped"] += img[0] - page.image_seq - 1
                    page.image_seq, page.image_busy = img[0], True
                    await ws.send(img[1])
                    self.stats["images_sent"] += 1
                if self.ended and not page.end_sent:
                    page.end_sent = True
                    await ws.send('{"t":"end"}')
        except ConnectionClosed:
            pass

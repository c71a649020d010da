"""The HTTP side of the live view: the listening socket, the shipped page, and who may see it.

* **Where**: :func:`bind` a TCP socket (a taken port is one :class:`~streamer.errors.ConfigError`).
* **What**: the page's three static files from the package (``static/``), no other path (no
  directory listing, nothing from disk outside the package), with a Content-Security-Policy
  that allows only this server: the page loads nothing from elsewhere.
* **Who**: on loopback anyone on this machine — but a websocket must come from this server's own
  page (``Origin`` check), so a web page from another site open in the same browser cannot read
  the stream. Beyond loopback (plan requires ``[pipeline.security]`` for that) every request
  must carry the access token, ``?token=…`` or the cookie the page sets; give TLS files there
  (:func:`tls_context`) or the token and the data cross the network in clear.
"""
from __future__ import annotations

import contextlib
import hmac
import http
import socket
import ssl
from collections.abc import MutableMapping
from http.cookies import SimpleCookie
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import ServerConnection
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from streamer.errors import ConfigError

STATIC = {"/": ("index.html", "text/html; charset=utf-8"), "/view.js": ("view.js", "text/javascript"),
          "/view.css": ("view.css", "text/css")}
CSP = "default-src 'self'; img-src 'self' blob:; connect-src 'self'; style-src 'self'; script-src 'self'"
COOKIE = "streamer_view"


LOOPBACK = ("localhost", "::1", "[::1]")


def page_url(params: dict) -> str:
    """The URL a view node with ``params`` serves (see ``nodes/view.py``), after checking the
    params that go together: ranges, TLS files in pairs, a token off loopback. ConfigError."""
    port, host = params["port"], params["host"]
    for k, v, lo, hi in (("port", port, 0, 65535), ("window", params["window"], 1, 64),
                         ("max_pages", params["max_pages"], 1, 1000)):
        if not lo <= v <= hi:
            raise ConfigError(f"param {k!r} = {v} is out of range", f"use {lo}..{hi}")
    if params["frames_hz"] < 0:
        raise ConfigError(f"param 'frames_hz' = {params['frames_hz']} is negative", "use 0 (no pictures) or > 0")
    if bool(params["tls_cert_file"]) != bool(params["tls_key_file"]):
        raise ConfigError("params 'tls_cert_file' and 'tls_key_file' go together", "give both or neither")
    if host not in LOOPBACK and not host.startswith("127.") and not params["token_file"]:
        raise ConfigError(f"param 'host' = {host!r} serves the page beyond this machine without a token",
                          "set token_file (a file holding a long random string), or serve on 127.0.0.1")
    h = f"[{host}]" if ":" in host and not host.startswith("[") else host
    return f"{'https' if params['tls_cert_file'] else 'http'}://{h}:{port}/"


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (0 = any free port). ConfigError when taken."""
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        return socket.create_server((host.strip("[]"), port), family=fam, backlog=16)
    except OSError as e:
        raise ConfigError(f"view: cannot listen on {host}:{port} ({e.strerror or e})",
                          "another program (an earlier run?) holds the port: stop it, or set the view's "
                          "param 'port' (0 = any free port)") from None


def rebind(host: str, port: int, memo: Path) -> socket.socket:
    """:func:`bind`; with ``port`` 0, first the port a previous process of this node bound, noted
    in ``memo`` (it crashed or was killed: its open pages reconnect there), any free port if that
    one is taken; the port bound is noted there. The node's ``<id>.url`` cannot serve: the runner
    closes a node that raised, and close() removes it."""
    if port != 0:
        return bind(host, port)
    sock = None
    with contextlib.suppress(ConfigError, OSError, ValueError):
        sock = bind(host, int(memo.read_text()))
    sock = sock or bind(host, 0)
    with contextlib.suppress(OSError):
        memo.write_text(f"{sock.getsockname()[1]}\n")
    return sock


def load_token(path: str | Path) -> str:
    """The access token in file ``path`` (≥ 16 of letters, digits, ``-``, ``_``). ConfigError if not."""
    token = Path(path).read_text().strip()
    if len(token) < 16 or not token.isascii() or not token.replace("-", "").replace("_", "").isalnum():
        raise ConfigError(f"view: the token in {str(path)!r} is too short or has other characters",
                          "use >= 16 letters, digits, - or _, e.g. from "
                          "python -c 'import secrets; print(secrets.token_urlsafe(24))'")
    return token


def tls_context(cert_file: str | Path, key_file: str | Path) -> ssl.SSLContext:
    """A server TLS context from PEM files. ConfigError when they do not load or match."""
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        ctx.load_cert_chain(str(cert_file), str(key_file))
    except (ssl.SSLError, OSError) as e:
        raise ConfigError(f"view: cannot load the TLS certificate/key ({e})", "give PEM files that match") from None
    return ctx


class Gate:
    """Answers plain HTTP requests and admits websocket upgrades of ``/ws`` (see the module
    docstring). ``stats`` gets ``http_requests`` and ``http_refused`` counted."""

    def __init__(self, host: str, port: int, *, token: str | None, tls: bool, stats: MutableMapping[str, int]):
        self.host, self.port, self.token, self.tls, self.stats = host, port, token, tls, stats
        root = resources.files("streamer.view") / "static"
        self.files = {path: (root.joinpath(name).read_bytes(), mime) for path, (name, mime) in STATIC.items()}

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        q = f"?token={self.token}" if self.token else ""
        return f"{'https' if self.tls else 'http'}://{host}:{self.port}/{q}"

    def origins(self) -> list[str | None] | None:
        """Origins a websocket may come from: this server's own (and none, for programs); any
        origin with a token (it has to know the token)."""
        if self.token:
            return None
        sch = "https" if self.tls else "http"
        hosts = {self.host, "127.0.0.1", "localhost", "[::1]"}
        return [f"{sch}://{h}:{self.port}" for h in sorted(hosts)] + [None]

    def authorised(self, request: Request) -> bool:
        if not self.token:
            return True
        q = parse_qs(urlsplit(request.path).query).get("token", [""])[0]
        c = SimpleCookie(request.headers.get("Cookie", ""))
        got = q or (c[COOKIE].value if COOKIE in c else "")
        return hmac.compare_digest(got.encode(), self.token.encode())

    def respond(self, conn: ServerConnection, request: Request) -> Response | None:
        """``websockets``' ``process_request``: a response, or None to go on with the upgrade."""
        path = urlsplit(request.path).path
        if not self.authorised(request):
            self.stats["http_refused"] += 1
            return conn.respond(http.HTTPStatus.FORBIDDEN, "open the URL with its ?token=… (see the view's log)\n")
        if path == "/ws":
            return None
        self.stats["http_requests"] += 1
        if path == "/favicon.ico":
            return Response(204, "No Content", Headers([("Cache-Control", "max-age=86400")]))
        if path not in self.files:
            return conn.respond(http.HTTPStatus.NOT_FOUND, "not found\n")
        body, mime = self.files[path]
        h = Headers([("Content-Type", mime), ("Content-Length", str(len(body))), ("Cache-Control", "no-store"),
                     ("X-Content-Type-Options", "nosniff"), ("Content-Security-Policy", CSP)])
        if self.token:
            h["Set-Cookie"] = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
        return Response(200, "OK", h, body)

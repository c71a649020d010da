"""Transport: endpoint resolution, CurveZMQ settings and socket construction.

This module (with :mod:`.publisher`, :mod:`.inputs`, :mod:`.runner`, :mod:`.subscribe`) is the
only code in streamer that imports zmq.

Endpoints
---------
Every node binds one XPUB socket (its outputs and its ``<id>/heartbeat``). Its endpoint is the
node's ``endpoint`` key if set, else ``ipc://<run_dir>/<id>.sock`` (``[pipeline] transport =
"ipc"``, the default) or ``tcp://127.0.0.1:<base_port + node index>`` (``transport = "tcp"``,
``base_port`` default 47100).

Security
--------
A node that binds a non-loopback endpoint (``tcp://*:…``, ``tcp://0.0.0.0:…``, a LAN address)
must run as a CURVE server; ``[pipeline.security]`` then names the key files (``zmq.auth``
certificate format, made with ``zmq.auth.create_certificates``)::

    [pipeline.security]
    curve_secret_key_file = "keys/server.key_secret"        # the pipeline's server certificate
    curve_authorized_dir = "keys/authorized"                # public certs of allowed clients
    curve_client_secret_key_file = "keys/client.key_secret" # used by nodes connecting to nodes
    # curve_allow_any = true   # encryption only: any client knowing the server key may connect

Connections to loopback endpoints are never encrypted; connections to non-loopback endpoints
always are (so both sides agree from the config alone).
"""
from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zmq

from streamer.config import NodeConfig, Pipeline
from streamer.errors import ConfigError, TransportError

log = logging.getLogger("streamer.transport")

DEFAULT_BASE_PORT = 47100
MAX_IPC_PATH = 100  # sun_path is 108 bytes; keep a margin
_LOOPBACK_HOSTS = {"localhost", "127.0.0.1", "::1", "[::1]", "ip6-localhost"}
_WILDCARD_HOSTS = {"*", "0.0.0.0", "::", "[::]"}


# ---- endpoints ------------------------------------------------------------------------------
def default_run_dir(pipeline: Pipeline) -> Path:
    """Short per-user run directory for ipc sockets: ``/tmp/streamer-<uid>/<pipeline name>``."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", pipeline.name) or "pipeline"
    d = Path("/tmp") / f"streamer-{os.getuid()}" / name
    if len(str(d)) > MAX_IPC_PATH - 12:
        raise ConfigError(f"run dir {str(d)!r} is too long for ipc socket paths",
                          "use a shorter [pipeline] name (ipc paths must stay < 100 characters)")
    return d


def resolve_endpoints(pipeline: Pipeline, run_dir: Path | str) -> dict[str, str]:
    """The endpoint each node binds (node id → endpoint), see the module docstring."""
    settings = pipeline.settings
    kind = settings.get("transport", "ipc")
    if kind not in ("ipc", "tcp"):
        raise ConfigError(f"[pipeline] transport = {kind!r} is not supported", 'use "ipc" or "tcp"')
    base = settings.get("base_port", DEFAULT_BASE_PORT)
    if type(base) is not int or not 1024 <= base <= 65535 - len(pipeline.nodes):
        raise ConfigError(f"[pipeline] base_port = {base!r} is not a usable port",
                          "use an integer in 1024..65000")
    out: dict[str, str] = {}
    for i, n in enumerate(pipeline.nodes):
        if n.endpoint:
            ep = str(n.endpoint)
            if not re.match(r"^(ipc|tcp|inproc)://.+", ep):
                raise ConfigError(f"node {n.id!r}: endpoint {ep!r} is not a zmq endpoint",
                                  'use "tcp://host:port" or "ipc:///path"')
        elif kind == "ipc":
            ep = f"ipc://{Path(run_dir) / (n.id + '.sock')}"
        else:
            ep = f"tcp://127.0.0.1:{base + i}"
        if ep.startswith("ipc://") and len(ep) - 6 >= MAX_IPC_PATH:
            raise ConfigError(f"node {n.id!r}: ipc path {ep[6:]!r} is {len(ep) - 6} characters long",
                              "ipc paths must stay < 100 characters: use a shorter run dir, "
                              "pipeline name or node id, or transport = \"tcp\"")
        out[n.id] = ep
    return out


def _host_of(endpoint: str) -> str | None:
    m = re.match(r"^tcp://(\[[^\]]*\]|[^:/]*)(:\d+)?$", endpoint)
    if not m:
        return None
    host = m.group(1)
    if ";" in host:  # "tcp://iface;host:port" connect syntax
        host = host.split(";")[-1]
    return host


def is_loopback(endpoint: str) -> bool:
    """True for endpoints reachable only from this machine (ipc, inproc, tcp on loopback)."""
    if endpoint.startswith(("ipc://", "inproc://")):
        return True
    host = _host_of(endpoint)
    if host is None:
        return False
    return host in _LOOPBACK_HOSTS or host.startswith("127.")


def connect_endpoint(node: NodeConfig, bind_endpoint: str) -> str:
    """Where peers connect to reach ``node`` bound at ``bind_endpoint`` (wildcards → its host)."""
    host = _host_of(bind_endpoint)
    if host in _WILDCARD_HOSTS:
        target = "127.0.0.1" if node.host in ("localhost", "", None) else node.host
        return bind_endpoint.replace(f"tcp://{host}", f"tcp://{target}", 1)
    return bind_endpoint


# ---- security --------------------------------------------------------------------------------
@dataclass(frozen=True)
class CurveSettings:
    """CurveZMQ keys of a pipeline (z85 bytes as loaded by ``zmq.auth.load_certificate``)."""

    server_public: bytes
    server_secret: bytes | None
    authorized_dir: Path | None
    allow_any: bool
    client_public: bytes | None
    client_secret: bytes | None


def _load_cert(path: Path, what: str, need_secret: bool) -> tuple[bytes, bytes | None]:
    import zmq.auth
    if not path.is_file():
        raise ConfigError(f"[pipeline.security] {what}: {str(path)!r} does not exist",
                          "create keys with zmq.auth.create_certificates(dir, name)")
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (ValueError, OSError) as e:
        raise ConfigError(f"[pipeline.security] {what}: {str(path)!r} is not a zmq certificate ({e})",
                          "use a file written by zmq.auth.create_certificates") from None
    if need_secret and not secret:
        raise ConfigError(f"[pipeline.security] {what}: {str(path)!r} holds no secret key",
                          "point it at the .key_secret file, not the public .key")
    return public, secret


def security_settings(pipeline: Pipeline) -> CurveSettings | None:
    """Read ``[pipeline.security]``; None when it is absent or empty."""
    sec = pipeline.settings.get("security")
    if not sec:
        return None
    if not isinstance(sec, dict):
        raise ConfigError("[pipeline.security] must be a table")
    known = {"curve_secret_key_file", "curve_authorized_dir", "curve_client_secret_key_file",
             "curve_allow_any", "curve_server_public_key_file"}
    unknown = sorted(set(sec) - known)
    if unknown:
        raise ConfigError(f"[pipeline.security] unknown key {unknown[0]!r}", f"valid keys: {', '.join(sorted(known))}")

    def path(key: str) -> Path | None:
        v = sec.get(key)
        if v is None:
            return None
        if not isinstance(v, str):
            raise ConfigError(f"[pipeline.security] {key} must be a path string")
        p = Path(v)
        return p if p.is_absolute() else pipeline.config_dir / p

    server_file, client_file = path("curve_secret_key_file"), path("curve_client_secret_key_file")
    public_file = path("curve_server_public_key_file")
    if server_file is not None:
        spub, ssec = _load_cert(server_file, "curve_secret_key_file", True)
    elif public_file is not None:  # a host that only connects (split pipeline, consumer side)
        spub, ssec = _load_cert(public_file, "curve_server_public_key_file", False)[0], None
    else:
        raise ConfigError("[pipeline.security] needs curve_secret_key_file",
                          "the pipeline's server certificate (zmq.auth .key_secret file)")
    cpub = csec = None
    if client_file is not None:
        cpub, csec = _load_cert(client_file, "curve_client_secret_key_file", True)
    auth_dir = path("curve_authorized_dir")
    allow_any = sec.get("curve_allow_any", False) is True
    if auth_dir is not None and not auth_dir.is_dir():
        raise ConfigError(f"[pipeline.security] curve_authorized_dir {str(auth_dir)!r} is not a directory",
                          "a directory of the allowed clients' public .key files")
    if ssec is not None and auth_dir is None and not allow_any:
        raise ConfigError("[pipeline.security] needs curve_authorized_dir (or curve_allow_any = true)",
                          "list the public certificates of the clients allowed to subscribe")
    return CurveSettings(spub, ssec, auth_dir, allow_any, cpub, csec)


class Authenticator:
    """A ZAP handler (``zmq.auth`` thread) checking CURVE clients against the authorized dir."""

    def __init__(self, ctx: zmq.Context, curve: CurveSettings):
        from zmq.auth.thread import ThreadAuthenticator
        self._auth = ThreadAuthenticator(ctx, log=logging.getLogger("streamer.transport.zap"))
        self._auth.start()
        import zmq.auth
        where = zmq.auth.CURVE_ALLOW_ANY if curve.allow_any or curve.authorized_dir is None \
            else str(curve.authorized_dir)
        self._auth.configure_curve(domain="*", location=where)

    def stop(self) -> None:
        self._auth.stop()


def apply_curve_server(sock: zmq.Socket, curve: CurveSettings) -> None:
    if curve.server_secret is None:
        raise ConfigError("this node binds a non-loopback endpoint but [pipeline.security] has no "
                          "curve_secret_key_file", "add the pipeline's server certificate")
    sock.curve_secretkey = curve.server_secret
    sock.curve_publickey = curve.server_public
    sock.curve_server = True


def apply_curve_client(sock: zmq.Socket, server_public: bytes, client_public: bytes | None,
                       client_secret: bytes | None) -> None:
    if client_secret is None or client_public is None:
        client_public, client_secret = zmq.curve_keypair()  # accepted only with curve_allow_any
    sock.curve_secretkey = client_secret
    sock.curve_publickey = client_public
    sock.curve_serverkey = server_public


# ---- sockets ---------------------------------------------------------------------------------
def bind_xpub(ctx: zmq.Context, endpoint: str, *, lossless: bool, hwm: int,
              curve: CurveSettings | None) -> zmq.Socket:
    """An XPUB bound at ``endpoint``: verbose subscriptions, NODROP when ``lossless``."""
    if not is_loopback(endpoint) and curve is None:
        raise ConfigError(f"endpoint {endpoint!r} is reachable from other machines but "
                          "[pipeline.security] is not configured",
                          "bind to 127.0.0.1/ipc, or configure CurveZMQ keys in [pipeline.security]")
    s = ctx.socket(zmq.XPUB)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.SNDHWM, hwm)
    s.setsockopt(zmq.XPUB_VERBOSER, 1)
    if lossless:
        s.setsockopt(zmq.XPUB_NODROP, 1)
    if not is_loopback(endpoint):
        apply_curve_server(s, curve)  # type: ignore[arg-type]
    if endpoint.startswith("ipc://"):
        Path(endpoint[6:]).parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    try:
        s.bind(endpoint)
    except zmq.ZMQError as e:
        s.close(0)
        raise TransportError(f"cannot bind {endpoint!r}: {e}",
                             "another process (an earlier run?) may hold it; stop it or change the endpoint") from None
    return s


def connect_sub(ctx: zmq.Context, endpoint: str, *, hwm: int, max_msg_bytes: int,
                curve: CurveSettings | None = None, server_public: bytes | None = None,
                client_public: bytes | None = None, client_secret: bytes | None = None,
                secure: bool | None = None) -> zmq.Socket:
    """A SUB connected to ``endpoint``, a CURVE client when ``secure``.

    ``secure`` must say whether the *bound* side is a CURVE server, i.e. whether its bind
    endpoint is non-loopback (``tcp://*:5601`` is connected as ``tcp://127.0.0.1:5601`` on its
    own host but still speaks CURVE); None = decide from ``endpoint`` itself. Prefer
    :func:`connect_node`, which gets this right from the node's config.
    """
    s = ctx.socket(zmq.SUB)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.RCVHWM, hwm)
    s.setsockopt(zmq.MAXMSGSIZE, max_msg_bytes)
    s.setsockopt(zmq.RECONNECT_IVL, 100)
    s.setsockopt(zmq.RECONNECT_IVL_MAX, 0)  # no backoff: a restarted producer is found within 0.1 s
    if server_public is None and curve is not None:
        server_public = curve.server_public
        client_public, client_secret = curve.client_public, curve.client_secret
    if secure is None:
        secure = not is_loopback(endpoint)
    if secure:
        if server_public is None:
            raise ConfigError(f"{endpoint!r} is a remote endpoint, so it uses CurveZMQ, but no server "
                              "public key is configured", "set [pipeline.security] or pass curve keys")
        apply_curve_client(s, server_public, client_public, client_secret)
    try:
        s.connect(endpoint)
    except zmq.ZMQError as e:
        s.close(0)
        raise TransportError(f"cannot connect to {endpoint!r}: {e}", "check the endpoint syntax") from None
    return s


def connect_node(ctx: zmq.Context, node: NodeConfig, bind_endpoint: str, *, hwm: int,
                 max_msg_bytes: int, curve: CurveSettings | None) -> zmq.Socket:
    """A SUB connected to pipeline node ``node`` that binds ``bind_endpoint`` (subscribes nothing)."""
    return connect_sub(ctx, connect_endpoint(node, bind_endpoint), hwm=hwm, max_msg_bytes=max_msg_bytes,
                       curve=curve, secure=not is_loopback(bind_endpoint))


def setting(pipeline: Pipeline | None, key: str, default: Any, typ: type | tuple[type, ...]) -> Any:
    """A runtime setting from ``[pipeline]`` with a type check."""
    if pipeline is None:
        return default
    v = pipeline.settings.get(key, default)
    if typ is float and type(v) is int:
        v = float(v)
    if not isinstance(v, typ) or (isinstance(v, bool) and typ is not bool):
        raise ConfigError(f"[pipeline] {key} = {v!r} has the wrong type", f"use a {getattr(typ, '__name__', typ)}")
    return v

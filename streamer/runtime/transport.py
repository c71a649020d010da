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
Non-loopback endpoints speak CurveZMQ (:mod:`.security`, ``[pipeline.security]``).

Run directory
-------------
ipc sockets live in ``/tmp/streamer-<uid>/<pipeline name>`` (or ``--run-dir``). Whoever can
write there can swap a socket file and play a producer, so both directories must be ours,
real directories (no symlinks) and closed to others (mode 0700): :func:`secure_run_dir` makes
them so or refuses with the remedy.
"""
from __future__ import annotations

import logging
import os
import re
import stat
from pathlib import Path

import zmq

from streamer.config import NodeConfig, Pipeline
from streamer.errors import ConfigError, TransportError
from streamer.runtime import settings
from streamer.runtime.security import (  # re-exported: the transport's public names
    Authenticator,
    CurveSettings,
    apply_curve_client,
    apply_curve_server,
    security_settings,
)

__all__ = ["Authenticator", "CurveSettings", "bind_xpub", "connect_endpoint", "connect_node", "connect_sub",
           "default_run_dir", "is_loopback", "resolve_endpoints", "secure_run_dir", "security_settings"]

log = logging.getLogger("streamer.transport")

MAX_IPC_PATH = 100  # sun_path is 108 bytes; keep a margin
_LOOPBACK_HOSTS = {"localhost", "127.0.0.1", "::1", "[::1]", "ip6-localhost"}
_WILDCARD_HOSTS = {"*", "0.0.0.0", "::", "[::]"}


# ---- endpoints ------------------------------------------------------------------------------
def default_run_dir(pipeline: Pipeline) -> Path:
    """Short per-user run directory for ipc sockets: ``/tmp/streamer-<uid>/<pipeline name>``
    (an explicit ``name`` must be plain, see :mod:`.settings`; a name taken from the config
    file's name has other characters replaced by ``_``)."""
    name = pipeline.settings.get("name")
    if name is not None:
        settings.get(pipeline, "name")          # ConfigError unless plain
    else:
        name = re.sub(r"[^A-Za-z0-9_.-]", "_", pipeline.name).lstrip(".") or "pipeline"
    d = Path("/tmp") / f"streamer-{os.getuid()}" / name
    if len(str(d)) > MAX_IPC_PATH - 12:
        raise ConfigError(f"run dir {str(d)!r} is too long for ipc socket paths",
                          "use a shorter [pipeline] name (ipc paths must stay < 100 characters)")
    return d


def _check_dir(d: Path, fix: str, tighten: bool) -> None:
    st = os.lstat(d)
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise TransportError(f"run dir {str(d)!r} is not a directory (a symlink or a file)", fix)
    if st.st_uid != os.getuid():
        raise TransportError(f"run dir {str(d)!r} belongs to uid {st.st_uid}, not to you (uid {os.getuid()}): "
                             "its owner could swap the socket files", fix)
    if st.st_mode & 0o022:
        raise TransportError(f"run dir {str(d)!r} has mode {stat.S_IMODE(st.st_mode):04o}: others could swap "
                             "the socket files", f"chmod 700 {d} (or {fix})")
    if st.st_mode & 0o077 and tighten:   # readable by others (an older streamer made it so): close it
        os.chmod(d, 0o700)


def secure_run_dir(run_dir: Path | str, create: bool = True) -> Path:
    """``run_dir`` (and, for the default layout, its ``/tmp/streamer-<uid>`` parent) created
    with mode 0700 if missing and checked: ours, a real directory, not writable by others
    (with ``create``, one readable by others is closed to mode 0700).

    With ``create=False`` a missing directory is fine (nothing to trust yet). Raises
    TransportError naming the directory and the fix.
    """
    d = Path(run_dir)
    fix = f"remove {d} (or pass --run-dir DIR, a directory of your own)"
    dirs = [d.parent, d] if d.parent.name == f"streamer-{os.getuid()}" else [d]
    for x in dirs:
        if create:
            try:
                x.mkdir(mode=0o700, exist_ok=True, parents=x is dirs[0])
            except OSError as e:
                raise TransportError(f"cannot create run dir {str(x)!r}: {e.strerror}", fix) from None
        if create or os.path.lexists(x):
            _check_dir(x, fix, tighten=create)
    return d


def resolve_endpoints(pipeline: Pipeline, run_dir: Path | str) -> dict[str, str]:
    """The endpoint each node binds (node id → endpoint), see the module docstring."""
    kind, base = settings.get(pipeline, "transport"), settings.get(pipeline, "base_port")
    if kind == "tcp" and base + len(pipeline.nodes) - 1 > 65535:
        raise ConfigError(f"[pipeline] base_port = {base} + {len(pipeline.nodes)} nodes runs past port 65535",
                          "use a lower base_port")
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


# ---- sockets ---------------------------------------------------------------------------------
def bind_xpub(ctx: zmq.Context, endpoint: str, *, lossless: bool, hwm: int,
              curve: CurveSettings | None, manual: bool = False) -> zmq.Socket:
    """An XPUB bound at ``endpoint``: verbose subscriptions, NODROP when ``lossless``, and
    XPUB_MANUAL when ``manual`` (the owner applies every subscription: :mod:`.publisher`)."""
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
    if manual:
        s.setsockopt(zmq.XPUB_MANUAL, 1)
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

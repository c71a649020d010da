"""CurveZMQ for pipelines that listen beyond this machine: ``[pipeline.security]``.

A node that binds a non-loopback endpoint (``tcp://*:…``, ``tcp://0.0.0.0:…``, a LAN address)
runs as a CURVE server; ``[pipeline.security]`` names the key files (``zmq.auth`` certificate
format, made with ``zmq.auth.create_certificates``)::

    [pipeline.security]
    curve_secret_key_file = "keys/server.key_secret"        # the pipeline's server certificate
    curve_authorized_dir = "keys/authorized"                # public certs of allowed clients
    curve_client_secret_key_file = "keys/client.key_secret" # used by nodes connecting to nodes
    # curve_allow_any = true   # encryption only: any client knowing the server key may connect

Connections to loopback endpoints are never encrypted; connections to non-loopback endpoints
always are (so both sides agree from the config alone). The pipeline's own consumers of a
CURVE server connect with the client certificate, which must be among the authorised ones
(``streamer plan`` checks it: without it they would be refused and record nothing).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import zmq

from streamer.config import Pipeline
from streamer.errors import ConfigError

KEYS = ("curve_secret_key_file", "curve_authorized_dir", "curve_client_secret_key_file",
        "curve_allow_any", "curve_server_public_key_file")


@dataclass(frozen=True)
class CurveSettings:
    """CurveZMQ keys of a pipeline (z85 bytes as loaded by ``zmq.auth.load_certificate``)."""

    server_public: bytes
    server_secret: bytes | None
    authorized_dir: Path | None
    allow_any: bool
    client_public: bytes | None
    client_secret: bytes | None

    def authorizes(self, public: bytes | None) -> bool:
        """Whether a client with public key ``public`` is let in by this pipeline's servers."""
        if self.allow_any:
            return True
        if public is None or self.authorized_dir is None:
            return False
        import zmq.auth
        try:
            return public in zmq.auth.load_certificates(str(self.authorized_dir))
        except (OSError, ValueError):
            return False


def _load_cert(path: Path, what: str, need_secret: bool) -> tuple[bytes, bytes | None]:
    import zmq.auth
    if not path.is_file():
        raise ConfigError(f"[pipeline.security] {what}: {str(path)!r} does not exist",
                          "create keys with zmq.auth.create_certificates(dir, name)")
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (ValueError, OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"[pipeline.security] {what}: {str(path)!r} is not a zmq certificate ({e})",
                          "use a file written by zmq.auth.create_certificates") from None
    if need_secret and not secret:
        raise ConfigError(f"[pipeline.security] {what}: {str(path)!r} holds no secret key",
                          "point it at the .key_secret file, not the public .key")
    return public, secret


def security_settings(pipeline: Pipeline) -> CurveSettings | None:
    """Read ``[pipeline.security]``; None when it is absent or empty."""
    sec = pipeline.settings.get("security")
    if sec is None or sec == {}:
        return None
    if not isinstance(sec, dict):
        raise ConfigError("[pipeline.security] must be a table", "write [pipeline.security] with its keys below it")
    unknown = sorted(set(map(str, sec)) - set(KEYS))
    if unknown:
        raise ConfigError(f"[pipeline.security] unknown key {unknown[0]!r}", f"valid keys: {', '.join(sorted(KEYS))}")

    def path(key: str) -> Path | None:
        v = sec.get(key)
        if v is None:
            return None
        if not isinstance(v, str) or not v or "\0" in v or len(v) > 4096:
            raise ConfigError(f"[pipeline.security] {key} = {v!r:.60} is not a path string",
                              "give the file's path, relative to the config file")
        p = Path(v)
        return p if p.is_absolute() else pipeline.config_dir / p

    allow_any = sec.get("curve_allow_any", False)
    if type(allow_any) is not bool:
        raise ConfigError(f"[pipeline.security] curve_allow_any = {allow_any!r:.60} is not a boolean",
                          "use true or false")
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
    if auth_dir is not None and not auth_dir.is_dir():
        raise ConfigError(f"[pipeline.security] curve_authorized_dir {str(auth_dir)!r} is not a directory",
                          "a directory of the allowed clients' public .key files")
    if ssec is not None and auth_dir is None and not allow_any:
        raise ConfigError("[pipeline.security] needs curve_authorized_dir (or curve_allow_any = true)",
                          "list the public certificates of the clients allowed to subscribe")
    return CurveSettings(spub, ssec, auth_dir, allow_any, cpub, csec)


def check_own_clients(curve: CurveSettings, edges: list[tuple[str, str]]) -> None:
    """The pipeline's consumers of its CURVE servers must get in: ``edges`` = (consumer id,
    producer id) pairs whose producer binds a non-loopback endpoint. Raises ConfigError."""
    if not edges or curve.allow_any:
        return
    consumer, producer = edges[0]
    if curve.client_secret is None:
        raise ConfigError(f"node {consumer!r} reads {producer!r} over CurveZMQ but [pipeline.security] has no "
                          "curve_client_secret_key_file: the pipeline's own consumers would be refused",
                          "add the client certificate (and put its public .key in curve_authorized_dir)")
    if not curve.authorizes(curve.client_public):
        raise ConfigError(f"node {consumer!r} reads {producer!r} over CurveZMQ, but the public key of "
                          "curve_client_secret_key_file is not in curve_authorized_dir: it would be refused",
                          "copy the client's public .key file into curve_authorized_dir")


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

"""Subscribe to a running pipeline from any program: ``streamer.subscribe``.

::

    import streamer
    for topic, header, rec in streamer.subscribe(["recognise/labels"], config="live.toml"):
        print(rec.label, rec.posterior.max())

A subscriber is outside the pipeline: it reads the public topics, which are lossy for it (a
slow reader's copies are dropped by the producer, the gaps counted here as ``gap_<topic>``) and
never slow the pipeline; it never counts as one of the consumers a producer waits for.

Records are decoded strictly (bad messages are counted in ``.stats`` and skipped). Iteration
ends when every producer of the topics reports ``done`` or has gone away (``stop_on_done``; a
producer that exited before its ``done`` reached a slow subscriber is counted as
``lost_end_<producer>`` and logged), after ``timeout_s`` without a record, or after
``duration_s`` in total.
"""
from __future__ import annotations

import contextlib
import logging
import re
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import zmq

from streamer.codec import DEFAULT_LIMITS, Limits
from streamer.config import Pipeline, load_pipeline
from streamer.errors import ConfigError
from streamer.messages import Record
from streamer.runtime import transport
from streamer.runtime.bindings import HEARTBEAT, Binding
from streamer.runtime.inputs import InputSet
from streamer.runtime.node import NodeKinds
from streamer.runtime.wiring import producer_of

log = logging.getLogger("streamer.subscribe")
#: seconds a producer stays disconnected before a subscriber takes it as gone (a restart by the
#: launcher, up to 8 s of backoff and a warm start, reconnects sooner)
GONE_S = 30.0
#: seconds without any heartbeat before "no heartbeat yet" is said
QUIET_S = 10.0


def _key(value: Any, what: str) -> tuple[bytes, bytes | None]:
    """(public, secret) from a z85 key (40 chars) or a zmq.auth certificate file."""
    if isinstance(value, bytes | str) and len(value) == 40 and not Path(str(value)).exists():
        k = value.encode() if isinstance(value, str) else value
        return k, None
    import zmq.auth
    try:
        return zmq.auth.load_certificate(value)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{what}: cannot read certificate {str(value)!r} ({e})",
                          "pass a zmq.auth certificate file or a 40-character z85 key") from None


def check_outputs(pipeline: Pipeline, run_dir: Path | None, topics: Iterable[str], kinds: NodeKinds) -> None:
    """A topic whose node has no such output is one line (a subscription to it would wait for
    ever). Only when the config plans: one that does not here (a file made by the run) is not
    held against the subscriber."""
    from streamer.runtime.plan import validate
    try:
        plan = validate(pipeline, run_dir, kinds=kinds)
    except ConfigError:
        return
    outs = {n.id: [*n.outputs, HEARTBEAT] for n in plan.nodes}
    for t in topics:
        node, _, out = t.lstrip("=").partition("/")
        if node in outs and out not in outs[node]:
            raise ConfigError(f"node {node!r} has no output {out!r} (topic {t!r})",
                              f"its outputs are: {', '.join(outs[node])}")


class Subscription:
    """Iterator of ``(topic, header, record)``; also a context manager. See :func:`subscribe`."""

    def __init__(self, topics: str | Iterable[str], *, config: str | Path | Pipeline | None = None,
                 endpoint: str | None = None, timeout_s: float | None = None,
                 curve_client_secret: Any = None, curve_server_public: Any = None,
                 stop_on_done: bool = True, duration_s: float | None = None,
                 run_dir: str | Path | None = None, limits: Limits = DEFAULT_LIMITS, hwm: int = 10000,
                 kinds: NodeKinds | None = None):
        topics = [topics] if isinstance(topics, str) else list(topics) if isinstance(topics, Iterable) else [topics]
        if not topics or not all(isinstance(t, str) and t for t in topics):
            raise ConfigError(f"subscribe: topics {topics!r} are not topics", 'pass topics like "pose/joints"')
        for what, v in (("timeout_s", timeout_s), ("duration_s", duration_s)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0):
                raise ConfigError(f"subscribe: {what} = {v!r}", "give seconds (a number ≥ 0) or None")
        if isinstance(hwm, bool) or not isinstance(hwm, int) or not 1 <= hwm <= 10**7:
            raise ConfigError(f"subscribe: hwm = {hwm!r}", "give a queue length (messages) in 1…10 000 000")
        if (config is None) == (endpoint is None):
            raise ConfigError("subscribe: pass exactly one of config= or endpoint=")
        curve = None
        spub = cpub = csec = None
        if config is not None:
            pl = config if isinstance(config, Pipeline) else load_pipeline(config)
            rd = Path(run_dir) if run_dir is not None else transport.default_run_dir(pl)
            eps = transport.resolve_endpoints(pl, rd)
            if any(e.startswith(f"ipc://{rd}/") for e in eps.values()):
                transport.secure_run_dir(rd, create=False)   # nobody else's sockets
            ups = {t: producer_of(pl, t) for t in topics}
            if kinds is not None:
                check_outputs(pl, rd, topics, kinds)
            endpoints = {u: transport.connect_endpoint(pl.node(u), eps[u]) for u in set(ups.values())}
            secure = {u for u in endpoints if not transport.is_loopback(eps[u])}
            if secure:
                curve = transport.security_settings(pl)
        else:
            ups = {t: t.rpartition("/")[0] or t for t in topics}
            if not re.match(r"^(ipc://.+|inproc://.+|tcp://[^:/]+:\d+)$", endpoint):
                raise ConfigError(f"endpoint {endpoint!r} is not a ZeroMQ endpoint",
                                  "use tcp://HOST:PORT or ipc://PATH (`streamer plan CONFIG` prints every node's)")
            endpoints = dict.fromkeys(set(ups.values()), endpoint)
            remote = curve_server_public is not None or not transport.is_loopback(endpoint)
            secure = set(endpoints) if remote else set()
        if curve_server_public is not None:
            spub = _key(curve_server_public, "curve_server_public")[0]
        if curve_client_secret is not None:
            cpub, csec = _key(curve_client_secret, "curve_client_secret")
            if csec is None:
                raise ConfigError("curve_client_secret must be a secret certificate (.key_secret)")
        if spub is None and curve is not None:
            spub = curve.server_public
        if cpub is None and curve is not None:
            cpub, csec = curve.client_public, curve.client_secret
        self.stats: Counter = Counter()
        self._ctx = zmq.Context()
        try:
            self._inputs = InputSet(self._ctx, [Binding(t, t, "all", None, ups[t]) for t in topics], endpoints,
                                    stats=self.stats, log=log, limits=limits, hwm_all=hwm,
                                    server_public=spub, client_public=cpub, client_secret=csec,
                                    secure=secure)
        except BaseException:
            self._ctx.destroy(linger=0)  # sockets InputSet made before failing must not block term()
            raise
        self._inputs.subscribe_data()
        self.timeout_s, self.stop_on_done = timeout_s, stop_on_done
        self._deadline = None if duration_s is None else time.monotonic() + duration_s
        self._buf: list = []
        self._closed = False
        self._t0, self._quiet_said = time.monotonic(), False

    @property
    def upstreams(self):
        """Producer node id → :class:`~streamer.runtime.bindings.Upstream` (state, pid, stats)."""
        return self._inputs.upstreams

    def __iter__(self) -> Subscription:
        return self

    def __next__(self) -> tuple[str, dict[str, Any], Record]:
        last = time.monotonic()
        while not self._buf:
            now = time.monotonic()
            if self._closed or (self.stop_on_done and self._ended(now)) \
                    or (self.timeout_s is not None and now - last >= self.timeout_s) \
                    or (self._deadline is not None and now >= self._deadline):
                self.close()
                raise StopIteration
            wait = 100.0
            if self._deadline is not None:
                wait = min(wait, (self._deadline - now) * 1000)
            if self.timeout_s is not None:
                wait = min(wait, (last + self.timeout_s - now) * 1000)
            got = self._inputs.poll(max(1, int(wait)))
            self._buf = [(b.topic, h, r) for b, h, r in got]
            self._buf.reverse()
        return self._buf.pop()

    def _ended(self, now: float) -> bool:
        """Every producer reported ``done``, or went away (disconnected for :data:`GONE_S`, nothing
        left to read, its last state not ``stopping``: a pipeline stopped by a signal may start
        again) without its ``done`` reaching us: a subscriber slower than the stream loses the end
        the producer still held when it exited — counted (``lost_end_<producer>``) and said once.
        Until a first heartbeat arrives, a warning after :data:`QUIET_S` says so."""
        if self._inputs.all_done():
            return True
        ups = self._inputs.upstreams
        if not self._quiet_said and now - self._t0 >= QUIET_S and not any(u.last_seen for u in ups.values()):
            self._quiet_said = True
            log.warning("no heartbeat from %s in %.0f s: is the pipeline running (streamer run CONFIG, and the same "
                        "run dir)? still waiting", ", ".join(ups), now - self._t0)
        gone = {w.name for w in self._inputs.watches if w.down_since is not None and now - w.down_since >= GONE_S
                and not w.sock.get(zmq.EVENTS) & zmq.POLLIN and ups[w.name].state != "stopping"}
        if not ups or not all(u.done or u.id in gone for u in ups.values()):
            return False
        for u in ups.values():
            if not u.done:
                self.stats[f"lost_end_{u.id}"] += 1
                log.warning("%s went away (no connection for %.0f s) without its 'done' reaching this subscriber: "
                            "ended; if it had finished, the end of its stream was lost (a subscriber slower than the "
                            "stream: read faster, or record the topic in the pipeline)", u.id, GONE_S)
        return True

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._inputs.close()
            self._ctx.term()

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()


def subscribe(topics: str | Iterable[str], *, config: str | Path | Pipeline | None = None,
              endpoint: str | None = None, timeout_s: float | None = None,
              curve_client_secret: Any = None, curve_server_public: Any = None,
              **kwargs: Any) -> Subscription:
    """Iterate ``(topic, header, record)`` published on ``topics`` by a running pipeline.

    Parameters
    ----------
    topics : str or list of str
        Exact topics, ``"<node id>/<output>"`` (``"<node id>/heartbeat"`` works too).
    config : path or Pipeline, optional
        The pipeline's TOML: endpoints (and CurveZMQ keys) are taken from it.
    endpoint : str, optional
        Or connect to this one endpoint (e.g. ``"tcp://rig:47103"``) for all topics.
    timeout_s : float, optional
        Stop after this many seconds without a record (None: wait forever).
    curve_client_secret, curve_server_public : path or z85 key, optional
        CurveZMQ keys for a non-loopback endpoint: this client's ``.key_secret`` certificate
        (authorised on the server) and the pipeline's public key (a ``.key`` file or z85).
    **kwargs
        ``stop_on_done`` (True), ``duration_s``, ``run_dir``, ``limits``, ``hwm``; ``kinds``
        (:class:`~streamer.runtime.node.NodeKinds`): with ``config``, a topic its node does not
        publish is refused (ConfigError naming the node's outputs) instead of waited for
        (``streamer.subscribe`` passes this project's ``nodes.KINDS``).
    """
    return Subscription(topics, config=config, endpoint=endpoint, timeout_s=timeout_s,
                        curve_client_secret=curve_client_secret, curve_server_public=curve_server_public,
                        **kwargs)

"""How one node is wired into its pipeline: endpoints, input bindings, consumers of its outputs.

Used by the runner (and by anything that needs the same answers, e.g. a launcher's plan):
topic ``"<id>/<output>"`` belongs to the node whose id is its longest matching prefix; a topic
is *lossless* when some in-pipeline consumer reads it with policy ``all``.

A lossless topic goes out twice: losslessly on its private name :func:`lossless_topic`
(``"=<topic>"``), subscribed by the ``all`` consumers only, and lossily on the public topic for
the ``latest``/``fresh`` consumers and anyone outside the pipeline, so neither a slow ``latest``
consumer (pose behind a camera that is also recorded) nor a slow outside program ever holds the
producer back: their copies are dropped (counted ``dropped_public_<out>``) instead. A producer
waits, before producing, for the ready marker (:func:`ready_topic`) of each in-pipeline consumer.
"""
from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import zmq

from streamer.config import Pipeline
from streamer.errors import ConfigError
from streamer.messages import Record
from streamer.runtime import transport
from streamer.runtime.bindings import HEARTBEAT, Binding, lossless_topic, ready_topic
from streamer.runtime.node import Node, NodeKinds
from streamer.runtime.publisher import Publisher

log = logging.getLogger("streamer.wiring")


@dataclass
class Wiring:
    endpoint: str                               # what this node binds
    outputs: dict[str, type[Record]]            # output name -> record type
    bindings: list[Binding]                     # its inputs
    upstream_endpoints: dict[str, str]          # upstream node id -> endpoint to connect
    upstream_secure: set[str]                   # upstream ids that are CURVE servers
    expected: dict[str, int]                    # ready marker of each in-pipeline consumer of each own topic -> 1
    lossless_topics: set[str]                   # own topics with an `all` consumer
    needs_curve: bool
    consumed: set[str] = frozenset()            # own topics with an in-pipeline consumer
    fresh_read: bool = False                    # some own topic is read with policy `fresh`


def producer_of(pipeline: Pipeline, topic: str) -> str:
    """Id of the node publishing ``topic`` (longest id such that topic = id + "/" + output)."""
    best = None
    for n in pipeline.nodes:
        if topic.startswith(n.id + "/") and len(topic) > len(n.id) + 1 and (best is None or len(n.id) > len(best)):
            best = n.id
    if best is None:
        raise ConfigError(f"no node publishes topic {topic!r}",
                          'topics are "<node id>/<output>"; check the [nodes.inputs] tables')
    return best


def input_wiring(pipeline: Pipeline, node_id: str, kinds: NodeKinds) -> dict[str, tuple[str, str]]:
    """Input name → (topic, policy) of node ``node_id``: its ``[inputs]`` as its kind's
    :meth:`~streamer.runtime.node.Node.input_topics` expands them (policy ``all`` and the
    configured inputs when its kind cannot be loaded)."""
    n = pipeline.node(node_id)
    try:
        cls = kinds.resolve(n.kind)
        try:
            params: dict[str, Any] = cls.resolve_params(n.params, pipeline.config_dir)
        except ConfigError:
            params = dict(n.params)
        specs = cls.input_specs(params)
        topics = cls.input_topics(params, dict(n.inputs))
    except Exception as e:
        log.debug("cannot load input specs of %r (%s); assuming policy 'all'", node_id, e)
        return {k: (t, "all") for k, t in n.inputs.items()}
    return {k: (t, specs[k].policy if k in specs else "all") for k, t in topics.items()}


def _mentions(n, topics: set[str]) -> bool:
    """Whether node config ``n`` names one of ``topics`` in its inputs or params (dynamic wiring,
    e.g. the recorder's ``topics`` param, is derived from params)."""
    vals = list(n.inputs.values())
    for v in n.params.values():
        vals.extend(v if isinstance(v, list) else [v])
    return any(isinstance(v, str) and v in topics for v in vals)


def check_served(pipeline: Pipeline, node_id: str, cls: type[Node], params: dict[str, Any]) -> None:
    """Refuse a URL the node serves beyond this machine (:meth:`Node.serves`) unless the pipeline
    has ``[pipeline.security]`` with its server key, as for a non-loopback ZeroMQ endpoint."""
    for url in cls.serves(params):
        host = urlsplit(url).hostname or ""
        if transport.is_loopback(f"tcp://{host}:1"):
            continue
        curve = transport.security_settings(pipeline)
        if curve is None or curve.server_secret is None:
            raise ConfigError(f"node {node_id!r} serves {url}, reachable from other machines, but "
                              "[pipeline.security] is not configured",
                              "serve on 127.0.0.1, or configure [pipeline.security] (curve_secret_key_file, "
                              "curve_authorized_dir) for a pipeline open to the network")


def wiring(pipeline: Pipeline, node_id: str, cls: type[Node], params: dict[str, Any],
           run_dir: Path | str, kinds: NodeKinds) -> Wiring:
    """Everything the runner needs to know about ``node_id``'s sockets. Raises ConfigError."""
    cfg = pipeline.node(node_id)
    eps = transport.resolve_endpoints(pipeline, run_dir)
    outputs = cls.output_specs(params)
    if HEARTBEAT in outputs:
        raise ConfigError(f"node kind {cls.kind!r} declares an output named {HEARTBEAT!r}",
                          "that topic is reserved for the runner's heartbeats; rename the output")
    in_specs = cls.input_specs(params)
    cfg_inputs = cls.input_topics(params, dict(cfg.inputs))
    extra = sorted(set(cfg_inputs) - set(in_specs))
    if extra:
        raise ConfigError(f"node {node_id!r} ({cls.kind}) has no input {extra[0]!r}",
                          f"its inputs are: {', '.join(sorted(in_specs)) or '(none)'}")
    missing = sorted(k for k in set(in_specs) - set(cfg_inputs) if not in_specs[k].optional)
    if missing:
        raise ConfigError(f"input {missing[0]!r} of node {node_id!r} is not connected",
                          f'add {missing[0]} = "<node id>/<output>" under [nodes.inputs]')
    bindings, ups = [], {}
    for name, topic in cfg_inputs.items():
        up = producer_of(pipeline, topic)
        spec = in_specs[name]
        wire = lossless_topic(topic) if spec.policy == "all" and topic != f"{up}/{HEARTBEAT}" else topic
        bindings.append(Binding(name, topic, spec.policy, spec.record, up, wire, spec.max_lag_ms))
        ups[up] = transport.connect_endpoint(pipeline.node(up), eps[up])
    mine = {f"{node_id}/{o}" for o in outputs}
    readers = topic_readers(pipeline, mine, kinds, exclude=node_id)
    lossless = {t for t, by_node in readers.items() if any("all" in pols for pols in by_node.values())}
    expected = {ready_topic(t, c): 1 for t, by_node in readers.items() for c in by_node}
    fresh = any("fresh" in pols for by_node in readers.values() for pols in by_node.values())
    check_served(pipeline, node_id, cls, params)
    secure = {u for u in ups if not transport.is_loopback(eps[u])}
    needs_curve = not transport.is_loopback(eps[node_id]) or bool(secure)
    return Wiring(eps[node_id], outputs, bindings, ups, secure, expected, lossless, needs_curve, set(readers), fresh)


def topic_readers(pipeline: Pipeline, topics: set[str], kinds: NodeKinds,
                  exclude: str | None = None) -> dict[str, dict[str, set[str]]]:
    """topic → {in-pipeline consumer node id → the policies it reads the topic with}."""
    out: dict[str, dict[str, set[str]]] = {}
    for n in pipeline.nodes:
        if n.id == exclude or not _mentions(n, topics):   # cheap test first: a kind may import numba/OpenCV
            continue
        for t, pol in input_wiring(pipeline, n.id, kinds).values():
            if t in topics:
                out.setdefault(t, {}).setdefault(n.id, set()).add(pol)
    return out


def open_publisher(ctx: zmq.Context, node_id: str, w: Wiring, run_dir: Path, curve: transport.CurveSettings | None,
                   *, hwm: int, latest_hwm: int, stats: Counter, log: logging.Logger, fresh_hwm: int = 64
                   ) -> tuple[Publisher, transport.Authenticator | None]:
    """The node's bound XPUB as a :class:`Publisher` (and its CurveZMQ authenticator, if it
    listens beyond this machine), the run dir checked first. Raises ConfigError/TransportError."""
    auth = None
    if not transport.is_loopback(w.endpoint):
        if curve is None:
            raise ConfigError(f"node {node_id!r} binds {w.endpoint!r}, reachable from other machines, "
                              "but [pipeline.security] is not configured",
                              "bind 127.0.0.1/ipc, or configure CurveZMQ keys")
        auth = transport.Authenticator(ctx, curve)
    if any(Path(ep[6:]).parent == Path(run_dir) for ep in [w.endpoint, *w.upstream_endpoints.values()]
           if ep.startswith("ipc://")):
        transport.secure_run_dir(run_dir)   # ours and closed, before binding or connecting there
    nodrop = bool(w.lossless_topics)
    small = not nodrop and w.consumed and len(w.consumed) == len(w.outputs)   # every reader lossy
    size = max(latest_hwm, fresh_hwm if w.fresh_read else 0) if small else hwm
    try:
        sock = transport.bind_xpub(ctx, w.endpoint, lossless=nodrop, hwm=size, curve=curve, manual=nodrop)
    except BaseException:
        if auth is not None:
            auth.stop()
        raise
    hb = f"{node_id}/{HEARTBEAT}"
    private = w.lossless_topics | {hb} if nodrop else set()
    return Publisher(sock, nodrop=nodrop, lossless_topics=w.lossless_topics, stats=stats, log=log,
                     private=private, public=[f"{node_id}/{o}" for o in w.outputs] + [hb]), auth

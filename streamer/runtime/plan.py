"""Pipeline validation: a parsed :class:`~streamer.config.Pipeline` → a checked :class:`Plan`.

Everything a pipeline can get wrong is caught here, before any process starts; each problem
raises :class:`~streamer.errors.ConfigError` with one line naming the file and key and the fix.
The plan lists the nodes in start order (consumers before producers), their endpoints and
their inputs/outputs with record types and delivery policies. ``streamer plan`` prints it,
``streamer run`` launches it, ``streamer label`` runs its stages in-process.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamer.config import RESTART_POLICIES, NodeConfig, Pipeline
from streamer.errors import ConfigError, StreamerError
from streamer.messages import Heartbeat, Record
from streamer.runtime import settings, transport
from streamer.runtime.inputs import HEARTBEAT
from streamer.runtime.node import POLICIES, Node, NodeKinds
from streamer.runtime.security import check_own_clients
from streamer.runtime.wiring import check_served

ID_RE = re.compile(r"^[a-z0-9_-]+$")
TOP_KEYS = {"pipeline", "nodes"}
MAX_RESTARTS = 1000
NODE_KEYS = ("id", "kind", "params", "inputs", "endpoint", "host", "restart", "max_restarts")
MAX_IPC_PATH = 100  # sun_path is 108 bytes on Linux; keep a margin


@dataclass(frozen=True)
class PlannedInput:
    name: str
    topic: str
    producer: str
    output: str
    record: type[Record]
    policy: str


@dataclass
class PlannedNode:
    id: str
    kind: str
    cls: type[Node]
    config: NodeConfig
    params: dict[str, Any]  # resolved (defaults filled, paths absolute)
    endpoint: str
    inputs: dict[str, PlannedInput]
    outputs: dict[str, type[Record]]
    level: int = 0  # start wave: 0 = sinks, producers get higher levels

    @property
    def is_source(self) -> bool:
        return not self.inputs

    @property
    def host(self) -> str:
        return self.config.host

    @property
    def restart(self) -> str:
        return self.config.restart

    @property
    def max_restarts(self) -> int:
        return self.config.max_restarts


@dataclass
class Plan:
    pipeline: Pipeline
    run_dir: Path
    nodes: list[PlannedNode]  # start order: consumers before producers
    kinds: NodeKinds
    security: Any = None
    _by_id: dict[str, PlannedNode] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._by_id = {n.id: n for n in self.nodes}

    def node(self, node_id: str) -> PlannedNode:
        return self._by_id[node_id]

    def consumers(self, node_id: str) -> list[PlannedNode]:
        return [n for n in self.nodes if any(i.producer == node_id for i in n.inputs.values())]

    def topological(self) -> list[PlannedNode]:
        """Producers before consumers (the reverse of the start order)."""
        return list(reversed(self.nodes))


def _fail(pipeline: Pipeline, where: str, problem: str, remedy: str | None = None) -> ConfigError:
    return ConfigError(f"{_shown(pipeline.path)}: {where}: {problem}".replace("\n", " "), remedy)


def _shown(path: Path) -> str:
    try:
        rel = os.path.relpath(path)
    except ValueError:  # pragma: no cover - other drive on Windows
        return str(path)
    return str(path) if rel.startswith("..") else rel


def _check_keys(pl: Pipeline) -> None:
    for k in pl.raw:
        if k not in TOP_KEYS:
            raise _fail(pl, f"top-level key {k!r}", "unknown key", "valid top-level tables: [pipeline], [[nodes]]")
    settings.check(pl, lambda where, problem, remedy=None: _fail(pl, where, problem, remedy))


def _check_node_shape(pl: Pipeline, i: int, nc: NodeConfig, seen: set[str]) -> None:
    where = f"nodes[{i}] (id {nc.id!r})"
    for k in nc.extra:
        raise _fail(pl, f"{where}.{k}", "unknown key", f"valid node keys: {', '.join(NODE_KEYS)}")
    if not ID_RE.match(nc.id) or len(nc.id) > 64:
        raise _fail(pl, f"{where}.id", f"{nc.id!r:.70} is not 1-64 of a-z 0-9 _ -",
                    "ids appear in topics and file names: use lower-case letters, digits, _ and -")
    if nc.id in seen:
        raise _fail(pl, f"{where}.id", f"duplicate id {nc.id!r}", "give every node a unique id")
    seen.add(nc.id)
    if nc.restart not in RESTART_POLICIES:
        raise _fail(pl, f"{where}.restart", f"{nc.restart!r} is not a restart policy",
                    f"use one of {', '.join(RESTART_POLICIES)}")
    if type(nc.max_restarts) is not int or not 0 <= nc.max_restarts <= MAX_RESTARTS:
        raise _fail(pl, f"{where}.max_restarts", f"{nc.max_restarts!r:.60} is not a non-negative integer ≤ {MAX_RESTARTS}",
                    "e.g. max_restarts = 5")
    if not isinstance(nc.host, str) or not nc.host or len(nc.host) > 255:
        raise _fail(pl, f"{where}.host", f"{nc.host!r} is not a host name", "e.g. host = \"localhost\"")
    if nc.endpoint is not None and not isinstance(nc.endpoint, str):
        raise _fail(pl, f"{where}.endpoint", f"{nc.endpoint!r} is not a string", "e.g. \"tcp://127.0.0.1:5601\"")
    for name, topic in nc.inputs.items():
        if not isinstance(topic, str):
            raise _fail(pl, f"{where}.inputs.{name}", f"{topic!r} is not a topic string", "write \"<node id>/<output>\"")


def _resolve_io(pl: Pipeline, nc: NodeConfig, kinds: NodeKinds) -> tuple[type[Node], dict, dict, dict, dict]:
    where = f"node {nc.id!r}"
    try:
        cls = kinds.resolve(nc.kind)
    except ConfigError as e:
        raise _fail(pl, f"{where}.kind", e.problem, e.remedy) from None
    try:
        params = cls.resolve_params(nc.params, pl.config_dir)
    except ConfigError as e:
        raise _fail(pl, f"{where}.params", e.problem, e.remedy) from None
    try:
        specs = cls.input_specs(params)
        outs = cls.output_specs(params)
        wiring = cls.input_topics(params, dict(nc.inputs))
    except ConfigError as e:
        raise _fail(pl, f"{where}.params", e.problem, e.remedy) from None
    return cls, params, specs, outs, wiring


def _resolve_topic(pl, where, topic, out_specs):
    node_id, sep, output = topic.partition("/")
    if not sep or not node_id or not output or "/" in output:
        raise _fail(pl, where, f"{topic!r} is not a topic", "write \"<node id>/<output>\", e.g. \"camera/frames\"")
    if node_id not in out_specs:
        raise _fail(pl, where, f"topic {topic!r} names unknown node {node_id!r}",
                    f"node ids are: {', '.join(out_specs)}")
    if output == HEARTBEAT:   # every node publishes its runner's heartbeats
        return node_id, output, Heartbeat
    if output not in out_specs[node_id]:
        raise _fail(pl, where, f"node {node_id!r} has no output {output!r}",
                    f"its outputs are: {', '.join(out_specs[node_id]) or '(none)'}")
    return node_id, output, out_specs[node_id][output]


def _levels(pl: Pipeline, edges: dict[str, set[str]]) -> dict[str, int]:
    """Node → start wave (longest path to a sink); raises on cycles. ``edges``: producer → consumers."""
    level: dict[str, int] = {}
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> int:
        if state.get(n) == 2:
            return level[n]
        if state.get(n) == 1:
            cyc = stack[stack.index(n):] + [n]
            raise _fail(pl, f"node {n!r}.inputs", f"cycle {' -> '.join(cyc)}",
                        "a pipeline must be a directed acyclic graph: remove one of these inputs")
        state[n] = 1
        level[n] = max((visit(c, stack + [n]) + 1 for c in sorted(edges[n])), default=0)
        state[n] = 2
        return level[n]

    for n in edges:
        visit(n, [])
    return level


def _check_endpoints(pl: Pipeline, nodes: list[PlannedNode], curve) -> None:
    seen: dict[str, str] = {}
    for n in nodes:
        ep, where = n.endpoint, f"node {n.id!r}.endpoint"
        if ep.startswith("ipc://"):
            if len(ep) - len("ipc://") > MAX_IPC_PATH:
                raise _fail(pl, where, f"ipc path {ep[6:]!r} is {len(ep) - 6} characters (> {MAX_IPC_PATH})",
                            "use a shorter --run-dir or pipeline name, or a tcp:// endpoint")
        elif not ep.startswith("tcp://"):
            raise _fail(pl, where, f"{ep!r} is not an ipc:// or tcp:// endpoint", "e.g. \"tcp://127.0.0.1:5601\"")
        if ep in seen:
            raise _fail(pl, where, f"{ep!r} is also the endpoint of node {seen[ep]!r}",
                        "give every node its own endpoint (or leave endpoint unset)")
        seen[ep] = n.id
        if not transport.is_loopback(ep) and (curve is None or curve.server_secret is None):
            raise _fail(pl, where, f"{ep!r} listens beyond this machine without CurveZMQ keys",
                        "set [pipeline.security] curve_secret_key_file (and curve_authorized_dir), "
                        "or bind tcp://127.0.0.1")
    by_id = {n.id: n for n in nodes}
    secure_edges = []
    for n in nodes:
        for i in n.inputs.values():
            p = by_id[i.producer]
            if p.host != n.host and (p.endpoint.startswith("ipc://") or transport.is_loopback(p.endpoint)):
                raise _fail(pl, f"node {p.id!r}.endpoint", f"{p.endpoint!r} is local to host {p.host!r} "
                            f"but consumer {n.id!r} runs on {n.host!r}",
                            "give the producer a tcp://<interface>:<port> endpoint reachable from the consumer")
            if not transport.is_loopback(p.endpoint):
                secure_edges.append((n.id, p.id))
    # `streamer run` watches every node's heartbeats, so it is a client of every CURVE server too
    secure_edges += [("streamer run (heartbeats)", n.id) for n in nodes if not transport.is_loopback(n.endpoint)]
    try:
        if curve is not None:
            check_own_clients(curve, secure_edges)
    except ConfigError as e:
        raise _fail(pl, "pipeline.security", e.problem, e.remedy) from None


def validate(pipeline: Pipeline, run_dir: str | Path | None = None, *, kinds: NodeKinds) -> Plan:
    """Check ``pipeline`` completely and return its :class:`Plan`, its node kinds looked up in
    ``kinds`` (e.g. ``nodes.KINDS``). Raises ConfigError."""
    pl = pipeline
    _check_keys(pl)
    seen: set[str] = set()
    for i, nc in enumerate(pl.nodes):
        _check_node_shape(pl, i, nc, seen)
    resolved = {nc.id: _resolve_io(pl, nc, kinds) for nc in pl.nodes}
    out_specs = {nid: r[3] for nid, r in resolved.items()}
    edges: dict[str, set[str]] = {nc.id: set() for nc in pl.nodes}
    planned_inputs: dict[str, dict[str, PlannedInput]] = {}
    for nc in pl.nodes:
        _cls, _params, specs, _outs, wiring = resolved[nc.id]
        for name in wiring:
            if name not in specs:
                raise _fail(pl, f"node {nc.id!r}.inputs.{name}", f"kind {nc.kind!r} has no input {name!r}",
                            f"its inputs are: {', '.join(specs) or '(none: it is a source)'}")
        ins = {}
        for name, spec in specs.items():
            where = f"node {nc.id!r}.inputs.{name}"
            if name not in wiring:
                if spec.optional:
                    continue
                raise _fail(pl, where, f"input {name!r} of kind {nc.kind!r} is not connected",
                            f"add {name} = \"<node id>/<output>\" under [nodes.inputs]")
            if spec.policy not in POLICIES:
                raise _fail(pl, where, f"policy {spec.policy!r} of kind {nc.kind!r}", "use latest or all")
            prod, output, rtype = _resolve_topic(pl, where, wiring[name], out_specs)
            if spec.record is not None and rtype is not spec.record:
                raise _fail(pl, where, f"{wiring[name]!r} carries {rtype.TYPE} but input {name!r} of kind "
                            f"{nc.kind!r} takes {spec.record.TYPE}", "connect a topic of the right record type")
            ins[name] = PlannedInput(name, wiring[name], prod, output, rtype, spec.policy)
            edges[prod].add(nc.id)
        planned_inputs[nc.id] = ins
    level = _levels(pl, edges)
    try:
        run_dir = Path(run_dir) if run_dir is not None else transport.default_run_dir(pl)
        endpoints = transport.resolve_endpoints(pl, run_dir)
        if any(ep.startswith(f"ipc://{run_dir}/") for ep in endpoints.values()):
            transport.secure_run_dir(run_dir, create=False)
    except StreamerError as e:
        raise _fail(pl, "run dir / endpoints", e.problem, e.remedy) from None
    order = {nc.id: i for i, nc in enumerate(pl.nodes)}
    nodes = [PlannedNode(nc.id, nc.kind, resolved[nc.id][0], nc, resolved[nc.id][1], endpoints[nc.id],
                         planned_inputs[nc.id], resolved[nc.id][3], level[nc.id]) for nc in pl.nodes]
    nodes.sort(key=lambda n: (n.level, order[n.id]))
    try:
        curve = transport.security_settings(pl)
    except ConfigError as e:
        raise _fail(pl, "pipeline.security", e.problem, e.remedy) from None
    _check_endpoints(pl, sorted(nodes, key=lambda n: order[n.id]), curve)  # report in config order
    for n in sorted(nodes, key=lambda n: order[n.id]):
        try:
            check_served(pl, n.id, n.cls, n.params)
        except ConfigError as e:
            raise _fail(pl, f"node {n.id!r}.params", e.problem, e.remedy) from None
    return Plan(pl, run_dir, nodes, kinds, curve)


def format_plan(plan: Plan) -> str:
    """Human-readable plan: start order, endpoints, inputs and outputs with types and policies."""
    pl = plan.pipeline
    lines = [f"pipeline {pl.name!r} ({_shown(pl.path)}), transport {pl.settings.get('transport', 'ipc')}, "
             f"run dir {plan.run_dir}",
             f"{len(plan.nodes)} nodes, start order (consumers before producers):"]
    for k, n in enumerate(plan.nodes, 1):
        role = "source" if n.is_source else ("sink" if not plan.consumers(n.id) else "stage")
        lines.append(f"  {k}. {n.id} [{n.kind}, {role}] host {n.host}, restart {n.restart} "
                     f"(max {n.max_restarts}), publishes on {n.endpoint}")
        for i in n.inputs.values():
            lines.append(f"       in  {i.name:<12} <- {i.topic} ({i.record.TYPE}, {i.policy})")
        for o, t in n.outputs.items():
            lines.append(f"       out {n.id}/{o} ({t.TYPE})")
    return "\n".join(lines)


def referenced_files(pipeline_text: str, config_dir: str | Path) -> list[tuple[str, Path]]:
    """``(param name, file)`` for every node param of a pipeline whose string value names an
    existing file (calibrations, models, recordings), for storing with a recording. Values are
    looked at, not the kinds' declarations, so no node module (OpenCV, numba) is imported."""
    import tomllib

    out: list[tuple[str, Path]] = []
    for nr in tomllib.loads(pipeline_text).get("nodes", []):
        for name, v in (nr.get("params") or {}).items():
            if isinstance(v, str) and v and len(v) < 4096 and "\0" not in v:
                p = Path(v) if Path(v).is_absolute() else Path(config_dir) / v
                if p.is_file() and p not in [f for _, f in out]:
                    out.append((name, p))
    return out

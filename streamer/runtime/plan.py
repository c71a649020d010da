"""Pipeline validation: a parsed :class:`~streamer.config.Pipeline` → a checked :class:`Plan`.

Everything a pipeline can get wrong is caught here, before any process starts; each problem
raises :class:`~streamer.errors.ConfigError` with one line naming the file and key and the fix.
The plan lists the nodes in start order (consumers before producers), their endpoints and
their inputs/outputs with record types and delivery policies. ``streamer plan`` prints it,
``streamer run`` launches it, ``streamer label`` runs its stages in-process.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamer.config import NodeConfig, Pipeline
from streamer.errors import ConfigError, StreamerError
from streamer.messages import Heartbeat, Record
from streamer.runtime import transport
from streamer.runtime.bindings import HEARTBEAT
from streamer.runtime.node import POLICIES, Node, NodeKinds
from streamer.runtime.plan_checks import check_endpoints, check_keys, check_node_shape, fail, kind_problem, levels, shown
from streamer.runtime.wiring import check_served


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


def _resolve_io(pl: Pipeline, nc: NodeConfig, kinds: NodeKinds) -> tuple[type[Node], dict, dict, dict, dict]:
    where = f"node {nc.id!r}"
    try:
        cls = kinds.resolve(nc.kind)
    except ConfigError as e:
        raise fail(pl, f"{where}.kind", e.problem, e.remedy) from None
    try:
        params = cls.resolve_params(nc.params, pl.config_dir)
    except StreamerError as e:       # check_params may read a file: a ModelError too
        raise fail(pl, f"{where}.params", e.problem, e.remedy) from None
    try:
        specs = cls.input_specs(params)
        outs = cls.output_specs(params)
        wiring = cls.input_topics(params, dict(nc.inputs))
    except StreamerError as e:       # e.g. a ModelError: the model file that decides the inputs is unreadable
        raise fail(pl, f"{where}.params", e.problem, e.remedy) from None
    if (why := kind_problem(cls, specs, outs)) is not None:
        raise fail(pl, f"{where}.kind", f"node kind {nc.kind!r}: {why}",
                   f"fix the declarations of class {cls.__name__} (records: streamer.messages; Param, Input: "
                   "streamer.runtime.node)")
    return cls, params, specs, outs, wiring


def _resolve_topic(pl, where, topic, out_specs):
    node_id, sep, output = topic.partition("/")
    if not sep or not node_id or not output or "/" in output:
        raise fail(pl, where, f"{topic!r} is not a topic", "write \"<node id>/<output>\", e.g. \"camera/frames\"")
    if node_id not in out_specs:
        raise fail(pl, where, f"topic {topic!r} names unknown node {node_id!r}",
                    f"node ids are: {', '.join(out_specs)}")
    if output == HEARTBEAT:   # every node publishes its runner's heartbeats
        return node_id, output, Heartbeat
    if output not in out_specs[node_id]:
        raise fail(pl, where, f"node {node_id!r} has no output {output!r}",
                    f"its outputs are: {', '.join(out_specs[node_id]) or '(none)'}")
    return node_id, output, out_specs[node_id][output]


def validate(pipeline: Pipeline, run_dir: str | Path | None = None, *, kinds: NodeKinds) -> Plan:
    """Check ``pipeline`` completely and return its :class:`Plan`, its node kinds looked up in
    ``kinds`` (e.g. ``nodes.KINDS``). Raises ConfigError."""
    pl = pipeline
    check_keys(pl)
    seen: set[str] = set()
    for i, nc in enumerate(pl.nodes):
        check_node_shape(pl, i, nc, seen)
    resolved = {nc.id: _resolve_io(pl, nc, kinds) for nc in pl.nodes}
    out_specs = {nid: r[3] for nid, r in resolved.items()}
    edges: dict[str, set[str]] = {nc.id: set() for nc in pl.nodes}
    planned_inputs: dict[str, dict[str, PlannedInput]] = {}
    for nc in pl.nodes:
        _cls, _params, specs, _outs, wiring = resolved[nc.id]
        for name in wiring:
            if name not in specs:
                raise fail(pl, f"node {nc.id!r}.inputs.{name}", f"kind {nc.kind!r} has no input {name!r}",
                            f"its inputs are: {', '.join(specs) or '(none: it is a source)'}")
        ins = {}
        for name, spec in specs.items():
            where = f"node {nc.id!r}.inputs.{name}"
            if name not in wiring:
                if spec.optional:
                    continue
                raise fail(pl, where, f"input {name!r} of kind {nc.kind!r} is not connected",
                            f"add {name} = \"<node id>/<output>\" under [nodes.inputs]")
            if spec.policy not in POLICIES:
                raise fail(pl, where, f"policy {spec.policy!r} of kind {nc.kind!r}", "use latest, fresh or all")
            prod, output, rtype = _resolve_topic(pl, where, wiring[name], out_specs)
            if spec.record is not None and rtype is not spec.record:
                raise fail(pl, where, f"{wiring[name]!r} carries {rtype.TYPE} but input {name!r} of kind "
                            f"{nc.kind!r} takes {spec.record.TYPE}", "connect a topic of the right record type")
            ins[name] = PlannedInput(name, wiring[name], prod, output, rtype, spec.policy)
            edges[prod].add(nc.id)
        planned_inputs[nc.id] = ins
        try:
            _cls.check_upstream(_params, {n: (i.producer, *resolved[i.producer][:2]) for n, i in ins.items()})
        except ConfigError as e:
            raise fail(pl, f"node {nc.id!r}.params", e.problem, e.remedy) from None
    level = levels(pl, edges)
    try:
        run_dir = Path(run_dir) if run_dir is not None else transport.default_run_dir(pl)
        endpoints = transport.resolve_endpoints(pl, run_dir)
        if any(ep.startswith(f"ipc://{run_dir}/") for ep in endpoints.values()):
            transport.secure_run_dir(run_dir, create=False)
    except StreamerError as e:
        raise fail(pl, "run dir / endpoints", e.problem, e.remedy) from None
    order = {nc.id: i for i, nc in enumerate(pl.nodes)}
    nodes = [PlannedNode(nc.id, nc.kind, resolved[nc.id][0], nc, resolved[nc.id][1], endpoints[nc.id],
                         planned_inputs[nc.id], resolved[nc.id][3], level[nc.id]) for nc in pl.nodes]
    nodes.sort(key=lambda n: (n.level, order[n.id]))
    try:
        curve = transport.security_settings(pl)
    except ConfigError as e:
        raise fail(pl, "pipeline.security", e.problem, e.remedy) from None
    check_endpoints(pl, sorted(nodes, key=lambda n: order[n.id]), curve)  # report in config order
    for n in sorted(nodes, key=lambda n: order[n.id]):
        try:
            check_served(pl, n.id, n.cls, n.params)
        except ConfigError as e:
            raise fail(pl, f"node {n.id!r}.params", e.problem, e.remedy) from None
    return Plan(pl, run_dir, nodes, kinds, curve)


def format_plan(plan: Plan) -> str:
    """Human-readable plan: start order, endpoints, inputs and outputs with types and policies."""
    pl = plan.pipeline
    lines = [f"pipeline {pl.name!r} ({shown(pl.path)}), transport {pl.settings.get('transport', 'ipc')}, "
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

"""The checks of :func:`streamer.runtime.plan.validate` on the shape of a pipeline: top-level
keys and ``[pipeline]`` settings, each node's own keys, the start waves (cycles), endpoints and
CurveZMQ. Each raises one ConfigError line naming the file and the key (:func:`fail`)."""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING

from streamer.config import RESTART_POLICIES, NodeConfig, Pipeline
from streamer.errors import ConfigError
from streamer.runtime import settings, transport
from streamer.runtime.security import check_own_clients

if TYPE_CHECKING:
    from streamer.runtime.plan import PlannedNode

ID_RE = re.compile(r"^[a-z0-9_-]+$")
TOP_KEYS = {"pipeline", "nodes"}
MAX_RESTARTS = 1000
NODE_KEYS = ("id", "kind", "params", "inputs", "endpoint", "host", "restart", "max_restarts")
MAX_IPC_PATH = 100  # sun_path is 108 bytes on Linux; keep a margin


def fail(pipeline: Pipeline, where: str, problem: str, remedy: str | None = None) -> ConfigError:
    return ConfigError(f"{shown(pipeline.path)}: {where}: {problem}".replace("\n", " "), remedy)


def shown(path: Path) -> str:
    try:
        rel = os.path.relpath(path)
    except ValueError:  # pragma: no cover - other drive on Windows
        return str(path)
    return str(path) if rel.startswith("..") else rel


def check_keys(pl: Pipeline) -> None:
    for k in pl.raw:
        if k not in TOP_KEYS:
            raise fail(pl, f"top-level key {k!r}", "unknown key", "valid top-level tables: [pipeline], [[nodes]]")
    settings.check(pl, lambda where, problem, remedy=None: fail(pl, where, problem, remedy))


def check_node_shape(pl: Pipeline, i: int, nc: NodeConfig, seen: set[str]) -> None:
    where = f"nodes[{i}] (id {nc.id!r})"
    for k in nc.extra:
        raise fail(pl, f"{where}.{k}", "unknown key", f"valid node keys: {', '.join(NODE_KEYS)}")
    if not ID_RE.match(nc.id) or len(nc.id) > 64:
        raise fail(pl, f"{where}.id", f"{nc.id!r:.70} is not 1-64 of a-z 0-9 _ -",
                    "ids appear in topics and file names: use lower-case letters, digits, _ and -")
    if nc.id in seen:
        raise fail(pl, f"{where}.id", f"duplicate id {nc.id!r}", "give every node a unique id")
    seen.add(nc.id)
    if nc.restart not in RESTART_POLICIES:
        raise fail(pl, f"{where}.restart", f"{nc.restart!r} is not a restart policy",
                    f"use one of {', '.join(RESTART_POLICIES)}")
    if type(nc.max_restarts) is not int or not 0 <= nc.max_restarts <= MAX_RESTARTS:
        raise fail(pl, f"{where}.max_restarts", f"{nc.max_restarts!r:.60} is not a non-negative integer ≤ {MAX_RESTARTS}",
                    "e.g. max_restarts = 5")
    if not isinstance(nc.host, str) or not nc.host or len(nc.host) > 255:
        raise fail(pl, f"{where}.host", f"{nc.host!r} is not a host name", "e.g. host = \"localhost\"")
    if nc.endpoint is not None and not isinstance(nc.endpoint, str):
        raise fail(pl, f"{where}.endpoint", f"{nc.endpoint!r} is not a string", "e.g. \"tcp://127.0.0.1:5601\"")
    for name, topic in nc.inputs.items():
        if not isinstance(topic, str):
            raise fail(pl, f"{where}.inputs.{name}", f"{topic!r} is not a topic string", "write \"<node id>/<output>\"")


def levels(pl: Pipeline, edges: dict[str, set[str]]) -> dict[str, int]:
    """Node → start wave (longest path to a sink); raises on cycles. ``edges``: producer → consumers."""
    level: dict[str, int] = {}
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> int:
        if state.get(n) == 2:
            return level[n]
        if state.get(n) == 1:
            cyc = stack[stack.index(n):] + [n]
            raise fail(pl, f"node {n!r}.inputs", f"cycle {' -> '.join(cyc)}",
                        "a pipeline must be a directed acyclic graph: remove one of these inputs")
        state[n] = 1
        level[n] = max((visit(c, stack + [n]) + 1 for c in sorted(edges[n])), default=0)
        state[n] = 2
        return level[n]

    for n in edges:
        visit(n, [])
    return level


def check_endpoints(pl: Pipeline, nodes: list[PlannedNode], curve) -> None:
    seen: dict[str, str] = {}
    for n in nodes:
        ep, where = n.endpoint, f"node {n.id!r}.endpoint"
        if ep.startswith("ipc://"):
            if len(ep) - len("ipc://") > MAX_IPC_PATH:
                raise fail(pl, where, f"ipc path {ep[6:]!r} is {len(ep) - 6} characters (> {MAX_IPC_PATH})",
                            "use a shorter --run-dir or pipeline name, or a tcp:// endpoint")
        elif not ep.startswith("tcp://"):
            raise fail(pl, where, f"{ep!r} is not an ipc:// or tcp:// endpoint", "e.g. \"tcp://127.0.0.1:5601\"")
        if ep in seen:
            raise fail(pl, where, f"{ep!r} is also the endpoint of node {seen[ep]!r}",
                        "give every node its own endpoint (or leave endpoint unset)")
        seen[ep] = n.id
        if not transport.is_loopback(ep) and (curve is None or curve.server_secret is None):
            raise fail(pl, where, f"{ep!r} listens beyond this machine without CurveZMQ keys",
                        "set [pipeline.security] curve_secret_key_file (and curve_authorized_dir), "
                        "or bind tcp://127.0.0.1")
    by_id = {n.id: n for n in nodes}
    secure_edges = []
    for n in nodes:
        for i in n.inputs.values():
            p = by_id[i.producer]
            if p.host != n.host and (p.endpoint.startswith("ipc://") or transport.is_loopback(p.endpoint)):
                raise fail(pl, f"node {p.id!r}.endpoint", f"{p.endpoint!r} is local to host {p.host!r} "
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
        raise fail(pl, "pipeline.security", e.problem, e.remedy) from None


def kind_problem(cls, specs: dict, outs: dict) -> str | None:
    """What is wrong with a node kind's own declarations (a custom kind's author's mistake), or
    None: a param default of another type than its own, an output or input whose record is not a
    record class (``streamer plan`` printed an AttributeError traceback)."""
    from streamer.messages import Record
    from streamer.runtime.node import Input
    from streamer.runtime.params import _typed, _types
    for name, spec in cls.params.items():
        if spec.default is not None:
            try:
                _typed(spec.default, _types(spec.type))
            except TypeError as e:
                return f"the default of param {name!r} ({spec.default!r}) {e}"
    def is_record(r) -> bool:
        return isinstance(r, type) and issubclass(r, Record)
    for name, rec in outs.items():
        if not is_record(rec):
            return f"output {name!r} is declared as {rec!r}, not a record class"
    for name, spec in specs.items():
        if not isinstance(spec, Input) or not (spec.record is None or is_record(spec.record)):
            return f"input {name!r} is declared as {spec!r}, not Input(<record class>, policy)"
    return None


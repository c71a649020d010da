"""In-process graph executor: a plan's nodes in ONE process, outputs routed by function call.

Deterministic and as fast as possible (``streamer label``, ``streamer evaluate``, tests): a
record fed on a topic is delivered to every consumer input that references it, depth-first, in
the plan's topological order; ``latest`` and ``fresh`` inputs get every message (offline there
is no overload). Source nodes, when included, are drained one after another by :meth:`run`.
"""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from streamer.messages import Record
from streamer.runtime.node import Node, NodeContext
from streamer.runtime.plan import Plan

Routed = tuple[str, Record]  # (topic, record)


class InlineGraph:
    """Run ``node_ids`` (default: every node) of ``plan`` in this process.

    Inputs of included nodes whose producer is not included are *external*: feed them with
    :meth:`feed` (e.g. from a recording). ``outputs`` of every included node are returned as
    ``(topic, record)`` pairs, in the order they were produced.
    """

    def __init__(self, plan: Plan, node_ids: Iterable[str] | None = None, run_dir: str | Path | None = None,
                 on_open: Callable[[str], None] | None = None):
        self.plan = plan
        self.on_open = on_open                 # called with each node id before its open() (warm-up)
        ids = {n.id for n in plan.nodes} if node_ids is None else set(node_ids)
        self.order = [n for n in plan.topological() if n.id in ids]
        pl = plan.pipeline
        self.nodes: dict[str, Node] = {}
        self.stats: dict[str, Counter] = {}
        for pn in self.order:
            ctx = NodeContext(node_id=pn.id, config_dir=pl.config_dir, run_dir=Path(run_dir or plan.run_dir),
                              log=logging.getLogger(f"streamer.node.{pn.id}"), pipeline_text=pl.text)
            self.nodes[pn.id] = pn.cls(pn.id, dict(pn.config.params), ctx)
            self.stats[pn.id] = ctx.stats
        self.routes: dict[str, list[tuple[str, str]]] = {}
        for pn in self.order:
            for i in pn.inputs.values():
                self.routes.setdefault(i.topic, []).append((pn.id, i.name))
        self.external = sorted({i.topic for pn in self.order for i in pn.inputs.values()
                                if i.producer not in ids})
        self._opened: list[Node] = []

    def open(self) -> None:
        for pn in self.order:
            node = self.nodes[pn.id]
            if self.on_open is not None:
                self.on_open(pn.id)
            node.open()
            self._opened.append(node)

    def _emit(self, node_id: str, items, out: list[Routed]) -> None:
        declared = self.plan.node(node_id).outputs
        for o, rec in items or ():
            if o not in declared:
                raise ValueError(f"node {node_id!r} produced undeclared output {o!r}")
            topic = f"{node_id}/{o}"
            out.append((topic, rec))
            self._deliver(topic, rec, out)

    def _deliver(self, topic: str, rec: Record, out: list[Routed]) -> None:
        for nid, name in self.routes.get(topic, ()):
            self._emit(nid, self.nodes[nid].on_input(name, rec), out)

    def feed(self, topic: str, record: Record) -> list[Routed]:
        """Deliver ``record`` on ``topic`` to its consumers; return everything produced downstream."""
        out: list[Routed] = []
        self._deliver(topic, record, out)
        return out

    def run(self) -> Iterator[Routed]:
        """Drain the included source nodes in plan order, yielding everything produced."""
        for pn in self.order:
            if pn.is_source:
                for item in self.nodes[pn.id].produce() or ():
                    if item is not None:
                        out: list[Routed] = []
                        self._emit(pn.id, [item], out)
                        yield from out

    def flush(self) -> list[Routed]:
        """End of stream: flush nodes in topological order (upstream flushes reach downstream first)."""
        out: list[Routed] = []
        for pn in self.order:
            self._emit(pn.id, self.nodes[pn.id].flush(), out)
        return out

    def close(self) -> None:
        while self._opened:
            node = self._opened.pop()
            try:
                node.close()
            except Exception:  # close() must not raise; never let one node's bug hide the others
                logging.getLogger(__name__).exception("node %s: close() raised", node.id)

    def __enter__(self) -> InlineGraph:
        try:
            self.open()
        except BaseException:
            self.close()                       # the nodes opened before the failing one
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_graph(plan: Plan, feed: Iterable[Routed] = (), node_ids: Iterable[str] | None = None) -> list[Routed]:
    """Open the graph, feed ``(topic, record)`` pairs, drain sources, flush, close; return all outputs."""
    out: list[Routed] = []
    with InlineGraph(plan, node_ids) as g:
        for topic, rec in feed:
            out.extend(g.feed(topic, rec))
        out.extend(g.run())
        out.extend(g.flush())
    return out

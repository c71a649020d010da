"""Node kinds: one small module per process kind. ``kind`` in a config = module name here.

Each module defines exactly one :class:`streamer.runtime.node.Node` subclass whose ``kind``
equals the module name. :func:`node_class` imports it lazily (so ``streamer plan`` does not
import OpenCV/numba for kinds a pipeline does not use). :data:`KINDS` hands them to the runtime
(``validate(pipeline, kinds=KINDS)``); ``python -m nodes CONFIG NODE_ID`` runs one node (the
launcher's child processes).
"""
from __future__ import annotations

import importlib
import pkgutil

from streamer.errors import ConfigError
from streamer.runtime.node import Node, NodeKinds


def kinds() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def node_class(kind: str) -> type[Node]:
    if kind not in kinds():
        raise ConfigError(f"unknown node kind {kind!r}", f"known kinds: {', '.join(kinds())}")
    try:
        mod = importlib.import_module(f"nodes.{kind}")
    except SyntaxError as e:     # a kind being written: its file and line, not importlib's traceback
        raise ConfigError(f"nodes/{kind}.py line {e.lineno}: {e.msg}: {(e.text or '').strip()!r}",
                          f"fix the syntax of nodes/{kind}.py") from None
    found = [v for v in vars(mod).values()
             if isinstance(v, type) and issubclass(v, Node) and v is not Node and v.kind == kind]
    if len(found) != 1:
        raise ConfigError(f"nodes/{kind}.py must define exactly one Node subclass with kind = {kind!r}")
    return found[0]


#: this project's node kinds, for :func:`streamer.runtime.plan.validate` and the runner
KINDS = NodeKinds(resolve=node_class, entry="nodes")

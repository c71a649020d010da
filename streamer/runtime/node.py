"""Node contract: a node declares its inputs, outputs and parameters and turns records into
``(output, record)`` pairs. It never sees a socket; the runner owns transport.

A node kind is a subclass of :class:`Node`; the runtime learns the kinds from a
:class:`NodeKinds` its caller passes in (the CLI passes ``nodes.KINDS``, one module per kind in
``nodes/``), so nothing under ``streamer/runtime`` imports ``nodes``.
Node logic is testable in-process::

    node = Pose("pose", {"calibration": "calib.toml"}, NodeContext.for_tests())
    node.open()
    out = list(node.on_input("frames", frameset))   # [("joints", Joints3D(...))]
    out += list(node.flush())
"""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from streamer.errors import ConfigError
from streamer.messages import Record
from streamer.runtime.params import Param, check_param

__all__ = ["POLICIES", "Input", "Node", "NodeContext", "NodeKinds", "Output", "Param", "run_inline"]

Output = tuple[str, Record]

POLICIES = ("latest", "fresh", "all")


@dataclass(frozen=True)
class Input:
    """A declared input: record type and delivery policy.

    ``latest`` — drain the socket and keep only the newest message;
    ``fresh`` — every message in order unless it waited longer than ``max_lag_ms`` (ms, since
    its producer published it): those are dropped, counted ``dropped_stale_<input>`` (live
    frames: a consumer descheduled for a moment catches up instead of skipping sets);
    ``all`` — every message in order, seq gaps counted (segments, labels); lossless.
    ``record = None`` accepts any record type (the recorder). ``optional`` inputs may be left
    unconnected (the node then never receives anything on them).
    """

    record: type[Record] | None
    policy: str = "all"
    optional: bool = False
    max_lag_ms: float = 200.0


@dataclass
class NodeContext:
    """What the runner gives a node besides its params."""

    node_id: str
    config_dir: Path = Path(".")
    run_dir: Path = Path(".")
    log: logging.Logger = field(default_factory=lambda: logging.getLogger("streamer.node"))
    stats: Counter = field(default_factory=Counter)
    #: the whole pipeline config as TOML text (the recorder stores it in recordings)
    pipeline_text: str = ""

    @classmethod
    def for_tests(cls, node_id: str = "test", config_dir: Path | str = ".") -> NodeContext:
        return cls(node_id=node_id, config_dir=Path(config_dir), run_dir=Path(config_dir),
                   log=logging.getLogger(f"streamer.node.{node_id}"))


class Node:
    """Base class of all node kinds.

    Class attributes
    ----------------
    kind : str
        The name used in pipeline configs (``kind = "pose"``).
    inputs : dict[str, Input]
        Declared inputs. A node with no inputs is a *source*.
    outputs : dict[str, type[Record]]
        Declared outputs; topic of output ``o`` is ``"<node id>/<o>"``.
    params : dict[str, Param]
        Declared parameters; unknown keys in the config are refused by ``streamer plan``.
    dynamic_io : bool
        True for nodes whose inputs/outputs come from their params (recorder, replayer):
        they override :meth:`input_specs` / :meth:`output_specs`.
    """

    kind: ClassVar[str] = ""
    inputs: ClassVar[dict[str, Input]] = {}
    outputs: ClassVar[dict[str, type[Record]]] = {}
    params: ClassVar[dict[str, Param]] = {}
    dynamic_io: ClassVar[bool] = False

    def __init__(self, node_id: str, params: dict[str, Any], ctx: NodeContext):
        self.id = node_id
        self.ctx = ctx
        self.log = ctx.log
        self.stats = ctx.stats
        self.p = self.resolve_params(params, ctx.config_dir)

    # ---- declaration helpers (used by plan validation too) -------------------------------
    @classmethod
    def resolve_params(cls, params: dict[str, Any], config_dir: Path) -> dict[str, Any]:
        """Check ``params`` against :attr:`params` (type, range, files: :func:`.params.check_param`),
        fill defaults, resolve paths, then :meth:`check_params`.

        Raises ConfigError naming the key on unknown/missing/bad params or missing files.
        """
        out: dict[str, Any] = {}
        unknown = set(params) - set(cls.params)
        if unknown:
            k = sorted(map(str, unknown))[0]
            raise ConfigError(f"unknown param {k!r} for node kind {cls.kind!r}",
                              f"valid params: {', '.join(sorted(cls.params)) or '(none)'}")
        for name, spec in cls.params.items():
            if name not in params:
                if spec.required:
                    raise ConfigError(f"missing required param {name!r} for node kind {cls.kind!r}",
                                      spec.help or "add it under the node's [params]")
                out[name] = spec.default
                continue
            out[name] = check_param(f"param {name!r}", spec, params[name], config_dir,
                                    missing_remedy=lambda pth, n=name: cls.missing_file_remedy(n, pth))
        cls.check_params(out)
        return out

    @classmethod
    def check_params(cls, params: dict[str, Any]) -> None:
        """Checks across params (resolved, defaults filled) that one :class:`Param` cannot
        express, e.g. "exactly one of a and b"; raise ConfigError. Called by ``streamer plan``
        and before :meth:`open`, so keep it cheap (no devices, no big files)."""

    @classmethod
    def preflight(cls, params: dict[str, Any]) -> None:
        """``streamer run``'s check before any process starts (a camera that is not plugged in):
        raise a StreamerError to refuse the run in one line. Default: nothing to check."""

    @classmethod
    def check_upstream(cls, params: dict[str, Any], upstream: dict[str, tuple[str, type[Node], dict[str, Any]]]) -> None:
        """Checks against the nodes feeding this one — ``upstream``: input name → (producer id,
        class, resolved params) — e.g. pose's calibration against the camera node's camera names
        and sizes; raise ConfigError. Called by ``streamer plan``; keep it cheap like
        :meth:`check_params`."""

    @classmethod
    def missing_file_remedy(cls, name: str, path: Path) -> str | None:
        """The fix shown when path param ``name`` names a missing file (e.g. the command that
        makes it); None = the param's help."""
        return None

    @classmethod
    def input_specs(cls, params: dict[str, Any]) -> dict[str, Input]:
        return dict(cls.inputs)

    @classmethod
    def output_specs(cls, params: dict[str, Any]) -> dict[str, type[Record]]:
        return dict(cls.outputs)

    @classmethod
    def input_topics(cls, params: dict[str, Any], configured: dict[str, str]) -> dict[str, str]:
        """Input name → topic wiring: the config's ``[inputs]``. Dynamic nodes (the recorder)
        may derive it from their params. An input declared as ``Input(None)`` accepts any
        record type; the plan resolves the concrete type from the upstream's outputs."""
        return dict(configured)

    @classmethod
    def serves(cls, params: dict[str, Any]) -> list[str]:
        """URLs this node listens on besides its ZeroMQ socket (its own output device, e.g. the
        view's web server: ``["http://127.0.0.1:8765/"]``). ``streamer plan`` and the runner
        refuse one reachable from other machines unless ``[pipeline.security]`` is configured.
        May raise ConfigError for inconsistent params."""
        return []

    @classmethod
    def is_source(cls, params: dict[str, Any]) -> bool:
        return not cls.input_specs(params)

    # ---- lifecycle -----------------------------------------------------------------------
    def open(self) -> None:
        """Acquire resources and warm up kernels. Called once before any data flows."""

    def on_input(self, name: str, record: Record) -> Iterable[Output]:
        """Handle one record arriving on input ``name``; return/yield outputs."""
        return ()

    def produce(self) -> Iterator[Output] | None:
        """Sources only: an iterator of outputs; the source is done when it is exhausted.

        The runner pulls one item at a time and services heartbeats and signals between
        items, so an item may block for up to ~100 ms (a camera read) but not longer. A source
        that has nothing to publish yet (a camera waiting or reconnecting) yields ``None``.
        """
        return None

    def on_upstream_restart(self, name: str) -> None:
        """An upstream producer on input ``name`` restarted (its seq went back to 0)."""

    def flush(self) -> Iterable[Output]:
        """End of stream (all upstreams done, or shutting down): emit what is pending."""
        return ()

    def close(self) -> None:
        """Release resources. Must not raise."""

    # ---- convenience ---------------------------------------------------------------------
    def count(self, key: str, n: int = 1) -> None:
        self.stats[key] += n


def run_inline(node: Node, inputs: Iterable[tuple[str, Record]]) -> list[Output]:
    """Drive a node in-process: open, feed ``(input, record)`` pairs, flush, close."""
    node.open()
    out: list[Output] = []
    try:
        for name, rec in inputs:
            out.extend(node.on_input(name, rec))
        out.extend(node.flush())
    finally:
        node.close()
    return out


@dataclass(frozen=True)
class NodeKinds:
    """Where node kinds come from, filled by the caller (``nodes.KINDS`` for this project's).

    ``resolve(kind)`` returns the :class:`Node` subclass of a kind (ConfigError naming the known
    kinds if there is none); every child process of a launched pipeline runs
    ``python -m <entry> CONFIG NODE_ID --run-dir DIR`` (``entry`` calls
    :func:`streamer.runtime.entry.main` with these kinds).
    """

    resolve: Callable[[str], type[Node]]
    entry: str

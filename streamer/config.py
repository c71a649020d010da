"""Pipeline configuration (TOML) → :class:`Pipeline`.

Layout::

    [pipeline]
    name = "demo"                 # used for the run dir and ipc socket names
    transport = "ipc"             # default endpoints: "ipc" (short run dir) or "tcp" (127.0.0.1)

    [[nodes]]
    id = "replay"                 # unique; topics are "<id>/<output>"
    kind = "replayer"             # a module in nodes/
    restart = "on-failure"        # never | on-failure | always
    max_restarts = 5
    endpoint = "tcp://127.0.0.1:5601"   # optional; the PUB socket this node binds
    host = "localhost"            # optional; the host that runs it (split pipelines)
    [nodes.params]                # checked against the kind's declared params
    path = "session.mcap"
    [nodes.inputs]                # input name -> topic
    frames = "camera/frames"

Validation beyond parsing lives in :func:`streamer.runtime.plan.validate` (``streamer plan``).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamer.errors import ConfigError

RESTART_POLICIES = ("never", "on-failure", "always")
MAX_CONFIG_BYTES = 1 << 20


@dataclass
class NodeConfig:
    id: str
    kind: str
    params: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, str] = field(default_factory=dict)
    endpoint: str | None = None
    host: str = "localhost"
    restart: str = "on-failure"
    max_restarts: int = 5
    extra: dict[str, Any] = field(default_factory=dict)  # keys not understood here


@dataclass
class Pipeline:
    name: str
    path: Path
    text: str
    nodes: list[NodeConfig]
    settings: dict[str, Any] = field(default_factory=dict)  # the [pipeline] table
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def config_dir(self) -> Path:
        return self.path.parent

    def node(self, node_id: str) -> NodeConfig:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise ConfigError(f"no node with id {node_id!r} in {self.path}",
                          f"ids are: {', '.join(n.id for n in self.nodes)}")


_NODE_KEYS = {"id", "kind", "params", "inputs", "endpoint", "host", "restart", "max_restarts"}


def load_pipeline(path: str | Path) -> Pipeline:
    """Parse a pipeline TOML file. Raises ConfigError naming the file/key on bad syntax or shape."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} not found", "pass the path of a pipeline TOML file")
    data = path.read_bytes()
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: {len(data)} bytes is too big for a pipeline config", "is it the right file?")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})",
                          "save the config as UTF-8 (TOML files are UTF-8)") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}", "fix the syntax at the line shown") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply to be a pipeline config", "flatten the arrays/tables") from None
    settings = raw.get("pipeline", {})
    if not isinstance(settings, dict):
        raise ConfigError(f"{path}: [pipeline] must be a table")
    nodes_raw = raw.get("nodes")
    if raw.get("format") == "streamer-behaviours":
        raise ConfigError(f"{path}: a behaviours file (format streamer-behaviours), not a pipeline config",
                          f"check it with `streamer behaviours check {path}`; use it as a `behaviours` node's "
                          "`behaviours` param (docs/behaviours.md); pipelines are e.g. configs/live-oak.toml")
    if not isinstance(nodes_raw, list) or not nodes_raw:
        raise ConfigError(f"{path}: no [[nodes]] defined", "add at least one [[nodes]] table")
    nodes = []
    for i, nr in enumerate(nodes_raw):
        if not isinstance(nr, dict):
            raise ConfigError(f"{path}: nodes[{i}] is not a table")
        for key in ("id", "kind"):
            if not isinstance(nr.get(key), str) or not nr.get(key):
                raise ConfigError(f"{path}: nodes[{i}].{key} missing or not a string",
                                  f"every [[nodes]] needs a {key} = \"...\"")
        for key, typ in (("params", dict), ("inputs", dict)):
            if key in nr and not isinstance(nr[key], typ):
                raise ConfigError(f"{path}: nodes[{i}] ({nr['id']}).{key} must be a table")
        nodes.append(NodeConfig(
            id=nr["id"], kind=nr["kind"], params=dict(nr.get("params", {})),
            inputs=dict(nr.get("inputs", {})), endpoint=nr.get("endpoint"),
            host=nr.get("host", "localhost"), restart=nr.get("restart", "on-failure"),
            max_restarts=nr.get("max_restarts", 5),
            extra={k: v for k, v in nr.items() if k not in _NODE_KEYS}))
    name = settings.get("name", path.stem)      # a non-string name is refused by `plan`
    return Pipeline(name=name if isinstance(name, str) else path.stem, path=path.resolve(), text=text, nodes=nodes,
                    settings=settings, raw=raw)


def dataclass_from_dict(cls, d: Any, what: str, ranges: dict[str, tuple[float, float]] | None = None):
    """An instance of the frozen settings dataclass ``cls`` from a config/model table ``d``.

    Every key must be a field (unknown ones are named with the valid list); a value must have
    the field's declared type (``bool`` only for bool fields, an integer is a valid float) and,
    for numbers, lie in ``ranges[name]`` (default 0 … 1e9, finite). Raises ConfigError naming
    ``what`` (e.g. ``"ik param"``), the key and the remedy.
    """
    import dataclasses
    import math

    if not isinstance(d, dict):
        raise ConfigError(f"{what}s: expected a table of name = value, got {type(d).__name__}",
                          "write e.g. { name = value }")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    bad = sorted(set(map(str, d)) - set(fields))
    if bad:
        raise ConfigError(f"unknown {what} {bad[0]!r}", f"valid: {', '.join(sorted(fields))}")
    out = {}
    for k, v in d.items():
        want = type(fields[k].default)
        if want is bool:
            ok = isinstance(v, bool)
        elif want is int:
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif want is float:
            ok = isinstance(v, int | float) and not isinstance(v, bool)
            v = float(v) if ok else v
        else:
            ok = isinstance(v, want)
        if not ok:
            raise ConfigError(f"{what} {k} = {v!r} has type {type(v).__name__}, expected {want.__name__}",
                              f"e.g. {k} = {fields[k].default!r}")
        if want in (int, float):
            lo, hi = (ranges or {}).get(k, (0, 1e9))
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"{what} {k} = {v!r} is out of range", f"use a value in {lo:g} … {hi:g}")
        out[k] = v
    return cls(**out)


# ---- how to make a file a config names but that does not exist yet (shown by `streamer plan`) --
#: the board `streamer markers` prints on A4 by default, as `streamer calibrate` options
A4_BOARD = "--board charuco --columns 5 --rows 7 --square-m 0.035 --marker-m 0.026"
#: where ``streamer run configs/record-webcams.toml`` writes a calibration take (docs/session-guide.md, 3a)
CALIBRATION_TAKE = "configs/recordings/take.mcap"


def shown(path: str | Path) -> str:
    """``path`` relative to the working directory when it lies inside it, else as it is."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd()))
    except ValueError:
        return str(p)


def recorders_writing(path: str | Path, search: int = 2, max_files: int = 64) -> list[Path]:
    """Pipeline TOMLs in ``path``'s folder and up to ``search`` folders above it whose recorder
    node writes ``path`` (its ``params.path``, relative to that TOML's folder)."""
    target = Path(path).resolve()
    dirs = [target.parent, *list(target.parent.parents)[:search]]
    out: list[Path] = []
    for toml in [f for d in dirs if d.is_dir() for f in sorted(d.glob("*.toml"))][:max_files]:
        try:
            nodes = tomllib.loads(toml.read_text()).get("nodes", [])
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            continue
        for n in nodes if isinstance(nodes, list) else ():
            p = (n.get("params") or {}).get("path") if isinstance(n, dict) and n.get("kind") == "recorder" else None
            if isinstance(p, str) and (toml.parent / p).resolve() == target and toml not in out:
                out.append(toml)
    return out


def recording_remedy(path: str | Path) -> str:
    """The commands that make a missing recording: a shipped config that records it, else a
    rendered session (``streamer synth``; ``streamer demo --dir`` writes ``session.mcap``)."""
    makers = recorders_writing(path)
    if makers:
        return "make it with " + " or ".join(f"`streamer run {shown(m)}`" for m in makers)
    p = shown(path)
    demo = f", or `streamer demo --dir {shown(Path(path).parent)}`" if Path(path).name == "session.mcap" else ""
    return f"make it with `streamer synth {p} --units 8` (a rendered session){demo}, or record one"


def calibration_remedy(path: str | Path) -> str:
    """The command that makes a missing camera calibration."""
    return (f"make it with `streamer run configs/record-webcams.toml` (a take: the board moved through both views) "
            f"then `streamer calibrate --recording {CALIBRATION_TAKE} {A4_BOARD} --world camera0-level "
            f"--out {shown(path)}` (docs/session-guide.md, 3a), or for an OAK set calibration = \"device\"")

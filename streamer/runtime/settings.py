"""The ``[pipeline]`` table: every key declared with a type and a range, checked in one place.

``streamer plan`` refuses a bad key or value with one line (:func:`check`); the runner reads
the checked values with :func:`get` (a child never crash-loops on a setting ``plan`` would have
refused: it exits 2 with the same line).
"""
from __future__ import annotations

import re
from typing import Any

from streamer.config import Pipeline
from streamer.errors import ConfigError
from streamer.runtime.params import Param, check_param

#: a pipeline name is one plain path component: it names the run dir of the ipc sockets
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _plain_name(v: str) -> None:
    if not NAME_RE.match(v):
        raise ValueError("is not a plain name (letters, digits, _ . -, starting with a letter or digit): "
                         "it names the run directory of the pipeline's sockets")


SETTINGS: dict[str, Param] = {
    "name": Param(str, None, "e.g. name = \"live\" (default: the config file's name)", check=_plain_name),
    "transport": Param(str, "ipc", "default endpoints: ipc sockets in the run dir, or tcp on 127.0.0.1",
                       choices=("ipc", "tcp")),
    "security": Param(dict, None, "CurveZMQ keys, see docs/runtime.md"),
    "base_port": Param(int, 47100, "first tcp port (transport = \"tcp\"): node i binds base_port + i",
                       min=1024, max=65535),
    "heartbeat_s": Param(float, 0.5, "seconds between heartbeats of an idle node", min=0.01, max=60.0),
    "ready_timeout_s": Param(float, 10.0, "seconds a producer waits for its consumers to subscribe",
                             min=0.1, max=3600.0),
    "done_linger_s": Param(float, 2.0, "seconds a finished node repeats 'done' for lossy consumers",
                           min=0.0, max=3600.0),
    "drain_timeout_s": Param(float, 30.0, "seconds a finished node waits for lossless consumers to read all",
                             min=0.0, max=86400.0),
    "hwm": Param(int, 1000, "messages queued per lossless subscriber before backpressure", min=1, max=100_000),
    "latest_hwm": Param(int, 4, "messages queued per subscriber of a lossy topic", min=1, max=10_000),
    "fresh_hwm": Param(int, 64, "messages queued per `fresh` input (each side) while within its max_lag_ms",
                       min=1, max=10_000),
}


def check(pipeline: Pipeline, fail=None) -> None:
    """Check every ``[pipeline]`` key and value. ``fail(where, problem, remedy)`` builds the
    error (default: a ConfigError naming ``pipeline.<key>``)."""
    fail = fail or (lambda where, problem, remedy=None: ConfigError(f"{where}: {problem}", remedy))
    for k in pipeline.settings:
        if k not in SETTINGS:
            raise fail(f"pipeline.{k}", "unknown key", f"valid keys: {', '.join(sorted(SETTINGS))}")
    for k in pipeline.settings:
        if k == "security":
            if not isinstance(pipeline.settings[k], dict):
                raise fail("pipeline.security", "must be a table", "write [pipeline.security] with its keys below it")
            continue
        try:
            get(pipeline, k)
        except ConfigError as e:
            raise fail(f"pipeline.{k}", e.problem.removeprefix(f"pipeline.{k}").lstrip(": "), e.remedy) from None
    base, n = get(pipeline, "base_port"), len(pipeline.nodes)
    if get(pipeline, "transport") == "tcp" and base + n - 1 > 65535:
        raise fail("pipeline.base_port", f"{base} + {n} nodes runs past port 65535", "use a lower base_port")


def get(pipeline: Pipeline | None, key: str) -> Any:
    """The checked value of ``[pipeline] key`` (its default when unset). Raises ConfigError."""
    spec = SETTINGS[key]
    if pipeline is None or key not in pipeline.settings:
        return spec.default
    return check_param(f"pipeline.{key}", spec, pipeline.settings[key], pipeline.config_dir)

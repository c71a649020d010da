"""relay: pass records through unchanged (a stand-in stage for tests, benchmarks and smoke tests).

Params: ``record`` (record type name, default ``Joints3D``), ``policy`` (``all`` | ``latest`` |
``fresh``, with ``max_lag_ms``), ``delay_ms`` (sleep per record, to simulate a slow stage).
Input ``in``, output ``out``.
"""
from __future__ import annotations

import time
from typing import Any

from streamer.errors import ConfigError
from streamer.messages import RECORD_TYPES, Record
from streamer.runtime.node import POLICIES, Input, Node, Param


def _record_type(params: dict[str, Any]) -> type[Record]:
    name = params.get("record", "Joints3D")
    if name not in RECORD_TYPES:
        raise ConfigError(f"relay: record = {name!r} is not a record type",
                          f"known types: {', '.join(sorted(RECORD_TYPES))}")
    return RECORD_TYPES[name]


class Relay(Node):
    kind = "relay"
    dynamic_io = True
    params = {
        "record": Param(str, "Joints3D", "record type passed through (e.g. Joints3D, FrameSet)",
                        choices=tuple(sorted(RECORD_TYPES))),
        "policy": Param(str, "all", "input policy: all (every record, in order), latest or fresh", choices=POLICIES),
        "max_lag_ms": Param(float, 200.0, "policy fresh: the freshness budget (ms)", min=1.0, max=60_000.0),
        "delay_ms": Param(float, 0.0, "sleep this long per record (simulates a slow stage)", min=0.0, max=60_000.0),
    }

    @classmethod
    def input_specs(cls, params: dict[str, Any]) -> dict[str, Input]:
        policy = params.get("policy", "all")
        if policy not in POLICIES:
            raise ConfigError(f"relay: policy = {policy!r} is not a policy", "use all, latest or fresh")
        return {"in": Input(_record_type(params), policy, max_lag_ms=params.get("max_lag_ms", 200.0))}

    @classmethod
    def output_specs(cls, params: dict[str, Any]) -> dict[str, type[Record]]:
        return {"out": _record_type(params)}

    def on_input(self, name: str, record: Record):
        if self.p["delay_ms"] > 0:
            time.sleep(self.p["delay_ms"] / 1000.0)
        yield "out", record

"""A recorder-like test sink, run as a real process: ``python tests/check_sink.py CONFIG ID --run-dir D``.

It runs node ID through the real runner (kind relay's declarations) but records every record
it receives: frame indices, whether each payload matches the ticker's, and writes
``<run dir>/<ID>.json`` at end of stream.
"""
from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from nodes import KINDS
from nodes.relay import Relay
from nodes.ticker import ticker_joints
from streamer.config import load_pipeline
from streamer.runtime.runner import run_node


class CheckSink(Relay):
    def open(self) -> None:
        self.frames: list[int] = []
        self.payload_ok = 0
        self.restarts: list[str] = []
        self.lag_ms: list[float] = []

    def on_input(self, name, record):
        self.frames.append(record.frame_index)
        self.lag_ms.append((time.time_ns() - record.stamp_ns) / 1e6)
        if hasattr(record, "joints") and np.array_equal(record.joints, ticker_joints(record.frame_index)):
            self.payload_ok += 1
        return ()

    def on_upstream_restart(self, name):
        self.restarts.append(name)

    def flush(self):
        out = {"frames": self.frames, "payload_ok": self.payload_ok, "restarts": self.restarts,
               "lag_ms": self.lag_ms}
        (Path(self.ctx.run_dir) / f"{self.id}.json").write_text(json.dumps(out))
        return ()


if __name__ == "__main__":
    config, node_id, _flag, run_dir = sys.argv[1:5]
    logging.basicConfig(level=logging.INFO, format=f"%(levelname)s [{node_id}] %(message)s")
    sys.exit(run_node(load_pipeline(config), node_id, run_dir, kinds=KINDS, node_class=CheckSink))

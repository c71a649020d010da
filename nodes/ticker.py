"""ticker: a synthetic source for tests, benchmarks and smoke tests.

Emits ``count`` records on output ``out`` at ``rate_hz`` (0 = as fast as possible). With
``payload = "joints"`` they are Joints3D whose ``joints`` are a pure function of
``frame_index`` (:func:`ticker_joints`, so consumers can check the payload); with ``"frames"``
they are FrameSets of two ``gray8`` images totalling ``frame_bytes``. ``stamp_ns`` is the
production time. Stats: ``produced``, ``produce_us`` (time from the first to the last record).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from streamer.errors import ConfigError
from streamer.messages import FrameSet, Joints3D, Record
from streamer.runtime.node import Node, Param
from streamer.skeleton import N_JOINTS


def ticker_joints(i: int) -> np.ndarray:
    """The joints of record ``i``: (16, 3) float32, value = i + joint/100 + axis/1000."""
    base = np.arange(N_JOINTS, dtype=np.float64)[:, None] / 100 + np.arange(3)[None, :] / 1000
    return (base + (i % 100000)).astype(np.float32)


def make_record(payload: str, i: int, stamp_ns: int, frame_bytes: int = 300_000) -> Record:
    if payload == "joints":
        return Joints3D(stamp_ns=stamp_ns, frame_index=i, joints=ticker_joints(i),
                        valid=np.ones(N_JOINTS, bool), flags=np.zeros(N_JOINTS, np.uint8),
                        reproj_px=np.zeros(N_JOINTS, np.float32))
    half = max(1, frame_bytes // 2)
    img = bytes([i % 256]) * half
    return FrameSet(stamp_ns=stamp_ns, frame_index=i, cameras=("cam0", "cam1"), encoding="gray8",
                    images=(img, img), stamps_ns=np.array([stamp_ns, stamp_ns], np.int64),
                    sizes=np.array([[half, 1], [half, 1]], np.int32))


def _payload(params: dict[str, Any]) -> str:
    p = params.get("payload", "joints")
    if p not in ("joints", "frames"):
        raise ConfigError(f"ticker: payload = {p!r} is unknown", 'use "joints" or "frames"')
    return p


class Ticker(Node):
    kind = "ticker"
    dynamic_io = True
    params = {
        "count": Param(int, 1000, "number of records to emit (then done)", min=0, max=10**12),
        "rate_hz": Param(float, 0.0, "emission rate; 0 = as fast as possible", min=0.0, max=1e6),
        "payload": Param(str, "joints", "joints (Joints3D) or frames (FrameSet)", choices=("joints", "frames")),
        "frame_bytes": Param(int, 300_000, "total image bytes per FrameSet (payload = frames; over the 64 MiB "
                             "message limit they are refused by the publisher, counted)", min=2, max=1 << 28),
    }

    @classmethod
    def input_specs(cls, params: dict[str, Any]) -> dict:
        return {}

    @classmethod
    def output_specs(cls, params: dict[str, Any]) -> dict[str, type[Record]]:
        return {"out": FrameSet if _payload(params) == "frames" else Joints3D}

    def produce(self):
        payload, n, rate = _payload(self.p), self.p["count"], self.p["rate_hz"]
        t0 = time.monotonic()
        for i in range(n):
            if rate > 0:
                while (wait := t0 + i / rate - time.monotonic()) > 0:
                    time.sleep(min(wait, 0.1))
            yield "out", make_record(payload, i, time.time_ns(), self.p["frame_bytes"])
            self.count("produced")
        self.stats["produce_us"] = int((time.monotonic() - t0) * 1e6)

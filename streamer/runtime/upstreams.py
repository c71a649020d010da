"""Sequence numbers and upstream state of a consumer's inputs (the half of :class:`.inputs.InputSet`
that needs no socket): seq gaps and restarts per input, heartbeats per upstream."""
from __future__ import annotations

import logging
import time
from collections import Counter

from streamer.codec_gen import INT64_MAX
from streamer.messages import Heartbeat
from streamer.runtime.bindings import Binding, Upstream


class UpstreamBook:
    """Mixed into :class:`.inputs.InputSet`, which sets these attributes."""

    bindings: list[Binding]
    upstreams: dict[str, Upstream]
    stats: Counter
    log: logging.Logger
    restarts: list[str]
    _last: dict[str, int]
    _fresh: dict

    def take_restarts(self) -> list[str]:
        out, self.restarts = self.restarts, []
        return out

    def _account(self, b: Binding, seq: int, lost_key: str) -> None:
        last = self._last[b.name]
        self._last[b.name] = seq
        if last >= 0 and seq != last + 1:
            self._seq_jump(b, last, seq, lost_key)

    def _seq_jump(self, b: Binding, last: int, seq: int, lost_key: str) -> None:
        if seq > last + 1:   # a crafted seq may jump by 2⁶³: counters saturate, never overflow
            key = f"{lost_key}{b.name}"
            self.stats[key] = min(self.stats[key] + seq - last - 1, INT64_MAX)
        elif seq <= last:
            self.upstreams[b.upstream].pid_reset = True
            self.upstreams[b.upstream].done = False
            self._restart(b, f"seq went back from {last} to {seq}")

    def _restart(self, b: Binding, why: str) -> None:
        self.stats[f"restart_{b.name}"] += 1
        self.restarts.append(b.name)
        self.log.warning("upstream %r of input %r restarted (%s)", b.upstream, b.name, why)

    def _on_heartbeat(self, up: Upstream, hb: Heartbeat) -> None:
        if up.pid is not None and hb.pid != up.pid and not up.pid_reset:   # (a seq reset already told us)
            for b in self.bindings:
                if b.upstream == up.id and not b.is_heartbeat:
                    self._last[b.name] = -1
                    self._restart(b, f"pid {up.pid} → {hb.pid}")
        up.pid_reset = False
        up.pid, up.state, up.stats = hb.pid, hb.state, dict(hb.stats)
        up.last_seen = time.monotonic()
        up.done = hb.state == "done"
        if up.done:   # a fresh input's messages lost after the last one that arrived: from the sent count
            for b in self.bindings:
                if b.name in self._fresh and b.upstream == up.id:
                    sent = up.stats.get(f"sent_{b.topic.rpartition('/')[2]}", 0)
                    if sent - 1 > self._last[b.name]:
                        self.stats[f"dropped_{b.name}"] += sent - 1 - self._last[b.name]
                        self._last[b.name] = sent - 1


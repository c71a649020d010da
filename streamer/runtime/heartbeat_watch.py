"""Watch nodes' ``<id>/heartbeat`` topics (the launcher's readiness check)."""
from __future__ import annotations

import zmq

from streamer.codec import DecodeError, decode_message
from streamer.messages import Heartbeat
from streamer.runtime import transport
from streamer.runtime.plan import Plan, PlannedNode

NOT_READY = ("starting",)


class HeartbeatWatch:
    """One SUB socket connected to every node in ``nodes``, subscribed to their heartbeats.

    :meth:`ready` returns the ids whose latest heartbeat state is past ``starting`` (ready,
    running, done, stopping); ``states`` holds the last state seen per node.
    """

    def __init__(self, plan: Plan, nodes: list[PlannedNode]):
        curve = transport.security_settings(plan.pipeline)
        self.ctx = zmq.Context()
        self.states: dict[str, str] = {}
        self.socks = []
        try:
            for n in nodes:
                s = transport.connect_node(self.ctx, n.config, n.endpoint, hwm=100, max_msg_bytes=1 << 20,
                                           curve=curve)
                self.socks.append(s)
                s.setsockopt(zmq.RECONNECT_IVL, 50)
                s.setsockopt(zmq.SUBSCRIBE, f"{n.id}/heartbeat".encode())
        except BaseException:
            self.close()                       # no sockets or context left behind
            raise
        self.poller = zmq.Poller()
        for s in self.socks:
            self.poller.register(s, zmq.POLLIN)

    def ready(self, timeout: float = 0.05) -> set[str]:
        """Ids of the nodes that reported a state past ``starting`` within ``timeout`` seconds."""
        out: set[str] = set()
        for s, _ in self.poller.poll(int(timeout * 1000)):
            while True:
                try:
                    frames = s.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                try:
                    topic, _, rec = decode_message(frames)
                except DecodeError:
                    continue
                if isinstance(rec, Heartbeat) and topic == f"{rec.node}/heartbeat":
                    self.states[rec.node] = rec.state
                    if rec.state not in NOT_READY:
                        out.add(rec.node)
        return out

    def close(self) -> None:
        for s in self.socks:
            s.close(0)
        self.ctx.term()

    def __enter__(self) -> HeartbeatWatch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

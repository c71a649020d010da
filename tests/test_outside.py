"""Subscribers from outside the pipeline (a user's program, ``streamer echo``, a monitor) are
not part of its contract: a producer never takes one for its in-pipeline consumer (issue: it
started before the real one was connected and that one lost its first messages), and a slow
or stopped one never slows the producer down, even on a lossless topic (it gets the lossy
public copy, its drops counted ``dropped_public_<output>``)."""
from __future__ import annotations

import json
import signal
import sys
import threading
import time

import pytest
import zmq
from runtime_helpers import REPO, HeartbeatLog, Nodes, write_pipeline

from streamer import subscribe

SINK = [sys.executable, str(REPO / "tests" / "check_sink.py")]
pytestmark = pytest.mark.slow   # real processes


def test_an_outside_subscriber_does_not_stand_in_for_the_real_consumer(run_dir):
    """An outside program subscribes src/out first; the pipeline's `all` consumer starts well
    after src is ready. src must wait for *it*: every message reaches it (main: src counted the
    outside subscriber, started at once and the consumer lost the first messages)."""
    n = 200
    cfg = write_pipeline(run_dir / "p.toml", "outside1", [
        {"id": "src", "kind": "ticker", "params": {"count": n, "rate_hz": 2000.0}},
        {"id": "sink", "kind": "relay", "inputs": {"in": "src/out"}},
    ], done_linger_s=0.3, ready_timeout_s=60.0)
    outside = subscribe(["src/out"], config=cfg, run_dir=run_dir, timeout_s=60, stop_on_done=False)
    try:
        with Nodes(cfg, run_dir) as ns:
            hb = HeartbeatLog(cfg, run_dir, ["src"])
            ns.start("src")
            deadline = time.monotonic() + 30        # src warmed up (ready, or on main already running)
            while getattr(hb.latest.get("src"), "state", "starting") == "starting":
                assert time.monotonic() < deadline, hb.states
                time.sleep(0.02)
            time.sleep(1.0)
            ns.start("sink", SINK)
            codes = ns.wait_all(60)
            hb.close()
            assert codes == {"src": 0, "sink": 0}, {k: p.output()[-2000:] for k, p in ns.procs.items()}
            frames = json.loads((run_dir / "sink.json").read_text())["frames"]
    finally:
        outside.close()
    assert frames == list(range(n))


def test_a_stalled_outside_subscriber_never_slows_a_lossless_topic(run_dir):
    """Two outside programs that stop reading once connected — one subscribed to the recorded
    (lossless) topic, one to everything ("") — and one that reads everything: the producer still finishes, its
    `all` consumer gets every message, the stalled ones' copies are dropped and counted, and
    the reading one sees the public topics but never the pipeline's private lossless copies."""
    n = 3000
    cfg = write_pipeline(run_dir / "p.toml", "outside2", [
        {"id": "src", "kind": "ticker", "params": {"count": n, "rate_hz": 0}},
        {"id": "sink", "kind": "relay", "inputs": {"in": "src/out"}},          # all: lossless
    ], hwm=50, latest_hwm=4, done_linger_s=0.3, ready_timeout_s=30.0)
    ctx = zmq.Context()
    ep = f"ipc://{run_dir}/src.sock"
    stalled = []
    for prefixes in ((b"src/out", b"src/heartbeat"), (b"",)):
        s = ctx.socket(zmq.SUB)
        s.setsockopt(zmq.RCVHWM, 10)
        s.setsockopt(zmq.RCVBUF, 4096)
        s.setsockopt(zmq.LINGER, 0)
        s.connect(ep)
        for p in prefixes:
            s.setsockopt(zmq.SUBSCRIBE, p)
        stalled.append(s)
    reader = ctx.socket(zmq.SUB)
    reader.setsockopt(zmq.LINGER, 0)
    reader.connect(ep)
    reader.setsockopt(zmq.SUBSCRIBE, b"")
    seen: set[bytes] = set()
    stop = threading.Event()

    def read():
        while not stop.is_set():
            if reader.poll(50):
                seen.add(reader.recv_multipart()[0])
    t = threading.Thread(target=read, daemon=True)
    try:
        with Nodes(cfg, run_dir) as ns:
            src = ns.start("src")                   # waits (ready) for its consumer, sink
            deadline = time.monotonic() + 30
            for s in stalled:                       # connected: each reads one heartbeat, then nothing
                assert s.poll(int(1000 * max(0.0, deadline - time.monotonic()))), "no heartbeat from src"
                s.recv_multipart()
            t.start()
            while b"src/heartbeat" not in seen:
                assert time.monotonic() < deadline, "the reading subscriber saw no heartbeat"
                time.sleep(0.02)
            ns.start("sink", SINK)
            assert src.wait(60) == 0, src.output()[-3000:]      # main: blocked for good
            assert ns["sink"].wait(30) == 0, ns["sink"].output()[-2000:]
            frames = json.loads((run_dir / "sink.json").read_text())["frames"]
            st = src.exit_stats()
    finally:
        stop.set()
        if t.is_alive():
            t.join(5)
        for s in [*stalled, reader]:
            s.close(0)
        ctx.term()
    assert frames == list(range(n))
    assert st["sent_out"] == n and st["dropped_public_out"] > 0, st
    assert seen == {b"src/out", b"src/heartbeat"}, seen   # the public topics, never "=src/…"


def test_a_slow_subscriber_whose_producer_exits_ends_and_says_the_end_was_lost(run_dir, monkeypatch, caplog):
    """A subscriber reading slower than the stream: what the producer still held when it exited
    (its `done` heartbeat too) never arrives and no later seq reveals it. It waited for ever;
    now it ends once the producer is gone, with `lost_end_<producer>` counted and one warning."""
    from streamer.runtime import subscribe as sub_mod
    monkeypatch.setattr(sub_mod, "GONE_S", 2.0)
    n = 3000
    cfg = write_pipeline(run_dir / "p.toml", "outside4", [     # 3 s of stream: the subscriber is connected in it
        {"id": "src", "kind": "ticker", "params": {"count": n, "rate_hz": 1000.0}},
        {"id": "sink", "kind": "relay", "inputs": {"in": "src/out"}},
    ], done_linger_s=0.3, ready_timeout_s=60.0)
    slow = subscribe(["src/out"], config=cfg, run_dir=run_dir, hwm=5, timeout_s=30)    # (a bound for the test)
    got = []
    with Nodes(cfg, run_dir) as ns:
        ns.start("sink")
        ns.start("src")
        t = time.monotonic()
        with caplog.at_level("WARNING", logger="streamer.subscribe"):
            for _topic, _header, rec in slow:
                got.append(rec.frame_index)
                time.sleep(0.01)
        assert time.monotonic() - t < 25, "it ended by its timeout only"
        assert ns.wait_all(60) == {"src": 0, "sink": 0}
    assert 0 < len(got) < n and got == sorted(got)
    assert slow.stats["lost_end_src"] == 1
    assert "src went away (no connection for 2 s) without its 'done' reaching this subscriber" in caplog.text


def test_a_subscriber_waits_through_a_pipeline_stopped_by_a_signal(run_dir, monkeypatch):
    """A producer stopped by Ctrl-C (its last state `stopping`) is no end of stream: the pipeline
    may be started again, and the subscriber waits on (until its own timeout here)."""
    from streamer.runtime import subscribe as sub_mod
    monkeypatch.setattr(sub_mod, "GONE_S", 1.0)
    cfg = write_pipeline(run_dir / "p.toml", "outside5", [
        {"id": "src", "kind": "ticker", "params": {"count": 10**6, "rate_hz": 50.0}}], done_linger_s=0.3)
    sub = subscribe(["src/out"], config=cfg, run_dir=run_dir, timeout_s=4.0)
    got = 0
    with Nodes(cfg, run_dir) as ns:
        ns.start("src")
        t = time.monotonic()
        for _ in sub:
            got += 1
            if got == 20:
                ns["src"].signal(signal.SIGINT)
        waited = time.monotonic() - t
        ns.wait_all(30)
    assert got >= 20 and sub.stats["lost_end_src"] == 0
    assert waited >= 4.0            # ended by its timeout, not taken for gone after GONE_S

"""A producer that sends what no streamer node sends (issue 10 cases 1, 2, 6): crafted sequence
numbers, messages over the size limit, a consumer that stops reading. Real processes; every
assertion is about what the edges promise, not about timing."""
from __future__ import annotations

import json
import signal
import sys
import threading
import time

from runtime_helpers import REPO, Nodes, RawPeer, write_pipeline

from nodes.ticker import make_record
from streamer import subscribe

FAST = {"done_linger_s": 0.3, "ready_timeout_s": 8.0}


def _relay_behind_peer(run_dir, record="Joints3D"):
    return write_pipeline(run_dir / "p.toml", "hostile", [
        {"id": "src", "kind": "ticker"},          # played by a RawPeer
        {"id": "relay", "kind": "relay", "params": {"record": record}, "inputs": {"in": "src/out"}},
    ], **FAST)


def _watch(cfg, run_dir, topics):
    got: dict[str, list] = {t: [] for t in topics}
    sub = subscribe(topics, config=cfg, run_dir=run_dir, timeout_s=30)

    def collect():
        for topic, _h, rec in sub:
            got[topic].append(rec)
    t = threading.Thread(target=collect, daemon=True)
    t.start()
    return got, t


def _relay_running(ns, cfg, run_dir, peer):
    """Start the relay behind ``peer``; return once it reads the peer and we read the relay."""
    relay = ns.start("relay")
    got, t = _watch(cfg, run_dir, ["relay/out", "relay/heartbeat"])
    peer.wait_subscribed("src/out")
    while not got["relay/heartbeat"]:   # our own subscriber is connected
        time.sleep(0.01)
    return relay, got, t


def test_crafted_sequence_numbers_are_counted_and_never_crash(run_dir):
    """Case 2: header seq 2⁶⁴−1, 0, 2⁶⁴−1 … overflowed the gap counter, the heartbeat failed to
    encode and the node exited 1 (a crash loop). Now a seq outside int64 is a bad header and
    huge in-range jumps saturate the counters: the node runs on and ends normally."""
    cfg = _relay_behind_peer(run_dir)
    peer = RawPeer(run_dir)
    try:
        with Nodes(cfg, run_dir) as ns:
            relay, got, t = _relay_running(ns, cfg, run_dir, peer)
            k = 0
            for _ in range(3):
                for seq in (2**64 - 1, 0, 2**64 - 1):            # not an int64: refused
                    peer.send_record("out", make_record("joints", k, time.time_ns()), seq)
                    k += 1
            for _ in range(3):
                for seq in (2**63 - 1, 0):                        # int64, but jumps of 2⁶³
                    peer.send_record("out", make_record("joints", k, time.time_ns()), seq)
                    k += 1
            n_hb = len(got["relay/heartbeat"])
            deadline = time.monotonic() + 10
            while len(got["relay/heartbeat"]) < n_hb + 3 and time.monotonic() < deadline:
                time.sleep(0.05)                                  # heartbeats still encode
            assert relay.proc.poll() is None, relay.output()[-3000:]
            peer.done()
            assert relay.wait(15) == 0, relay.output()[-3000:]
            t.join(10)
            assert "Traceback" not in relay.output()
    finally:
        peer.close()
    st = got["relay/heartbeat"][-1].stats
    assert got["relay/heartbeat"][-1].state == "done"
    assert st["bad_header"] == 6, st                  # the six seq = 2⁶⁴−1
    assert st["recv_in"] == 9 and len(got["relay/out"]) == 9
    assert 0 < st["gap_in"] < 2**63 and st["restart_in"] >= 2, st


def test_a_message_over_the_limit_is_counted_and_the_stream_goes_on(run_dir):
    """Case 1: one message over the 64 MiB decode limit made libzmq (MAXMSGSIZE) drop the
    consumer's connection for good: no counter, no log line, the pipeline never ended."""
    cfg = _relay_behind_peer(run_dir)
    peer = RawPeer(run_dir)
    try:
        with Nodes(cfg, run_dir) as ns:
            relay, got, t = _relay_running(ns, cfg, run_dir, peer)
            peer.send_record("out", make_record("joints", 0, time.time_ns()), 0)
            big = make_record("joints", 1, time.time_ns())
            from streamer import codec
            frames = codec.encode_message(peer.wire("src/out"), big, seq=1)
            peer.send([frames[0], frames[1], frames[2] + b"\0" * (70_000_000 - len(frames[2]))])
            peer.wait_subscribed("src/out", n=2, timeout=20)      # the consumer came back by itself
            for i in range(2, 12):
                peer.send_record("out", make_record("joints", i, time.time_ns()), i)
            deadline = time.monotonic() + 15
            while len(got["relay/out"]) < 11 and time.monotonic() < deadline:
                time.sleep(0.05)
            peer.done()
            assert relay.wait(15) == 0, relay.output()[-3000:]
            t.join(10)
            log = relay.output()
    finally:
        peer.close()
    assert [r.frame_index for r in got["relay/out"]] == [0, *range(2, 12)]
    st = got["relay/heartbeat"][-1].stats
    assert st["bad_cut_oversize"] == 1 and st["recv_in"] == 11 and st["gap_in"] == 1, st
    assert log.count("was cut by libzmq: a message over the 67108864-byte limit") == 1


def test_a_node_never_sends_a_record_its_consumers_cannot_take(run_dir):
    """The producer side of case 1 (ticker frame_bytes = 70 MB → relay): refused at the
    publisher, counted and logged; the consumer sees the end of the stream and exits 0."""
    cfg = write_pipeline(run_dir / "p.toml", "big", [
        {"id": "src", "kind": "ticker", "params": {"payload": "frames", "frame_bytes": 70_000_000, "count": 3}},
        {"id": "relay", "kind": "relay", "params": {"record": "FrameSet"}, "inputs": {"in": "src/out"}},
    ], **FAST)
    with Nodes(cfg, run_dir) as ns:
        ns.start("relay")
        ns.start("src")
        assert ns.wait_all(40) == {"relay": 0, "src": 0}, {k: p.output()[-2000:] for k, p in ns.procs.items()}
        src, relay = ns["src"].exit_stats(), ns["relay"].exit_stats()
        assert "over the 67108864-byte message limit" in ns["src"].output()
    assert src["dropped_oversize_out"] == 3 and "sent_out" not in src, src
    assert "recv_in" not in relay and not any(k.startswith(("bad_", "gap_")) for k in relay), relay


def test_a_stopped_latest_consumer_never_holds_back_a_recorded_stream(run_dir):
    """Case 6, the shape of configs/live-*.toml (recorder `all` + pose `latest` on the camera's
    frames): with a `latest` reader that does not read at all (SIGSTOP), the producer still
    finishes and the `all` reader gets every message in order (main: the producer blocked as
    soon as the stopped reader's pipe was full, for good)."""
    n = 3000
    cfg = write_pipeline(run_dir / "p.toml", "shadow", [
        {"id": "src", "kind": "ticker", "params": {"count": n, "rate_hz": 1000.0}},
        {"id": "rec", "kind": "relay", "inputs": {"in": "src/out"}},                        # all
        {"id": "slow", "kind": "relay", "params": {"policy": "latest"}, "inputs": {"in": "src/out"}},
    ], hwm=50, **FAST)
    with Nodes(cfg, run_dir) as ns:
        ns.start("rec", [sys.executable, str(REPO / "tests" / "check_sink.py")])
        slow = ns.start("slow")
        got, _t = _watch(cfg, run_dir, ["slow/heartbeat"])
        src = ns.start("src")
        deadline = time.monotonic() + 30
        while not any(h.stats.get("recv_in") for h in got["slow/heartbeat"]) and time.monotonic() < deadline:
            time.sleep(0.01)
        slow.signal(signal.SIGSTOP)                  # connected, reading, then not at all
        try:                                         # the whole stream reaches the `all` reader
            assert ns["rec"].wait(60) == 0, ns["rec"].output()[-2000:] + src.output()[-2000:]
        finally:
            slow.signal(signal.SIGCONT)
        # the producer repeats `done` until the thawed reader has seen it (its copies of the
        # heartbeat may have been dropped while it was frozen), then both end normally
        assert slow.wait(30) == 0, slow.output()[-2000:]
        assert src.wait(30) == 0, src.output()[-2000:]
        frames = json.loads((run_dir / "rec.json").read_text())["frames"]
        st = src.exit_stats()
    assert frames == list(range(n))
    assert st["sent_out"] == n and st["dropped_public_out"] > 0, st   # the stopped reader's public copies were dropped

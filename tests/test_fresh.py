"""Policy ``fresh``: every message in order unless it waited longer than ``max_lag_ms``; each
drop counted. The queue alone, an InputSet behind a raw publisher on a clock of the test's
own (which messages are stale is then exact), and real processes (a slow consumer that
catches up instead of skipping, and one that must drop)."""
from __future__ import annotations

import json
import sys
import time
from collections import Counter

import pytest
import zmq
from runtime_helpers import REPO, Nodes, RawPeer, write_pipeline

from nodes.ticker import make_record
from streamer import codec
from streamer.runtime.bindings import Binding
from streamer.runtime.fresh import FreshQueue
from streamer.runtime.inputs import InputSet

MS = 1_000_000


def test_queue_delivers_in_order_and_drops_only_what_waited_too_long():
    st = Counter()
    q = FreshQueue("in", max_lag_ms=10.0, cap=100, stats=st)
    for i in range(20):
        q.push(i * MS, i)                       # published at i ms
    # at 15 ms: 0..4 waited > 10 ms; 5 waited exactly 10 ms (within the budget)
    assert q.pop(15 * MS) == 5 and st["dropped_stale_in"] == 5
    assert [q.pop(15 * MS) for _ in range(14)] == list(range(6, 20))
    assert q.pop(15 * MS) is None and len(q) == 0 and st["dropped_stale_in"] == 5
    q.push(100 * MS, "a")
    assert q.pop(95 * MS) == "a"                # published "after" now (clock skew): age 0, fresh
    assert st["dropped_in"] == 0


def test_queue_full_drops_the_oldest_and_counts_it():
    st = Counter()
    q = FreshQueue("in", max_lag_ms=1e6, cap=3, stats=st)
    for i in range(5):
        q.push(0, i)
    assert st["dropped_in"] == 2 and [q.pop(0) for _ in range(3)] == [2, 3, 4]


def test_inputset_fresh_edge_drops_exactly_the_stale_and_counts_every_loss(run_dir):
    """Messages published (header sent_ns) at 0..99 ms, the consumer's clock at 70 ms, budget
    10 ms: 0..59 are stale whenever they arrive; seq 80 never sent (lost upstream)."""
    peer = RawPeer(run_dir)
    ctx = zmq.Context()
    base = time.time_ns()
    st = Counter()
    ins = InputSet(ctx, [Binding("in", "src/out", "fresh", None, "src", max_lag_ms=10.0)],
                   {"src": f"ipc://{run_dir}/src.sock"}, stats=st, hwm_fresh=1000, clock_ns=lambda: base + 70 * MS)
    try:
        ins.subscribe_data()
        deadline = time.monotonic() + 15
        want = b"\x01src/out"                    # the public topic: a fresh input reads the lossy copy
        while want not in peer.subs:
            assert time.monotonic() < deadline, peer.subs
            if peer.sock.poll(50):
                peer.subs.append(peer.sock.recv())
        for i in range(100):
            if i != 80:
                peer.send(codec.encode_message("src/out", make_record("joints", i, base), seq=i,
                                               sent_ns=base + i * MS))
        got = []
        while len(got) < 39 and time.monotonic() < deadline:
            got += [rec.frame_index for _b, _h, rec in ins.poll(50)]
        for _ in range(5):                       # nothing more comes
            got += [rec.frame_index for _b, _h, rec in ins.poll(20)]
    finally:
        ins.close()
        ctx.term()
        peer.close()
    assert got == [i for i in range(60, 100) if i != 80]
    assert st["dropped_stale_in"] == 60 and st["dropped_in"] == 1 and st["recv_in"] == 39


FAST = {"done_linger_s": 0.3, "ready_timeout_s": 20.0}


def _run(run_dir, n, delay_ms, max_lag_ms, rate_hz, recorded):
    nodes = [{"id": "src", "kind": "ticker", "params": {"count": n, "rate_hz": rate_hz}},
             {"id": "slow", "kind": "relay", "params": {"policy": "fresh", "max_lag_ms": max_lag_ms,
                                                        "delay_ms": delay_ms}, "inputs": {"in": "src/out"}}]
    nodes.append({"id": "sink", "kind": "relay", "inputs": {"in": "slow/out"}})         # what slow delivered
    if recorded:
        nodes.append({"id": "rec", "kind": "relay", "inputs": {"in": "src/out"}})      # all
    cfg = write_pipeline(run_dir / "p.toml", "fresh", nodes, fresh_hwm=1000, **FAST)
    sink = [sys.executable, str(REPO / "tests" / "check_sink.py")]
    with Nodes(cfg, run_dir) as ns:
        ns.start("sink", sink)
        ns.start("slow")
        if recorded:
            ns.start("rec", sink)
        ns.start("src")
        codes = ns.wait_all(60)
        assert set(codes.values()) == {0}, {k: p.output()[-2000:] for k, p in ns.procs.items()}
        got = json.loads((run_dir / "sink.json").read_text())["frames"]
        rec = json.loads((run_dir / "rec.json").read_text())["frames"] if recorded else None
        return got, ns["slow"].exit_stats(), ns["src"].exit_stats(), rec


@pytest.mark.slow
def test_a_slow_fresh_consumer_catches_up_instead_of_skipping(run_dir):
    """A consumer 3x slower than its producer for 0.5 s, budget far above the backlog: every
    message, in order (a latest edge would keep about one in three), and the producer, also
    recorded losslessly, never waited for it."""
    n = 500
    got, slow, src, rec = _run(run_dir, n, delay_ms=3.0, max_lag_ms=60_000.0, rate_hz=1000.0, recorded=True)
    assert got == list(range(n)) and rec == list(range(n))
    assert slow["recv_in"] == n and "dropped_stale_in" not in slow and "dropped_in" not in slow
    assert src.get("dropped_public_out", 0) == 0


@pytest.mark.slow
def test_a_fresh_consumer_that_cannot_keep_up_counts_every_drop(run_dir):
    """20 ms per message against 1 kHz with a 30 ms budget: most messages go stale. What was
    delivered is in order, and every message is delivered or counted dropped (stale, or lost
    before arriving)."""
    n = 600
    got, slow, src, _ = _run(run_dir, n, delay_ms=20.0, max_lag_ms=30.0, rate_hz=1000.0, recorded=False)
    assert got == sorted(got) and len(set(got)) == len(got) and 0 < len(got) < n
    assert slow["dropped_stale_in"] > 0
    assert slow["recv_in"] + slow["dropped_stale_in"] + slow.get("dropped_in", 0) == n, slow
    assert "send_blocked" not in src   # the producer never waited

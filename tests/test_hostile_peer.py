"""A producer that sends what no streamer node sends (issue 10 cases 1, 2, 6): crafted sequence
numbers, messages over the size limit, a consumer that stops reading. Real processes; every
assertion is about what the edges promise, not about timing."""
from __future__ import annotations

import shutil
import threading
import time

import pytest
from runtime_helpers import Nodes, RawPeer, short_run_dir, write_pipeline

from nodes.ticker import make_record
from streamer import subscribe

FAST = {"done_linger_s": 0.3, "ready_timeout_s": 8.0}


@pytest.fixture
def run_dir():
    d = short_run_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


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


def test_crafted_sequence_numbers_are_counted_and_never_crash(run_dir):
    """Case 2: header seq 2⁶⁴−1, 0, 2⁶⁴−1 … overflowed the gap counter, the heartbeat failed to
    encode and the node exited 1 (a crash loop). Now a seq outside int64 is a bad header and
    huge in-range jumps saturate the counters: the node runs on and ends normally."""
    cfg = _relay_behind_peer(run_dir)
    peer = RawPeer(run_dir)
    try:
        with Nodes(cfg, run_dir) as ns:
            relay = ns.start("relay")
            got, t = _watch(cfg, run_dir, ["relay/out", "relay/heartbeat"])
            peer.wait_subscribed("src/out")
            while not got["relay/heartbeat"]:
                time.sleep(0.01)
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

"""The runner over real processes and sockets: lossless chains, latest policy, end of stream,
upstream restarts, signals, exit codes."""
from __future__ import annotations

import json
import signal
import sys
import threading
import time

import pytest
from runtime_helpers import REPO, HeartbeatLog, Nodes, write_pipeline

from nodes import KINDS

SINK = [sys.executable, str(REPO / "tests" / "check_sink.py")]
FAST = {"done_linger_s": 0.3, "ready_timeout_s": 8.0}
pytestmark = pytest.mark.slow   # real processes (-m "not slow" skips them)


def test_chain_all_delivers_every_message_in_order_under_backpressure(run_dir):
    # ticker → relay → relay (slowish) → sink, 4 processes, small HWMs so backpressure happens.
    n = 3000
    cfg = write_pipeline(run_dir / "p.toml", "chain", [
        {"id": "src", "kind": "ticker", "params": {"count": n, "rate_hz": 0}},
        {"id": "r1", "kind": "relay", "inputs": {"in": "src/out"}},
        {"id": "r2", "kind": "relay", "params": {"delay_ms": 0.2}, "inputs": {"in": "r1/out"}},
        {"id": "sink", "kind": "relay", "inputs": {"in": "r2/out"}},
    ], hwm=20, **FAST)
    with Nodes(cfg, run_dir) as ns:
        ns.start("sink", SINK)
        ns.start("r2")
        ns.start("r1")
        ns.start("src")
        codes = ns.wait_all(14)
        assert codes == {"sink": 0, "r2": 0, "r1": 0, "src": 0}, {k: p.output()[-2000:] for k, p in ns.procs.items()}
        got = json.loads((run_dir / "sink.json").read_text())
        assert got["frames"] == list(range(n))
        assert got["payload_ok"] == n
        st = {k: ns[k].exit_stats() for k in ("src", "r1", "r2", "sink")}
    assert st["src"]["sent_out"] == n and st["r1"]["recv_in"] == n and st["r2"]["sent_out"] == n
    assert st["sink"]["recv_in"] == n
    for k in ("r1", "r2", "sink"):
        assert st[k].get("gap_in", 0) == 0 and not any(s.startswith("bad_") for s in st[k])
    # the fast producers were held back by the slow r2 instead of dropping
    assert st["src"].get("send_blocked", 0) + st["r1"].get("send_blocked", 0) > 0


def _latest_run(run_dir, slow: bool, n: int, rate: float):
    nodes = [{"id": "src", "kind": "ticker", "params": {"count": n, "rate_hz": rate}}]
    if slow:
        nodes += [{"id": "slow", "kind": "relay", "params": {"policy": "latest", "delay_ms": 50.0},
                   "inputs": {"in": "src/out"}},
                  {"id": "sink", "kind": "relay", "inputs": {"in": "slow/out"}}]
    cfg = write_pipeline(run_dir / f"p{int(slow)}.toml", f"latest{int(slow)}", nodes, **FAST)
    with Nodes(cfg, run_dir) as ns:
        hb = HeartbeatLog(cfg, run_dir, ["slow"]) if slow else None
        if slow:
            ns.start("sink", SINK)
            ns.start("slow")
        ns.start("src")
        codes = ns.wait_all(14)
        if hb:
            hb.close()
        assert set(codes.values()) == {0}, {k: p.output()[-2000:] for k, p in ns.procs.items()}
        src = ns["src"].exit_stats()
        if not slow:
            return src, None, None, None
        got = json.loads((run_dir / "sink.json").read_text())
        return src, ns["slow"].exit_stats(), got, hb.latest["slow"]


def test_latest_slow_consumer_does_not_slow_producer_and_counts_its_drops(run_dir):
    n, rate = 1500, 1000.0
    alone, _, _, _ = _latest_run(run_dir, False, n, rate)
    run_dir.mkdir(exist_ok=True)
    src, slow, got, last_hb = _latest_run(run_dir, True, n, rate)
    ratio = src["produce_us"] / alone["produce_us"]
    print(f"producer {alone['produce_us']} µs alone, {src['produce_us']} µs with the slow consumer; "
          f"consumer got {len(got['frames'])}, last {got['frames'][-1]}, dropped_in {slow['dropped_in']}")
    # the producer never waited for the slow consumer (a timing ratio would be flaky on a loaded
    # machine; tools/bench_transport.py measures it)
    assert "send_blocked" not in src and "send_blocked" not in alone, src
    assert ratio > 0
    frames = got["frames"]
    # ~1.5 s at 50 ms per record: a few dozen records, in order. What a latest edge promises is
    # the newest message *queued* when the consumer looks, not the stream's last one (a full
    # queue drops the newest; on a loaded machine the last ones can be lost): no assertion on it
    assert 1 <= len(frames) < n / 2
    assert frames == sorted(frames)
    assert got["payload_ok"] == len(frames)
    assert slow["recv_in"] == len(frames)
    # every message between the first and the last delivered one was delivered or counted dropped
    assert slow["dropped_in"] == frames[-1] - frames[0] + 1 - len(frames)
    assert last_hb.state == "done" and last_hb.stats["dropped_in"] == slow["dropped_in"]


def test_upstream_restart_is_detected_once(run_dir):
    def config(count, rate):
        return write_pipeline(run_dir / "p.toml", "restart", [
            {"id": "src", "kind": "ticker", "params": {"count": count, "rate_hz": rate}},
            {"id": "sink", "kind": "relay", "inputs": {"in": "src/out"}},
        ], **FAST)
    cfg = config(100000, 200.0)
    with Nodes(cfg, run_dir) as ns:
        hb = HeartbeatLog(cfg, run_dir, ["src"])
        ns.start("sink", SINK)
        ns.start("src")
        hb.wait_state("src", "running")
        time.sleep(0.5)
        ns["src"].signal(signal.SIGTERM)
        assert ns["src"].wait(5) == 143
        assert hb.states["src"][-1] == "stopping"
        hb.close()
        # a new src process (a restart by the launcher) with a short finite stream
        config(50, 0.0)
        ns.start("src")
        assert ns.wait_all(12) == {"sink": 0, "src": 0}, ns["sink"].output()[-2000:]
        got = json.loads((run_dir / "sink.json").read_text())
        st = ns["sink"].exit_stats()
    assert got["restarts"] == ["in"] and st["restart_in"] == 1
    assert got["frames"][-50:] == list(range(50))  # the restarted stream is delivered from 0
    assert got["frames"][0] == 0 and got["frames"][:-50] == list(range(len(got["frames"]) - 50))


def test_sigint_stops_a_stage_gracefully_with_code_130(run_dir):
    cfg = write_pipeline(run_dir / "p.toml", "sigint", [
        {"id": "src", "kind": "ticker", "params": {"count": 100000, "rate_hz": 100}},
        {"id": "sink", "kind": "relay", "inputs": {"in": "src/out"}},
    ], **FAST)
    with Nodes(cfg, run_dir) as ns:
        hb = HeartbeatLog(cfg, run_dir, ["sink", "src"])
        ns.start("sink", SINK)
        ns.start("src")
        hb.wait_state("src", "running")
        hb.wait_state("sink", "running")
        time.sleep(0.2)
        ns["sink"].signal(signal.SIGINT)
        assert ns["sink"].wait(5) == 130
        ns["src"].signal(signal.SIGINT)
        assert ns["src"].wait(5) == 130
        hb.close()
        order = ["starting", "ready", "running", "stopping"]
        seen = [order.index(s) for s in hb.states["sink"]]  # the listener may join late
        assert seen == sorted(seen) and hb.states["sink"][-2:] == ["running", "stopping"]
        got = json.loads((run_dir / "sink.json").read_text())  # flush() ran on stop
    assert got["frames"] == list(range(len(got["frames"]))) and got["frames"]


def test_in_process_run_node_counts_on_input_errors_and_keeps_going(run_dir):
    from nodes.relay import Relay
    from streamer.config import load_pipeline
    from streamer.runtime.runner import NodeRunner, run_node

    class Flaky(Relay):
        def on_input(self, name, record):
            if record.frame_index % 10 == 3:
                raise ValueError("bad luck")
            yield "out", record

    cfg = write_pipeline(run_dir / "p.toml", "inproc", [
        {"id": "src", "kind": "ticker", "params": {"count": 200, "rate_hz": 0}},
        {"id": "mid", "kind": "relay", "inputs": {"in": "src/out"}},
        {"id": "end", "kind": "relay", "inputs": {"in": "mid/out"}},
    ], **FAST)
    pl = load_pipeline(cfg)
    codes, stops = {}, threading.Event()

    class Count(Relay):
        seen: list[int] = []

        def on_input(self, name, record):
            Count.seen.append(record.frame_index)
            return ()

    runners = {}

    def go(node_id, cls=None):
        if node_id == "mid":  # keep the runner to look at its stats
            r = runners[node_id] = NodeRunner(pl, node_id, run_dir, KINDS, stops, cls)
            codes[node_id] = r.run()
        else:
            codes[node_id] = run_node(pl, node_id, run_dir, stops, kinds=KINDS, node_class=cls)

    ts = [threading.Thread(target=go, args=a) for a in (("end", Count), ("mid", Flaky), ("src",))]
    for t in ts:
        t.start()
    for t in ts:
        t.join(15)
    assert codes == {"end": 0, "mid": 0, "src": 0}
    assert Count.seen == [i for i in range(200) if i % 10 != 3]
    assert runners["mid"].stats["error_on_input"] == 20 and runners["mid"].stats["sent_out"] == 180


def test_stop_event_stops_a_source(run_dir):
    from streamer.config import load_pipeline
    from streamer.runtime.runner import run_node
    cfg = write_pipeline(run_dir / "p.toml", "stopev", [
        {"id": "src", "kind": "ticker", "params": {"count": 10**9, "rate_hz": 50}}], **FAST)
    stop = threading.Event()
    threading.Timer(0.5, stop.set).start()
    t0 = time.monotonic()
    assert run_node(load_pipeline(cfg), "src", run_dir, stop, kinds=KINDS) == 0
    assert time.monotonic() - t0 < 5


def test_config_errors_exit_2_with_one_line(run_dir):
    cfg = write_pipeline(run_dir / "p.toml", "bad", [
        {"id": "src", "kind": "ticker", "params": {"count": 10}, "endpoint": "tcp://0.0.0.0:47999"},
        {"id": "r", "kind": "relay", "params": {"record": "Nope"}, "inputs": {"in": "src/out"}},
    ], **FAST)
    with Nodes(cfg, run_dir) as ns:
        ns.start("src")
        ns.start("r")
        assert ns.wait_all(10) == {"src": 2, "r": 2}
        assert "reachable from other machines" in ns["src"].output()
        assert "Traceback" not in ns["src"].output()
        assert "'Nope' is unknown: use one of" in ns["r"].output()


def test_exit_codes_of_failing_sources(run_dir):
    from nodes.ticker import Ticker
    from streamer.config import load_pipeline
    from streamer.errors import CaptureError
    from streamer.runtime.runner import run_node

    class Crashing(Ticker):
        def produce(self):
            yield from super().produce()
            raise RuntimeError("boom")

    class Gone(Ticker):
        def produce(self):
            raise CaptureError("camera 0 disappeared")
            yield

    class BadOpen(Ticker):
        def open(self):
            raise CaptureError("no camera at /dev/video0", "plug it in")

    pl = load_pipeline(write_pipeline(run_dir / "p.toml", "codes", [
        {"id": "src", "kind": "ticker", "params": {"count": 3}}], **FAST))
    assert run_node(pl, "src", run_dir, kinds=KINDS, node_class=Crashing) == 1
    assert run_node(pl, "src", run_dir, kinds=KINDS, node_class=Gone) == 1
    assert run_node(pl, "src", run_dir, kinds=KINDS, node_class=BadOpen) == 2
    assert run_node(pl, "src", run_dir, kinds=KINDS, node_class=Ticker) == 0

"""10,000 malformed messages from a raw pyzmq peer, interleaved with good ones, into a running
relay: it keeps running, forwards every good message, counts every bad one, memory stays flat."""
from __future__ import annotations

import random
import struct
import threading
import time
from collections import Counter

import msgpack
import numpy as np
import zmq
from runtime_helpers import Nodes, rss_kb, short_run_dir, write_pipeline

from nodes.ticker import make_record, ticker_joints
from streamer import codec, subscribe
from streamer.messages import Heartbeat, LimbSegment

TOPIC = b"=src/out"   # the relay reads the lossless wire name of src/out (bindings.lossless_topic)


def _good(i: int) -> list[bytes]:
    return codec.encode_message("=src/out", make_record("joints", i, time.time_ns()), seq=i)


def _bad_messages(rng: random.Random, n: int) -> list[tuple[str, list[bytes]]]:
    """``n`` malformed messages on the relay's input topic, each with its expected reason."""
    good = _good(0)
    hdr = msgpack.unpackb(good[1])
    body = msgpack.unpackb(good[2], raw=False)
    seg = LimbSegment(stamp_ns=1, limb="left_arm", seg_index=0, start_frame=0, end_frame=1, start_ns=0,
                      end_ns=1, primitive=-1, residual=0.0, plane=np.zeros(4, np.float32),
                      features=np.zeros(4, np.float32), descriptor=np.zeros(0, np.float32))

    def h(**kw):
        return msgpack.packb({**hdr, "seq": 10**6, **kw})

    def b(**kw):
        return msgpack.packb({**body, **kw}, use_bin_type=True)

    def ext(dtype: str, shape: tuple[int, ...], payload: bytes = b"") -> msgpack.ExtType:
        dt = dtype.encode()
        return msgpack.ExtType(1, struct.pack(f"<B{len(dt)}sB{len(shape)}I", len(dt), dt, len(shape), *shape) + payload)

    makers = {
        "frames": lambda: [TOPIC] * rng.choice([1, 2, 4, 5]),
        "msgpack": lambda: [TOPIC, b"\xc1" + rng.randbytes(rng.randint(0, 30)), good[2]],
        "header": lambda: [TOPIC, msgpack.packb([1, 2, 3]), good[2]],
        "envelope": lambda: [TOPIC, h(v=2), good[2]],
        "type": lambda: [TOPIC, h(type="NoSuchRecord"), good[2]],
        "version": lambda: [TOPIC, h(tv=99), good[2]],
        "field": lambda: [TOPIC, h(), b(joints="not an array")],
        "fields": lambda: [TOPIC, h(), msgpack.packb({k: v for k, v in body.items() if k != "valid"}, use_bin_type=True)],
        "oversize": lambda: [TOPIC, h(), b(joints=ext("<f4", (100000, 100000, 3)))],
        "dtype": lambda: [TOPIC, h(), b(joints=ext("|O", (16, 3), b"\0" * 48))],
        "ndarray": lambda: [TOPIC, h(), b(joints=ext("<f4", (16, 3), b"\0" * 7))],
        "body": lambda: [TOPIC, h(), msgpack.packb([1, 2])],
        "wrongtype": lambda: codec.encode_message("=src/out", seg, seq=10**6),
        "random": lambda: [TOPIC, rng.randbytes(rng.randint(1, 64)), rng.randbytes(rng.randint(0, 256))],
    }
    names = sorted(makers)
    return [(name, makers[name]()) for name in (rng.choice(names) for _ in range(n))]


def test_malformed_inputs_are_counted_and_never_crash():
    run_dir = short_run_dir()
    n_bad, n_good = 10_000, 1000
    cfg = write_pipeline(run_dir / "p.toml", "fuzz", [
        {"id": "src", "kind": "ticker"},          # played by the raw zmq peer below
        {"id": "relay", "kind": "relay", "inputs": {"in": "src/out"}},
    ], done_linger_s=0.3)
    rng = random.Random(7)
    bad = _bad_messages(rng, n_bad)
    ctx = zmq.Context()
    peer = ctx.socket(zmq.XPUB)
    peer.setsockopt(zmq.XPUB_NODROP, 1)
    peer.setsockopt(zmq.SNDHWM, 100_000)
    peer.setsockopt(zmq.LINGER, 1000)
    peer.bind(f"ipc://{run_dir}/src.sock")
    out, hbs = [], []
    try:
        with Nodes(cfg, run_dir) as ns:
            relay = ns.start("relay")
            sub = subscribe(["relay/out", "relay/heartbeat"], config=cfg, run_dir=run_dir, timeout_s=20)

            def collect():
                for topic, _h, rec in sub:
                    (out if topic == "relay/out" else hbs).append(rec)
            t = threading.Thread(target=collect)
            t.start()
            deadline = time.monotonic() + 10
            subs = set()
            while b"\x01=src/out" not in subs and time.monotonic() < deadline:
                if peer.poll(100):
                    subs.add(peer.recv())
            assert b"\x01=src/out" in subs, "relay never subscribed"
            while not hbs and time.monotonic() < deadline:  # our subscriber is connected
                time.sleep(0.01)
            time.sleep(0.1)
            rss0 = rss_kb(relay.pid)
            good_at = set(rng.sample(range(n_bad + n_good), n_good))
            i_good = i_bad = 0
            for k in range(n_bad + n_good):
                if k in good_at:
                    peer.send_multipart(_good(i_good))
                    i_good += 1
                else:
                    peer.send_multipart(bad[i_bad][1])
                    i_bad += 1
                if k % 500 == 0:
                    peer.send_multipart([b"=src/outX", b"junk", b"ignored: longer topic"])
                    assert relay.proc.poll() is None, relay.output()[-2000:]
            peer.send_multipart([b"=src/heartbeat", b"\x93", b""])  # a bad heartbeat is counted too
            time.sleep(0.3)
            rss1 = rss_kb(relay.pid)
            done = Heartbeat(stamp_ns=time.time_ns(), node="src", state="done", pid=1, stats={})
            peer.send_multipart(codec.encode_message("=src/heartbeat", done, seq=0))
            assert relay.wait(10) == 0, relay.output()[-3000:]
            t.join(10)
            log = relay.output()
    finally:
        peer.close()
        ctx.term()
    assert [r.frame_index for r in out] == list(range(n_good))
    assert all(np.array_equal(r.joints, ticker_joints(r.frame_index)) for r in out)
    final = hbs[-1]
    print("relay stats", final.stats, "rss KB", rss0, rss1)
    assert final.state == "done"
    st = final.stats
    expect = Counter(name for name, _ in bad)
    for reason in expect.keys() - {"random"}:
        assert st.get(f"bad_{reason}", 0) >= expect[reason], (reason, st)
    n_counted = sum(v for k, v in st.items() if k.startswith("bad_"))
    assert n_counted == n_bad + 1, st
    assert st["recv_in"] == n_good and st["sent_out"] == n_good and st.get("gap_in", 0) == 0
    assert st.get("restart_in", 0) == 0
    assert rss1 - rss0 < 30_000, (rss0, rss1)   # KB: bounded, no accumulation
    # rate-limited logging: far fewer lines than bad messages
    assert 0 < log.count("dropped a bad message") < 100

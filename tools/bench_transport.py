"""Per-hop latency of streamer's transport path against raw pyzmq, over ipc, in one run.

Ours: ``Publisher.send`` (encode header + body, XPUB NODROP send — exactly what the runner does)
→ ``InputSet.poll`` (SUB recv, exact-topic check, strict header + body decode, seq accounting).
Raw: a plain PUB → SUB of the same bytes (the bodies of the same pool of records, pre-encoded;
a 16-byte stamp instead of our header), no decoding: both sides read their payload from the
same memory, not one hot buffer for raw and a pool for ours. Both pairs run between the same two processes, messages interleaved
one by one (ours, raw, ours, raw …, paced so nothing queues), so machine noise hits both alike.
Latency = receive time − send time (CLOCK_REALTIME, same machine). Percentiles are computed
per round; the medians over rounds are reported.

    python tools/bench_transport.py [--rounds 5] [--per-round 300]

The last line reads ``frame_p50_ratio: X frame_p99_ratio: Y joints_p50_ratio: Z joints_p99_ratio: W``
(ours / raw; targets: p50 ≤ 1.5, p99 ≤ 2).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
import zmq

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from nodes.ticker import make_record
from streamer import codec
from streamer.runtime import transport
from streamer.runtime.bindings import Binding
from streamer.runtime.inputs import InputSet
from streamer.runtime.publisher import Publisher

KINDS = {"frame": ("bench/frames", "frames"), "joints": ("bench/joints", "joints")}
STAMP = struct.Struct("<qii")  # send time ns, kind (0 frame / 1 joints), index


def consumer(run_dir: Path, path: str) -> None:
    """One consumer process per path, each receiving the way its side normally does."""
    ctx = zmq.Context()
    back = ctx.socket(zmq.PUSH)
    back.connect(f"ipc://{run_dir}/back.sock")
    out: dict[str, list[tuple[int, float]]] = {k: [] for k in KINDS}
    said_ready = False
    if path == "ours":  # exactly the runner's receive path: InputSet.poll with a timeout
        ours = InputSet(ctx, [Binding(k, t, "all", None, "bench") for k, (t, _) in KINDS.items()],
                        {"bench": f"ipc://{run_dir}/ours.sock"}, hwm_all=1000)
        ours.subscribe_data()
        while True:
            for b, h, rec in ours.poll(100):
                now = time.time_ns()
                if rec.frame_index >= 0:
                    out[b.name].append((rec.frame_index, (now - h["sent_ns"]) / 1e3))
                elif rec.frame_index == -2:
                    back.send(json.dumps({"path": path, "out": out}).encode())
                    ours.close()
                    back.close(1000)
                    ctx.term()
                    return
                elif not said_ready:
                    said_ready = True
                    back.send(b"ready ours")
    raw = ctx.socket(zmq.SUB)
    raw.setsockopt(zmq.RCVHWM, 1000)
    raw.connect(f"ipc://{run_dir}/raw.sock")
    raw.setsockopt(zmq.SUBSCRIBE, b"raw/")
    while True:
        f = raw.recv_multipart()
        now = time.time_ns()
        t, kind, i = STAMP.unpack(f[1])
        if i >= 0:
            out["frame" if kind == 0 else "joints"].append((i, (now - t) / 1e3))
        elif i == -2:
            break
        elif not said_ready:
            said_ready = True
            back.send(b"ready raw")
    back.send(json.dumps({"path": path, "out": out}).encode())
    raw.close(0)
    back.close(1000)
    ctx.term()


def producer(rounds: int, per_round: int) -> dict[str, dict[str, float]]:
    run_dir = Path(tempfile.mkdtemp(prefix="stb-", dir="/tmp"))
    ctx = zmq.Context()
    back = ctx.socket(zmq.PULL)
    back.bind(f"ipc://{run_dir}/back.sock")
    stats: Counter = Counter()
    pub = Publisher(transport.bind_xpub(ctx, f"ipc://{run_dir}/ours.sock", lossless=True, hwm=1000, curve=None),
                    nodrop=True, lossless_topics={t for t, _ in KINDS.values()}, stats=stats)
    raw = ctx.socket(zmq.PUB)
    raw.setsockopt(zmq.SNDHWM, 1000)
    raw.bind(f"ipc://{run_dir}/raw.sock")
    children = [subprocess.Popen([sys.executable, __file__, "--consumer", str(run_dir), "--path", p])
                for p in ("ours", "raw")]
    recs = {k: make_record(p, -1, time.time_ns()) for k, (_, p) in KINDS.items()}
    bodies = {k: codec.encode_body(r) for k, r in recs.items()}
    raw_topic = {k: ("raw/" + t.split("/")[1]).encode() for k, (t, _) in KINDS.items()}
    assert not pub.wait_for({t: 1 for t, _ in KINDS.values()}, 20.0), "consumer never subscribed"
    ready: set[bytes] = set()
    while len(ready) < 2:  # hello on both paths until both consumers have seen one
        for k, (t, _) in KINDS.items():
            pub.send(t, recs[k])
            raw.send_multipart([raw_topic[k], STAMP.pack(time.time_ns(), 0, -1), bodies[k]])
        if back.poll(20):
            ready.add(back.recv())
    n = rounds * per_round
    for kind_i, (k, (t, payload)) in enumerate(KINDS.items()):
        gap = 0.0015 if k == "frame" else 0.0008
        pool = [make_record(payload, i, time.time_ns()) for i in range(min(n, 50))]
        raw_pool = [codec.encode_body(r) for r in pool]  # raw sends these same bytes, pre-encoded
        for i in range(n):
            rec = pool[i % len(pool)].replace(frame_index=i)
            pub.send(t, rec)
            time.sleep(gap)
            raw.send_multipart([raw_topic[k], STAMP.pack(time.time_ns(), kind_i, i), raw_pool[i % len(pool)]])
            time.sleep(gap)
    raw.send_multipart([b"raw/end", STAMP.pack(0, 0, -2), b""])
    pub.send(KINDS["joints"][0], recs["joints"].replace(frame_index=-2))
    res = {}
    for _ in children:
        got = json.loads(back.recv())
        res[got["path"]] = got["out"]
    for c in children:
        c.wait(30)
    pub.close(0)
    raw.close(0)
    back.close(0)
    ctx.term()
    shutil.rmtree(run_dir, ignore_errors=True)
    out: dict[str, dict[str, float]] = {}
    for k in KINDS:
        per = {p: [[] for _ in range(rounds)] for p in ("ours", "raw")}
        for p in per:
            got = res[p][k]
            if len(got) != n:
                print(f"warning: {k} {p}: received {len(got)} of {n}", file=sys.stderr)
            for i, lat in got:
                per[p][i // per_round].append(lat)
        row: dict[str, float] = {}
        for p in per:
            for q in (50, 99):
                vals = [np.percentile(r[per_round // 10:], q) for r in per[p] if len(r) > per_round // 2]
                row[f"{p}_p{q}"] = float(np.median(vals))
        for q in (50, 99):
            ratios = [np.percentile(a[per_round // 10:], q) / np.percentile(b[per_round // 10:], q)
                      for a, b in zip(per["ours"], per["raw"]) if len(a) > per_round // 2 and len(b) > per_round // 2]
            row[f"p{q}_ratio"] = float(np.median(ratios))
        out[k] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--per-round", type=int, default=300)
    ap.add_argument("--consumer", help=argparse.SUPPRESS)
    ap.add_argument("--path", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.consumer:
        consumer(Path(args.consumer), args.path)
        return
    t0 = time.monotonic()
    res = producer(args.rounds, args.per_round)
    sizes = {k: len(b"".join(codec.encode_message(t, make_record(p, 0, 0), 0))) for k, (t, p) in KINDS.items()}
    print(f"per-hop latency over ipc, µs (medians of {args.rounds} rounds × {args.per_round} messages; "
          f"{os.cpu_count()} cpus; {time.monotonic() - t0:.1f} s)")
    print(f"{'payload':>8} {'bytes':>8} {'raw p50':>9} {'ours p50':>9} {'raw p99':>9} {'ours p99':>9}")
    for k, r in res.items():
        print(f"{k:>8} {sizes[k]:>8} {r['raw_p50']:9.1f} {r['ours_p50']:9.1f} {r['raw_p99']:9.1f} {r['ours_p99']:9.1f}")
    f, j = res["frame"], res["joints"]
    print(f"frame_p50_ratio: {f['p50_ratio']:.2f} frame_p99_ratio: {f['p99_ratio']:.2f} "
          f"joints_p50_ratio: {j['p50_ratio']:.2f} joints_p99_ratio: {j['p99_ratio']:.2f}")


if __name__ == "__main__":
    main()

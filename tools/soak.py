"""Soak: the demo pipeline on a looping recording, with random kills, stops and injected bad
and oversized messages, for N minutes.

    python tools/soak.py --minutes 10 [--seed 0] [--session S.mcap] [--kill-every 25] [--stop-every 20]

camera (replayer, ``loop = true``) → pose → segment → recognise → monitor, plus a recorder of
pose/joints, segment/segments, recognise/labels and ``inject/out``. ``inject`` is played by this
tool: good Joints3D messages (a lossless edge to the recorder), malformed ones of 13 kinds and
messages over the 64 MiB limit. Faults: SIGKILL of pose/segment/recognise (the launcher restarts
them), SIGSTOP/SIGCONT of any node but the recorder for 0.5–3 s. The recorder is the witness:
never killed, it must count every injected fault (``bad_*``) and lose nothing.

Reported: messages out/in per edge (summed over each node's processes), lost messages on the
lossless edges (seq gaps counted by the consumers: sent while both ends were up, never
received), restarts, RSS per node over time (growth from the first sample after warm-up,
``max(60 s, 20 %)`` into the run, to the end, for processes that lived through that window),
the injected faults against the counted ones and the monitor's unit accuracy. Exit 1 unless
lost = 0, every fault is counted and RSS grew < 10 %. Last line:
``lost: L restarts: R rss_growth_pct: G``.
"""
from __future__ import annotations

import argparse
import random
import shutil
import signal
import struct
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import msgpack
import numpy as np
import zmq

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from nodes import KINDS  # noqa: E402
from nodes.ticker import make_record  # noqa: E402
from streamer import codec, subscribe  # noqa: E402
from streamer.commands.demo import write_config  # noqa: E402
from streamer.config import load_pipeline  # noqa: E402
from streamer.messages import Heartbeat, LimbSegment  # noqa: E402
from streamer.runtime import transport  # noqa: E402
from streamer.runtime.bindings import lossless_topic  # noqa: E402
from streamer.runtime.launch import Launcher  # noqa: E402
from streamer.runtime.plan import validate  # noqa: E402

KILLABLE = ("pose", "segment", "recognise")
STOPPABLE = ("camera", "pose", "segment", "recognise", "monitor")
EXTRA = """
[[nodes]]
id = "inject"                 # played by tools/soak.py (never launched)
kind = "ticker"

[[nodes]]
id = "rec"
kind = "recorder"
[nodes.params]
path = "soak.mcap"
topics = ["pose/joints", "segment/segments", "recognise/labels", "inject/out"]
"""


#: the wire name the recorder reads ``inject/out`` on (an `all` input: the private lossless name)
WIRE = lossless_topic("inject/out").encode()


def _bad_messages(rng: random.Random) -> list[list[bytes]]:
    """One malformed message of each of 13 kinds on inject/out (each is counted bad_<reason>)."""
    t = WIRE
    good = codec.encode_message("inject/out", make_record("joints", 0, time.time_ns()), seq=0)
    hdr, body = msgpack.unpackb(good[1]), msgpack.unpackb(good[2], raw=False)

    def h(**kw):
        return msgpack.packb({**hdr, "seq": 10**6, **kw})

    def b(**kw):
        return msgpack.packb({**body, **kw}, use_bin_type=True)

    def ext(dtype: str, shape: tuple, payload: bytes = b"") -> msgpack.ExtType:
        dt = dtype.encode()
        return msgpack.ExtType(1, struct.pack(f"<B{len(dt)}sB{len(shape)}I", len(dt), dt, len(shape), *shape) + payload)
    seg = LimbSegment(stamp_ns=1, limb="left_arm", seg_index=0, start_frame=0, end_frame=1, start_ns=0, end_ns=1,
                      primitive=-1, residual=0.0, plane=np.zeros(4, np.float32), features=np.zeros(4, np.float32),
                      descriptor=np.zeros(0, np.float32))
    return [[t] * rng.choice([1, 2, 4]), [t, b"\xc1" + rng.randbytes(8), good[2]], [t, msgpack.packb([1, 2]), good[2]],
            [t, h(v=2), good[2]], [t, h(type="NoSuchRecord"), good[2]], [t, h(tv=99), good[2]],
            [t, h(), b(joints="not an array")], [t, h(), b(joints=ext("<f4", (100000, 100000, 3)))],
            [t, h(), b(joints=ext("|O", (16, 3), b"\0" * 48))], [t, h(), b(joints=ext("<f4", (16, 3), b"\0" * 7))],
            [t, h(), msgpack.packb([1, 2])], [t, h(seq=2**64 - 1), good[2]],
            [t, h(type="LimbSegment", tv=3), codec.encode_message("inject/out", seg, seq=0)[2][:-3]]]


class Injector(threading.Thread):
    """Plays node ``inject``: good messages at ~20 Hz, a malformed one every ``bad_s`` s and an
    oversized one every ``big_s`` s (then waits until the recorder has reconnected)."""

    def __init__(self, run_dir: Path, rng: random.Random, bad_s: float, big_s: float):
        super().__init__(daemon=True)
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.XPUB)
        self.sock.setsockopt(zmq.XPUB_NODROP, 1)
        self.sock.setsockopt(zmq.SNDHWM, 100_000)
        self.sock.bind(f"ipc://{run_dir}/inject.sock")
        self.rng, self.bad_s, self.big_s = rng, bad_s, big_s
        self.subs = 0
        self.sent = self.bad = self.big = 0
        self.stop = threading.Event()

    def _service(self, wait_ms: int = 0) -> None:
        while self.sock.poll(wait_ms):
            msg = self.sock.recv()
            if msg == b"\x01" + WIRE:      # the recorder (an `all` consumer) reads the private name
                self.subs += 1
            wait_ms = 0

    def run(self) -> None:
        next_bad, next_big = time.monotonic() + self.bad_s, time.monotonic() + self.big_s
        while not self.stop.is_set():
            self._service(50)
            if not self.subs:
                continue
            now = time.monotonic()
            self.sock.send_multipart([WIRE, *codec.encode_message(
                "inject/out", make_record("joints", self.sent, time.time_ns()), seq=self.sent)[1:]])
            self.sent += 1
            if now >= next_bad:
                next_bad = now + self.rng.uniform(0.5, 1.5) * self.bad_s
                self.sock.send_multipart(self.rng.choice(_bad_messages(self.rng)))
                self.bad += 1
            if now >= next_big:
                next_big = now + self.rng.uniform(0.5, 1.5) * self.big_s
                subs = self.subs
                frames = codec.encode_message("inject/out", make_record("joints", 0, time.time_ns()), seq=self.sent)
                self.sock.send_multipart([WIRE, frames[1], frames[2] + bytes(65 << 20)])
                self.big += 1
                deadline = time.monotonic() + 30
                while self.subs == subs and time.monotonic() < deadline and not self.stop.is_set():
                    self._service(50)      # the cut connection comes back by itself: then go on
        self.sock.close(0)
        self.ctx.term()


class Stats(threading.Thread):
    """Every node's last heartbeat stats, per process (pid)."""

    def __init__(self, cfg: Path, run_dir: Path, ids: list[str]):
        super().__init__(daemon=True)
        self.by_pid: dict[str, dict[int, dict[str, int]]] = defaultdict(dict)
        self.sub = subscribe([f"{i}/heartbeat" for i in ids], config=cfg, run_dir=run_dir, stop_on_done=False)
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            for _b, _h, rec in self.sub._inputs.poll(100):
                if isinstance(rec, Heartbeat):
                    self.by_pid[rec.node][rec.pid] = dict(rec.stats)
        self.sub.close()

    def total(self, node: str, key: str) -> int:
        return sum(s.get(key, 0) for s in self.by_pid[node].values())

    def keys(self, node: str, prefix: str) -> int:
        return sum(v for s in self.by_pid[node].values() for k, v in s.items() if k.startswith(prefix))


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _session(args, work: Path) -> Path:
    if args.session:
        return Path(args.session).resolve()
    cached = Path.home() / ".cache" / "streamer" / "demo" / "session.mcap"
    if cached.is_file():
        return cached
    from streamer.commands import synth
    sp = argparse.ArgumentParser()
    synth.add_arguments(sp)
    out = work / "session.mcap"
    print(f"rendering a session into {out} ...", flush=True)
    synth.run(sp.parse_args([str(out), "--units", "8", "--seed", "1", "--streams", "synced", "--marker-layout",
                             "compact", "--jpeg-quality", "85"]))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--session", help="recording to loop (default: the demo's, rendered if missing)")
    ap.add_argument("--kill-every", type=float, default=25.0, help="mean seconds between kills")
    ap.add_argument("--stop-every", type=float, default=20.0, help="mean seconds between SIGSTOPs")
    ap.add_argument("--bad-every", type=float, default=2.0, help="mean seconds between malformed messages")
    ap.add_argument("--big-every", type=float, default=60.0, help="mean seconds between oversized messages")
    ap.add_argument("--keep", action="store_true", help="keep the work directory (config, log, recording)")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    import logging
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    logging.getLogger("streamer.subscribe").setLevel(logging.ERROR)   # our heartbeat watch: restarts are expected
    work = Path(tempfile.mkdtemp(prefix="soak-"))
    run_dir = Path(tempfile.mkdtemp(prefix="sk-", dir="/tmp"))
    log = open(work / "soak.log", "w")
    try:
        session = _session(a, work)
        cfg = write_config(work / "soak.toml", session, REPO / "configs" / "model-default.npz", name="soak")
        text = cfg.read_text().replace('speed = 1.0', 'speed = 1.0\nloop = true')
        text = text.replace('kind = "pose"', 'kind = "pose"\nmax_restarts = 1000').replace(
            'kind = "segment"', 'kind = "segment"\nmax_restarts = 1000').replace(
            'kind = "recognise"', 'kind = "recognise"\nmax_restarts = 1000')
        cfg.write_text(text + EXTRA)
        plan = validate(load_pipeline(cfg), run_dir, kinds=KINDS)
        transport.secure_run_dir(run_dir)
        injector = Injector(run_dir, rng, a.bad_every, a.big_every)
        injector.start()
        nodes = [n for n in plan.nodes if n.id != "inject"]
        launcher = Launcher(plan, nodes, out=log, err=log)
        stats = Stats(cfg, run_dir, [n.id for n in nodes])
        stats.start()
        t_launch = threading.Thread(target=launcher.run, kwargs={"handle_signals": False}, daemon=True)
        t_launch.start()
        return _soak(a, rng, launcher, injector, stats, log, work)
    finally:
        log.close()
        shutil.rmtree(run_dir, ignore_errors=True)
        if a.keep:
            print(f"kept {work} (soak.toml, soak.log, soak.mcap)")
        else:
            shutil.rmtree(work, ignore_errors=True)


def _soak(a, rng, launcher: Launcher, injector: Injector, stats: Stats, log, work: Path) -> int:
    child = {c.node.id: c for c in launcher.children}
    t0 = time.monotonic()
    end = t0 + a.minutes * 60
    t_ref = t0 + max(60.0, 0.2 * a.minutes * 60)
    rss: dict[str, list[tuple[float, int, int]]] = defaultdict(list)     # node → (t, pid, kB)
    kills = stops = 0
    next_kill, next_stop, next_rss, next_line = t0 + 30 + rng.expovariate(1 / a.kill_every), \
        t0 + 20 + rng.expovariate(1 / a.stop_every), t0, t0 + 60
    pids: dict[str, set[int]] = defaultdict(set)
    while time.monotonic() < end:
        now = time.monotonic()
        for nid, c in child.items():
            if (p := c.proc) is not None:
                pids[nid].add(p.pid)
        if now >= next_rss:
            next_rss = now + 5
            for nid, c in child.items():
                p = c.proc
                if p is not None and (kb := rss_kb(p.pid)):
                    rss[nid].append((now - t0, p.pid, kb))
        if now >= next_kill:
            next_kill = now + rng.expovariate(1 / a.kill_every)
            c = child[rng.choice(KILLABLE)]
            if c.proc is not None:
                c.proc.send_signal(signal.SIGKILL)
                kills += 1
        if now >= next_stop:
            next_stop = now + rng.expovariate(1 / a.stop_every)
            c = child[rng.choice(STOPPABLE)]
            p = c.proc
            if p is not None:
                p.send_signal(signal.SIGSTOP)
                time.sleep(rng.uniform(0.5, 3.0))
                p.send_signal(signal.SIGCONT)
                stops += 1
        if now >= next_line:
            next_line = now + 60
            print(f"{(now - t0) / 60:5.1f} min: kills {kills} stops {stops} injected {injector.sent} good "
                  f"{injector.bad} bad {injector.big} oversized; lost {_lost(stats)}", flush=True)
        time.sleep(0.2)
    injector.stop.set()
    injector.join(10)
    time.sleep(2.0)                       # the last heartbeats
    launcher.request_stop("soak over")
    for _ in range(200):
        if all(c.proc is None for c in launcher.children):
            break
        time.sleep(0.1)
    stats.stop.set()
    stats.join(5)
    restarts = sum(len(s) - 1 for s in pids.values())
    return _report(a, injector, stats, rss, t_ref - t0, kills, stops, restarts, work)


#: the default model is a frames model: recognise reads pose/joints (a segment-based one: segment/segments)
EDGES = [("camera", "frames", "pose", "frames", "fresh"), ("pose", "joints", "segment", "joints", "all"),
         ("pose", "joints", "recognise", "joints", "all"), ("recognise", "labels", "monitor", "labels", "all"),
         ("camera", "units", "monitor", "truth", "all"), ("pose", "joints", "rec", "pose/joints", "all"),
         ("segment", "segments", "rec", "segment/segments", "all"),
         ("recognise", "labels", "rec", "recognise/labels", "all"), ("inject", "out", "rec", "inject/out", "all")]


def _lost(stats: Stats) -> int:
    return sum(stats.total(c, f"gap_{i}") for _p, _o, c, i, pol in EDGES if pol == "all")


def _report(a, injector, stats, rss, t_ref, kills, stops, restarts, work) -> int:
    print("\nedges (messages summed over each node's processes; lost = seq gaps on lossless edges):")
    print(f"  {'edge':44s} {'policy':6s} {'out':>8s} {'in':>8s} {'lost':>6s}")
    for p, o, c, i, pol in EDGES:
        out = injector.sent if p == "inject" else stats.total(p, f"sent_{o}")
        gone = stats.total(c, f"gap_{i}") if pol == "all" else \
            stats.total(c, f"dropped_{i}") + stats.total(c, f"dropped_stale_{i}")
        print(f"  {p + '/' + o + ' -> ' + c + '.' + i:44s} {pol:6s} {out:8d} {stats.total(c, f'recv_{i}'):8d} "
              f"{gone:6d}{'' if pol == 'all' else f' (dropped: {pol})'}")
    print(f"\nfaults: {kills} kills, {stops} stops, {restarts} restarts; injected {injector.bad} malformed + "
          f"{injector.big} oversized, counted by rec: {stats.keys('rec', 'bad_') - stats.total('rec', 'bad_cut_oversize')} "
          f"malformed + {stats.total('rec', 'bad_cut_oversize')} oversized")
    growth = 0.0
    print("\nRSS (kB) per node: first sample after warm-up -> last, for the processes that lived through it")
    for nid, samples in sorted(rss.items()):
        by_pid: dict[int, list] = defaultdict(list)
        for t, pid, kb in samples:
            by_pid[pid].append((t, kb))
        for pid, s in by_pid.items():
            ref = [kb for t, kb in s if t >= t_ref]
            if s[0][0] <= t_ref and len(ref) >= 2:
                g = 100 * (ref[-1] - ref[0]) / ref[0]
                growth = max(growth, g)
                print(f"  {nid:10s} pid {pid:7d}: {ref[0]:8d} -> {ref[-1]:8d} ({g:+.1f} %), "
                      f"peak {max(kb for _, kb in s)}")
    mon = [line for line in (work / "soak.log").read_text().splitlines() if "accuracy:" in line]
    if mon:
        print(f"\nmonitor: {mon[-1].split('] ', 1)[-1]}")
    lost = _lost(stats)
    counted = (stats.keys("rec", "bad_") == injector.bad + injector.big
               and stats.total("rec", "bad_cut_oversize") == injector.big)
    ok = lost == 0 and counted and injector.bad > 0 and growth < 10.0   # a soak that injected nothing proves nothing
    print(f"{'OK' if ok else 'FAILED'}: every injected fault counted: {counted}")
    print(f"lost: {lost} restarts: {restarts} rss_growth_pct: {growth:.1f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

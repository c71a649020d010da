"""Helpers for runtime tests: write pipeline TOML, start nodes as real processes, read stats."""
from __future__ import annotations

import ast
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def short_run_dir() -> Path:
    """A short directory for ipc sockets (pytest's tmp_path can exceed the 100-char limit)."""
    return Path(tempfile.mkdtemp(prefix="st-", dir="/tmp"))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def write_pipeline(path: Path, name: str, nodes: list[dict[str, Any]], **settings: Any) -> Path:
    """Write a pipeline TOML: ``nodes`` are dicts of id/kind/params/inputs/endpoint."""
    security = settings.pop("security", None)
    lines = ["[pipeline]", f"name = {json.dumps(name)}"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in settings.items()]
    if security:
        lines.append("[pipeline.security]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in security.items()]
    for n in nodes:
        lines.append("[[nodes]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in n.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


class NodeProc:
    """A node running in a child process (``python -m nodes``)."""

    def __init__(self, config: Path, node_id: str, run_dir: Path, script: list[str] | None = None):
        self.id = node_id
        self.log_path = Path(run_dir) / f"{node_id}.log"
        self._log = open(self.log_path, "wb")
        cmd = script or [sys.executable, "-m", "nodes"]
        env = dict(os.environ, PYTHONUNBUFFERED="1", DEPTHAI_TELEMETRY="0")
        self.proc = subprocess.Popen(cmd + [str(config), node_id, "--run-dir", str(run_dir), "-v"],
                                     stdout=self._log, stderr=subprocess.STDOUT, cwd=REPO, env=env)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def wait(self, timeout: float = 15.0) -> int:
        try:
            return self.proc.wait(timeout)
        finally:
            self._log.close()

    def signal(self, sig: int = signal.SIGINT) -> None:
        self.proc.send_signal(sig)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.wait(5)

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def exit_stats(self) -> dict[str, int]:
        """The stats dict from the runner's final ``exit N; stats {...}`` log line."""
        m = re.findall(r"exit -?\d+; stats (\{.*\})", self.output())
        assert m, f"no exit line from {self.id}:\n{self.output()[-3000:]}"
        return ast.literal_eval(m[-1])


class Nodes:
    """Start several nodes; always reaped on exit (context manager)."""

    def __init__(self, config: Path, run_dir: Path):
        self.config, self.run_dir = config, run_dir
        self.procs: dict[str, NodeProc] = {}

    def start(self, node_id: str, script: list[str] | None = None) -> NodeProc:
        p = self.procs[node_id] = NodeProc(self.config, node_id, self.run_dir, script)
        return p

    def __getitem__(self, node_id: str) -> NodeProc:
        return self.procs[node_id]

    def wait_all(self, timeout: float = 15.0) -> dict[str, int]:
        deadline = time.monotonic() + timeout
        return {k: p.wait(max(0.1, deadline - time.monotonic())) for k, p in self.procs.items()}

    def __enter__(self) -> Nodes:
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self.procs.values():
            p.kill()
        shutil.rmtree(self.run_dir, ignore_errors=True)


class HeartbeatLog:
    """Collect heartbeats of ``node_ids`` in a background thread (latest per node)."""

    def __init__(self, config: Path, run_dir: Path, node_ids: list[str]):
        from streamer import subscribe
        self.latest: dict[str, Any] = {}
        self.states: dict[str, list[str]] = {n: [] for n in node_ids}
        self._sub = subscribe([f"{n}/heartbeat" for n in node_ids], config=config, run_dir=run_dir,
                              stop_on_done=False, timeout_s=30)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        sub = self._sub
        while not self._stop.is_set():
            got = sub._inputs.poll(50)
            for _b, _h, rec in got:
                self.latest[rec.node] = rec
                if not self.states[rec.node] or self.states[rec.node][-1] != rec.state:
                    self.states[rec.node].append(rec.state)
        sub.close()

    def wait_state(self, node_id: str, state: str, timeout: float = 10.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hb = self.latest.get(node_id)
            if hb is not None and hb.state == state:
                return hb
            time.sleep(0.02)
        raise AssertionError(f"{node_id} never reached state {state!r}: {self.states.get(node_id)}")

    def close(self) -> None:
        self._stop.set()
        self._t.join(5)


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


class RawPeer:
    """A raw pyzmq XPUB bound where node ``node_id`` of a pipeline would bind: it plays that
    producer and can send anything (well-formed or not) to the pipeline's consumers of it.
    Topics are given as the pipeline names them; an ``all`` consumer reads them (and the
    heartbeats) on their lossless wire names, ``wire(topic)`` = ``"=" + topic``."""

    def __init__(self, run_dir: Path, node_id: str = "src"):
        import zmq
        self.zmq, self.node_id = zmq, node_id
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.XPUB)
        self.sock.setsockopt(zmq.XPUB_NODROP, 1)
        self.sock.setsockopt(zmq.SNDHWM, 100_000)
        self.sock.setsockopt(zmq.LINGER, 1000)
        self.sock.bind(f"ipc://{run_dir}/{node_id}.sock")
        self.subs: list[bytes] = []

    @staticmethod
    def wire(topic: str) -> str:
        from streamer.runtime.bindings import lossless_topic
        return lossless_topic(topic)

    def wait_subscribed(self, topic: str, n: int = 1, timeout: float = 15.0) -> None:
        """Until ``topic`` has been subscribed ``n`` times in all (a reconnect subscribes again)."""
        deadline = time.monotonic() + timeout
        want = b"\x01" + self.wire(topic).encode()
        while self.subs.count(want) < n:
            assert time.monotonic() < deadline, f"{topic!r} subscribed {self.subs.count(want)} of {n} times"
            if self.sock.poll(50):
                self.subs.append(self.sock.recv())

    def send(self, frames: list[bytes]) -> None:
        self.sock.send_multipart(frames)

    def send_record(self, output: str, record: Any, seq: int) -> None:
        from streamer import codec
        self.send(codec.encode_message(self.wire(f"{self.node_id}/{output}"), record, seq=seq))

    def done(self) -> None:
        """The producer's ``done`` heartbeat: its consumers finish."""
        from streamer.messages import Heartbeat
        hb = Heartbeat(stamp_ns=time.time_ns(), node=self.node_id, state="done", pid=1, stats={})
        self.send_record("heartbeat", hb, 0)

    def close(self) -> None:
        self.sock.close()
        self.ctx.term()

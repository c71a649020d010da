"""Does a slow ``latest`` consumer slow its producer when an ``all`` consumer reads the same topic?

The shape of ``configs/live-*.toml`` (recorder ``all`` + pose ``latest`` on the camera's frames):
a ticker publishes ``--count`` FrameSets of ``--frame-bytes`` as fast as it can to a relay that
reads them ``all``; in the second run a relay reading them ``latest`` with ``--delay-ms`` per
record joins. Both runs in this process's time, alternating ``--rounds`` times; reported: the
producer's time (its ``produce_us``) alone and with the slow reader, medians, and their ratio
(issue 10 case 6 measured 1.6 s alone, 8.1 s with a 50 ms reader before the fix: ratio 5).

    python tools/bench_latest.py [--count 2000] [--frame-bytes 300000] [--delay-ms 50] [--rounds 3]

Last line: ``alone_s: A with_slow_latest_s: B ratio: R`` (target ≈ 1).
"""
from __future__ import annotations

import argparse
import ast
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _toml(nodes: list[dict], name: str) -> str:
    out = [f'[pipeline]\nname = "{name}"\ndone_linger_s = 0.3\nready_timeout_s = 30.0']
    for n in nodes:
        out.append("[[nodes]]")
        for k, v in n.items():
            if isinstance(v, dict):
                out.append(f"{k} = {{ " + ", ".join(f'{a} = {b!r}'.replace("'", '"') for a, b in v.items()) + " }")
            else:
                out.append(f'{k} = "{v}"')
    return "\n".join(out) + "\n"


def run_once(count: int, frame_bytes: int, delay_ms: float | None) -> float:
    d = Path(tempfile.mkdtemp(prefix="bl-", dir="/tmp"))
    nodes = [{"id": "src", "kind": "ticker", "params": {"count": count, "payload": "frames", "frame_bytes": frame_bytes}},
             {"id": "rec", "kind": "relay", "params": {"record": "FrameSet"}, "inputs": {"in": "src/out"}}]
    if delay_ms is not None:
        nodes.append({"id": "pose", "kind": "relay", "params": {"record": "FrameSet", "policy": "latest",
                                                                 "delay_ms": float(delay_ms)},
                      "inputs": {"in": "src/out"}})
    cfg = d / "p.toml"
    cfg.write_text(_toml(nodes, "benchlatest"))
    procs = {}
    try:
        for nid in [n["id"] for n in nodes[1:]] + ["src"]:
            procs[nid] = subprocess.Popen([sys.executable, "-m", "nodes", str(cfg), nid, "--run-dir", str(d), "-v"],
                                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=REPO, text=True)
            if nid != "src":
                time.sleep(1.0)
        out, _ = procs["src"].communicate(timeout=600)
        for p in procs.values():
            p.wait(60)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        shutil.rmtree(d, ignore_errors=True)
    stats = ast.literal_eval(re.findall(r"exit -?\d+; stats (\{.*\})", out)[-1])
    return stats["produce_us"] / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--frame-bytes", type=int, default=300_000)
    ap.add_argument("--delay-ms", type=float, default=50.0)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    alone, slow = [], []
    for r in range(a.rounds):
        alone.append(run_once(a.count, a.frame_bytes, None))
        slow.append(run_once(a.count, a.frame_bytes, a.delay_ms))
        print(f"round {r + 1}: alone {alone[-1]:.2f} s, with a {a.delay_ms:g} ms latest reader {slow[-1]:.2f} s", flush=True)
    ma, ms = statistics.median(alone), statistics.median(slow)
    print(f"alone_s: {ma:.2f} with_slow_latest_s: {ms:.2f} ratio: {ms / ma:.2f}")


if __name__ == "__main__":
    main()

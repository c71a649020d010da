"""Latency and keep-up of the live view in headless Chromium, broken down by hop.

Replays a labelled skeleton-level session (``tests/_viewkit.py``: joints, segments, labels at
30 fps, real time) through ``streamer run`` into a view node and opens the page in headless
Chromium (Playwright). For every frame the page drew it knows four clocks (one machine, one
clock): the replayer's publish (header ``sent_ns``, seen by a subscriber here), the view node's
receipt, the page's receipt of the websocket message and the end of the draw. Reported: the
medians and 95th percentiles of each hop, frames drawn / published, the JS heap (after GC) at
the start and the end; the baseline measured in the same run is the transport alone
(replayer publish → this script's subscriber), and the frame period.

    python tools/bench_view.py [--seconds 30] [--screenshot docs/img/view.png]

Last line: ``publish_to_drawn_ms_p50: A p95: B vs_transport_ratio: C drawn_ratio: D heap_growth_kb: E``.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _viewkit import Live  # the same harness as tests/test_view_browser.py


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="measured interval (default 30)")
    ap.add_argument("--units", type=int, default=0, help="action units in the session (default: enough for --seconds)")
    ap.add_argument("--screenshot", help="also save a PNG of the page at the end of the interval")
    args = ap.parse_args()
    units = args.units or int(args.seconds / 1.5) + 8
    with tempfile.TemporaryDirectory(prefix="bench-view-") as d:
        lv = Live(Path(d), n_units=units, seed=21)
        try:
            lv.start()
            lv.wait("streamerView.lastDrawn !== null", 60)
            time.sleep(2.0)
            lv.js("streamerView.takeDrawLog()")
            heap0, _ = lv.heap()
            pid = int(re.search(r"started view \(pid (\d+)\)", "".join(lv.out)).group(1))
            cpu0 = _cpu_s(pid)
            t0 = time.monotonic()
            n0 = len(lv.sent)
            rows: list[list] = []
            while time.monotonic() - t0 < args.seconds:
                time.sleep(1.0)
                rows += lv.js("streamerView.takeDrawLog()")
            published = len(lv.sent) - n0
            cpu = (_cpu_s(pid) - cpu0) / (time.monotonic() - t0)
            heap1, _ = lv.heap()
            if args.screenshot:
                lv.page.screenshot(path=args.screenshot)
            recv = dict(lv.recv)
        finally:
            lv.close()
    r = np.array([(lv.sent[s] / 1e6, v, a, dr) for s, v, a, dr in rows if s in lv.sent], float)
    hops = {"publish_to_view": r[:, 1] - r[:, 0], "view_to_page": r[:, 2] - r[:, 1],
            "page_to_drawn": r[:, 3] - r[:, 2], "publish_to_drawn": r[:, 3] - r[:, 0]}
    base = np.array([(recv[s] - lv.sent[s]) / 1e6 for s in recv if s in lv.sent])
    for name, v in hops.items():
        print(f"{name:18s} p50 {np.median(v):7.2f} ms  p95 {np.percentile(v, 95):7.2f} ms")
    print(f"{'transport baseline':18s} p50 {np.median(base):7.2f} ms  p95 {np.percentile(base, 95):7.2f} ms "
          "(replayer publish -> a Python subscriber)")
    drawn = len({s for s, *_ in rows})
    p50, p95 = float(np.median(hops["publish_to_drawn"])), float(np.percentile(hops["publish_to_drawn"], 95))
    print(f"frames published {published}, drawn {drawn} ({drawn / max(published, 1):.3f}); "
          f"frame period {1000 / 30:.1f} ms; JS heap {heap0 // 1024} -> {heap1 // 1024} KB; "
          f"view node CPU {100 * cpu:.1f} % of one core")
    print(f"publish_to_drawn_ms_p50: {p50:.1f} p95: {p95:.1f} vs_transport_ratio: {p50 / np.median(base):.1f} "
          f"drawn_ratio: {drawn / max(published, 1):.3f} heap_growth_kb: {(heap1 - heap0) // 1024}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

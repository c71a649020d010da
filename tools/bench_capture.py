"""A long capture session: 2 × 640×480 × 30 fps recorded for N seconds through the real processes.

A short session is rendered (``streamer synth``, per-camera streams) and written as two MJPG
videos, one per camera, as two webcams would deliver them. The real camera node reads them
(``source = "video"``, ``loop = true``, paced at ×1 and stamped on the wall clock) and pairs
them; a recorder writes every FrameSet and pose's joints to an MCAP file; the pose node runs on
the frames too (``streamer run``, one process per node). After N seconds of capture the
pipeline is stopped with SIGINT, as a user would.

Reported: frame sets the camera published; frame sets **lost** — never recorded: unpaired by the
camera, or published but not recorded — which is what a user loses; separately, frame sets
**late** — recorded, but published by the camera more than 4 frame periods (133 ms) after their
capture time (the camera node's ``late_framesets``): nothing is lost here, but with a live V4L2
webcam, whose driver queue holds 4 buffers, a camera process that late would have let the driver
drop frames, so late sets measure how close the file-source run came to a live loss; and sets pose
did not turn into joints (its ``fresh`` input drops only sets older than its budget:
``dropped_stale_frames``; they are recorded all the same). Also the recording's MB per second, and
the RSS growth of the camera, recorder and pose processes from the first fifth of the run (after
warm-up) to its last tenth, in % (their sum; each is printed too). Memory is sampled from /proc
every 2 s; also printed: each process's CPU time per frame set and the machine's load average (the
development machine is shared: a late set is most often a process that did not get a core in
time).

Last line: ``frame_sets: A lost: B mb_per_s: C rss_growth_pct: D late: E``. Targets (issue 11):
``lost: 0`` over 600 s, RSS growth < 10 %; ``late`` is reported, not a loss.

    python tools/bench_capture.py --seconds 600
    python tools/bench_capture.py --seconds 30 --dir /tmp/cap    # keep the recording
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _proc import children, cpu_s, rss_kb

from streamer.capture.base import frameset_images
from streamer.io.recording import RecordingReader
from streamer.io.replay import recording_attachment
from streamer.runtime.subscribe import Subscription

SYNTH = ["--streams", "per-camera", "--marker-layout", "compact", "--resolution", "640x480", "--fps", "30",
         "--noise", "4"]
PIPELINE = """\
[pipeline]
name = "benchcap"
ready_timeout_s = 180.0

[[nodes]]
id = "camera"
kind = "camera"
[nodes.params]
source = "video"
paths = ["cam_0.avi", "cam_1.avi"]
cameras = ["cam_0", "cam_1"]
fps = 30.0
loop = true
speed = 1.0

[[nodes]]
id = "pose"
kind = "pose"
params = {{ calibration = "calibration.toml", policy = "fresh", max_lag_ms = 200.0 }}
inputs = {{ frames = "camera/frames" }}

[[nodes]]
id = "record"
kind = "recorder"
params = {{ path = "{out}", topics = ["camera/frames", "pose/joints"] }}
"""
LATE_MS = 4 * 1000 / 30


def prepare(base: Path, seconds: float, seed: int) -> None:
    """A rendered session as two MJPG videos + its true calibration (the camera node's inputs)."""
    rec = base / "session.mcap"
    subprocess.run([sys.executable, "-m", "streamer.cli", "synth", str(rec), "--seconds", str(seconds), "--seed",
                    str(seed), *SYNTH, "--overwrite"], check=True, capture_output=True)
    (base / "calibration.toml").write_bytes(recording_attachment(rec, "calibration.toml"))
    writers = {}
    for m in RecordingReader(rec):
        if m.topic in ("cam_0/frames", "cam_1/frames"):
            img = frameset_images(m.record)[0]
            if m.topic not in writers:
                writers[m.topic] = cv2.VideoWriter(str(base / f"{m.topic.split('/')[0]}.avi"),
                                                   cv2.VideoWriter_fourcc(*"MJPG"), 30, img.shape[1::-1], img.ndim == 3)
            writers[m.topic].write(img)
    for w in writers.values():
        w.release()
    rec.unlink()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="capture this long (after warm-up)")
    ap.add_argument("--clip-seconds", type=float, default=20.0, help="length of the rendered clip that loops")
    ap.add_argument("--seed", type=int, default=501)
    ap.add_argument("--dir", help="keep the videos and the recording here (default: a temp dir, removed)")
    a = ap.parse_args(argv)
    tmp = tempfile.TemporaryDirectory(prefix="bench-cap-") if not a.dir else None
    base = Path(a.dir or tmp.name)
    base.mkdir(parents=True, exist_ok=True)
    out = base / "take.mcap"
    for old in base.glob("take*.mcap"):
        old.unlink()
    t = time.monotonic()
    prepare(base, a.clip_seconds, a.seed)
    (base / "capture.toml").write_text(PIPELINE.format(out=out))
    print(f"rendered a {a.clip_seconds:g} s clip as two MJPG videos in {time.monotonic() - t:.0f} s; capturing "
          f"{a.seconds:g} s (camera loops it) -> {out}", flush=True)
    run_dir = Path(tempfile.mkdtemp(prefix="st-cap-", dir="/tmp"))
    hb = Subscription(["camera/heartbeat", "record/heartbeat", "pose/heartbeat"], config=base / "capture.toml",
                      run_dir=run_dir, stop_on_done=False)
    log = open(base / "run.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "streamer.cli", "run", str(base / "capture.toml"), "--run-dir",
                             str(run_dir), "--ready-timeout", "180"], stdout=log, stderr=subprocess.STDOUT)
    latest: dict[str, object] = {}
    samples: list[tuple[float, dict[str, int]]] = []
    subs, cpu0, load0 = [hb], {}, os.getloadavg()
    t_run = None
    next_sample = 0.0
    try:
        while proc.poll() is None:
            for sub in subs:
                for _b, _h, rec in sub._inputs.poll(100):
                    latest[rec.node] = rec
                    if rec.node == "camera" and rec.state == "running" and t_run is None:
                        t_run = time.monotonic()
                        cpu0 = {k: cpu_s(p) for k, p in children(proc.pid).items()}
            now = time.monotonic()
            if t_run is not None and now >= next_sample:
                next_sample = now + 2.0
                pids = children(proc.pid)
                samples.append((now - t_run, {k: rss_kb(p) for k, p in pids.items()}))
            if t_run is not None and now - t_run >= a.seconds:
                cpu1 = {k: cpu_s(p) for k, p in children(proc.pid).items()}
                proc.send_signal(signal.SIGINT)
                break
        rc = proc.wait(timeout=120)
    finally:
        for sub in subs:
            sub.close()
        if proc.poll() is None:
            proc.kill()
        log.close()
        shutil.rmtree(run_dir, ignore_errors=True)
    load1 = os.getloadavg()
    cam = dict(latest["camera"].stats) if "camera" in latest else {}
    idx, lag, posed = [], [], 0
    for m in RecordingReader(out):
        if m.topic == "camera/frames":
            idx.append(m.record.frame_index)
            lag.append((m.publish_time - m.log_time) / 1e6)   # recorder's write − capture stamp (ms)
        elif m.topic == "pose/joints":
            posed += 1
    idx, lag = np.array(idx), np.array(lag)
    sent = int(idx.max()) + 1 if idx.size else 0               # sets published up to the last one recorded
    missing = sent - np.unique(idx).size                       # published but never recorded
    unpaired = sum(v for k, v in cam.items() if k.startswith("sync_dropped_"))
    late = cam.get("late_framesets", 0)
    span = (samples[-1][0] if samples else a.seconds)
    print(f"camera: {sent} frame sets published and {idx.size} recorded ({missing} missing), {unpaired} unpaired "
          f"frames, {cam.get('loops', 0)} loops of the clip; exit {rc}; load average {load0[0]:.1f} at the start, "
          f"{load1[0]:.1f} at the end ({os.cpu_count()} cores)")
    print(f"camera: {late} sets left later than {LATE_MS:.0f} ms after capture (a 4-buffer V4L2 queue would have "
          f"overflowed; largest lag {cam.get('lag_ms_max', 0)} ms); capture -> recorded p50 {np.median(lag):.1f} ms, "
          f"p99 {np.percentile(lag, 99):.1f} ms")
    pose = dict(latest["pose"].stats) if "pose" in latest else {}
    print(f"pose: {posed} sets became joints ({sent - posed} did not: {pose.get('dropped_stale_frames', 0)} older than "
          f"its 200 ms budget, {pose.get('dropped_frames', 0)} lost before reaching it, the rest in flight at the stop)")
    for k in sorted(cpu0):
        used = cpu1.get(k, 0.0) - cpu0[k]
        print(f"  {k}: CPU {1000 * used / max(sent, 1):.1f} ms per frame set ({100 * used / a.seconds:.0f} % of a core)")
    growth = {}
    if len(samples) >= 10:
        times = np.array([s for s, _ in samples])
        for k in sorted(samples[-1][1]):
            v = np.array([d.get(k, 0) for _, d in samples], float)
            b = np.median(v[(times >= 0.1 * span) & (times <= 0.2 * span)])
            e = np.median(v[times >= 0.9 * span])
            growth[k] = (b, e)
            print(f"  {k}: RSS {b / 1024:.0f} MB -> {e / 1024:.0f} MB ({100 * (e / b - 1):+.1f} %)")
    b, e = sum(x for x, _ in growth.values()), sum(y for _, y in growth.values())
    lost = unpaired + missing                                  # never recorded: what a user loses
    print(f"frame_sets: {sent} lost: {lost} mb_per_s: {out.stat().st_size / 1e6 / max(span, 1e-9):.2f} "
          f"rss_growth_pct: {100 * (e / b - 1) if b else float('nan'):.1f} late: {late}")
    if tmp is not None:
        tmp.cleanup()
    return 0 if rc in (0, 130) else 1


if __name__ == "__main__":
    sys.exit(main())

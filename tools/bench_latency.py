"""Capture → label latency of a live session, end to end through the real processes.

A session is rendered with ``streamer synth`` (2 × 640×480 × 30 fps, per-camera JPEG streams,
image noise, held-out seeds) and replayed at ×1 by the real camera node (``source =
"recording"``: it pairs the two cameras' frames like webcams and stamps every frame with the
replay-time wall clock, as a live camera would, not the recorded 2023 clock) → pose → segment →
recognise, plus a recorder of all four topics, each its own OS process (``streamer run``). A
subscriber in this process takes every record with its header.

Reported, per stage (camera/frames, pose/joints, segment/segments, recognise/labels): latency
from capture stamp to the record's publish time (``sent_ns`` − ``stamp_ns``, one wall clock), p50
and p99 (camera = pairing + JPEG re-encode; pose = camera + transport + markers + triangulation +
IK; segment/labels: from the capture of the frame that closed the segment/decided the label;
camera/frames is taken from the recording: capture → the recorder's write, because a subscriber
here to the frames, a lossless topic, would slow the camera when this process lags).
Frame sets lost: frames the session holds that never became joints (unpaired by the camera, or
dropped on pose's ``fresh`` input: older than its 200 ms budget, or lost before reaching it),
and camera sets the recorder missed — for live labelling a set without joints is lost even
though it is recorded (and can be labelled again offline); also printed: the
camera's ``late_framesets`` (left > 133 ms after capture) and the load average. Final-label latency
after each unit's true end: the publish time of the final label matched to a true unit one-to-one
(``streamer.recognise.evaluation.assign``, as ``streamer evaluate`` scores),
minus the capture stamp (replay clock) of the unit's last frame.

Last line: ``capture_to_joints_p99_ms: A capture_to_label_p50_s: B lost: C`` (B = final-label
latency median). Targets (issue 11): A ≤ 50, B ≤ 0.5, C = 0.

    python tools/bench_latency.py                    # 2 sessions x 12 units (~25 s each), ~3 min
    python tools/bench_latency.py --sessions 1 --units 6
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_live import run_live, truth_units

from streamer.commands.demo import default_model, primitives_model, recognise_input
from streamer.io.recording import RecordingReader
from streamer.recognise.evaluation import assign
from streamer.recognise.labels import settled_with

SYNTH = ["--streams", "per-camera", "--marker-layout", "compact", "--jpeg-quality", "85", "--resolution", "640x480",
         "--fps", "30", "--noise", "4"]
STAGES = ["camera/frames", "pose/joints", "segment/segments", "recognise/labels"]
PIPELINE = """\
[pipeline]
name = "{name}"
ready_timeout_s = 180.0

[[nodes]]
id = "camera"
kind = "camera"
params = {{ source = "recording", path = "{rec}", speed = 1.0, slop_ms = 15.0, cameras = ["cam_0", "cam_1"] }}

[[nodes]]
id = "pose"
kind = "pose"
params = {{ calibration_from_recording = "{rec}", policy = "fresh", max_lag_ms = 200.0 }}
inputs = {{ frames = "camera/frames" }}

[[nodes]]
id = "segment"
kind = "segment"
params = {{ model = "{segment_model}" }}
inputs = {{ joints = "pose/joints" }}

[[nodes]]
id = "recognise"
kind = "recognise"
params = {{ model = "{model}" }}
inputs = {{ {recognise_input} }}

[[nodes]]
id = "record"
kind = "recorder"
params = {{ path = "{out}", topics = {topics} }}
"""


def render(out: Path, units: int, seed: int) -> None:
    subprocess.run([sys.executable, "-m", "streamer.cli", "synth", str(out), "--units", str(units), "--seed",
                    str(seed), *SYNTH, "--overwrite"], check=True, capture_output=True, text=True)


def pct(x, q) -> float:
    return float(np.percentile(x, q)) if len(x) else float("nan")


def session(base: Path, seed: int, units: int, model: Path) -> dict:
    rec, out, cfg = base / f"s{seed}.mcap", base / f"s{seed}-out.mcap", base / f"s{seed}.toml"
    for old in base.glob(f"s{seed}-out*.mcap"):      # the recorder never overwrites: start clean
        old.unlink()
    t = time.monotonic()
    render(rec, units, seed)
    n_frames = sum(1 for m in RecordingReader(rec) if m.topic == "cam_0/frames")
    truth = truth_units(rec)
    cfg.write_text(PIPELINE.format(name=f"lat{seed}", rec=rec, model=model, out=out,
                                   segment_model=primitives_model(model),
                                   recognise_input=recognise_input(model, "pose/joints", comment=False),
                                   topics="[" + ", ".join(f'"{s}"' for s in STAGES) + "]"))
    print(f"  seed {seed}: rendered {n_frames} frame pairs, {len(truth)} units in {time.monotonic() - t:.0f} s",
          flush=True)
    live = run_live(cfg, timeout_s=600, log_path=base / f"s{seed}.run.log",
                    topics=STAGES[1:] + ["camera/heartbeat", "pose/heartbeat"])
    if live.rc != 0:
        print(live.out[-3000:], flush=True)
    lat = {s: np.array([(h["sent_ns"] - r.stamp_ns) / 1e6 for _, h, r in live.got.get(s, [])]) for s in STAGES}
    lat[STAGES[0]] = np.array([(m.publish_time - m.log_time) / 1e6 for m in RecordingReader(out)
                               if m.topic == STAGES[0]]) if out.is_file() else np.zeros(0)
    frames = {r.frame_index: r.stamp_ns for _, _, r in live.got.get("pose/joints", [])}
    finals = settled_with((h["sent_ns"], r) for _, h, r in live.got.get("recognise/labels", []))
    flab = [(r.start_frame, r.end_frame, r.label) for _, r in finals]
    final_lat = [(finals[k][0] - frames[e - 1]) / 1e9 for (s, e, _), k in zip(truth, assign(truth, flab).tolist())
                 if k >= 0 and e - 1 in frames]
    joints = live.got.get("pose/joints", [])
    recorded = sum(1 for m in RecordingReader(out) if m.topic == "camera/frames") if out.is_file() else 0
    cam = live.last_stats("camera")
    sent = cam.get("sent_frames", 0)
    pose = live.last_stats("pose")
    return {"seed": seed, "frames": n_frames, "sets": sent, "joints": len(joints), "recorded": recorded,
            "lost": (n_frames - len(joints)) + (sent - recorded), "unpaired": n_frames - sent,
            "pose_dropped": pose.get("dropped_frames", 0), "pose_stale": pose.get("dropped_stale_frames", 0),
            "late": cam.get("late_framesets", 0),
            "lag_max": cam.get("lag_ms_max", 0), "load": os.getloadavg()[0], "lat": lat, "final": final_lat, "units": len(truth),
            "matched": len(final_lat), "rc": live.rc}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sessions", type=int, default=2)
    ap.add_argument("--units", type=int, default=12, help="action units per session (~1.7 s each)")
    ap.add_argument("--seed", type=int, default=401, help="first session seed (held out: not used in development)")
    ap.add_argument("--model", help="model file (default: configs/model-default.npz)")
    ap.add_argument("--dir", help="keep recordings and configs here (default: a temp dir, removed)")
    a = ap.parse_args(argv)
    model = Path(a.model) if a.model else default_model()
    tmp = tempfile.TemporaryDirectory(prefix="bench-lat-") if not a.dir else None
    base = Path(a.dir or tmp.name)
    base.mkdir(parents=True, exist_ok=True)
    print(f"{a.sessions} sessions x {a.units} units, replayed at x1 through camera -> pose -> segment -> recognise "
          f"+ recorder ({base})", flush=True)
    res = [session(base, a.seed + i, a.units, model) for i in range(a.sessions)]
    for r in res:
        print(f"session seed {r['seed']}: {r['frames']} frame pairs -> {r['sets']} sets -> {r['joints']} joints, "
              f"{r['recorded']} sets recorded; lost {r['lost']} (unpaired {r['unpaired']}, pose dropped "
              f"{r['pose_stale']} older than 200 ms + {r['pose_dropped']} lost on the way, not recorded "
              f"{r['sets'] - r['recorded']}); camera: {r['late']} sets late > 133 ms, largest lag {r['lag_max']} ms; final "
              f"labels for {r['matched']}/{r['units']} units; exit {r['rc']}; load average {r['load']:.1f} "
              f"({os.cpu_count()} cores)")
    print(f"{'stage':<18}{'n':>7}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}   (capture stamp -> publish; camera/frames: "
          "-> written by the recorder)")
    for s in STAGES:
        x = np.concatenate([r["lat"][s] for r in res])
        print(f"{s:<18}{x.size:>7}{pct(x, 50):>9.1f}{pct(x, 99):>9.1f}{(x.max() if x.size else np.nan):>9.1f}")
    fin = np.concatenate([r["final"] for r in res])
    print(f"final label after the unit's true end: n {fin.size}, p50 {pct(fin, 50):.3f} s, p90 {pct(fin, 90):.3f} s, "
          f"max {(fin.max() if fin.size else np.nan):.3f} s")
    joints = np.concatenate([r["lat"]["pose/joints"] for r in res])
    print(f"capture_to_joints_p99_ms: {pct(joints, 99):.1f} capture_to_label_p50_s: {pct(fin, 50):.3f} "
          f"lost: {sum(r['lost'] for r in res)}")
    if tmp is not None:
        tmp.cleanup()
    return 0 if all(r["rc"] == 0 for r in res) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Live acceptance: synthetic two-camera sessions labelled by the real pipeline processes.

For each session (held-out seeds; 640×480, 30 fps, image noise on) this renders a recording
with ``streamer synth``, writes the demo pipeline (:func:`streamer.commands.demo.write_config`:
replayer as ``camera`` → pose → segment → recognise → monitor), runs it with ``streamer run``
(one OS process per node, replayer at ``--speed``, 1 = real time) while a subscriber in this
process records what arrives, then labels the same recording offline (``streamer label``) and
compares. Measured per session:

- **live accuracy**: true units and live *final* labels matched one-to-one by maximum overlap
  (:func:`streamer.recognise.evaluation.match_units`: a label is credited to one unit at most,
  a merge leaves the other unit unlabelled, a split's extra label is an insertion); correct when
  the classes agree. Also segmental F1@0.5 (the action-segmentation convention).
- **provisional labels**: how many arrived, and whether every one arrived before the final
  label of its unit (same ``unit_index``) and covered less than it (the unit was growing).
- **final-label latency** of a true unit = arrival time (wall clock, this subscriber) of its
  matched final label − publish time (``sent_ns`` in the header, wall clock) of the unit's
  ``TruthUnit`` record by the replayer. The replayer publishes that record at the log time of
  the unit's last frame, right after that frame, so this is "last frame of the unit leaves the
  camera → its final label reaches a consumer". It includes the segmenter's look-ahead (a cut
  is confirmed only after later frames) and can be negative when a label closes early.
- **stage lag**: arrival − expected publish time of the frame a record derives from
  (``pose/joints``, ``segment/segments``, ``recognise/labels`` by ``stamp_ns``; the replayer
  paces frame k at t0 + stamp_k / speed, t0 estimated from the TruthUnit publish times).
- **pose drops**: from pose's last heartbeat, ``recv_frames`` (frames pose processed) and the
  frames it did not: ``dropped_stale_frames`` (its ``fresh`` input: waited longer than its
  200 ms budget) + ``dropped_frames`` (lost before reaching it, or superseded with policy
  ``latest``; counted from the sequence numbers).
- **offline**: ``streamer label`` on the same recording and config (every frame, deterministic):
  its accuracy, whether its final labels equal the live ones (start, end, class), and the share
  of true units whose matched class agrees live vs offline.

Last line: ``live_accuracy: A live_f1_50: F provisional_labels: P final_latency_p50_s: L
offline_accuracy: O`` (pooled over sessions: correct/units, F1@0.5 of the pooled counts, total
count, median over all matched units).

**Clip files** (``--clips``, e.g. UTKinect recordings imported by ``streamer import-clips``):
instead of rendered sessions, the ``clips`` node streams the files end to end at the model's
rate (``--speed``: 1 = real time) through segment → recognise → monitor, and the live finals
are scored one-to-one against the clips' units (:mod:`live_clips`); the offline reference is
the same timeline recognised in-process. Select test subjects with ``--exclude-subjects`` /
``--subjects`` (as ``streamer evaluate``).

    python tools/eval_live.py                      # 3 sessions x 20 units (~35 s each), ~5 min
    python tools/eval_live.py --quick              # 1 session x 8 units, ~1 min
    python tools/eval_live.py --speed 0.5 --sessions 1
    python tools/eval_live.py --clips utk/ --subjects even --model utk-odd.npz --speed 4
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from streamer.commands.demo import default_model, write_config
from streamer.io.recording import RecordingReader
from streamer.recognise.evaluation import format_summary, match_units
from streamer.recognise.labels import add_final_label, settled_with
from streamer.runtime.subscribe import Subscription

TOPICS = ["recognise/labels", "camera/units", "pose/joints", "segment/segments", "camera/heartbeat",
          "pose/heartbeat", "segment/heartbeat", "recognise/heartbeat", "monitor/heartbeat"]
SYNTH_ARGS = ["--streams", "synced", "--marker-layout", "compact", "--jpeg-quality", "85",
              "--resolution", "640x480", "--fps", "30", "--noise", "4"]
SUMMARY_RE = re.compile(r"\[monitor\] (units: .*)$", re.M)


def render(out: Path, units: int, seed: int) -> str:
    """``streamer synth`` a session in a child process; returns its report."""
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "synth", str(out), "--units", str(units),
                        "--seed", str(seed), *SYNTH_ARGS, "--overwrite"], capture_output=True, text=True, check=True)
    return r.stdout


def truth_units(path: Path) -> list[tuple[int, int, str]]:
    return [(m.record.start_frame, m.record.end_frame, m.record.label)
            for m in RecordingReader(path) if m.topic == "truth/units"]


@dataclass
class LiveRun:
    """What a subscriber saw of one ``streamer run``: (arrival_ns, header, record) per topic."""
    got: dict[str, list] = field(default_factory=dict)
    rc: int = -1
    out: str = ""
    wall_s: float = 0.0

    def records(self, topic):
        return [r for _, _, r in self.got.get(topic, [])]

    def finals(self):
        """(arrival ns of its first final record, label) per unit, revisions applied."""
        return settled_with((t, r) for t, _, r in self.got.get("recognise/labels", []))

    def last_stats(self, node: str) -> dict[str, int]:
        hb = self.records(f"{node}/heartbeat")
        return dict(hb[-1].stats) if hb else {}


def run_live(cfg: Path, timeout_s: float = 120, log_path: Path | None = None, deadline_s: float = 900,
             topics: list[str] | None = None) -> LiveRun:
    """``streamer run cfg`` in a child process, subscribed to ``topics`` (default :data:`TOPICS`) from the start.

    Gives up after ``timeout_s`` without any record (heartbeats included) or ``deadline_s`` in all.
    """
    run_dir = Path(tempfile.mkdtemp(prefix="st-live-", dir="/tmp"))   # short: ipc path limit
    live = LiveRun()
    sub = Subscription(topics or TOPICS, config=cfg, run_dir=run_dir)  # connects before anything binds
    log = open(log_path or run_dir / "run.log", "w+")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "streamer.cli", "run", str(cfg), "--run-dir", str(run_dir),
                             "--ready-timeout", "180"], stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, "DEPTHAI_TELEMETRY": "0"})
    try:
        # the Subscription's own poll: unlike iterating it, this also notices a launcher that
        # exited (a node failed) at once instead of after timeout_s of silence
        last = time.monotonic()
        while not sub._inputs.all_done():
            got = sub._inputs.poll(100)
            now = time.monotonic()
            for b, header, rec in got:
                live.got.setdefault(b.topic, []).append((time.time_ns(), header, rec))
            last = now if got else last
            if now - last > timeout_s or now - t0 > deadline_s or (not got and proc.poll() is not None):
                break
        sub.close()          # leave first: producers of lossless topics linger while a subscriber stays
        live.rc = proc.wait(timeout=60)
    finally:
        sub.close()
        if proc.poll() is None:
            proc.terminate()
            live.rc = proc.wait(timeout=15)
        live.wall_s = time.monotonic() - t0
        log.seek(0)
        live.out = log.read()
        log.close()
        shutil.rmtree(run_dir, ignore_errors=True)
    return live


def run_offline(rec: Path, cfg: Path) -> list[dict]:
    """``streamer label`` (one process, every frame): its label records as dicts."""
    with tempfile.NamedTemporaryFile(suffix=".jsonl") as f:
        subprocess.run([sys.executable, "-m", "streamer.cli", "label", str(rec), "--config", str(cfg),
                        "--out", f.name], check=True, capture_output=True, text=True)
        return [json.loads(line) for line in Path(f.name).read_text().splitlines()]


def analyse(truth, live: LiveRun, offline: list[dict], speed: float) -> dict:
    """The per-session numbers described in the module docstring."""
    fin = live.finals()
    flab = [(r.start_frame, r.end_frame, r.label) for _, r in fin]
    sc = match_units(truth, flab)
    # provisional labels: count, and order relative to the final of the same unit
    labels = live.got.get("recognise/labels", [])
    final_at = {r.unit_index: (t, r) for t, r in fin}
    prov = [(t, r) for t, _, r in labels if not r.final]
    prov_ok = sum(1 for t, r in prov if r.unit_index in final_at and t <= final_at[r.unit_index][0])
    units_with_prov = len({r.unit_index for _, r in prov} & set(final_at))
    # latency: matched final's arrival − TruthUnit publish (replayer, header sent_ns)
    sent = {(r.start_frame, r.end_frame): h["sent_ns"] for _, h, r in live.got.get("camera/units", [])}
    matched = [(s, e, k) for (s, e, _), k in zip(truth, sc.matched) if k >= 0 and (s, e) in sent]
    lat = [(fin[k][0] - sent[(s, e)]) / 1e9 for s, e, k in matched]
    # stage lag: arrival − (t0 + stamp/speed); t0 from the TruthUnit records (stamp = unit's last frame)
    t0 = [h["sent_ns"] - r.stamp_ns / speed for _, h, r in live.got.get("camera/units", [])]
    lag = {}
    if t0:
        base = float(np.median(t0))
        for topic in ("pose/joints", "segment/segments", "recognise/labels"):
            d = np.array([(t - base - r.stamp_ns / speed) / 1e6 for t, _, r in live.got.get(topic, [])])
            if d.size:
                lag[topic.split("/")[0]] = (float(np.median(d)), float(np.percentile(d, 95)), float(d.max()),
                                            float(np.median(d[-max(1, d.size // 5):]) - np.median(d[:max(1, d.size // 5)])))
        lag["pacing_ms"] = float((np.max(t0) - np.min(t0)) / 1e6)
        stamps = {r.frame_index: r.stamp_ns for _, _, r in live.got.get("pose/joints", [])}
        lag["stale_stamps"] = _stale(live.got.get("pose/joints", []), live.got.get("segment/segments", []))
        if stamps and matched:   # latency = (label's last frame − unit's last frame) + decision delay
            idx = np.array(sorted(stamps))
            def pub(f):
                return base + stamps[int(idx[np.abs(idx - f).argmin()])] / speed
            first_end = {}     # the end a unit's first final record had (its revisions move it)
            for _, _, r in labels:
                if r.final:
                    first_end.setdefault(r.unit_index, r.end_frame)
            ends = [(first_end[fin[k][1].unit_index], e, k) for s, e, k in matched]
            lag["label_end_minus_truth_end_s"] = float(np.median([(pub(f - 1) - pub(e - 1)) / 1e9 for f, e, k in ends]))
            lag["decision_delay_s"] = float(np.median([(fin[k][0] - pub(f - 1)) / 1e9 for f, e, k in ends]))
        joints, labs = live.got.get("pose/joints", []), live.got.get("recognise/labels", [])
        if joints and labs:   # last frame leaves the camera → last label (flushed at end of stream) arrives
            lag["eos_s"] = (labs[-1][0] - base - max(r.stamp_ns for _, _, r in joints) / speed) / 1e9
    offd, last = [], {}        # the offline final labels, revisions applied (streamer.recognise.labels)
    for d in offline:
        if d.get("final") and d.get("type") == "ActionLabel":
            add_final_label(offd, last, "", d)
    off = [(d["start_frame"], d["end_frame"], d["label"]) for d in offd]
    osc = match_units(truth, off)
    pose = live.last_stats("pose")
    m = SUMMARY_RE.search(live.out)
    return {"score": sc, "units": sc.n, "correct": sc.correct, "insertions": sc.insertions, "finals": len(flab),
            "accuracy": sc.accuracy, "ordered": all(a[1] <= b[0] and a[0] < a[1] for a, b in itertools.pairwise(flab))
            and [r.unit_index for _, r in fin] == sorted({r.unit_index for _, r in fin}),
            "coverage": _coverage(truth, flab), "provisional": len(prov), "prov_before_final": prov_ok,
            "units_with_prov": units_with_prov, "latency_s": lat, "lag_ms": lag,
            "offline_accuracy": osc.accuracy, "offline_correct": osc.correct, "same_as_offline": flab == off,
            "offline_labels": off,
            "agree": sum(a == b for a, b in zip(sc.pred, osc.pred)), "offline_finals": len(off),
            "pose_recv": pose.get("recv_frames", 0), "pose_dropped": pose.get("dropped_frames", 0) + pose.get("dropped_stale_frames", 0),
            "replayed": live.last_stats("camera").get("sent_frames", 0), "rc": live.rc,
            "monitor": m.group(1) if m else "(no monitor summary)",
            "differ": [(x, y) for x, y in zip(flab, off) if x != y][:3]}


def _stale(joints, segments, margin_ns=100_000_000) -> tuple[int, int, int]:
    """(segments whose ``stamp_ns`` is older than the newest joints that reached us ≥ 100 ms
    before them, of which ``stamp_ns == 0``, all segments): ``stamp_ns`` should be the capture
    time of the frame that closed the segment, so the first count should be 0."""
    if not joints:
        return (0, 0, len(segments))
    ta = np.array([t for t, _, _ in joints])
    js = np.maximum.accumulate(np.array([r.stamp_ns for _, _, r in joints]))
    n = zero = 0
    for t, _, r in segments:
        k = np.searchsorted(ta, t - margin_ns, side="right") - 1
        if k >= 0 and r.stamp_ns < js[k]:
            n += 1
            zero += r.stamp_ns == 0
    return (n, zero, len(segments))


def _coverage(truth, labels) -> float:
    """Share of the frames of the true units inside some final label."""
    if not truth:
        return 0.0
    lo, hi = min(s for s, _, _ in truth), max(e for _, e, _ in truth)
    cov = np.zeros(hi - lo, bool)
    for s, e, _ in labels:
        cov[max(s, lo) - lo:max(min(e, hi) - lo, 0)] = True
    return float(cov.mean())


def report_line(i: int, seed: int, a: dict) -> str:
    lat = np.array(a["latency_s"])
    lag = a["lag_ms"]
    lags = " ".join(f"{k} {v[0]:.0f}/{v[1]:.0f}/{v[2]:.0f} ms (drift {v[3]:+.0f})" for k, v in lag.items()
                    if isinstance(v, tuple) and k != "stale_stamps")
    split = (f" = first final's end − truth end {lag.get('label_end_minus_truth_end_s', float('nan')):+.2f} s + decision "
             f"delay after the label's last frame {lag.get('decision_delay_s', float('nan')):.2f} s (medians)")
    return (f"session {i} seed {seed}: {a['units']} units, live acc {a['accuracy']:.3f} ({a['correct']}/"
            f"{a['units']}, F1@0.5 {a['score'].f1_score(0.5):.3f}, {a['finals']} finals, {a['insertions']} "
            f"insertions, {a['score'].merged} merged, ordered {a['ordered']}, "
            f"coverage {a['coverage']:.2f}) | provisional {a['provisional']} ({a['prov_before_final']} before "
            f"their final; {a['units_with_prov']}/{a['finals']} units had some) | final latency p50 "
            f"{np.median(lat) if lat.size else float('nan'):.2f} s p90 "
            f"{np.percentile(lat, 90) if lat.size else float('nan'):.2f} s max "
            f"{lat.max() if lat.size else float('nan'):.2f} s{split} | offline acc {a['offline_accuracy']:.3f}, "
            f"live == offline: {a['same_as_offline']} (matched class agrees on {a['agree']}/{a['units']}; "
            f"offline {a['offline_finals']} finals{'; first differences live/offline ' + str(a['differ']) if a['differ'] else ''})"
            f" | pose processed {a['pose_recv']}/{a['replayed']} frames "
            f"(dropped {a['pose_dropped']}) | lag p50/p95/max {lags}; pacing spread "
            f"{lag.get('pacing_ms', float('nan')):.0f} ms; stale segment stamps {lag.get('stale_stamps')} "
            f"(stale, = 0, all); end of stream → last label {lag.get('eos_s', float('nan')):.2f} s"
            f" | monitor: {a['monitor']} | exit {a['rc']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sessions", type=int, default=3)
    ap.add_argument("--units", type=int, default=20, help="action units per session (~1.7 s each)")
    ap.add_argument("--seed", type=int, default=101, help="first session seed (held out: training uses 0-9)")
    ap.add_argument("--speed", type=float, default=1.0, help="replay speed (1 = real time)")
    ap.add_argument("--quick", action="store_true", help="1 session x 8 units")
    ap.add_argument("--model", help="model file (default: configs/model-default.npz)")
    ap.add_argument("--dir", help="keep recordings and configs here (default: a temp dir, removed)")
    ap.add_argument("--clips", nargs="+", metavar="PATH", help="stream these clip files instead (see above)")
    ap.add_argument("--subjects", help="with --clips: only these subjects (1,3 / s01 / odd / even)")
    ap.add_argument("--exclude-subjects", help="with --clips: leave these subjects out")
    ap.add_argument("--gap-s", type=float, default=1.0, help="with --clips: seconds of no performer between clips")
    a = ap.parse_args(argv)
    if a.clips:
        return main_clips(a)
    if a.quick:
        a.sessions, a.units = 1, 8
    model = Path(a.model) if a.model else default_model()
    tmp = tempfile.TemporaryDirectory(prefix="eval-live-") if not a.dir else None
    base = Path(a.dir or tmp.name)
    base.mkdir(parents=True, exist_ok=True)
    print(f"model {model}; {a.sessions} sessions x {a.units} units, speed {a.speed:g}, in {base}", flush=True)
    allr = []
    for i in range(a.sessions):
        seed = a.seed + i
        rec, cfg = base / f"session{seed}.mcap", base / f"session{seed}.toml"
        t = time.monotonic()
        info = render(rec, a.units, seed).splitlines()
        truth = truth_units(rec)
        print(f"  rendered {info[0].removeprefix('wrote ')} in {time.monotonic() - t:.0f} s", flush=True)
        write_config(cfg, rec, model, speed=a.speed, name=f"evallive{seed}")
        t = time.monotonic()
        live = run_live(cfg, timeout_s=120, log_path=base / f"session{seed}.run.log")
        t_live = time.monotonic() - t
        t = time.monotonic()
        offline = run_offline(rec, cfg)
        print(f"  live run {t_live:.0f} s (exit {live.rc}), offline label {time.monotonic() - t:.0f} s", flush=True)
        if live.rc != 0:
            print(live.out[-3000:], flush=True)
        r = analyse(truth, live, offline, a.speed)
        allr.append(r)
        print(report_line(i + 1, seed, r), flush=True)
    n = sum(r["units"] for r in allr)
    lat = [x for r in allr for x in r["latency_s"]]
    drops = sum(r["pose_dropped"] for r in allr), sum(r["pose_recv"] for r in allr)
    print(f"pooled: {n} units; live {sum(r['correct'] for r in allr)} correct, offline "
          f"{sum(r['offline_correct'] for r in allr)}; live == offline in {sum(r['same_as_offline'] for r in allr)}"
          f"/{len(allr)} sessions, matched class agrees on {sum(r['agree'] for r in allr)}/{n} units; "
          f"pose dropped {drops[0]} of {drops[0] + drops[1]} frames")
    pooled = match_units([], [])
    for r in allr:
        pooled.extend(r["score"])
    print("\n".join("pooled live " + x for x in format_summary(pooled)))
    print(f"live_accuracy: {sum(r['correct'] for r in allr) / max(n, 1):.3f} live_f1_50: {pooled.f1_score(0.5):.3f} "
          f"provisional_labels: {sum(r['provisional'] for r in allr)} "
          f"final_latency_p50_s: {np.median(lat) if lat else float('nan'):.3f} "
          f"offline_accuracy: {sum(r['offline_correct'] for r in allr) / max(n, 1):.3f}")
    if tmp is not None:
        tmp.cleanup()
    return 0 if all(r["rc"] == 0 for r in allr) else 1


def main_clips(a) -> int:
    """``--clips``: the clip files through the live processes, scored one-to-one (tools/live_clips.py)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("live_clips", Path(__file__).resolve().parent / "live_clips.py")
    live_clips = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(live_clips)
    return live_clips.main(a, run_live, SUMMARY_RE)


if __name__ == "__main__":
    sys.exit(main())

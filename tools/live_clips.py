"""Clip files through the live processes, for ``tools/eval_live.py --clips`` (e.g. UTKinect).

Pipeline: ``clips`` (the clip files end to end at the model's rate, their true units as
``TruthUnit``) → segment → recognise → monitor (score), one OS process each. The offline
reference segments the very same timeline (:meth:`streamer.io.clipstream.ClipStream.joints`)
with the segment node's parameters and replays it through the recogniser, so with lossless
``all`` edges live and offline final labels must be equal.
"""
from __future__ import annotations

import itertools
import re
from pathlib import Path

from streamer.commands.demo import recognise_input
from streamer.recognise.evaluation import format_summary, match_units

CLIPS_CONFIG = """\
# clip files through the live pipeline (written by tools/eval_live.py --clips)
[pipeline]
name = "{name}"
ready_timeout_s = 180.0

[[nodes]]
id = "clips"
kind = "clips"
[nodes.params]
paths = {paths}
fps = {fps}
speed = {speed}
gap_s = {gap_s}

[[nodes]]
id = "segment"
kind = "segment"
[nodes.params]
model = "{model}"
[nodes.inputs]
joints = "clips/joints"

[[nodes]]
id = "recognise"
kind = "recognise"
[nodes.params]
model = "{model}"
[nodes.inputs]
{recognise_input}

[[nodes]]
id = "monitor"
kind = "monitor"
[nodes.params]
score = true
[nodes.inputs]
labels = "recognise/labels"
truth = "clips/units"
"""
#: what the harness subscribes to (lossily, as any outside program: it never holds the pipeline
#: back). The truth is known offline; the latency is the monitor's.
TOPICS = ["recognise/labels", "segment/segments", "clips/heartbeat", "segment/heartbeat",
          "recognise/heartbeat", "monitor/heartbeat"]
MONITOR_RE = re.compile(r"units: (\d+) correct: (\d+) .* latency_p50_s: (\S+)")


def write_clips_config(path: Path, clips: list[str], model: Path, *, speed: float, fps: float,
                       gap_s: float, name: str) -> Path:
    path.write_text(CLIPS_CONFIG.format(name=name, paths="[" + ", ".join(f'"{Path(c).resolve()}"' for c in clips) + "]",
                                        fps=float(fps), speed=float(speed), gap_s=float(gap_s),
                                        model=Path(model).resolve(), recognise_input=recognise_input(model, "clips/joints")))
    return path


def offline(clips: list[str], model, gap_s: float):
    """(stream, final ActionLabels) of the clips' timeline segmented and recognised in-process."""
    from streamer.io.clipstream import ClipStream
    from streamer.io.splits import select_clips
    from streamer.recognise.training import recording_labels
    stream = ClipStream(select_clips(clips).clips, model.fps, gap_s)
    return stream, recording_labels(model, stream.joints(), stream.fps)


def analyse_clips(live, stream, off_labels, summary_re) -> dict:
    """One-to-one scores of the live finals, the monitor's summary (its latency: TruthUnit
    arrival → final label arrival, wall clock), and the comparison with the offline labels of
    the same timeline (whose latency is in stream time: deciding frame − the unit's last frame)."""
    truth = stream.truth()
    fin = live.finals()
    flab = [(r.start_frame, r.end_frame, r.label) for _, r in fin]
    sc = match_units(truth, flab)
    off = [(r.start_frame, r.end_frame, r.label) for r in off_labels]
    osc = match_units(truth, off, label_times=[r.stamp_ns / 1e9 for r in off_labels],
                      truth_times=[(e - 1) / stream.fps for _, e, _ in truth])
    hb = live.records("clips/heartbeat")
    m = summary_re.search(live.out)
    mon = MONITOR_RE.search(m.group(1)) if m else None
    return {"score": sc, "offline": osc, "monitor": m.group(1) if m else "(no monitor summary)",
            "monitor_units": int(mon.group(1)) if mon else -1, "monitor_correct": int(mon.group(2)) if mon else -1,
            "latency_p50_s": float(mon.group(3)) if mon else float("nan"), "same_as_offline": flab == off,
            "ordered": all(a[1] <= b[0] for a, b in itertools.pairwise(flab)), "finals": len(flab),
            "provisional": sum(1 for _, _, r in live.got.get("recognise/labels", []) if not r.final),
            "sent_joints": dict(hb[-1].stats).get("sent_joints", 0) if hb else 0, "n_frames": stream.n_frames,
            "differ": [(x, y) for x, y in zip(flab, off) if x != y][:3], "rc": live.rc}


def report_clips(a: dict, wall_s: float, speed: float) -> list[str]:
    sc, osc = a["score"], a["offline"]
    out = [f"live (speed {speed:g}, {wall_s:.0f} s wall): {a['sent_joints']}/{a['n_frames']} frames published, "
           f"{a['finals']} finals ordered {a['ordered']}, {a['provisional']} provisional; live == offline: "
           f"{a['same_as_offline']}"
           + (f" (first differences live/offline {a['differ']})" if a["differ"] else "") + f"; exit {a['rc']}"]
    out += ["live: " + x for x in format_summary(sc)]
    out.append(f"monitor: {a['monitor']} (latency: wall clock at speed {speed:g}, TruthUnit arrival → final label)")
    out.append(f"offline (same timeline, in-process): accuracy {osc.accuracy:.4f} F1@0.5 {osc.f1_score(0.5):.3f} "
               f"insertions {osc.insertions}; final-label latency in stream time median "
               f"{osc.latency_quantile(0.5):.3f} s, p90 {osc.latency_quantile(0.9):.3f} s")
    return out


def main(a, run_live, summary_re) -> int:
    """``tools/eval_live.py --clips`` (``a``: its arguments; ``run_live``: its process runner)."""
    import tempfile
    import time

    from streamer.commands.demo import default_model
    from streamer.io.clipstream import clip_files
    from streamer.io.splits import Split, parse_subjects, select_clips
    from streamer.recognise.model import load_model
    model_path = Path(a.model) if a.model else default_model()
    model = load_model(model_path)
    split = None
    if a.subjects or a.exclude_subjects:
        split = Split(parse_subjects(a.subjects), parse_subjects(a.exclude_subjects) or ())
    clips = [c.path for c in select_clips(clip_files(a.clips), split).clips]
    tmp = tempfile.TemporaryDirectory(prefix="eval-live-") if not a.dir else None
    base = Path(a.dir or tmp.name)
    base.mkdir(parents=True, exist_ok=True)
    cfg = write_clips_config(base / "clips.toml", clips, model_path, speed=a.speed, fps=model.fps,
                             gap_s=a.gap_s, name="evalclips")
    print(f"model {model_path}; {len(clips)} clips at {model.fps:g} fps, speed {a.speed:g}, in {base}", flush=True)
    t = time.monotonic()
    live = run_live(cfg, timeout_s=120, log_path=base / "clips.run.log", deadline_s=7200, topics=TOPICS)
    t_live = time.monotonic() - t
    if live.rc != 0:
        print(live.out[-3000:], flush=True)
    stream, off = offline(clips, model, a.gap_s)
    r = analyse_clips(live, stream, off, summary_re)
    print("\n".join(report_clips(r, t_live, a.speed)), flush=True)
    sc = r["score"]
    print(f"live_accuracy: {sc.accuracy:.3f} live_f1_50: {sc.f1_score(0.5):.3f} provisional_labels: "
          f"{r['provisional']} final_latency_p50_s: {r['latency_p50_s']:.3f} "
          f"offline_accuracy: {r['offline'].accuracy:.3f}")
    if tmp is not None:
        tmp.cleanup()
    return 0 if live.rc == 0 else 1

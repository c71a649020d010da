"""Behaviour units on synthetic sessions with planted behaviours: mining, then live recognition.

Sessions come from :func:`streamer.synth.planted.planted_script` (default plants
punch–uppercut–kick and march–march–bend–bend_up, placed with probability 0.35 among random
units, never two in a row) performed by performers of held-out seeds (the default model was
trained on seeds 0 and 1's), skeleton level with 2 mm joint noise. True behaviours = the plants plus the
structural pairs bend+bend_up and squat+squat_up (the generator always follows bend with bend_up).

**Mining** (``--mine-sessions`` sessions from ``--mine-seed``): every session is segmented and
recognised offline with the model (the recogniser's own final labels, not the truth) and mined
(:func:`streamer.behaviours.mine.mine`, ``--support`` etc.; runs of one label fused into one
unit, ``merge_repeats``, because the segment-based recogniser often labels one long march as two or
three march units — the plants therefore repeat no unit; units whose posterior of their own label is
below 0.99 are left out, ``min_confidence``: the recogniser often labels the start of a punch
as a short uppercut, a recurring "uppercut+punch" of its output, and such fragments are less
sure — on validation sessions (seeds 701-2001) the filter kept 98 % of the right labels and 19 %
of the wrong ones, and took "uppercut+punch" from support 52 out of the frequent sequences). Printed: the selected behaviours,
precision and recall of their unit sequences against the true ones, and the *unplanted* ones —
selected behaviours that are no true behaviour, all of which have support ≥ the threshold by
construction. For reference the same on the true units, and how many of the frequent sequences
(the ``[[pattern]]`` list) are no part of a true behaviour.

**Live** (``--live-sessions`` other sessions from ``--live-seed``): each session is written as a
joints recording (``pose/joints`` Joints3D per frame + ``truth/units``) and run through the
processes — a replayer standing in for pose (real time, ``--speed``) → segment → recognise →
behaviours (the file mined above) — while this process subscribes. Measured: behaviour-level
segmental F1@0.5 of the final BehaviourLabels against the true occurrences (frames of the first
unit's start to the last unit's end, same name = same unit sequence), and the latency of each
true-positive final label = its arrival − the arrival of the final ActionLabel of its last unit.

Last line: ``mining_precision: P mining_recall: R unplanted: U live_f1_50: F latency_p50_s: L``.

    python tools/eval_behaviours.py                 # mining 20 x 40 units, live 2 x 40 units (~5 min)
    python tools/eval_behaviours.py --quick         # mining 6 x 30, live 1 x 25
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from eval_live import run_live

from streamer.behaviours.mine import MineParams, mine
from streamer.behaviours.score import f1, f1_counts, pattern_scores
from streamer.behaviours.sets import dumps_behaviours
from streamer.behaviours.timeline import Timeline, Unit, unit_of
from streamer.commands.demo import default_model, primitives_model, recognise_input
from streamer.io.recording import RecordingWriter
from streamer.messages import Joints3D, TruthUnit
from streamer.recognise.labels import settled_with
from streamer.recognise.model import load_model
from streamer.recognise.training import recording_labels
from streamer.synth.motion import corrupt, generate_session, random_performer
from streamer.synth.planted import DEFAULT_PLANTS, STRUCTURAL, parse_plants, planted_script

START_NS = 1_700_000_000_000_000_000


def make_session(seed: int, units: int, plant_prob: float, noise_mm: float, plants=DEFAULT_PLANTS):
    """(clip, true occurrences [(start frame, end frame, name)]) of one planted session."""
    rng = np.random.default_rng(seed)
    perf = random_performer(rng, name=f"P{seed}")
    script, occ = planted_script(rng, units, plants, plant_prob)
    m = generate_session(script, perf, rng, position=(rng.normal(0, 0.1), rng.normal(0, 0.1), 0.0),
                         facing_deg=rng.normal(0, 10))
    clip = m.to_clip()
    clip.joints = corrupt(clip.joints, rng, noise_mm, 0.0).astype(np.float32)
    return clip, [(m.units[a][0], m.units[b][1], name) for name, a, b in occ]


def recognised_timeline(model, clip, name: str) -> Timeline:
    return Timeline(name, [unit_of(lab) for lab in recording_labels(model, clip.joints, clip.fps)])


def truth_timeline(clip, name: str) -> Timeline:
    return Timeline(name, [Unit(lab, s / clip.fps, e / clip.fps, int(s), int(e))
                           for (s, e), lab in zip(clip.segments, clip.segment_labels)])


def flat_set(bs) -> set[tuple[str, ...]]:
    return {b.sequence for b in bs.flat()}


def part_of_truth(seq: tuple[str, ...], true: set[tuple[str, ...]]) -> bool:
    n = len(seq)
    return any(t[i:i + n] == seq for t in true for i in range(len(t) - n + 1))


def mining_report(tag: str, bs, true) -> tuple[float, float, list]:
    got = flat_set(bs)
    prec, rec = pattern_scores(got, true)
    unplanted = sorted(got - true)
    print(f"{tag}: {len(bs.behaviours)} behaviours selected from {len(bs.patterns)} frequent sequences "
          f"(support ≥ {bs.mining['support']}); precision {prec:.3f} recall {rec:.3f}; unplanted {len(unplanted)}"
          + (f" {['+'.join(u) for u in unplanted]}" if unplanted else ""))
    for b in bs.behaviours:
        print(f"    {b.stats['rank']:2d}. {b.name:34s} support {b.stats['support']:3d}  gain {b.stats['gain_bits']:7.1f}"
              f"  {'true' if b.sequence in true or tuple(x for x in b.name.split('+')) in true else 'UNPLANTED'}")
    loose = [r for r in bs.patterns if not part_of_truth(tuple(r["sequence"]), true)]
    print(f"    frequent sequences that are no part of a true behaviour: {len(loose)}"
          + (f" (largest support {max(r['support'] for r in loose)}: "
             f"{'+'.join(max(loose, key=lambda r: r['support'])['sequence'])})" if loose else ""))
    return prec, rec, unplanted


def write_joints_recording(path: Path, clip, occ) -> None:
    per = 1e9 / clip.fps
    ends: dict[int, list] = {}
    for (s, e), lab in zip(clip.segments, clip.segment_labels):
        ends.setdefault(int(e) - 1, []).append((int(s), int(e), lab))
    with RecordingWriter(path) as w:
        for f, j in enumerate(clip.joints):
            stamp = START_NS + round(f * per)
            w.write("pose/joints", Joints3D(stamp, f, j.astype(np.float32), np.isfinite(j).all(1),
                                            np.zeros(16, np.uint8), np.full(16, np.nan, np.float32)))
            for s, e, lab in ends.get(f, ()):
                w.write("truth/units", TruthUnit(stamp, s, e, START_NS + round(s * per), START_NS + round(e * per), lab))
        w.attach("behaviours_truth.json", json.dumps(occ).encode(), "application/json")


CONFIG = """\
[pipeline]
name = "{name}"
ready_timeout_s = 180.0

[[nodes]]
id = "pose"                   # the replayer stands in for pose: consumers keep pose/joints
kind = "replayer"
[nodes.params]
path = "{recording}"
topics = ["pose/joints", "truth/units"]
speed = {speed}

[[nodes]]
id = "segment"
kind = "segment"
[nodes.params]
model = "{segment_model}"
[nodes.inputs]
joints = "pose/joints"

[[nodes]]
id = "recognise"
kind = "recognise"
[nodes.params]
model = "{model}"
[nodes.inputs]
{recognise_input}

[[nodes]]
id = "behaviours"
kind = "behaviours"
[nodes.params]
behaviours = "{behaviours}"
model = "{model}"
[nodes.inputs]
labels = "recognise/labels"
"""
TOPICS = ["recognise/labels", "behaviours/behaviours", "pose/units", "pose/heartbeat", "segment/heartbeat",
          "recognise/heartbeat", "behaviours/heartbeat"]


def live_session(base: Path, seed: int, clip, occ, model_path: Path, bfile: Path, speed: float) -> dict:
    rec, cfg = base / f"live{seed}.mcap", base / f"live{seed}.toml"
    write_joints_recording(rec, clip, occ)
    cfg.write_text(CONFIG.format(name=f"evalbeh{seed}", recording=rec, speed=float(speed), model=model_path,
                                 segment_model=primitives_model(model_path),
                                 recognise_input=recognise_input(model_path, "pose/joints"), behaviours=bfile))
    live = run_live(cfg, timeout_s=120, log_path=base / f"live{seed}.log", topics=TOPICS)
    labels = live.got.get("recognise/labels", [])
    unit_final = {r.unit_index: t for t, r in settled_with((t, r) for t, _, r in labels)}
    beh = [(t, r) for t, _, r in live.got.get("behaviours/behaviours", [])]
    finals = settled_with(beh)                              # a revision moves its occurrence's end
    pred = [(r.start_frame, r.end_frame, r.name) for _, r in finals]
    tp, fp, fn = f1_counts(occ, pred, 0.5)
    lat = []
    hit = np.zeros(len(occ), bool)
    for t, r in sorted(finals, key=lambda x: x[1].start_frame):    # latency of the true positives
        ious = [(min(e, r.end_frame) - max(s, r.start_frame)) / (max(e, r.end_frame) - min(s, r.start_frame))
                if n == r.name else 0.0 for s, e, n in occ]
        k = int(np.argmax(ious)) if ious else -1
        if k >= 0 and ious[k] >= 0.5 and not hit[k] and len(r.unit_indices) and int(r.unit_indices[-1]) in unit_final:
            hit[k] = True
            lat.append((t - unit_final[int(r.unit_indices[-1])]) / 1e9)
    return {"tp": tp, "fp": fp, "fn": fn, "latency": lat, "finals": len(finals), "provisional": sum(not r.final for _, r in beh),
            "unit_finals": len(unit_final), "rc": live.rc, "out": live.out,
            "stats": dict(live.records("behaviours/heartbeat")[-1].stats) if live.records("behaviours/heartbeat") else {}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mine-sessions", type=int, default=20)
    ap.add_argument("--mine-seed", type=int, default=501)
    ap.add_argument("--live-sessions", type=int, default=2)
    ap.add_argument("--live-seed", type=int, default=601)
    ap.add_argument("--units", type=int, default=40, help="action units per mining session")
    ap.add_argument("--live-units", type=int, default=40, help="action units per live session")
    ap.add_argument("--plant-prob", type=float, default=0.35)
    ap.add_argument("--noise-mm", type=float, default=2.0)
    ap.add_argument("--support", type=float, default=0.5, help="mining support (count, or fraction of sessions)")
    ap.add_argument("--max-gap", type=float, default=2.0)
    ap.add_argument("--max-skip", type=int, default=0)
    ap.add_argument("--min-duration", type=float, default=0.0)
    ap.add_argument("--min-confidence", type=float, default=0.99,
                    help="ignore recognised units less sure of their label (default 0.99, see above)")
    ap.add_argument("--no-merge-repeats", dest="merge_repeats", action="store_false",
                    help="mine the recognised labels as they are (default: runs of one label fused, see above)")
    ap.add_argument("--plant", action="append", default=[], help="planted behaviours (default: the default plants)")
    ap.add_argument("--speed", type=float, default=1.0, help="live replay speed (1 = real time)")
    ap.add_argument("--model", help="model file (default: configs/model-default.npz)")
    ap.add_argument("--dir", help="keep recordings, configs and the behaviour file here")
    ap.add_argument("--quick", action="store_true", help="mining 6 x 30 units, live 1 x 25")
    ap.add_argument("--no-live", action="store_true", help="mining only")
    a = ap.parse_args(argv)
    if a.quick:
        a.mine_sessions, a.units, a.live_sessions, a.live_units = 6, 30, 1, 25
    model_path = Path(a.model) if a.model else default_model()
    model = load_model(model_path)
    tmp = tempfile.TemporaryDirectory(prefix="eval-beh-") if not a.dir else None
    base = Path(a.dir or tmp.name)
    base.mkdir(parents=True, exist_ok=True)
    plants = parse_plants(a.plant) if a.plant else DEFAULT_PLANTS
    true = set(plants.values()) | set(STRUCTURAL.values())
    print(f"model {model_path}; true behaviours: {', '.join('+'.join(t) for t in sorted(true))}", flush=True)
    rec_tl, truth_tl = [], []
    n_true = 0
    for i in range(a.mine_sessions):
        clip, occ = make_session(a.mine_seed + i, a.units, a.plant_prob, a.noise_mm, plants)
        n_true += len(occ)
        rec_tl.append(recognised_timeline(model, clip, f"mine{a.mine_seed + i}"))
        truth_tl.append(truth_timeline(clip, f"mine{a.mine_seed + i}"))
    agree = sum(len(t.units) for t in truth_tl), sum(len(t.units) for t in rec_tl)
    print(f"mining sessions: {a.mine_sessions} x {a.units} units (seeds {a.mine_seed}..), {n_true} true "
          f"occurrences; {agree[0]} true units, {agree[1]} recognised final labels", flush=True)
    mp = MineParams(min_support=a.support, max_gap_s=a.max_gap, max_skip=a.max_skip, min_duration_s=a.min_duration,
                    min_confidence=a.min_confidence, merge_repeats=a.merge_repeats)
    mining_report("truth (reference)", mine(truth_tl, mp), true)
    bs = mine(rec_tl, mp)
    prec, rec, unplanted = mining_report("recognised (the check)", bs, true)
    bfile = base / "behaviours.toml"
    bfile.write_text(dumps_behaviours(bs, f"tools/eval_behaviours.py: mined from {a.mine_sessions} recognised sessions"))
    f1_50, lat_p50 = float("nan"), float("nan")
    if not a.no_live and a.live_sessions > 0:
        tot = [0, 0, 0]
        lat: list[float] = []
        for i in range(a.live_sessions):
            seed = a.live_seed + i
            clip, occ = make_session(seed, a.live_units, a.plant_prob, a.noise_mm, plants)
            r = live_session(base, seed, clip, occ, model_path.resolve(), bfile.resolve(), a.speed)
            tot = [x + y for x, y in zip(tot, (r["tp"], r["fp"], r["fn"]))]
            lat += r["latency"]
            print(f"live session seed {seed}: {len(occ)} true occurrences, {r['finals']} final / {r['provisional']} "
                  f"provisional BehaviourLabels ({r['unit_finals']} final unit labels); tp {r['tp']} fp {r['fp']} "
                  f"fn {r['fn']}, F1@0.5 {f1(r['tp'], r['fp'], r['fn']):.3f}; latency after the last unit's final label "
                  f"median {np.median(r['latency']) if r['latency'] else float('nan'):.3f} s max "
                  f"{max(r['latency'], default=float('nan')):.3f} s; node stats {r['stats']}; exit {r['rc']}", flush=True)
            if r["rc"] != 0:
                print(r["out"][-3000:])
        f1_50 = f1(*tot)
        lat_p50 = float(np.median(lat)) if lat else float("nan")
    print(f"mining_precision: {prec:.3f} mining_recall: {rec:.3f} unplanted: {len(unplanted)} "
          f"live_f1_50: {f1_50:.3f} latency_p50_s: {lat_p50:.3f}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The live pipeline end to end, as real processes: replayer (as camera) → pose → segment →
recognise → monitor, run by ``streamer run`` on the demo config, against ``streamer label``
on the same synthetic recording (4 units, fixed seed; ~30 s warm, more on a cold numba cache).

The live and offline runs see the same frames when pose keeps up (the frames input is
``fresh``: a frame that waited longer than 200 ms for pose is dropped, and then the
segmentation, hence the labels, may legitimately differ); that is checked with pose's own
heartbeat counters.
"""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from streamer.commands.demo import default_model, write_config
from streamer.messages import ActionLabel, TruthUnit

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]
N_UNITS, SEED, SPEED = 4, 7, 1.0
N_CLASSES = 8


def _eval_live():
    spec = importlib.util.spec_from_file_location("eval_live", REPO / "tools" / "eval_live.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("eval_live", mod)   # its dataclasses resolve annotations via sys.modules
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    ev = _eval_live()
    d = tmp_path_factory.mktemp("live")
    rec = d / "session.mcap"
    ev.render(rec, N_UNITS, SEED)
    cfg = write_config(d / "live.toml", rec, default_model(), speed=SPEED, name="test-live")
    live = ev.run_live(cfg, timeout_s=120)
    assert live.rc == 0, live.out[-4000:]
    offline = ev.run_offline(rec, cfg)
    truth = ev.truth_units(rec)
    n_frames = sum(1 for m in ev.RecordingReader(rec) if m.topic == "camera/frames")
    a = ev.analyse(truth, live, offline, SPEED)
    print(ev.report_line(1, SEED, a))               # shown with pytest -rA / -s
    return ev, truth, live, offline, a, n_frames


def test_labels_reach_a_consumer_provisional_first_then_final(session):
    _ev, truth, _live, _offline, a, n_frames = session
    assert len(truth) == N_UNITS
    assert a["finals"] >= 1 and a["provisional"] >= 1
    assert a["prov_before_final"] == a["provisional"]  # every provisional precedes its unit's final
    assert a["units_with_prov"] >= 1
    assert a["replayed"] == n_frames                   # the replayer published the whole session


def test_final_labels_are_ordered_and_cover_the_session(session):
    _ev, truth, live, _offline, a, _n_frames = session
    assert a["ordered"]
    if a["pose_dropped"] == 0:       # frames dropped on pose's input change the segments' bounds
        assert a["coverage"] >= 0.9, a
    from streamer.recognise.evaluation import overlaps
    ov = overlaps(truth, [(r.start_frame, r.end_frame, r.label) for _, r in live.finals()])
    assert (ov.sum(axis=1) > 0).all(), ov               # every true unit overlaps some final label
    # chance is 1/8 per unit; a broken pipeline (constant or random labels) rarely gets 2 of 4
    assert a["accuracy"] >= 1 / N_CLASSES + 0.1, a
    assert len(a["latency_s"]) == N_UNITS and all(math.isfinite(x) for x in a["latency_s"])
    assert "units: 4" in a["monitor"]                  # the monitor node printed its summary


def test_live_equals_offline_when_pose_keeps_up(session):
    _ev, _truth, live, _offline, a, n_frames = session
    processed = a["pose_recv"]                         # frames pose took (the others were dropped)
    assert processed + a["pose_dropped"] == n_frames
    live_finals = [(r.start_frame, r.end_frame, r.label) for _, r in live.finals()]
    off_finals = a["offline_labels"]                   # streamer label's, revisions applied
    if processed == n_frames:
        assert live_finals == off_finals
        assert a["offline_accuracy"] == a["accuracy"]
    else:  # pose dropped frames (an overloaded machine): the labels may differ, most must agree
        print(f"pose processed {processed}/{n_frames} frames; matched class agrees on {a['agree']}/{a['units']}")
        assert a["agree"] >= a["units"] / 2, (live_finals, off_finals)


def _label(unit, s, e, label, final, classes=("bend", "kick", "punch")):
    post = np.array([0.8 if c == label else 0.1 for c in classes])
    return ActionLabel(stamp_ns=e, unit_index=unit, start_frame=s, end_frame=e, start_ns=s, end_ns=e, label=label,
                       final=final, classes=classes, posterior=post, log_likelihood=np.log(post))


def test_monitor_marks_labels_and_scores_like_match_units(capsys):
    """In-process (no sockets): the monitor's verdicts and summary agree with match_units."""
    from nodes.monitor import Monitor
    from streamer.recognise.evaluation import match_units
    from streamer.runtime.node import NodeContext, run_inline
    truth = [(0, 30, "kick"), (30, 60, "bend"), (60, 90, "punch")]
    finals = [(0, 28, "kick"), (28, 40, "punch"), (40, 65, "bend"), (65, 95, "kick")]
    feed = []
    for k, (fs, fe, fc) in enumerate(finals):
        feed.append(("labels", _label(k, fs, fs + 3, fc, False)))
        if k < len(truth):   # a true unit is published at its end, before the final label closing it
            ts, te, tc = truth[k]
            feed.append(("truth", TruthUnit(stamp_ns=te, start_frame=ts, end_frame=te, start_ns=ts, end_ns=te,
                                            label=tc)))
        feed.append(("labels", _label(k, fs, fe, fc, True)))
    mon = Monitor("monitor", {"score": True}, NodeContext.for_tests("monitor"))
    run_inline(mon, feed)
    out = capsys.readouterr().out.splitlines()
    assert [ln.split()[-1] for ln in out[:4]] == ["ok", "bend", "ok", "punch"]   # "WRONG, true <class>"
    sc = match_units(truth, finals)
    s = mon.summary()
    assert (s["units"], s["correct"], s["insertions"], s["finals"], s["provisional"]) == (3, sc.correct, 1, 4, 4)
    assert out[-1].startswith(f"units: 3 correct: {sc.correct} accuracy: {sc.accuracy:.3f} "
                              f"f1_50: {sc.f1_score(0.5):.3f} insertions: 1 merged: 0 ")


def test_monitor_credits_one_label_once(capsys):
    """Two back-to-back kicks decoded as one kick: one correct, one error (was 2/2 and 1.000)."""
    from nodes.monitor import Monitor
    from streamer.runtime.node import NodeContext, run_inline
    feed = [("truth", TruthUnit(stamp_ns=0, start_frame=0, end_frame=30, start_ns=0, end_ns=0, label="kick")),
            ("truth", TruthUnit(stamp_ns=0, start_frame=30, end_frame=60, start_ns=0, end_ns=0, label="kick")),
            ("labels", _label(0, 0, 60, "kick", True)),
            ("truth", TruthUnit(stamp_ns=0, start_frame=60, end_frame=90, start_ns=0, end_ns=0, label="bend")),
            ("labels", _label(1, 60, 80, "bend", True)), ("labels", _label(2, 80, 90, "bend", True))]
    mon = Monitor("monitor", {"score": True}, NodeContext.for_tests("monitor"))
    run_inline(mon, feed)
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("ok") and out[1].endswith("ok") and out[2].endswith("extra, true bend already labelled")
    s = mon.summary()
    assert (s["units"], s["correct"], s["insertions"], s["merged"]) == (3, 2, 1, 1)
    assert out[-1].startswith("units: 3 correct: 2 accuracy: 0.667 ")

"""Final labels and their revisions (streamer.recognise.labels) and every consumer of them."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from streamer.messages import ActionLabel
from streamer.recognise.labels import Finals, settled, settled_with


def lab(index: int, start: int, end: int, label: str = "walk", final: bool = True, stamp: int = 0) -> ActionLabel:
    return ActionLabel(stamp_ns=stamp, unit_index=index, start_frame=start, end_frame=end, start_ns=start * 10,
                       end_ns=end * 10, label=label, final=final, classes=("walk", "wave"),
                       posterior=np.array([0.9, 0.1]), log_likelihood=np.array([-1.0, -3.0]))


STREAM = [lab(0, 0, 5, final=False), lab(0, 0, 8, stamp=1), lab(0, 0, 20, stamp=2),   # final, revision
          lab(1, 20, 24, "wave", final=False), lab(1, 20, 30, "wave", stamp=3),
          lab(1, 20, 44, "wave", stamp=4), lab(1, 20, 50, "wave", stamp=5),               # two revisions
          lab(2, 60, 70, stamp=6)]


def test_settled_keeps_one_label_per_unit_with_its_last_end_and_first_stamp():
    out = settled(STREAM)
    assert [(x.unit_index, x.start_frame, x.end_frame, x.label) for x in out] == [
        (0, 0, 20, "walk"), (1, 20, 50, "wave"), (2, 60, 70, "walk")]
    assert [x.end_ns for x in out] == [200, 500, 700]
    assert [x.stamp_ns for x in out] == [1, 3, 6]                 # when the class was decided


def test_settled_with_keeps_the_first_final_arrival():
    pairs = [(100 + k, x) for k, x in enumerate(STREAM)]
    assert [(t, x.end_frame) for t, x in settled_with(pairs)] == [(101, 20), (104, 50), (107, 70)]


def test_finals_reports_each_record_and_a_restart_starts_a_new_unit():
    f = Finals()
    assert [f.add(x) for x in STREAM] == [None, "new", "revised", None, "new", "revised", "revised", "new"]
    f.restart()                                  # the recogniser restarted: numbering from 0 again
    assert f.add(lab(2, 0, 4)) == "new"          # the same unit_index as the last final: a new unit
    assert f.add(lab(2, 0, 9)) == "revised"
    assert [(x.unit_index, x.end_frame) for x in f.labels][-2:] == [(2, 70), (2, 9)]


def test_monitor_scores_the_revised_ends_and_counts_one_final(capsys):
    """A label published at a third of its unit (IoU 0.33) and revised to its end: F1@0.5 1, one
    final; the revision line only with provisional = true; a restart of the recogniser makes an
    equal unit_index a new unit."""
    from nodes.monitor import Monitor
    from streamer.messages import TruthUnit
    from streamer.runtime.node import NodeContext, run_inline
    truth = [("truth", TruthUnit(stamp_ns=0, start_frame=0, end_frame=30, start_ns=0, end_ns=0, label="walk"))]
    for prov in (False, True):
        mon = Monitor("monitor", {"score": True, "provisional": prov}, NodeContext.for_tests("monitor"))
        run_inline(mon, truth + [("labels", lab(0, 0, 10)), ("labels", lab(0, 0, 30))])
        s, out = mon.summary(), capsys.readouterr().out
        assert (s["correct"], s["finals"], s["f1_50"]) == (1, 1, 1.0)
        assert ("end  unit   0  frames     0-   30" in out) == prov
    mon = Monitor("monitor", {"score": True}, NodeContext.for_tests("monitor"))
    mon.open()
    mon.on_input("labels", lab(0, 0, 10))
    mon.on_upstream_restart("labels")
    mon.on_input("labels", lab(0, 40, 50))
    assert [f[:2] for f in mon.finals] == [(0, 10), (40, 50)]


def test_recognise_node_counts_a_revised_unit_once(tmp_path):
    """The node counts final_labels per unit and the decoder revised_labels, on a stream whose
    long units end after their early final labels."""
    from nodes.recognise import Recognise
    from streamer.messages import Joints3D
    from streamer.runtime.node import NodeContext, run_inline
    from streamer.synth.motion import generate_session, random_performer, random_script
    rng = np.random.default_rng(3)
    m = generate_session(random_script(rng, 6), random_performer(rng), rng)
    feed = [("joints", Joints3D(stamp_ns=int(t * 1e9 / 30), frame_index=t, joints=m.joints[t].astype(np.float32),
                                valid=np.ones(16, bool), flags=np.zeros(16, np.uint8), reproj_px=np.zeros(16, np.float32)))
            for t in range(m.n_frames)]
    model = Path(__file__).resolve().parents[1] / "configs" / "model-default.npz"
    node = Recognise("recognise", {"model": str(model), "provisional": False}, NodeContext.for_tests("recognise"))
    out = [r for _, r in run_inline(node, feed)]
    units = settled(out)
    assert node.stats["revised_labels"] > 0 and len(out) == len(units) + node.stats["revised_labels"]
    assert node.stats["final_labels"] == len(units) >= 4
    # the producer restarts (frame numbers from 0 again) mid-stream: unit numbering goes on
    half = feed[: len(feed) // 2]
    node.open()
    out = [r for name, rec in half for _, r in node.on_input(name, rec)]
    node.on_upstream_restart("joints")
    out += [r for name, rec in half for _, r in node.on_input(name, rec)] + [r for _, r in node.flush()]
    first = [r.unit_index for r in settled(out)]
    assert first == sorted(set(first)) and len(first) >= 4 and node.stats["upstream_restart"] == 1


def test_behaviour_revisions_export_and_settle(tmp_path):
    """A final BehaviourLabel and its revision (the same occurrence): one behaviour unit with the
    later end, in the export session (recording and JSON lines) and through settled()."""
    import json

    from streamer.codec import to_jsonable
    from streamer.export import load_session
    from streamer.io.recording import RecordingWriter
    from streamer.messages import BehaviourLabel

    def beh(occ, end):
        return BehaviourLabel(stamp_ns=end, occurrence=occ, name="combo", final=True, probability=0.9, matched=2,
                              length=2, start_frame=0, end_frame=end, start_ns=0, end_ns=end * 33_333_333,
                              units=("walk", "wave"), behaviours=("combo",), unit_indices=np.array([0, 1]),
                              posterior=np.array([0.9]))
    recs = [beh(0, 30), beh(0, 45), beh(1, 60), beh(1, 61), beh(2, 90)]
    assert [(b.occurrence, b.end_frame) for b in settled(recs)] == [(0, 45), (1, 61), (2, 90)]
    with RecordingWriter(tmp_path / "b.mcap") as w:
        for b in recs:
            w.write("behaviours/behaviours", b)
    (tmp_path / "b.jsonl").write_text("".join(json.dumps({"topic": "behaviours/behaviours", **to_jsonable(b)}) + "\n"
                                              for b in recs))
    for src in ("b.mcap", "b.jsonl"):
        got = load_session([str(tmp_path / src)]).level("behaviour_unit")
        assert [(i.index, i.end_frame) for i in got] == [(0, 45), (1, 61), (2, 90)], src


def test_a_final_with_the_last_index_but_another_start_is_a_new_unit(tmp_path):
    """Two sources (or a restarted publisher) numbering from 0 again: the same unit_index with
    another start is a new unit, in settled() and in the export of a JSON-lines file."""
    import json

    from streamer.codec import to_jsonable
    from streamer.export import load_session
    recs = [lab(0, 0, 20), lab(0, 0, 30), lab(0, 40, 50), lab(0, 40, 55)]
    assert [(x.start_frame, x.end_frame) for x in settled(recs)] == [(0, 30), (40, 55)]
    (tmp_path / "l.jsonl").write_text("".join(json.dumps({"topic": "recognise/labels", **to_jsonable(x)}) + "\n"
                                              for x in recs))
    got = load_session([str(tmp_path / "l.jsonl")]).level("action_unit")
    assert [(i.start_frame, i.end_frame) for i in got] == [(0, 30), (40, 55)]

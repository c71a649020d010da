"""The ``clips`` source (streamer.io.clipstream + nodes/clips.py): the timeline, its records,
the node's errors, and the clips streamed through real segment → recognise → monitor processes
(live final labels equal the offline labels of the same timeline)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from streamer.errors import ConfigError
from streamer.io.clips import Clip, save_clip
from streamer.io.clipstream import ClipStream
from streamer.messages import Joints3D, TruthUnit

REPO = Path(__file__).resolve().parents[1]


def _clip(T, fps, label=None, segments=None, names=None, subject="s01", seed=0):
    rng = np.random.default_rng(seed)
    j = (rng.normal(0, 0.01, (T, 16, 3)) + np.linspace(0, 1, T)[:, None, None]).astype(np.float32)
    c = Clip(joints=j, fps=fps, label=label, subject=subject)
    if segments is not None:
        c.segments, c.segment_labels = np.array(segments, np.int64), tuple(names)
    return c


def test_timeline_records_and_truth():
    a = _clip(61, 60.0, label="kick")                                      # 1 s at 60 fps -> 31 frames at 30
    b = _clip(40, 30.0, segments=[(0, 10), (15, 40)], names=["bend", "squat"], seed=1)
    cs = ClipStream([a, b], fps=30.0, gap_s=0.5)
    assert cs.spans == [(0, 31), (46, 86)] and cs.n_frames == 86
    assert cs.truth() == [(0, 31, "kick"), (46, 56, "bend"), (61, 86, "squat")]
    recs = list(cs.records())
    joints = [r for o, r in recs if o == "joints"]
    assert all(isinstance(r, Joints3D) for r in joints) and [r.frame_index for r in joints] == list(range(86))
    assert [r.stamp_ns for r in joints[:3]] == [0, 33333333, 66666667]
    np.testing.assert_allclose(np.stack([r.joints for r in joints]), cs.joints().astype(np.float32))
    np.testing.assert_allclose(joints[2].joints, a.joints[4], atol=1e-6)  # every 2nd frame of the 60 fps clip
    gap = joints[31:46]
    assert all(not r.valid.any() and (r.flags == 3).all() and np.isnan(r.joints).all() for r in gap)
    assert joints[0].valid.all() and (joints[0].flags == 0).all()
    # each TruthUnit comes right after the last frame of its unit
    order = [(o, r.frame_index if o == "joints" else (r.start_frame, r.end_frame)) for o, r in recs]
    for s, e, _ in cs.truth():
        k = order.index(("units", (s, e)))
        assert order[k - 1] == ("joints", e - 1)
    units = [r for o, r in recs if o == "units"]
    assert all(isinstance(u, TruthUnit) for u in units) and units[1].stamp_ns == round(55 * 1e9 / 30)
    looped = [r.frame_index for o, r in cs.records(first=86 + 15) if o == "joints"]
    assert looped[0] == 101 and looped[-1] == 101 + 85


def test_rates_must_agree_or_be_given():
    with pytest.raises(ConfigError, match="different frame rates"):
        ClipStream([_clip(10, 30.0, "a"), _clip(10, 15.0, "b")])
    assert ClipStream([_clip(10, 30.0, "a"), _clip(10, 15.0, "b")], fps=15.0).fps == 15.0


def test_node_params_paths_and_bad_clips(tmp_path, caplog):
    from nodes.clips import ClipsSource
    from streamer.runtime.node import NodeContext
    d = tmp_path / "clips"
    d.mkdir()
    save_clip(d / "a.npz", _clip(20, 30.0, "kick", subject="s01"))
    save_clip(d / "b.npz", _clip(20, 30.0, "bend", subject="s02"))
    nan = _clip(20, 30.0, "bend", subject="s02")
    nan.joints[:] = np.nan
    save_clip(d / "nan.npz", nan)
    np.savez(d / "bad.npz", joints=np.zeros((5, 3)), fps=30.0, label="x")
    ctx = NodeContext.for_tests("clips", config_dir=tmp_path)
    with pytest.raises(ConfigError, match="does not exist"):
        ClipsSource("clips", {"paths": ["nowhere/"]}, ctx)
    with pytest.raises(ConfigError, match="non-empty list"):
        ClipsSource("clips", {"paths": []}, ctx)
    node = ClipsSource("clips", {"paths": ["clips"], "speed": 0.0, "gap_s": 0.0, "subjects": "2"}, ctx)
    node.open()
    out = list(node.produce())
    assert node.stats["clips"] == 1 and node.stats["clips_skipped"] == 2
    assert sum(o == "joints" for o, _ in out) == 20 and [r.label for o, r in out if o == "units"] == ["bend"]
    text = caplog.text
    assert "no joint data (all NaN): nan.npz" in text and "unreadable" in text and "bad.npz" in text


def _tool(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_clips_through_live_processes_equal_offline(tmp_path):
    """Real processes (streamer run): clips → segment → recognise → monitor over ipc."""
    from streamer.commands.demo import default_model
    from streamer.recognise.model import load_model
    from streamer.synth.motion import generate_session, random_performer
    ev, lc = _tool("eval_live"), _tool("live_clips")
    rng = np.random.default_rng(3)
    perf = random_performer(rng)
    paths = []
    for i, script in enumerate((["kick", "punch", "squat", "squat_up"], ["bend", "bend_up", "march"])):
        paths.append(tmp_path / f"s{i}.npz")
        save_clip(paths[-1], generate_session(script, perf, rng).to_clip())
    model = load_model(default_model())
    cfg = lc.write_clips_config(tmp_path / "c.toml", [str(p) for p in paths], default_model(), speed=0.0,
                                fps=model.fps, gap_s=1.0, name="test-clips")
    live = ev.run_live(cfg, timeout_s=120, topics=lc.TOPICS)
    assert live.rc == 0, live.out[-4000:]
    stream, off = lc.offline([str(p) for p in paths], model, 1.0)
    a = lc.analyse_clips(live, stream, off, ev.SUMMARY_RE)
    assert a["sent_joints"] == stream.n_frames == a["n_frames"]
    assert a["same_as_offline"], a["differ"]                  # `all` edges: nothing lost, same labels
    assert a["score"].n == 7 and a["score"].accuracy == a["offline"].accuracy
    assert a["score"].accuracy >= 3 / 7, a["score"].pred     # chance is 1/8 per unit
    # the monitor got every true unit and scored like the harness
    assert (a["monitor_units"], a["monitor_correct"]) == (7, a["score"].correct), live.out[-3000:]

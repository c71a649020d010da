"""Recorder and replayer: round trip, truncation, pacing (in-process and over real processes)."""
from __future__ import annotations

import logging
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nodes import KINDS
from streamer.config import load_pipeline
from streamer.io.recording import RecordingWriter, read_all
from streamer.io.replay import Pacer, recording_channels
from streamer.messages import FrameSet, Heartbeat, Joints3D
from streamer.runtime.inline import run_graph
from streamer.runtime.plan import validate

PY = sys.executable


def joints(i: int) -> Joints3D:
    return Joints3D(stamp_ns=1_000_000_000 + i * 50_000_000, frame_index=i,
                    joints=np.full((16, 3), i, np.float32), valid=np.ones(16, bool),
                    flags=np.zeros(16, np.uint8), reproj_px=np.full(16, np.nan, np.float32))


def frames(i: int) -> FrameSet:
    return FrameSet(stamp_ns=1_000_000_000 + i * 50_000_000 + 1, frame_index=i, cameras=("a", "b"),
                    encoding="gray8", images=(bytes([i % 256]) * 12, b""),
                    stamps_ns=np.array([i, i], np.int64), sizes=np.array([[4, 3], [4, 3]], np.int32))


CALIB = b"[cam_0]\nname = \"a\"\n"


def make_recording(path: Path, n: int = 40) -> list[int]:
    """Write n joints + n frames (+ heartbeats); return each message's end offset in the file."""
    ends = []
    with RecordingWriter(path) as w:
        w.attach("calibration.toml", CALIB)
        for i in range(n):
            w.write("pose/joints", joints(i))
            ends.append(path.stat().st_size)
            w.write("camera/frames", frames(i))
            ends.append(path.stat().st_size)
            w.write("pose/heartbeat", Heartbeat(stamp_ns=i, node="pose", state="running", pid=1, stats={}))
            ends.append(path.stat().st_size)
    return ends


def write_config(d: Path, body: str) -> Path:
    p = d / "pipe.toml"
    p.write_text(body)
    return p


REPLAY_RECORD = """
[pipeline]
name = "rr"
[[nodes]]
id = "pose"
kind = "replayer"
params = {{ path = "in.mcap", speed = {speed}, topics = ["pose/joints"{extra}] }}
[[nodes]]
id = "rec"
kind = "recorder"
params = {{ path = "out.mcap", topics = ["pose/joints"{extra}] }}
"""


def test_round_trip_in_process(tmp_path):
    make_recording(tmp_path / "in.mcap")
    cfg = write_config(tmp_path, REPLAY_RECORD.format(speed=0, extra=""))
    plan = validate(load_pipeline(cfg), kinds=KINDS)
    assert plan.node("rec").inputs["pose/joints"].record is Joints3D  # resolved from the recording
    assert [n.id for n in plan.nodes] == ["rec", "pose"]  # consumers first
    out = run_graph(plan)
    assert len(out) == 40 and all(t == "pose/joints" for t, _ in out)
    msgs, reader = read_all(tmp_path / "out.mcap")
    assert not reader.truncated
    assert [m.topic for m in msgs] == ["pose/joints"] * 40
    assert all(m.record.equals(joints(i)) for i, m in enumerate(msgs))
    assert reader.attachments["pipeline.toml"].decode() == cfg.read_text()
    assert reader.attachments["calibration.toml"] == CALIB  # carried over from the source recording
    # a second run never overwrites: it writes out-1.mcap
    run_graph(plan)
    assert (tmp_path / "out-1.mcap").is_file() and len(read_all(tmp_path / "out.mcap")[0]) == 40


def test_replayer_rename_and_default_topics(tmp_path):
    make_recording(tmp_path / "in.mcap", n=3)
    assert recording_channels(tmp_path / "in.mcap") == {
        "pose/joints": "Joints3D", "camera/frames": "FrameSet", "pose/heartbeat": "Heartbeat"}
    cfg = write_config(tmp_path, """
[[nodes]]
id = "replay"
kind = "replayer"
params = { path = "in.mcap", speed = 0, rename = { "camera/frames" = "images" } }
""")
    plan = validate(load_pipeline(cfg), kinds=KINDS)
    assert plan.node("replay").outputs == {"images": FrameSet, "joints": Joints3D}  # no heartbeat
    out = run_graph(plan)
    assert [t for t, _ in out] == ["replay/joints", "replay/images"] * 3


def cut(src: Path, dst: Path, offset: int) -> None:
    dst.write_bytes(src.read_bytes()[:offset])


def test_truncated_recording_replays_every_complete_message(tmp_path, caplog):
    src = tmp_path / "full.mcap"
    ends = make_recording(src, n=30)
    size = src.stat().st_size
    rng = np.random.default_rng(7)
    offsets = list(rng.integers(8, size, 15)) + list(rng.choice(ends, 5))  # 5 exactly on a boundary
    for k, off in enumerate(offsets):
        cfg = write_config(tmp_path, f"""
[[nodes]]
id = "pose"
kind = "replayer"
params = {{ path = "cut{k}.mcap", speed = 0, topics = [] }}
""")
        cut(src, tmp_path / f"cut{k}.mcap", int(off))
        caplog.clear()
        with caplog.at_level(logging.INFO):
            plan = validate(load_pipeline(cfg), kinds=KINDS)  # plan-time channel scan must not log
            assert not caplog.records
            out = run_graph(plan)
        complete = sum(e <= off for e in ends)
        order = [(f, i) for i in range(30) for f in (joints, frames, None)][:complete]
        want = [f(i) for f, i in order if f is not None]  # heartbeats are not replayed by default
        got = [r for _, r in out]
        assert len(got) == len(want), f"cut at {off}"
        assert all(g.equals(w) for g, w in zip(got, want))
        recs = [r for r in caplog.records if r.levelno >= logging.WARNING]
        assert len(recs) == 1 and "truncated" in recs[0].getMessage(), [r.getMessage() for r in recs]
        assert "\n" not in recs[0].getMessage() and recs[0].exc_info is None


def test_pacer_follows_log_time_at_speed():
    now = [100.0]
    p = Pacer(2.0, clock=lambda: now[0])
    assert p.wait(5_000_000_000) == 0.0  # first message: now
    assert p.wait(6_000_000_000) == pytest.approx(0.5)  # 1 s of log time at ×2
    now[0] += 0.2
    assert p.wait(6_000_000_000) == pytest.approx(0.3)
    now[0] += 1.0
    assert p.wait(6_000_000_000) == 0.0  # late: publish at once
    p.reset()
    assert p.wait(1_000_000_000) == 0.0  # a new loop pass re-bases the clock
    assert Pacer(0.0, clock=lambda: now[0]).wait(10**12) == 0.0  # as fast as possible


def test_speed_is_roughly_honoured(tmp_path):
    with RecordingWriter(tmp_path / "in.mcap") as w:
        for i in range(21):  # 1 s of log time
            w.write("pose/joints", joints(i))
    cfg = write_config(tmp_path, REPLAY_RECORD.format(speed=2.0, extra=""))
    plan = validate(load_pipeline(cfg), kinds=KINDS)
    from nodes.replayer import Replayer
    node = Replayer("pose", dict(plan.node("pose").config.params), _ctx(tmp_path))
    node.open()
    t0 = time.monotonic()
    got = [r.frame_index for _, r in node.produce()]
    dt = time.monotonic() - t0
    assert got == list(range(21))
    assert 0.45 <= dt < 1.2, f"1 s of log time at ×2 took {dt:.2f} s"


def _ctx(d):
    from streamer.runtime.node import NodeContext
    return NodeContext.for_tests("pose", d)


EXAMPLES = Path(__file__).resolve().parents[1] / "configs" / "examples"


def example_replay(tmp_path: Path, recording: str) -> Path:
    """configs/examples/replay.toml, as fast as possible, reading ``recording``."""
    text = (EXAMPLES / "replay.toml").read_text()
    assert 'speed = 1.0' in text and '"recordings/example.mcap"' in text
    (tmp_path / "recordings").mkdir(exist_ok=True)
    return write_config(tmp_path, text.replace("speed = 1.0", "speed = 0.0").replace(
        "recordings/example.mcap", recording))


def run_streamer(tmp_path, cfg, timeout=18):
    return subprocess.run([PY, "-m", "streamer.cli", "run", str(cfg), "--run-dir", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=timeout, cwd=tmp_path)


@pytest.mark.slow
def test_as_fast_as_possible_over_processes_loses_nothing(tmp_path):
    from nodes.ticker import make_record
    n = 3000
    cfg = example_replay(tmp_path, "in.mcap")
    with RecordingWriter(tmp_path / "in.mcap") as w:
        for i in range(n):
            w.write("tick/out", make_record("joints", i, 10**9 + i * 1000))
    r = run_streamer(tmp_path, cfg)
    assert r.returncode == 0, r.stderr
    msgs, reader = read_all(tmp_path / "recordings" / "replayed.mcap")
    assert not reader.truncated
    assert [m.record.frame_index for m in msgs] == list(range(n))
    assert all(m.record.stamp_ns == 10**9 + i * 1000 for i, m in enumerate(msgs))  # stamps unchanged


@pytest.mark.slow
def test_truncated_recording_over_processes_one_line(tmp_path):
    from nodes.ticker import make_record
    ends = []
    src = tmp_path / "full.mcap"
    with RecordingWriter(src) as w:
        for i in range(500):
            w.write("tick/out", make_record("joints", i, 10**9 + i * 1000))
            ends.append(src.stat().st_size)
    off = ends[300] + 17  # mid-record
    (tmp_path / "cut.mcap").write_bytes(src.read_bytes()[:off])
    r = run_streamer(tmp_path, example_replay(tmp_path, "cut.mcap"))
    assert r.returncode == 0, r.stderr
    assert [m.record.frame_index for m in read_all(tmp_path / "recordings" / "replayed.mcap")[0]] == list(range(301))
    lines = [line for line in r.stderr.splitlines() if "is truncated" in line]
    assert len(lines) == 1 and "[tick]" in lines[0] and "301 messages" in lines[0], r.stderr
    assert "Traceback" not in r.stderr + r.stdout


def test_referenced_files_are_attachable(tmp_path):
    from streamer.runtime.plan import referenced_files
    (tmp_path / "calib.toml").write_text("x")
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "model.npz").write_bytes(b"y")
    text = """
[[nodes]]
id = "pose"
kind = "pose"
params = { calibration = "calib.toml", dictionary = "DICT_4X4_50", ik = { a = 1 } }
[[nodes]]
id = "rec"
kind = "recognise"
params = { model = "m/model.npz", other = "m" }
"""
    assert referenced_files(text, tmp_path) == [("calibration", tmp_path / "calib.toml"),
                                                ("model", tmp_path / "m" / "model.npz")]


def test_recorder_attaches_calibration_and_config(tmp_path):
    from nodes.recorder import Recorder
    from streamer.runtime.node import NodeContext, run_inline
    (tmp_path / "calib").mkdir()
    (tmp_path / "calib" / "rig.toml").write_bytes(CALIB)
    text = '[[nodes]]\nid = "pose"\nkind = "pose"\nparams = { calibration = "calib/rig.toml" }\n'
    ctx = NodeContext(node_id="rec", config_dir=tmp_path, run_dir=tmp_path, pipeline_text=text)
    rec = Recorder("rec", {"path": "sub/x.mcap", "topics": ["pose/joints"]}, ctx)
    assert run_inline(rec, [("pose/joints", joints(i)) for i in range(3)]) == []
    msgs, reader = read_all(tmp_path / "sub" / "x.mcap")
    assert len(msgs) == 3 and ctx.stats["recorded"] == 3
    assert reader.attachments == {"pipeline.toml": text.encode(), "files/calib/rig.toml": CALIB,
                                  "calibration.toml": CALIB}
    assert reader.meta["streamer"]["topics"] == "pose/joints"


def test_two_recorders_starting_at_once_never_share_a_file(tmp_path, monkeypatch):
    from nodes.recorder import Recorder
    from streamer.runtime.node import NodeContext, run_inline

    def recorder() -> Recorder:
        return Recorder("rec", {"path": "take.mcap", "topics": ["pose/joints"]},
                        NodeContext(node_id="rec", config_dir=tmp_path, run_dir=tmp_path, pipeline_text=""))
    run_inline(recorder(), [("pose/joints", joints(i)) for i in range(3)])
    first = (tmp_path / "take.mcap").read_bytes()
    # the other session's recorder looked for a free name just before the first one created it
    other = recorder()
    other.open()
    with monkeypatch.context() as m:
        m.setattr(Path, "exists", lambda self: False)
        for i in range(5):
            other.on_input("pose/joints", joints(i))
    other.close()
    assert (tmp_path / "take.mcap").read_bytes() == first
    assert len(read_all(tmp_path / "take-1.mcap")[0]) == 5


def test_a_record_the_file_cannot_hold_is_skipped_and_counted(tmp_path, caplog):
    """A peer publishing another record type on a recorded topic: the writer's check (a record the
    reader could not read back) raised out of the recorder's on_input for every such message."""
    from nodes.recorder import Recorder
    from streamer.messages import ActionLabel
    from streamer.runtime.node import NodeContext, run_inline
    ctx = NodeContext(node_id="rec", config_dir=tmp_path, run_dir=tmp_path, pipeline_text="")
    odd = ActionLabel(stamp_ns=5, unit_index=0, start_frame=0, end_frame=1, start_ns=0, end_ns=1, label="x",
                      final=True, classes=("x",), posterior=np.ones(1), log_likelihood=np.zeros(1))
    with caplog.at_level("WARNING"):
        run_inline(Recorder("rec", {"path": "t.mcap", "topics": ["pose/joints"]}, ctx),
                   [("pose/joints", joints(0)), ("pose/joints", odd), ("pose/joints", odd), ("pose/joints", joints(1))])
    assert len(read_all(tmp_path / "t.mcap")[0]) == 2 and ctx.stats["unrecordable"] == 2
    assert [r.getMessage() for r in caplog.records].count(next(r.getMessage() for r in caplog.records
                                                                if "unrecordable" in r.getMessage())) == 1


def test_replayer_loops(tmp_path):
    import itertools

    from nodes.replayer import Replayer
    with RecordingWriter(tmp_path / "in.mcap") as w:
        for i in range(4):
            w.write("pose/joints", joints(i))
    node = Replayer("pose", {"path": "in.mcap", "speed": 0.0, "loop": True}, _ctx(tmp_path))
    node.open()
    recs = [(o, r) for o, r in itertools.islice(node.produce(), 10)]
    # each loop continues the frame numbers and stamps: consumers see one stream, not time going back
    assert [(o, r.frame_index) for o, r in recs] == [("joints", i) for i in range(10)]
    stamps = [r.stamp_ns for _, r in recs]
    assert stamps == sorted(stamps) and len(set(np.diff(stamps))) == 1
    assert all(np.array_equal(a.joints, b.joints) for (_, a), (_, b) in zip(recs, recs[4:]))
    assert node.stats["loops"] == 2


def test_a_looping_replay_of_a_cut_recording_reports_the_cut_once(tmp_path, caplog):
    import itertools

    from nodes.replayer import Replayer
    src = tmp_path / "full.mcap"
    ends = make_recording(src, n=4)
    cut(src, tmp_path / "in.mcap", ends[-1] - 3)           # the recorder was killed mid-message
    node = Replayer("pose", {"path": "in.mcap", "speed": 0.0, "loop": True, "topics": ["pose/joints"]},
                    _ctx(tmp_path))
    node.open()
    with caplog.at_level(logging.INFO):
        recs = list(itertools.islice(node.produce(), 12))   # three loops of the 4 joints
    assert [r.frame_index for _, r in recs] == list(range(12)) and node.stats["truncated"] == 2
    assert len([r for r in caplog.records if "truncated" in r.getMessage()]) == 1


@pytest.mark.parametrize("name", ["record.toml", "replay.toml"])
def test_example_configs_are_valid(tmp_path, name):
    text = (EXAMPLES / name).read_text()
    if name == "replay.toml":
        (tmp_path / "recordings").mkdir()
        with RecordingWriter(tmp_path / "recordings" / "example.mcap") as w:
            w.write("tick/out", joints(0))
    plan = validate(load_pipeline(write_config(tmp_path, text)), tmp_path / "run", kinds=KINDS)
    assert [n.id for n in plan.nodes] == ["rec", "pose", "tick"]


def test_recording_calibration_intact_truncated_and_bad(tmp_path):
    from streamer.errors import ConfigError
    from streamer.geometry.camera import Camera, dumps_calibration
    from streamer.io.replay import recording_calibration
    cams = [Camera(f"c{i}", (640, 480), [[600, 0, 320], [0, 600, 240], [0, 0, 1]], [0.1 * i, 0, 0, 0, 0],
                   np.eye(3), [0.2 * i, 0, 3]) for i in range(2)]
    src = tmp_path / "s.mcap"
    with RecordingWriter(src) as w:
        w.attach("calibration.toml", dumps_calibration(cams).encode())
        for i in range(5):
            w.write("pose/joints", joints(i))
    cut(src, tmp_path / "t.mcap", src.stat().st_size - 40)     # no summary: found by scanning
    for p in (src, tmp_path / "t.mcap"):
        got = recording_calibration(p)
        assert [c.name for c in got] == ["c0", "c1"]
        assert all(np.allclose(a.dist, b.dist) and np.allclose(a.t, b.t) for a, b in zip(got, cams))
    with pytest.raises(ConfigError, match="not found"):
        recording_calibration(tmp_path / "nope.mcap")
    make_recording(tmp_path / "bad.mcap", 1)                  # CALIB is a [cam_0] without its fields
    with pytest.raises(ConfigError, match="lacks"):
        recording_calibration(tmp_path / "bad.mcap")
    with RecordingWriter(tmp_path / "toml.mcap") as w:
        w.attach("calibration.toml", b"[cam_0\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        recording_calibration(tmp_path / "toml.mcap")
    with RecordingWriter(tmp_path / "bare.mcap") as w:
        w.write("pose/joints", joints(0))
    with pytest.raises(ConfigError, match=r"no calibration\.toml"):
        recording_calibration(tmp_path / "bare.mcap")


FULL_DISK = """
import logging, resource, sys
import numpy as np
from nodes.recorder import Recorder
from streamer.messages import Joints3D
from streamer.runtime.node import NodeContext, run_inline
logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(message)s")
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]),) * 2)     # the disk is full at argv[2] bytes
ctx = NodeContext(node_id="rec", config_dir=sys.argv[1], run_dir=sys.argv[1], pipeline_text="")
rec = Recorder("rec", {"path": "take.mcap", "topics": ["pose/joints"]}, ctx)
recs = [Joints3D(stamp_ns=10**9 + i, frame_index=i, joints=np.full((16, 3), i, np.float32), valid=np.ones(16, bool),
                 flags=np.zeros(16, np.uint8), reproj_px=np.zeros(16, np.float32)) for i in range(300)]
run_inline(rec, [("pose/joints", r) for r in recs])
print(ctx.stats["recorded"], ctx.stats["error_not_recorded"])
"""


def test_a_recorder_refused_at_open_closes_quietly(tmp_path, monkeypatch):
    import nodes.recorder
    from streamer.errors import ConfigError
    from streamer.runtime.node import NodeContext
    rec = nodes.recorder.Recorder("rec", {"path": "take.mcap", "topics": ["pose/joints"]},
                                  NodeContext(node_id="rec", config_dir=tmp_path, run_dir=tmp_path, pipeline_text=""))
    monkeypatch.setattr(nodes.recorder.os, "access", lambda *a: False)     # a folder it may not write
    with pytest.raises(ConfigError, match="cannot write"):
        rec.open()
    rec.close()                                   # the runner calls it after the failed open


def test_recorder_on_a_full_disk_keeps_the_part_written_and_says_so_once(tmp_path):
    r = subprocess.run([PY, "-c", FULL_DISK, str(tmp_path), "40000"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    recorded, lost = map(int, r.stdout.split())
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("ERROR")]
    assert "Traceback" not in r.stderr and len(errors) == 1, r.stderr[-2000:]
    assert "File too large" in errors[0] and "free space" in errors[0]
    assert 0 < recorded < 300 and recorded + lost == 300
    msgs, reader = read_all(tmp_path / "take.mcap")
    assert reader.truncated and [m.record.frame_index for m in msgs] == list(range(len(msgs)))
    assert recorded - 1 <= len(msgs) <= recorded      # the message cut by the full disk may be lost


def test_a_recorder_on_a_disk_full_from_the_start_leaves_no_empty_file(tmp_path):
    """The disk already full when the first record arrives: the take held no message, yet an
    empty take.mcap (or one of a cut header) was left behind and the last line said 'wrote
    take.mcap (0 messages…)'; a later run then wrote take-1.mcap beside that empty file."""
    r = subprocess.run([PY, "-c", FULL_DISK, str(tmp_path), "100"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["0", "300"]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("ERROR")]
    assert len(errors) == 1 and "free space" in errors[0] and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert not list(tmp_path.glob("*.mcap")) and "wrote" not in r.stderr, r.stderr[-2000:]


@pytest.mark.parametrize("topic, record, what", [
    ("pose/joints", "joints15", "shape"),
    ("pose/joints", "joints64", "dtype"),
    ("pose/joints", {"stamp_ns": 1}, "not a record"),
    (5, "joints", "not a topic"),
    ("pose/joints", "heartbeat", "topic of Joints3D"),
])
def test_writer_refuses_a_record_the_reader_would_drop(tmp_path, topic, record, what):
    """They were written and silently dropped when read (reader.errors); the good ones stay readable."""
    import dataclasses

    from streamer.errors import SchemaError
    made = {"joints": joints(1), "joints15": dataclasses.replace(joints(1), joints=np.zeros((15, 3), np.float32)),
            "joints64": dataclasses.replace(joints(1), joints=np.zeros((16, 3))),
            "heartbeat": Heartbeat(stamp_ns=1, node="pose", state="running", pid=1, stats={})}
    with RecordingWriter(tmp_path / "r.mcap") as w:
        w.write("pose/joints", joints(0))
        with pytest.raises(SchemaError, match=what):
            w.write(topic, made.get(record, record) if isinstance(record, str) else record)
    msgs, reader = read_all(tmp_path / "r.mcap")
    assert [m.record.frame_index for m in msgs] == [0] and reader.errors == 0


def test_reader_takes_one_topic_as_a_string_and_says_which_topics_it_lacks(tmp_path, caplog):
    """topics="pose/joints" was the set of its characters, and a misspelt topic read nothing without a word."""
    make_recording(tmp_path / "r.mcap", n=3)
    from streamer.io.recording import RecordingReader
    assert [m.topic for m in RecordingReader(tmp_path / "r.mcap", topics="pose/joints")] == ["pose/joints"] * 3
    with caplog.at_level(logging.WARNING, logger="streamer.io.recording"):
        assert list(RecordingReader(tmp_path / "r.mcap", topics={"pose/joint"})) == []
    assert "has no topic pose/joint (its topics: camera/frames, pose/heartbeat, pose/joints)" in caplog.text

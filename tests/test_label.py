"""`streamer label`: a config's stages over a recording, in one process, deterministically."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nodes import KINDS
from nodes.ticker import make_record, ticker_joints
from streamer.cli import main
from streamer.config import load_pipeline
from streamer.io.recording import RecordingWriter, read_all
from streamer.messages import ActionLabel
from streamer.runtime.inline import InlineGraph
from streamer.runtime.plan import validate

CHAIN = """
[[nodes]]
id = "tick"
kind = "ticker"
[[nodes]]
id = "pose"
kind = "relay"
inputs = { in = "tick/out" }
[[nodes]]
id = "pose2"
kind = "relay"
params = { policy = "latest" }
inputs = { in = "pose/out" }
[[nodes]]
id = "rec"
kind = "recorder"
params = { path = "never-written.mcap", topics = ["pose2/out"] }
"""


@pytest.fixture
def session(tmp_path):
    """A recording with tick/out (frames 0..99) and pose/out (frames 1000..1049), and the config."""
    with RecordingWriter(tmp_path / "s.mcap") as w:
        for i in range(100):
            w.write("tick/out", make_record("joints", i, 10**9 + i))
            if i % 2 == 0:
                w.write("pose/out", make_record("joints", 1000 + i // 2, 2 * 10**9 + i))
    (tmp_path / "pipe.toml").write_text(CHAIN)
    return tmp_path


def label(capsys, *argv) -> tuple[int, list[dict]]:
    rc = main(["label", *map(str, argv)])
    out = capsys.readouterr().out
    return rc, [json.loads(line) for line in out.splitlines()]


def test_label_runs_stages_in_order_and_prints_last_stage(session, capsys):
    rc, rows = label(capsys, session / "s.mcap", "--config", session / "pipe.toml")
    assert rc == 0
    assert [r["topic"] for r in rows] == ["pose2/out"] * 100  # recorded pose/out is recomputed by pose
    assert [r["frame_index"] for r in rows] == list(range(100))  # latest input gets every message
    np.testing.assert_allclose(np.array(rows[7]["joints"]), ticker_joints(7), rtol=0, atol=0)
    assert not (session / "never-written.mcap").exists()  # recorders are not run offline


def test_label_is_deterministic_and_writes_files(session, capsys):
    args = [session / "s.mcap", "--config", session / "pipe.toml"]
    first = subprocess.run([sys.executable, "-m", "streamer.cli", "label", *map(str, args)],
                           capture_output=True, text=True, timeout=60)
    assert first.returncode == 0, first.stderr
    _rc, rows = label(capsys, *args)
    assert first.stdout == "".join(json.dumps(r) + "\n" for r in rows)  # byte-identical
    assert label(capsys, *args, "--out", session / "l.jsonl")[0] == 0
    assert (session / "l.jsonl").read_text() == first.stdout
    assert label(capsys, *args, "--out", session / "l.mcap")[0] == 0
    msgs, reader = read_all(session / "l.mcap")
    assert [m.record.frame_index for m in msgs] == list(range(100)) and "pipeline.toml" in reader.attachments


def test_topics_option_feeds_a_recorded_intermediate(session, capsys):
    rc, rows = label(capsys, session / "s.mcap", "--config", session / "pipe.toml", "--topics", "pose/out")
    assert rc == 0
    assert [r["frame_index"] for r in rows] == list(range(1000, 1050))  # pose left out, recording feeds pose2


def test_label_prefers_action_labels(tmp_path, capsys):
    lab = ActionLabel(stamp_ns=5, unit_index=0, start_frame=0, end_frame=10, start_ns=0, end_ns=5,
                      label="kick", final=True, classes=("kick", "punch"),
                      posterior=np.array([0.9, 0.1]), log_likelihood=np.array([-1.0, -3.0]))
    with RecordingWriter(tmp_path / "labels.mcap") as w:
        w.write("labs/labels", lab)
    with RecordingWriter(tmp_path / "s.mcap") as w:
        for i in range(5):
            w.write("tick/out", make_record("joints", i, i))
        w.write("labs/labels", lab.replace(label="punch"))
    (tmp_path / "pipe.toml").write_text(CHAIN + """
[[nodes]]
id = "labs"
kind = "replayer"
params = { path = "labels.mcap" }
[[nodes]]
id = "lab"
kind = "relay"
params = { record = "ActionLabel" }
inputs = { in = "labs/labels" }
""")
    rc, rows = label(capsys, tmp_path / "s.mcap", "--config", tmp_path / "pipe.toml")
    assert rc == 0
    assert [(r["topic"], r["type"], r["label"]) for r in rows] == [("lab/out", "ActionLabel", "punch")]
    # the recorded labs/labels and the relayed lab/out: a timeline's one row of labels cannot hold both
    assert main(["label", str(tmp_path / "s.mcap"), "--config", str(tmp_path / "pipe.toml"),
                 "--timeline", str(tmp_path / "t.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --timeline") and "(lab/out, labs/labels)" in err and "--labels TOPIC" in err
    assert err.count("\n") == 0 and not (tmp_path / "t.png").exists()


def test_label_with_nothing_to_run_is_a_user_error(session, capsys):
    with RecordingWriter(session / "other.mcap") as w:
        w.write("cam/out", make_record("joints", 0, 0))
    assert main(["label", str(session / "other.mcap"), "--config", str(session / "pipe.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: no stage of") and "cam/out" in err
    assert main(["label", str(session / "s.mcap"), "--config", str(session / "pipe.toml"),
                 "--topics", "nope/out"]) == 2
    assert "'nope/out' is not in" in capsys.readouterr().err


def test_label_of_a_clip_or_other_file_says_it_is_not_a_recording(session, capsys):
    """`label clip.npz` said "its topics () feed none of the config's inputs"."""
    from streamer.io.clips import Clip, save_clip
    clip = session / "c.npz"
    save_clip(clip, Clip(joints=np.zeros((5, 16, 3), np.float32), fps=30.0, label="bend"))
    assert main(["label", str(clip), "--config", str(session / "pipe.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "is not an MCAP recording but a skeleton clip" in err, err
    assert f"streamer evaluate --model MODEL.npz --clips {clip}" in err and "`clips` source node" in err
    assert main(["label", str(session / "pipe.toml"), "--config", str(session / "pipe.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "is not an MCAP recording — pass an .mcap file" in err, err


def test_interrupted_label_keeps_its_part_and_says_so(session, capsys, monkeypatch):
    """Ctrl-C mid-way (exit 130): --out keeps the records written so far, and one line says it
    holds only that part (no 'done' line)."""
    import streamer.commands.label as label_cmd

    class Cut(label_cmd.RecordingReader):
        def __iter__(self):
            for i, m in enumerate(super().__iter__()):
                if i == 30:
                    raise KeyboardInterrupt
                yield m

    monkeypatch.setattr(label_cmd, "RecordingReader", Cut)
    out = session / "l.jsonl"
    assert main(["label", str(session / "s.mcap"), "--config", str(session / "pipe.toml"), "--out", str(out)]) == 130
    err = capsys.readouterr().err.splitlines()
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert 0 < len(rows) <= 30 and [r["frame_index"] for r in rows] == list(range(len(rows)))
    assert err[-1] == f"label interrupted: {out} holds only the part done, {len(rows)} records from 30 of 150 messages"
    assert not any("done" in line for line in err if line.startswith("labelling"))
    assert not [p for p in session.iterdir() if ".tmp" in p.name]


def test_a_stage_failing_before_any_record_leaves_the_earlier_out_untouched(session, capsys, monkeypatch):
    """A stage that fails to open (e.g. an invalid calibration TOML) wiped an earlier labels.jsonl
    to 0 lines and printed a misleading "holds only the part done, 0 records" line first."""
    import streamer.commands.label as label_cmd
    from streamer.errors import ConfigError

    class Broken(label_cmd.InlineGraph):
        def __enter__(self):
            raise ConfigError("calibration c.toml: invalid TOML", "fix it")

    monkeypatch.setattr(label_cmd, "InlineGraph", Broken)
    for name in ("l.jsonl", "l.mcap"):
        out, fresh = session / name, session / f"new-{name}"
        out.write_text("earlier labels\n")
        for o in (out, fresh):
            assert main(["label", str(session / "s.mcap"), "--config", str(session / "pipe.toml"),
                         "--out", str(o)]) == 2
            err = capsys.readouterr().err.splitlines()
            assert err[-1].startswith("error: calibration c.toml") and not any("part done" in e for e in err), err
        assert out.read_text() == "earlier labels\n" and not fresh.exists()
    assert not [p for p in session.iterdir() if ".tmp" in p.name]


def test_inline_graph_routes_depth_first(session):
    plan = validate(load_pipeline(session / "pipe.toml"), kinds=KINDS)
    with InlineGraph(plan, ["pose", "pose2"]) as g:
        assert g.external == ["tick/out"]
        out = g.feed("tick/out", make_record("joints", 3, 3))
        assert [(t, r.frame_index) for t, r in out] == [("pose/out", 3), ("pose2/out", 3)]
        assert g.flush() == []


def test_no_command_overwrites_its_input(session, capsys, tmp_path):
    """Issue 10 case 4: `streamer label S.mcap --out S.mcap` truncated the recording to 1 KB and
    exited 0. Every command refuses an output that is one of its inputs; outputs are written
    under a temporary name and renamed, so a failure never leaves a half file under the name."""
    rec = session / "s.mcap"
    before = rec.read_bytes()
    (session / "alias.mcap").symlink_to(rec)
    for out in (rec, session / "alias.mcap", session / "." / "s.mcap"):
        assert main(["label", str(rec), "--config", str(session / "pipe.toml"), "--out", str(out)]) == 2
        assert "also an input" in capsys.readouterr().err
    assert rec.read_bytes() == before
    assert main(["label", str(rec), "--config", str(session / "pipe.toml"), "--out", str(session / "pipe.toml")]) == 2
    assert main(["label", str(rec), "--config", str(session / "pipe.toml"), "--out", str(session / "o.jsonl")]) == 0
    assert not [p for p in session.iterdir() if ".tmp" in p.name]
    # train over one of its clips, evaluate --json over the model
    from streamer.io.clips import Clip, save_clip
    clip = session / "c.npz"
    save_clip(clip, Clip(joints=np.zeros((5, 16, 3), np.float32), fps=30.0, label="bend"))
    clip_bytes = clip.read_bytes()
    assert main(["train", "--clips", str(clip), "--out", str(clip)]) == 2
    assert clip.read_bytes() == clip_bytes and "also an input" in capsys.readouterr().err
    model = Path(__file__).resolve().parents[1] / "configs" / "model-default.npz"
    assert main(["evaluate", "--model", str(model), "--clips", str(clip), "--json", str(clip)]) == 2
    assert clip.read_bytes() == clip_bytes


def test_outputs_are_renamed_into_place_only_when_complete(tmp_path):
    from streamer.errors import ConfigError
    from streamer.io.atomic import atomic_path
    out = tmp_path / "o.mcap"
    out.write_bytes(b"previous")
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("a stage failed")
    assert out.read_bytes() == b"previous" and list(tmp_path.iterdir()) == [out]
    with pytest.raises(RuntimeError), atomic_path(out, keep_partial=True) as tmp:   # valid up to the cut (MCAP)
        tmp.write_bytes(b"complete up to here")
        raise RuntimeError("a stage failed")
    assert out.read_bytes() == b"complete up to here" and list(tmp_path.iterdir()) == [out]
    with pytest.raises(ConfigError, match="does not exist"), atomic_path(tmp_path / "no" / "o.mcap"):
        pass

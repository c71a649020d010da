"""`streamer plan` / plan.validate: every bad config → one clear line naming the key or file."""
from __future__ import annotations

import subprocess
import sys

import pytest

from nodes import KINDS
from streamer.config import load_pipeline
from streamer.errors import ConfigError
from streamer.messages import FrameSet, Joints3D
from streamer.runtime.plan import format_plan, validate

STREAMER = [sys.executable, "-m", "streamer.cli"]

TICK = '[[nodes]]\nid = "tick"\nkind = "ticker"\n'
RELAY = '[[nodes]]\nid = "pose"\nkind = "relay"\ninputs = { in = "tick/out" }\n'
REC = '[[nodes]]\nid = "rec"\nkind = "recorder"\nparams = { path = "o.mcap", topics = ["pose/out"] }\n'
GOOD = '[pipeline]\nname = "good"\n' + TICK + RELAY + REC

# (case id, config text, substrings the one-line message must contain)
BAD = [
    ("unknown_kind", GOOD.replace('kind = "relay"', 'kind = "rleay"'), ["'pose'.kind", "unknown node kind 'rleay'", "known kinds"]),
    ("unknown_param", GOOD.replace(TICK, TICK + "params = { rat_hz = 5.0 }\n"), ["'tick'.params", "unknown param 'rat_hz'", "rate_hz"]),
    ("param_type", GOOD.replace(TICK, TICK + 'params = { count = "ten" }\n'), ["'tick'.params", "'count'", "expected int"]),
    ("missing_required", GOOD.replace('path = "o.mcap", ', ""), ["'rec'.params", "missing required param 'path'"]),
    ("missing_file", TICK.replace("ticker", "replayer") + 'params = { path = "nope.mcap" }\n', ["'tick'.params", "nope.mcap", "does not exist"]),
    ("undeclared_input", GOOD.replace("{ in = ", "{ inn = "), ["'pose'.inputs.inn", "no input 'inn'", "its inputs are: in"]),
    ("missing_input", GOOD.replace('inputs = { in = "tick/out" }\n', ""), ["'pose'.inputs.in", "not connected"]),
    ("unknown_node", GOOD.replace('"tick/out"', '"camera/out"'), ["'pose'.inputs.in", "unknown node 'camera'", "tick"]),
    ("unknown_output", GOOD.replace('"tick/out"', '"tick/frames"'), ["'pose'.inputs.in", "no output 'frames'", "out"]),
    ("bad_topic", GOOD.replace('"tick/out"', '"tick"'), ["'pose'.inputs.in", "'tick' is not a topic"]),
    ("type_mismatch", GOOD.replace(TICK, TICK + 'params = { payload = "frames" }\n'), ["'pose'.inputs.in", "FrameSet", "takes Joints3D"]),
    ("duplicate_id", GOOD.replace('id = "rec"', 'id = "pose"'), ["nodes[2]", ".id", "duplicate id 'pose'"]),
    ("bad_id_chars", GOOD.replace('id = "pose"', 'id = "Pose.1"'), ["nodes[1]", ".id", "'Pose.1'", "a-z 0-9 _ -"]),
    ("cycle", TICK + RELAY.replace('"tick/out"', '"pose2/out"') + RELAY.replace('"pose"', '"pose2"').replace('"tick/out"', '"pose/out"'),
     ["cycle", "pose -> pose2 -> pose"]),
    ("restart_policy", GOOD.replace(RELAY, RELAY + 'restart = "sometimes"\n'), ["'pose')", ".restart", "'sometimes'", "on-failure"]),
    ("max_restarts", GOOD.replace(RELAY, RELAY + "max_restarts = -1\n"), [".max_restarts", "-1", "non-negative"]),
    ("duplicate_endpoint", GOOD.replace(TICK, TICK + 'endpoint = "tcp://127.0.0.1:47999"\n').replace(RELAY, RELAY + 'endpoint = "tcp://127.0.0.1:47999"\n'),
     ["'pose'.endpoint", "also the endpoint of node 'tick'"]),
    ("open_bind_no_keys", GOOD.replace(TICK, TICK + 'endpoint = "tcp://0.0.0.0:47999"\n'), ["'tick'.endpoint", "without CurveZMQ keys", "[pipeline.security]"]),
    ("missing_key_file", GOOD.replace('name = "good"\n', 'name = "good"\n[pipeline.security]\ncurve_secret_key_file = "keys/server.key_secret"\ncurve_allow_any = true\n'),
     ["pipeline.security", "keys/server.key_secret", "does not exist"]),
    ("top_level_typo", GOOD.replace("[pipeline]", "[pipelin]"), ["top-level key 'pipelin'", "[pipeline]"]),
    ("pipeline_key_typo", GOOD.replace('name = "good"', 'name = "good"\ntrasport = "tcp"'), ["pipeline.trasport", "unknown key", "transport"]),
    ("bad_transport", GOOD.replace('name = "good"', 'name = "good"\ntransport = "udp"'), ["pipeline.transport", "'udp'", "ipc"]),
    ("node_key_typo", GOOD.replace(RELAY, RELAY + 'restrat = "never"\n'), ["nodes[1]", ".restrat", "unknown key", "restart"]),
    ("cross_host_ipc", GOOD.replace(RELAY, RELAY + 'host = "otherbox"\n'), ["'tick'.endpoint", "local to host 'localhost'", "'otherbox'"]),
    ("recorder_topics", GOOD.replace('topics = ["pose/out"]', 'topics = "pose/out"'), ["'rec'.params", "'topics'", "list"]),
    ("bad_speed", TICK.replace("ticker", "replayer") + 'params = { path = "in.mcap", speed = -2 }\n', ["'tick'.params", "'speed'", "negative"]),
]


def write(tmp_path, text, name="pipe.toml"):
    (tmp_path / "in.mcap").write_bytes(_tiny_recording())
    p = tmp_path / name
    p.write_text(text)
    return p


def _tiny_recording() -> bytes:
    import tempfile
    from pathlib import Path

    from nodes.ticker import make_record
    from streamer.io.recording import RecordingWriter
    with tempfile.TemporaryDirectory() as d:
        with RecordingWriter(Path(d) / "r.mcap") as w:
            w.write("tick/out", make_record("joints", 0, 1))
        return (Path(d) / "r.mcap").read_bytes()


@pytest.mark.parametrize("case,text,parts", BAD, ids=[b[0] for b in BAD])
def test_bad_config_one_clear_line(tmp_path, case, text, parts):
    cfg = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        validate(load_pipeline(cfg), tmp_path / "run", kinds=KINDS)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith("pipe.toml: ") or "pipe.toml" in msg, msg  # names the file
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"
    assert ei.value.remedy, "every message carries a remedy"
    assert not (tmp_path / "run").exists()


def test_ipc_path_too_long(tmp_path):
    cfg = write(tmp_path, GOOD)
    with pytest.raises(ConfigError, match=r"ipc path .* characters") as ei:
        validate(load_pipeline(cfg), tmp_path / ("r" * 100), kinds=KINDS)
    assert "'pose'" in str(ei.value) or "'tick'" in str(ei.value) or "'rec'" in str(ei.value)


@pytest.mark.parametrize("case", ["unknown_param", "type_mismatch", "cycle", "open_bind_no_keys"])
def test_cli_plan_bad_config_exit_2(tmp_path, case):
    text, parts = next((t, p) for c, t, p in BAD if c == case)
    cfg = write(tmp_path, text)
    r = subprocess.run([*STREAMER, "plan", str(cfg)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "pipe.toml" in lines[0], r.stderr
    assert all(p in lines[0] for p in parts)


def test_cli_run_bad_config_starts_nothing(tmp_path):
    cfg = write(tmp_path, GOOD.replace('"tick/out"', '"tick/frames"'))
    r = subprocess.run([*STREAMER, "run", str(cfg), "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "no output 'frames'" in r.stderr
    assert "started" not in r.stdout + r.stderr and not (tmp_path / "run").exists()


def test_good_plan_order_types_and_text(tmp_path):
    cfg = write(tmp_path, GOOD.replace(REC, REC.replace('["pose/out"]', '["pose/out", "tick/out"]')))
    plan = validate(load_pipeline(cfg), tmp_path / "run", kinds=KINDS)
    assert [n.id for n in plan.nodes] == ["rec", "pose", "tick"]  # consumers before producers
    assert [n.level for n in plan.nodes] == [0, 1, 2]
    rec = plan.node("rec")
    assert {i.topic: i.record for i in rec.inputs.values()} == {"pose/out": Joints3D, "tick/out": Joints3D}
    assert plan.node("pose").inputs["in"].producer == "tick" and plan.node("tick").is_source
    assert plan.node("pose").endpoint == f"ipc://{tmp_path / 'run' / 'pose.sock'}"
    text = format_plan(plan)
    assert text.index("rec [recorder, sink]") < text.index("pose [relay, stage]") < text.index("tick [ticker, source]")
    assert "in  in           <- tick/out (Joints3D, all)" in text
    r = subprocess.run([*STREAMER, "plan", str(cfg), "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and r.stdout.strip() == text and not (tmp_path / "run").exists()


def test_frames_pipeline_type_flows_through_relay(tmp_path):
    text = GOOD.replace(TICK, TICK + 'params = { payload = "frames" }\n').replace(
        RELAY, RELAY + 'params = { record = "FrameSet", policy = "latest" }\n')
    plan = validate(load_pipeline(write(tmp_path, text)), tmp_path / "run", kinds=KINDS)
    assert plan.node("pose").inputs["in"].policy == "latest"
    assert plan.node("rec").inputs["pose/out"].record is FrameSet

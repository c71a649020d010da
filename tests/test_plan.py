"""`streamer plan` / plan.validate: every bad config → one clear line naming the key or file."""
from __future__ import annotations

import subprocess
import sys

import pytest

from nodes import KINDS
from streamer.config import load_pipeline
from streamer.errors import ConfigError
from streamer.messages import FrameSet, Joints3D
from streamer.runtime.params import Param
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


# issue 10 case 5: configs `plan` passed that then lost data or crash-looped at run
SEG = '[[nodes]]\nid = "seg"\nkind = "segment"\ninputs = { joints = "tick/out" }\n'
RANGES = [
    ("heartbeat_type", GOOD.replace('name = "good"', 'name = "good"\nheartbeat_s = "fast"'),
     ["pipeline.heartbeat_s", "'fast'", "expected float"]),
    ("ready_timeout_negative", GOOD.replace('name = "good"', 'name = "good"\nready_timeout_s = -10'),
     ["pipeline.ready_timeout_s", "-10", "below 0.1"]),
    ("hwm_negative", GOOD.replace('name = "good"', 'name = "good"\nhwm = -1'), ["pipeline.hwm", "-1", "below 1"]),
    ("hwm_float", GOOD.replace('name = "good"', 'name = "good"\nlatest_hwm = 2.5'), ["pipeline.latest_hwm", "expected int"]),
    ("linger_nan", GOOD.replace('name = "good"', 'name = "good"\ndone_linger_s = nan'), ["pipeline.done_linger_s", "finite"]),
    ("base_port_range", GOOD.replace('name = "good"', 'name = "good"\ntransport = "tcp"\nbase_port = 80'),
     ["pipeline.base_port", "below 1024"]),
    ("name_dotdot", GOOD.replace('name = "good"', 'name = ".."'), ["pipeline.name", "'..'", "plain name"]),
    ("name_slash", GOOD.replace('name = "good"', 'name = "a/../../etc"'), ["pipeline.name", "plain name"]),
    ("name_type", GOOD.replace('name = "good"', 'name = 5'), ["pipeline.name", "expected str"]),
    ("security_not_table", GOOD.replace('name = "good"', 'name = "good"\nsecurity = 3'), ["pipeline.security", "table"]),
    ("count_negative", GOOD.replace(TICK, TICK + "params = { count = -5 }\n"), ["'tick'.params", "'count'", "negative"]),
    ("frame_bytes_huge", GOOD.replace(TICK, TICK + 'params = { payload = "frames", frame_bytes = 100000000000 }\n')
     .replace(RELAY, RELAY + 'params = { record = "FrameSet" }\n'), ["'tick'.params", "'frame_bytes'", "above"]),
    ("delay_huge", GOOD.replace(RELAY, RELAY + "params = { delay_ms = 1e308 }\n"), ["'pose'.params", "'delay_ms'", "above"]),
    ("delay_inf", GOOD.replace(RELAY, RELAY + "params = { delay_ms = inf }\n"), ["'pose'.params", "'delay_ms'", "finite"]),
    ("policy_choice", GOOD.replace(RELAY, RELAY + 'params = { policy = "newest" }\n'), ["'pose'.params", "'policy'", "'latest'"]),
    ("rate_negative", GOOD.replace(TICK, TICK + "params = { rate_hz = -1.0 }\n"), ["'tick'.params", "'rate_hz'", "negative"]),
    ("seg_fps_negative", TICK + SEG + 'params = { fps = -30.0 }\n', ["'seg'.params", "'fps'", "below 1"]),
    ("seg_history_huge", TICK + SEG + 'params = { history = 1000000000 }\n', ["'seg'.params", "history", "32768"]),
    ("recorder_path_is_dir", GOOD.replace('path = "o.mcap"', 'path = "."'), ["'rec'.params", "'path'", "is a directory"]),
    ("recorder_parent_is_file", GOOD.replace('path = "o.mcap"', 'path = "in.mcap/o.mcap"'),
     ["'rec'.params", "'path'", "is not a directory"]),
    ("recorder_topics_items", GOOD.replace('topics = ["pose/out"]', 'topics = ["pose/out", 3]'), ["'rec'.params", "item 1"]),
    ("max_restarts_huge", GOOD.replace(RELAY, RELAY + "max_restarts = 10000000000\n"), [".max_restarts", "≤ 1000"]),
]


@pytest.mark.parametrize("case,text,parts", RANGES, ids=[b[0] for b in RANGES])
def test_every_setting_and_param_has_a_type_and_range(tmp_path, case, text, parts):
    test_bad_config_one_clear_line(tmp_path, case, text, parts)


def test_pose_ik_and_marker_params_are_checked_by_plan(tmp_path):
    from _kit import make_cams

    from streamer.geometry.camera import save_calibration
    save_calibration(tmp_path / "calib.toml", make_cams(2))
    pose = '[[nodes]]\nid = "pose"\nkind = "pose"\ninputs = { frames = "cam/out" }\n'
    cam = '[[nodes]]\nid = "cam"\nkind = "ticker"\nparams = { payload = "frames" }\n'
    for extra, part in (('calibration = "calib.toml", ik = { iterations = 1000000000 }', "iterations"),
                        ('calibration = "calib.toml", ik = { iterations = 2.5 }', "expected int"),
                        ('calibration = "calib.toml", ik = { hinge_max_deg = 400.0 }', "hinge_max_deg"),
                        ('calibration = "calib.toml", marker_ids = [1, 1, 2]', "marker_ids"),
                        ('calibration = "calib.toml", dictionary = "DICT_9X9"', "ArUco dictionary"),
                        ('ik = {}', "exactly one of")):
        cfg = write(tmp_path, cam + pose + f"params = {{ {extra} }}\n")
        with pytest.raises(ConfigError, match=r"'pose'\.params") as ei:
            validate(load_pipeline(cfg), tmp_path / "run", kinds=KINDS)
        assert part in str(ei.value) and "\n" not in str(ei.value)


def test_plan_checks_the_calibration_against_the_camera_node(tmp_path, caplog):
    """configs/live-webcams.toml (size = [640, 480]) with a 640×512 calibration passed `streamer
    plan`, then labelled nothing (every frame of the wrong size skipped); camera names the
    calibration lacks, or a calibration that is not TOML, likewise. Each is one line now."""
    import dataclasses
    from pathlib import Path

    from _kit import make_cams

    from streamer.geometry.camera import save_calibration
    configs = Path(__file__).resolve().parents[1] / "configs"
    for m in ("model-default.npz", "model-descriptor.npz"):
        (tmp_path / m).symlink_to(configs / m)
    text = (configs / "live-webcams.toml").read_text()
    cams = [dataclasses.replace(c, name=f"cam_{i}", size=(640, 480)) for i, c in enumerate(make_cams(2))]
    save_calibration(tmp_path / "calibration.toml", cams)
    (tmp_path / "live.toml").write_text(text)
    validate(load_pipeline(tmp_path / "live.toml"), tmp_path / "run", kinds=KINDS)          # they agree
    save_calibration(tmp_path / "calibration.toml", [dataclasses.replace(c, size=(640, 512)) for c in cams])
    cases = [(text, ["calibration.toml is for 640x512 images of 'cam_0'", "node 'camera' asks for size = [640, 480]",
                     "re-calibrate at 640x480, or set size = [640, 512] in node 'camera'"]),
             (text.replace('size = [640, 480]', 'size = [640, 512]').replace('"cam_0", "cam_1"', '"left", "cam_1"'),
              ["has no camera 'left'", 'set cameras = ["cam_0", "cam_1"] in node \'camera\'']),
             (text.replace('calibration = "calibration.toml"', 'calibration = "bad.toml"'), ["invalid TOML"])]
    (tmp_path / "bad.toml").write_text("[cam_0\nsize = [640, 480]\n")
    for cfg, parts in cases:
        (tmp_path / "live.toml").write_text(cfg)
        with pytest.raises(ConfigError, match=r"'pose'\.params") as ei:
            validate(load_pipeline(tmp_path / "live.toml"), tmp_path / "run", kinds=KINDS)
        assert all(p in str(ei.value) for p in parts) and "\n" not in str(ei.value), str(ei.value)
    # a third camera the calibration lacks: pose triangulates from the two calibrated ones (a warning)
    save_calibration(tmp_path / "calibration.toml", cams)
    (tmp_path / "live.toml").write_text(text.replace("devices = [0, 2]", "devices = [0, 2, 4]")
                                        .replace('"cam_0", "cam_1"', '"cam_0", "cam_1", "cam_2"'))
    with caplog.at_level("WARNING"):
        validate(load_pipeline(tmp_path / "live.toml"), tmp_path / "run", kinds=KINDS)
    assert "has no camera 'cam_2' of node 'camera': pose uses the 2 calibrated ones" in caplog.text
    save_calibration(tmp_path / "calibration.toml", [dataclasses.replace(c, size=(640, 512)) for c in cams])
    # a recorded source's frames have the recording's size: `size` is not checked there
    (tmp_path / "live.toml").write_text(text.replace('source = "v4l2"', 'source = "video"\npaths = ["a", "b"]'))
    validate(load_pipeline(tmp_path / "live.toml"), tmp_path / "run", kinds=KINDS)


def test_every_numeric_param_of_every_kind_declares_a_range():
    """The rule behind the table above, for every kind in nodes/ (new kinds included)."""
    from nodes import kinds, node_class
    from streamer.runtime.settings import SETTINGS
    specs = [(f"pipeline.{k}", s) for k, s in SETTINGS.items()]
    for kind in kinds():
        specs += [(f"{kind}.{k}", s) for k, s in node_class(kind).params.items()]
    missing = []
    for name, s in specs:
        types = s.type if isinstance(s.type, tuple) else (s.type,)
        numeric = {int, float} & set(types) or (list in types and s.items in (int, float))
        if numeric and s.check is None and (s.min is None or s.max is None) and s.choices is None:
            missing.append(name)
    assert not missing, f"numeric params without a range: {missing}"


def _certs(d):
    """server and client certificates in ``d``, an empty ``d/authorized``; the client's public key file."""
    import zmq.auth
    (d / "authorized").mkdir(parents=True)
    zmq.auth.create_certificates(d, "server")
    return zmq.auth.create_certificates(d, "client")[0]


def test_security_without_the_pipelines_own_client_key_is_refused(tmp_path):
    import shutil
    client_pub = _certs(tmp_path / "keys")
    secure = GOOD.replace(TICK, TICK + 'endpoint = "tcp://0.0.0.0:47998"\n').replace(
        'name = "good"\n', 'name = "good"\n[pipeline.security]\ncurve_secret_key_file = "keys/server.key_secret"\n'
        'curve_authorized_dir = "keys/authorized"\n')
    # no client certificate: the recorder and pose would be refused by tick (0 messages recorded)
    with pytest.raises(ConfigError, match="curve_client_secret_key_file") as ei:
        validate(load_pipeline(write(tmp_path, secure)), tmp_path / "run", kinds=KINDS)
    assert "refused" in str(ei.value)
    # a client certificate that is not among the authorised ones
    with_client = secure.replace('curve_authorized_dir', 'curve_client_secret_key_file = "keys/client.key_secret"\n'
                                 'curve_authorized_dir')
    with pytest.raises(ConfigError, match="not in curve_authorized_dir"):
        validate(load_pipeline(write(tmp_path, with_client)), tmp_path / "run", kinds=KINDS)
    shutil.copy(client_pub, tmp_path / "keys" / "authorized")
    plan = validate(load_pipeline(write(tmp_path, with_client)), tmp_path / "run", kinds=KINDS)
    assert plan.security.client_secret is not None


@pytest.mark.parametrize("case", ["heartbeat_type", "hwm_negative", "ready_timeout_negative"])
def test_a_node_given_a_bad_setting_exits_2_with_one_line(tmp_path, case):
    """`python -m nodes` (the launcher's children) on a setting plan refuses: exit 2 (never restarted),
    one error line, no traceback (main: every node crash-looped with a traceback)."""
    text = next(t for c, t, _ in RANGES if c == case)
    cfg = write(tmp_path, text)
    r = subprocess.run([sys.executable, "-m", "nodes", str(cfg), "tick", "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr


def test_device_calibration_needs_a_depthai_camera_upstream(tmp_path):
    """calibration = "device" fed by webcams passed `streamer plan`; at run pose logged once that
    the file was not written and labelled nothing. Now plan refuses it in one line."""
    from pathlib import Path
    configs = Path(__file__).resolve().parents[1] / "configs"
    for m in ("model-default.npz", "model-descriptor.npz"):
        (tmp_path / m).symlink_to(configs / m)
    oak = (configs / "live-oak.toml").read_text()
    (tmp_path / "oak.toml").write_text(oak)
    validate(load_pipeline(tmp_path / "oak.toml"), tmp_path / "run", kinds=KINDS)          # the OAK: fine
    text = (configs / "live-webcams.toml").read_text().replace('"calibration.toml"', '"device"')
    (tmp_path / "webcams.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"'pose'\.params") as ei:
        validate(load_pipeline(tmp_path / "webcams.toml"), tmp_path / "run", kinds=KINDS)
    msg = str(ei.value)
    assert "needs a depthai camera node" in msg and "node 'camera' is source = 'v4l2'" in msg and "\n" not in msg


def test_plan_checks_the_depthai_sockets(tmp_path):
    """configs/live-oak.toml with a socket typo or a third camera name passed `streamer plan`; the
    error came only after the device had opened (or, for the count, not before a device was found)."""
    from pathlib import Path
    configs = Path(__file__).resolve().parents[1] / "configs"
    for m in ("model-default.npz", "model-descriptor.npz"):
        (tmp_path / m).symlink_to(configs / m)
    oak = (configs / "live-oak.toml").read_text()
    cases = [(oak.replace('"CAM_B", "CAM_C"]', '"CAM_B", "CAMC"]'), "'CAMC' is not a DepthAI board socket"),
             (oak.replace('"cam_0", "cam_1"]', '"cam_0", "cam_1", "cam_2"]'),
              "3 cameras for 2 sockets — give one camera name per socket"),
             (oak.replace('device_id = ""', 'paths = ["l.avi"]'), "2 cameras for 1 videos in paths")]
    for text, part in cases:
        (tmp_path / "oak.toml").write_text(text)
        with pytest.raises(ConfigError, match=r"'camera'\.params") as ei:
            validate(load_pipeline(tmp_path / "oak.toml"), tmp_path / "run", kinds=KINDS)
        assert part in str(ei.value), str(ei.value)


def test_plan_checks_the_webcam_devices(tmp_path):
    """No devices, or not one camera name per device, passed `streamer plan` and failed in the node."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "configs" / "record-webcams.toml").read_text()
    for cfg, part in ((text.replace("devices = [0, 2]", "devices = []"), "source 'v4l2' needs param 'devices'"),
                      (text.replace("devices = [0, 2]", "devices = [0]"), "2 cameras for 1 devices")):
        (tmp_path / "rec.toml").write_text(cfg)
        with pytest.raises(ConfigError, match=r"'camera'\.params") as ei:
            validate(load_pipeline(tmp_path / "rec.toml"), tmp_path / "run", kinds=KINDS)
        assert part in str(ei.value), str(ei.value)


@pytest.mark.parametrize("decl, what", [
    ({"params": {"factor": Param(float, "one", "scale", min=0.0, max=9.0)}}, "the default of param 'factor'"),
    ({"outputs": {"joints": dict}}, "output 'joints' is declared as"),
    ({"inputs": {"joints": Joints3D}}, "input 'joints' is declared as"),
])
def test_a_custom_kind_with_bad_declarations_is_one_line(tmp_path, decl, what):
    """A param default of another type passed `streamer plan`; an output declared as a non-record
    was an AttributeError traceback in its printing."""
    from streamer.runtime.node import Input, Node, NodeKinds

    attrs = {"kind": "scaler", "inputs": {"joints": Input(Joints3D)}, "outputs": {"joints": Joints3D},
             "params": {}, **decl}
    custom = type("Scaler", (Node,), attrs)
    kinds = NodeKinds(resolve=lambda k: custom if k == "scaler" else KINDS.resolve(k), entry="nodes")
    cfg = tmp_path / "p.toml"
    cfg.write_text('[[nodes]]\nid = "tick"\nkind = "ticker"\n[[nodes]]\nid = "s"\nkind = "scaler"\n'
                   'inputs = { joints = "tick/out" }\n')
    with pytest.raises(ConfigError, match=f"node 's'.kind: node kind 'scaler': {what}"):
        validate(load_pipeline(cfg), tmp_path / "run", kinds=kinds)


def test_a_kind_with_a_syntax_error_is_one_line(monkeypatch):
    """A node kind being written with a syntax error made `streamer plan` print importlib's traceback."""
    import nodes

    def broken(name):
        raise SyntaxError("invalid syntax", ("nodes/scale.py", 8, 7, "def f(:\n"))
    monkeypatch.setattr(nodes, "kinds", lambda: ["scale"])
    monkeypatch.setattr(nodes.importlib, "import_module", broken)
    with pytest.raises(ConfigError, match=r"nodes/scale.py line 8: invalid syntax: 'def f\(:'"):
        nodes.node_class("scale")

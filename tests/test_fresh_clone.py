"""A new user's first minutes: every shipped config plans as is or says in one line which
command makes the file it lacks; the commands it names work; nothing is left behind by a
pipeline whose cameras never deliver."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from nodes.camera import CameraNode
from nodes.recorder import Recorder
from streamer.errors import CaptureError
from streamer.messages import FrameSet
from streamer.runtime.node import NodeContext

REPO = Path(__file__).resolve().parents[1]
#: the shipped pipeline configs (other TOML files there, e.g. behaviour files, have no [[nodes]])
CONFIGS = sorted(p.relative_to(REPO / "configs") for p in (REPO / "configs").rglob("*.toml")
                 if "nodes" in tomllib.loads(p.read_text()))


def cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "streamer.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """The shipped configs (and the default model) as a fresh clone has them: no recordings, no calibration."""
    d = tmp_path_factory.mktemp("clone")
    shutil.copytree(REPO / "configs", d / "configs",
                    ignore=shutil.ignore_patterns("recordings", "calibration.toml", "*.mcap"))
    return d


@pytest.mark.parametrize("config", CONFIGS, ids=str)
def test_every_shipped_config_plans_or_names_the_command_that_makes_what_is_missing(clone, config):
    r = cli("plan", str(Path("configs") / config), cwd=clone)
    if r.returncode == 0:
        return
    assert r.returncode == 2 and r.stdout == "", r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert "does not exist" in lines[0] and "Traceback" not in r.stderr
    assert re.search(r"make it with `streamer (calibrate|synth|run) [^`]+`", lines[0]), lines[0]


def test_the_named_commands_make_the_configs_plan(clone):
    """replay.toml needs what record.toml records; replay-session.toml what `streamer synth` renders
    (here a synchronised-only session, as `streamer demo` writes: the camera node pairs its sets)."""
    r = cli("plan", "configs/examples/replay.toml", cwd=clone)
    cmd = re.search(r"make it with `streamer (run [^`]+)`", r.stderr).group(1).split()
    assert cli(*cmd, "--seconds", "3", cwd=clone).returncode == 0    # the ticker would go on for 10 s
    assert cli("plan", "configs/examples/replay.toml", cwd=clone).returncode == 0
    r = cli("plan", "configs/replay-session.toml", cwd=clone)
    synth = re.search(r"make it with `streamer (synth [^`]+)`", r.stderr).group(1).split()
    assert synth[1] == "configs/recordings/session.mcap" and not (clone / "configs" / "recordings").exists()
    r = cli(*synth[:2], "--seconds", "1", "--streams", "synced", cwd=clone)   # synth makes the folder
    assert r.returncode == 0, r.stderr
    assert "streamer calibrate" in r.stdout and "ChArUco board" in r.stdout   # the board and the command
    r = cli("plan", "configs/replay-session.toml", cwd=clone)
    assert r.returncode == 0, r.stderr
    node = CameraNode("camera", {"source": "recording", "path": "recordings/session.mcap", "speed": 0.0},
                      NodeContext.for_tests(config_dir=clone / "configs"))
    node.open()
    try:
        sets = [fs for o in node.produce() if o is not None for fs in [o[1]]]
    finally:
        node.close()
    assert len(sets) == 30 and all(isinstance(s, FrameSet) and s.cameras == ("cam_0", "cam_1") for s in sets)
    assert node.stats["sync_matched"] == 30


def test_recorder_writes_no_file_before_the_first_record(tmp_path):
    rec = Recorder("rec", {"path": "out/take.mcap", "topics": ["camera/frames"]}, NodeContext.for_tests(
        "rec", tmp_path))
    rec.open()
    rec.close()
    assert not (tmp_path / "out" / "take.mcap").exists()


def test_a_pipeline_whose_camera_is_missing_leaves_no_recording(tmp_path):
    (tmp_path / "p.toml").write_text("""
[pipeline]
name = "nocam"
[[nodes]]
id = "camera"
kind = "camera"
restart = "never"
params = { source = "v4l2", devices = ["/dev/video97"], cameras = ["cam_0"] }
[[nodes]]
id = "rec"
kind = "recorder"
params = { path = "recordings/take.mcap", topics = ["camera/frames"] }
""")
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "run", "p.toml", "--run-dir",
                        str(tmp_path / "run"), "--seconds", "30"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert r.returncode == 2
    assert "error: camera 'cam_0': device /dev/video97 does not exist" in r.stderr
    assert "started" not in r.stdout + r.stderr          # said before any process starts (the preflight)
    assert not list((tmp_path / "recordings").glob("*.mcap"))


def test_a_live_oak_config_without_a_device_is_refused_before_anything_starts(tmp_path):
    """The OAK config said 'no DepthAI device found' only after every other node had warmed up
    (50 s on a fresh install); the preflight says it at once."""
    from streamer.capture.session import preflight
    with pytest.raises(CaptureError, match="no DepthAI device found"):
        preflight("depthai", [], ["left", "right"], None, [])
    preflight("depthai", [], ["left", "right"], None, ["a.mp4", "b.mp4"])   # host-side replay: no device needed
    with pytest.raises(CaptureError, match=r"camera 'cam_1': device /dev/video5 does not exist"):
        preflight("v4l2", ["/dev/null", 5], ["cam_0"], None, [])
    preflight("recording", [], [], None, [])


def test_plan_on_a_shipped_behaviours_file_says_what_it_is(clone):
    """configs/ also ships behaviour files; `plan` on one names the command that uses it."""
    r = cli("plan", "configs/behaviours-seed.toml", cwd=clone)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr
    assert "a behaviours file" in lines[0] and "streamer behaviours check configs/behaviours-seed.toml" in lines[0]

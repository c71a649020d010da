"""Every numba kernel a live node calls is compiled (or loaded from the cache) by its ``open()``,
not on the first record: a kernel specialised on a live record costs 0.1–10 s, and the frames
arriving meanwhile are lost. Each node kind runs in a fresh interpreter (``kernel_calls.py``) on
records of a rendered session (pose: frame sets; segment: pose's joints; recognise: the
segments) and reports every kernel it called from Python and whether the warm-up had it."""
from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from nodes.pose import Pose
from nodes.segment import SegmentNode
from streamer.commands.demo import default_model, descriptor_model
from streamer.io.recording import read_all
from streamer.runtime.node import NodeContext, run_inline

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow   # fresh interpreters: every kernel loaded from the cache again


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    d = tmp_path_factory.mktemp("warm")
    rec = d / "s.mcap"
    subprocess.run([sys.executable, "-m", "streamer.cli", "synth", str(rec), "--units", "3", "--seed", "951",
                    "--marker-layout", "compact", "--resolution", "640x480", "--fps", "30", "--noise", "4"],
                   check=True, capture_output=True, cwd=REPO)
    model, frames_model = str(descriptor_model()), str(default_model())
    frames = [("frames", m.record) for m in read_all(rec)[0] if m.topic == "camera/frames"]
    pose = {"calibration_from_recording": str(rec), "policy": "all"}
    joints = [("joints", r) for _, r in run_inline(Pose("pose", pose, NodeContext.for_tests("pose", d)), frames)]
    seg = {"model": model}
    segments = [("segments", r) for _, r in run_inline(SegmentNode("segment", seg, NodeContext.for_tests("s", d)),
                                                       joints)]
    assert len(joints) == len(frames) > 100 and len(segments) > 10
    cases = {}
    for case, params, inputs in (("pose", pose, frames), ("segment", seg, joints),
                                 ("recognise", {"model": model}, segments),
                                 ("recognise-frames", {"model": frames_model}, joints)):
        (d / f"{case}.pkl").write_bytes(pickle.dumps(inputs))
        cases[case] = (json.dumps(params), str(d), str(d / f"{case}.pkl"))
    return cases


@pytest.mark.parametrize("case", ["pose", "segment", "recognise", "recognise-frames"])
def test_open_warms_up_every_kernel_the_node_calls(session, case):
    kind = case.split("-")[0]          # recognise-frames: the recognise node with the default (frames) model
    r = subprocess.run([sys.executable, str(REPO / "tests" / "kernel_calls.py"), kind, *session[case]],
                       capture_output=True, text=True, cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    calls = json.loads(r.stdout.strip().splitlines()[-1])
    assert calls, f"{kind} called no kernel at all: the check checks nothing"
    cold = sorted(k for k, warmed in calls.items() if not warmed)
    assert not cold, f"{kind}: open() did not compile/load {cold} (called on the first records)"

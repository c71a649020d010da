"""A replayable labelled session for the live view's tests and tools.

A skeleton-level synthetic session (``streamer.synth.motion``) goes through the real segment and
recognise nodes in-process (default model); the joints, the segments and the labels they
produced are written to one MCAP recording in publish order, as a recorder on a live pipeline
would have written ``pose/joints``, ``segment/segments`` and ``recognise/labels``. A replayer with
id ``pose`` then stands in for the whole pipeline in front of a view node.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from nodes.recognise import Recognise
from nodes.segment import SegmentNode
from streamer.commands.demo import default_model
from streamer.io.recording import RecordingWriter
from streamer.messages import ActionLabel, Joints3D
from streamer.runtime.node import NodeContext
from streamer.skeleton import N_JOINTS
from streamer.synth.motion import generate_session, random_performer, random_script

START_NS = 1_700_000_000_000_000_000


def labelled_session(path: Path, n_units: int = 12, seed: int = 5, fps: float = 30.0) -> dict:
    """Write the recording; returns ``n_frames``, ``fps``, ``finals`` [(unit, label)] and ``joints``."""
    rng = np.random.default_rng(seed)
    perf = random_performer(rng)
    m = generate_session(random_script(rng, n_units), perf, rng, fps=fps, facing_deg=30.0)
    model = str(default_model())
    seg = SegmentNode("segment", {"model": model}, NodeContext.for_tests("segment"))
    rec = Recognise("recognise", {"model": model}, NodeContext.for_tests("recognise"))
    seg.open()
    rec.open()
    finals: list[tuple[int, str]] = []
    joints = m.joints.astype(np.float32)
    with RecordingWriter(path, flush_every=1000) as w:
        def labels(items):
            for _o, lab in items:
                w.write("recognise/labels", lab)
                if isinstance(lab, ActionLabel) and lab.final:
                    finals.append((lab.unit_index, lab.label))

        for k, j in enumerate(joints):
            jr = Joints3D(stamp_ns=START_NS + round(k * 1e9 / fps), frame_index=k, joints=j,
                          valid=np.ones(N_JOINTS, bool), flags=np.zeros(N_JOINTS, np.uint8),
                          reproj_px=np.full(N_JOINTS, np.nan, np.float32))
            w.write("pose/joints", jr)
            for _o, s in seg.on_input("joints", jr):
                w.write("segment/segments", s)
                labels(rec.on_input("segments", s))
        for _o, s in seg.flush():
            w.write("segment/segments", s)
            labels(rec.on_input("segments", s))
        labels(rec.flush())
    return {"n_frames": len(joints), "fps": fps, "finals": finals, "joints": joints, "units": m.units}


def view_pipeline(path: Path, recording: Path, port: int, *, speed: float = 1.0, name: str = "view-test",
                  nodes: tuple[str, ...] = ("pose",), extra: str = "") -> Path:
    """Replayer (as ``pose``: joints, segments, labels) → view on ``port``."""
    path.write_text(f"""
[pipeline]
name = "{name}"
[[nodes]]
id = "pose"
kind = "replayer"
[nodes.params]
path = "{recording}"
speed = {float(speed)}
rename = {{ "segment/segments" = "segments", "recognise/labels" = "labels" }}
[[nodes]]
id = "view"
kind = "view"
[nodes.params]
port = {int(port)}
nodes = {list(nodes)!r}
{extra}
[nodes.inputs]
joints = "pose/joints"
labels = "pose/labels"
segments = "pose/segments"
""".replace("'", '"'))
    return path

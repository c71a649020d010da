"""A replayable labelled session for the live view's tests and tools.

A skeleton-level synthetic session (``streamer.synth.motion``) goes through the real segment and
recognise nodes in-process (default model); the joints, the segments and the labels they
produced are written to one MCAP recording in publish order, as a recorder on a live pipeline
would have written ``pose/joints``, ``segment/segments`` and ``recognise/labels``. A replayer with
id ``pose`` then stands in for the whole pipeline in front of a view node.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from nodes.recognise import Recognise
from nodes.segment import SegmentNode
from streamer.commands.demo import descriptor_model
from streamer.io.recording import RecordingWriter
from streamer.messages import ActionLabel, Joints3D
from streamer.recognise.labels import Finals
from streamer.runtime.node import NodeContext
from streamer.skeleton import N_JOINTS
from streamer.synth.motion import generate_session, random_performer, random_script

START_NS = 1_700_000_000_000_000_000


def labelled_session(path: Path, n_units: int = 12, seed: int = 5, fps: float = 30.0) -> dict:
    """Write the recording; returns ``n_frames``, ``fps``, ``finals`` [(unit, label)] and ``joints``."""
    rng = np.random.default_rng(seed)
    perf = random_performer(rng)
    m = generate_session(random_script(rng, n_units), perf, rng, fps=fps, facing_deg=30.0)
    model = str(descriptor_model())     # segment → recognise on segments (the limb rows)
    seg = SegmentNode("segment", {"model": model}, NodeContext.for_tests("segment"))
    rec = Recognise("recognise", {"model": model}, NodeContext.for_tests("recognise"))
    seg.open()
    rec.open()
    finals: list[tuple[int, str]] = []
    fin = Finals()
    joints = m.joints.astype(np.float32)
    with RecordingWriter(path, flush_every=1000) as w:
        def labels(items):
            for _o, lab in items:
                w.write("recognise/labels", lab)
                if isinstance(lab, ActionLabel) and fin.add(lab) == "new":     # a unit once, not its revision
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


CHROMIUM = os.environ.get("STREAMER_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
def browser_missing() -> str | None:
    """Why a browser test cannot run here (None: Playwright and Chromium are installed)."""
    import importlib.util
    if importlib.util.find_spec("playwright") is None:
        return "playwright is not installed (pip install playwright)"
    if not Path(CHROMIUM).is_file():
        return f"no Chromium at {CHROMIUM} (apt-get install -y chromium)"
    return None


CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


class Live:
    """`streamer run` of replayer → view, a subscriber noting publish times, one browser page."""

    def __init__(self, d: Path, n_units: int = 46, seed: int = 11, fps: float = 30.0):
        self.info = labelled_session(d / "s.mcap", n_units=n_units, seed=seed, fps=fps)
        self.cfg = view_pipeline(d / "v.toml", d / "s.mcap", 0, name="vbrowser")
        self.run = d / "run"
        self.sent: dict[str, int] = {}            # joints stamp (str) -> publish time (ns)
        self.recv: dict[str, int] = {}            # ... -> when the subscriber here got it (ns)
        self.stamps = {str(START_NS + round(k * 1e9 / fps)): k
                       for k in range(self.info["n_frames"])}
        self.out: list[str] = []
        self.browser = self._pw = self._sub = None

    def start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "streamer.cli", "run", str(self.cfg),
                                      "--run-dir", str(self.run)], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self._reader = threading.Thread(target=lambda: self.out.extend(self.proc.stdout), daemon=True)
        self._reader.start()
        deadline = time.monotonic() + 60
        while not (self.run / "view.url").is_file():
            assert self.proc.poll() is None and time.monotonic() < deadline, "".join(self.out)
            time.sleep(0.05)
        self.url = (self.run / "view.url").read_text().strip()
        self._sub_stop = threading.Event()
        self._sub = threading.Thread(target=self._subscribe, daemon=True)
        self._sub.start()
        from playwright.sync_api import sync_playwright
        self._pw = sync_playwright().start()
        self.browser = self._pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        self.page = self.browser.new_page(viewport={"width": 1200, "height": 760})
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.goto(self.url)
        self.cdp = self.page.context.new_cdp_session(self.page)

    def _subscribe(self) -> None:
        from streamer import subscribe
        with contextlib.closing(subscribe(["pose/joints"], config=self.cfg, run_dir=self.run, timeout_s=60)) as sub:
            for _topic, header, rec in sub:
                self.recv[str(rec.stamp_ns)] = time.time_ns()
                self.sent[str(rec.stamp_ns)] = header["sent_ns"]
                if self._sub_stop.is_set():
                    return

    def js(self, expr: str):
        return self.page.evaluate(expr)

    def wait(self, expr: str, timeout_s: float = 30.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            v = self.js(expr)
            if v:
                return v
            time.sleep(0.1)
        raise AssertionError(f"page never satisfied {expr!r}; errors {self.errors}; out {''.join(self.out)[-2000:]}")

    def heap(self) -> tuple[int, int]:
        """(JS heap used after a full GC, DOM nodes)."""
        self.cdp.send("HeapProfiler.collectGarbage")
        used = self.cdp.send("Runtime.getHeapUsage")["usedSize"]
        return int(used), int(self.cdp.send("Memory.getDOMCounters")["nodes"])

    def close(self) -> None:
        if self.browser is not None:
            with contextlib.suppress(Exception):
                self.browser.close()
        if self._pw is not None:
            with contextlib.suppress(Exception):
                self._pw.stop()
        if not hasattr(self, "proc"):
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(5)
        self.proc.stdout.close()
        if self._sub is not None:
            self._sub_stop.set()
            self._sub.join(10)



"""Camera loss and the other source wrappers: a webcam that stops delivering and comes back
(a test double of the V4L2 device layer, :mod:`camera_double`; the real V4L2Source, wrappers,
camera node and runner around it), wall-clock stamps, paced replay, looping file sources."""
from __future__ import annotations

import logging
import shutil
import signal
import sys
import time
from collections import Counter

import cv2
import numpy as np
import pytest
from camera_double import FlakyDevices, cv2_with
from runtime_helpers import REPO, HeartbeatLog, Nodes, short_run_dir, write_pipeline

from streamer.capture import ImageSource, V4L2Source
from streamer.capture.base import Frame
from streamer.capture.wrappers import LoopingSource, PacedSource, ReconnectingSource, WallClockSource
from streamer.io.recording import RecordingReader

MS = 1_000_000


class FakeClock:
    def __init__(self):
        self.t = 100.0
        self.sleeps: list[float] = []

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += s


def test_a_camera_that_stops_is_reopened_with_backoff(caplog):
    devs = FlakyDevices(deliver=5, refuse=3, fail_dev=1, pace=False)
    clock = FakeClock()
    stats = Counter()
    src = ReconnectingSource(V4L2Source([0, 1], ["l", "r"], opener=devs.open), stats, (0.5, 1.5),
                             clock=clock, sleep=clock.sleep)
    src.open()
    got, attempts = [], []
    with caplog.at_level(logging.INFO, logger="streamer.capture.wrappers"):
        for _ in range(500):
            n_open = devs.opens.get(1, 0)
            fr = src.read(0.1)
            if devs.opens.get(1, 0) > n_open:
                attempts.append(clock.t)
            got += [f for f in fr if f.camera == "r"]
            if len(got) >= 8:
                break
    assert [int(f.image[0, 0, 0]) for f in got][:8] == [1, 2, 3, 4, 5, 6, 7, 8]    # nothing lost before, all after
    assert (stats["camera_lost"], stats["reopen_failed"], stats["reopen_ok"]) == (1, 3, 1)
    # attempts 0.5 s after the loss, then waits of 1.0, 1.5 (capped), 1.5 s
    assert np.allclose(np.diff(attempts), [1.0, 1.5, 1.5]), attempts
    assert stats["camera_down_ms"] == pytest.approx(4500, abs=1)
    lost = [r for r in caplog.records if "camera lost" in r.getMessage()]
    assert len(lost) == 1 and "'r'" in lost[0].getMessage() and "stopped delivering" in lost[0].getMessage()
    assert any("camera back after 4.5 s" in r.getMessage() for r in caplog.records)
    src.close()


class _OpensButNeverDelivers:
    """A webcam that opens but whose every grab fails (VIDIOC_STREAMON: no USB bandwidth left)."""

    def __init__(self, dev):
        self.props = {cv2.CAP_PROP_FRAME_WIDTH: 640.0, cv2.CAP_PROP_FRAME_HEIGHT: 480.0,
                      cv2.CAP_PROP_FOURCC: float(cv2.VideoWriter_fourcc(*"MJPG")), cv2.CAP_PROP_FPS: 30.0}

    def isOpened(self):
        return True

    def set(self, prop, value):
        return True

    def get(self, prop):
        return self.props.get(prop, 0.0)

    def grab(self):
        return False

    def release(self):
        pass


def test_a_camera_that_opens_but_delivers_nothing_backs_off_quietly(caplog):
    """It was 'back' at every open and 'lost' at the next grab: 75 pairs of log lines in 37 s,
    reopen_ok 75, and the backoff never left 0.5 s."""
    clock, stats = FakeClock(), Counter()
    src = ReconnectingSource(V4L2Source([0], ["l"], opener=_OpensButNeverDelivers), stats, (0.5, 8.0),
                             clock=clock, sleep=clock.sleep)
    src.open()
    with caplog.at_level(logging.INFO, logger="streamer.capture.wrappers"):
        for _ in range(600):
            assert src.read(0.1) == []
    assert stats["camera_lost"] == 1 and stats["reopen_ok"] == 0 and 8 <= stats["reopen_failed"] <= 12
    assert not any("camera back" in r.getMessage() for r in caplog.records)
    assert len(caplog.records) <= 3 and src.lost
    src.close()


def test_wall_clock_stamps():
    class One:
        cameras = ("a",)

        def open(self):
            pass

        def read(self, timeout_s=0.1):
            return [Frame("a", time.monotonic_ns(), np.zeros((2, 2), np.uint8))]

        def close(self):
            pass

    src = WallClockSource(One())
    src.open()
    f = src.read()[0]
    assert abs(f.stamp_ns - time.time_ns()) < 1_000 * MS    # on the epoch clock, not CLOCK_MONOTONIC
    assert src.offset_ns == pytest.approx(time.time_ns() - time.monotonic_ns(), abs=1_000 * MS)


class Recorded:
    """Frames of two cameras at the recorded stamps (2023 clock), 1 per read."""
    cameras = ("a", "b")

    def __init__(self, stamps):
        self.stamps, self.k = list(stamps), 0

    def open(self):
        self.k = 0

    def read(self, timeout_s=0.1):
        if self.k >= len(self.stamps):
            return None
        cam, st = self.stamps[self.k]
        self.k += 1
        return [Frame(cam, st, np.zeros((2, 2), np.uint8), self.k)]

    def close(self):
        pass


def test_paced_replay_releases_on_time_and_restamps_on_the_replay_clock():
    base = 1_690_000_000_000_000_000
    rec = Recorded([("a", base), ("b", base + 2 * MS), ("a", base + 40 * MS), ("b", base + 42 * MS)])
    mono = [5_000 * MS]
    sleeps = []

    def sleep(s):
        sleeps.append(s)
        mono[0] += int(s * 1e9)

    src = PacedSource(rec, speed=2.0, clock=lambda: mono[0], wall=lambda: 1_800_000_000_000_000_000, sleep=sleep)
    src.open()
    out = []
    while (fr := src.read(0.005)) is not None:
        out += fr
    assert [f.stamp_ns - 1_800_000_000_000_000_000 for f in out] == [0, 1 * MS, 20 * MS, 21 * MS]   # /2: speed 2
    assert sum(sleeps) == pytest.approx(0.021, abs=1e-9)            # released when due, never early
    assert max(sleeps) <= 0.005 + 1e-12                             # a read waits at most its timeout
    kept = PacedSource(Recorded([("a", base)]), 1.0, restamp=False, clock=lambda: 0, sleep=lambda s: None)
    kept.open()
    assert kept.read()[0].stamp_ns == base


def test_looping_image_source_keeps_stamps_increasing(tmp_path):
    for k in range(3):
        for c in ("l", "r"):
            cv2.imwrite(str(tmp_path / f"{c}{k}.png"), np.full((4, 6), 10 * k, np.uint8))
    src = LoopingSource(lambda: ImageSource([str(tmp_path / "l*.png"), str(tmp_path / "r*.png")], ["l", "r"],
                                            fps=25.0, start_ns=0))
    src.open()
    sets = []
    while len(sets) < 8:
        fr = src.read()
        if fr:
            sets.append(fr)
    st = [fr[0].stamp_ns for fr in sets]
    assert st == [k * 40 * MS for k in range(8)]                     # seam one period after the last frame
    assert [int(fr[0].image[0, 0]) for fr in sets] == [0, 10, 20, 0, 10, 20, 0, 10]
    assert src.loops == 2 and all(fr[0].stamp_ns == fr[1].stamp_ns for fr in sets)
    src.close()


@pytest.mark.slow
def test_camera_loss_through_real_processes():
    """camera node (real code; webcams = the test double) → recorder; one webcam stops after 45
    frames and refuses two reopens: the node reports it in one line, reopens it, stays up, and
    its heartbeats count camera_lost and reopen_ok; the recording holds frames from both sides of
    the gap."""
    run_dir = short_run_dir()
    try:
        cfg = write_pipeline(run_dir / "p.toml", "loss", [
            {"id": "camera", "kind": "camera",
             "params": {"source": "v4l2", "devices": [0, 1], "cameras": ["cam_0", "cam_1"], "size": [640, 480],
                        "encoding": "jpeg", "reopen_max_s": 1.0}},
            {"id": "rec", "kind": "recorder", "params": {"path": str(run_dir / "take.mcap"),
                                                          "topics": ["camera/frames"]}},
        ], ready_timeout_s=30.0)
        hb = HeartbeatLog(cfg, run_dir, ["camera"])
        with Nodes(cfg, run_dir) as ns:
            ns.start("rec")
            cam = ns.start("camera", [sys.executable, str(REPO / "tests" / "camera_double.py")])
            deadline = time.monotonic() + 90
            back = None
            while time.monotonic() < deadline:
                h = hb.latest.get("camera")
                if h is not None and h.stats.get("reopen_ok", 0) >= 1:
                    back = back or h.stats.get("framesets", 0)
                    if h.stats.get("framesets", 0) >= back + 20:
                        break
                assert cam.proc.poll() is None, cam.output()[-3000:]   # the camera node stays up
                time.sleep(0.05)
            h = hb.latest["camera"]
            hb.close()
            assert back is not None, cam.output()[-3000:]
            assert h.stats["camera_lost"] == 1 and h.stats["reopen_ok"] == 1 and h.stats["reopen_failed"] == 2
            assert h.state == "running" and h.pid == cam.pid
            cam.signal(signal.SIGINT)
            assert cam.wait(20) == 130
            ns["rec"].signal(signal.SIGINT)
            ns["rec"].wait(20)
            lines = cam.output().splitlines()
            msgs = [m for m in RecordingReader(run_dir / "take.mcap") if m.topic == "camera/frames"]
        assert len([ln for ln in lines if "camera lost:" in ln]) == 1, lines
        assert any("camera back after" in ln for ln in lines)
        st = np.array([m.record.stamp_ns for m in msgs])
        assert len(msgs) >= 65 and np.all(np.diff(st) > 0)
        gap = np.diff(st).max() / 1e9
        assert gap >= 1.5                                      # the outage (0.5 + 1 + 1 s of backoff) shows
        assert abs(st[-1] / 1e9 - time.time()) < 60            # stamps on the wall clock
        assert [m.record.frame_index for m in msgs] == list(range(len(msgs)))
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)


def test_sets_that_leave_long_after_their_capture_are_counted_late(monkeypatch):
    """A camera whose buffers are 0.5 s old when read (a machine that does not keep up: the driver's
    queue overflows) — every set counts in late_framesets, lag_ms_max shows how late."""
    from streamer.capture.session import CameraSession

    devs = FlakyDevices(deliver=10**9, pace=False)
    stale = devs.open                                       # the double's buffer time = now − 0.5 s

    def open_stale(dev, api=None):
        cam = stale(dev)
        cam.get = lambda prop, cam=cam: (time.monotonic() - 0.5) * 1000.0 if prop == cv2.CAP_PROP_POS_MSEC \
            else cam.props.get(prop, 0.0)
        return cam

    monkeypatch.setattr("streamer.capture.v4l2.cv2", cv2_with(open_stale))
    s = CameraSession("v4l2", {"devices": [0, 1], "cameras": ["a", "b"]}, encoding="gray8", late_ms=133.0)
    s.open(["a", "b"])
    try:
        sets = []
        for fs in s.framesets():
            if fs is not None:
                sets.append(fs)
            if len(sets) == 5:
                break
    finally:
        s.close()
    assert s.stats["framesets"] == 5 and s.stats["late_framesets"] == 5 and s.stats["lag_ms_max"] >= 500
    assert abs(sets[0].stamp_ns / 1e9 - (time.time() - 0.5)) < 60      # stamps on the wall clock

"""Capture: approximate-time pairing (pure logic), file sources, V4L2 error paths and the logic
around the device (a fake VideoCapture stands in for hardware), DepthAI host-side replay, and
the camera node."""
from __future__ import annotations

import itertools
import logging

import cv2
import numpy as np
import pytest

from nodes.camera import CameraNode
from streamer.capture import (
    ApproxTimeSync,
    FrameSetAssembler,
    ImageSource,
    RecordingSource,
    V4L2Source,
    VideoSource,
    frameset_images,
    make_frameset,
    make_source,
)
from streamer.capture.base import Frame
from streamer.errors import CaptureError, ConfigError
from streamer.io.recording import RecordingWriter
from streamer.messages import FrameSet
from streamer.runtime.node import NodeContext

MS = 1_000_000


def feed(sync: ApproxTimeSync, events):
    """events: (name, stamp, item) in arrival order → list of matched sets."""
    out = []
    for name, st, item in events:
        out += sync.update(name, st, item)
    return out


def interleave(streams: dict[str, list[int]]):
    """Arrival order by stamp (ties: stream order)."""
    ev = [(st, i, name, k) for i, (name, sts) in enumerate(streams.items()) for k, st in enumerate(sts)]
    return [(name, st, (name, k)) for st, _, name, k in sorted(ev)]


# ---- ApproxTimeSync ---------------------------------------------------------------------
def test_identical_stamps_all_match():
    s = ApproxTimeSync(["a", "b"], slop_ns=5 * MS)
    st = [k * 33 * MS for k in range(20)]
    sets = feed(s, interleave({"a": st, "b": st}))
    assert len(sets) == 20 and s.matched == 20 and sum(s.dropped.values()) == 0
    assert all(x[0][1][1] == x[1][1][1] for x in sets)          # frame k with frame k


def test_jittered_streams_pair_true_counterparts():
    rng = np.random.default_rng(0)
    n = 300
    base = np.arange(n) * 33 * MS
    a = (base + rng.integers(-3 * MS, 3 * MS, n)).tolist()
    b = (base + 7 * MS + rng.integers(-3 * MS, 3 * MS, n)).tolist()     # 7 ms offset, ±3 ms jitter
    s = ApproxTimeSync(["a", "b"], slop_ns=15 * MS)
    sets = feed(s, interleave({"a": a, "b": b}))
    assert len(sets) >= n - 1
    assert all(x[0][1][1] == x[1][1][1] for x in sets)
    assert all(abs(x[0][0] - x[1][0]) <= 15 * MS for x in sets)


def test_missing_frames_are_dropped_and_counted():
    st = [k * 33 * MS for k in range(10)]
    b = [t + 2 * MS for k, t in enumerate(st) if k not in (3, 7)]
    s = ApproxTimeSync(["a", "b"], slop_ns=10 * MS)
    sets = feed(s, interleave({"a": st, "b": b}))
    assert [x[0][1][1] for x in sets] == [0, 1, 2, 4, 5, 6, 8, 9]
    assert s.dropped["a"] == 2 and s.dropped["b"] == 0 and s.pending == 0


def test_offset_beyond_slop_matches_nothing_and_stays_bounded():
    st = [k * 100 * MS for k in range(50)]
    s = ApproxTimeSync(["a", "b"], slop_ns=10 * MS, queue_size=5)
    sets = feed(s, interleave({"a": st, "b": [t + 50 * MS for t in st]}))
    assert sets == [] and s.pending <= 10
    assert s.dropped["a"] + s.dropped["b"] + s.pending == 100


def test_silent_camera_overflows_queue_and_counts():
    s = ApproxTimeSync(["a", "b"], slop_ns=10 * MS, queue_size=4)
    feed(s, [("a", k * 33 * MS, k) for k in range(12)])
    assert s.pending == 4 and s.dropped["a"] == 8
    assert s.flush() == 4 and s.dropped["a"] == 12 and s.pending == 0


def test_out_of_order_frame_is_refused():
    s = ApproxTimeSync(["a", "b"], slop_ns=10 * MS)
    feed(s, [("a", 100 * MS, 0), ("a", 50 * MS, 1)])
    assert s.out_of_order["a"] == 1 and s.pending == 1
    with pytest.raises(KeyError):
        s.update("c", 0, None)


def test_spread_of_a_set_never_exceeds_slop_three_cameras():
    """Property over random streams: sets are time-ordered, within slop, use each frame once,
    and every frame is either matched, dropped or pending."""
    rng = np.random.default_rng(1)
    for _trial in range(20):
        streams = {}
        for name in ("a", "b", "c"):
            n = int(rng.integers(20, 60))
            streams[name] = np.cumsum(rng.integers(5 * MS, 60 * MS, n)).tolist()
        slop = int(rng.integers(2, 30)) * MS
        s = ApproxTimeSync(list(streams), slop_ns=slop, queue_size=int(rng.integers(1, 8)))
        sets = feed(s, interleave(streams))
        used = set()
        last = -1
        for x in sets:
            stamps = [t for t, _ in x]
            assert max(stamps) - min(stamps) <= slop
            assert [it[0] for _, it in x] == ["a", "b", "c"]
            assert min(stamps) >= last
            last = min(stamps)
            for _, it in x:
                assert it not in used
                used.add(it)
        total = sum(len(v) for v in streams.values())
        assert 3 * s.matched + sum(s.dropped.values()) + s.pending == total


def test_greedy_pairing_matches_brute_force_on_clean_streams():
    """With per-stream periods equal and offsets < slop / 2, the optimal (brute-force minimum
    total |Δt|) pairing is frame k ↔ frame k; the synchroniser finds it."""
    rng = np.random.default_rng(2)
    a = (np.arange(40) * 40 * MS).tolist()
    b = [t + int(rng.integers(-4, 4)) * MS for t in a]
    s = ApproxTimeSync(["a", "b"], slop_ns=10 * MS)
    sets = feed(s, interleave({"a": a, "b": b}))
    best = min(itertools.permutations(range(4)), key=lambda p: sum(abs(a[i] - b[j]) for i, j in enumerate(p)))
    assert best == (0, 1, 2, 3)
    assert [(x[0][1][1], x[1][1][1]) for x in sets] == [(k, k) for k in range(40)]


# ---- FrameSets --------------------------------------------------------------------------
def test_make_frameset_roundtrip_and_missing_camera():
    img = (np.arange(48 * 64) % 251).astype(np.uint8).reshape(48, 64)
    fs = make_frameset([Frame("a", 10, img), None], ("a", "b"), 7, encoding="gray8")
    assert fs.stamp_ns == 10 and fs.images[1] == b"" and fs.sizes.tolist() == [[64, 48], [0, 0]]
    back = frameset_images(fs)
    np.testing.assert_array_equal(back[0], img)
    assert back[1] is None
    fj = make_frameset([Frame("a", 10, img), Frame("b", 12, img)], ("a", "b"), 0, encoding="jpeg", ref=1)
    assert fj.stamp_ns == 12 and np.abs(frameset_images(fj)[1].astype(int) - img).mean() < 6
    with pytest.raises(CaptureError):
        make_frameset([Frame("a", 1, img)], ("a",), 0, encoding="webp")


# ---- file sources -----------------------------------------------------------------------
def _write_session(path, n=12, drop_b=(5,), jitter_ms=3):
    rng = np.random.default_rng(3)
    imgs = {}
    with RecordingWriter(path) as w:
        for k in range(n):
            t = 1_000_000_000 + k * 33 * MS
            for c, name in enumerate(("cam_0", "cam_1")):
                if name == "cam_1" and k in drop_b:
                    continue
                st = t + (int(rng.integers(-jitter_ms, jitter_ms + 1)) * MS if c else 0)
                img = np.full((24, 32), (k * 10 + c) % 256, np.uint8)
                imgs[name, k] = (st, img)
                w.write(f"{name}/frames", make_frameset([Frame(name, st, img)], (name,), k, encoding="gray8"))
            # the already-synchronised stream a synth session also writes: must not be re-read
            w.write("camera/frames", make_frameset([Frame("cam_0", t, imgs["cam_0", k][1]), Frame("cam_1", t, img)],
                                                   ("cam_0", "cam_1"), k, encoding="gray8"))
    return imgs


def test_recording_source_reads_per_camera_streams(tmp_path):
    p = tmp_path / "s.mcap"
    imgs = _write_session(p)
    src = RecordingSource(p)
    src.open()
    assert src.cameras == ("cam_0", "cam_1")
    got = []
    while (fr := src.read()) is not None:
        got += fr
    src.close()
    assert len(got) == len(imgs)                      # camera/frames (multi-camera) not duplicated
    for f in got:
        st, img = imgs[f.camera, f.seq]
        assert f.stamp_ns == st
        np.testing.assert_array_equal(f.image, img)
    with pytest.raises(CaptureError, match="not found"):
        RecordingSource(tmp_path / "nope.mcap").open()


def test_a_cut_recording_source_reports_the_cut_once_in_words(tmp_path, caplog):
    p = tmp_path / "s.mcap"
    imgs = _write_session(p)
    data = p.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:len(data) // 2])        # the recorder was killed
    src = RecordingSource(tmp_path / "cut.mcap")
    with caplog.at_level(logging.INFO):
        src.open()
        got = []
        while (fr := src.read()) is not None:
            got += fr
    src.close()
    assert 0 < len(got) < len(imgs)
    lines = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(lines) == 1 and "truncated" in lines[0] and "was killed" in lines[0], lines


def test_video_and_image_sources(tmp_path):
    frames = [[np.full((40, 48), 30 * k + 100 * c, np.uint8) for k in range(5)] for c in range(2)]
    paths = []
    for c in range(2):
        p = str(tmp_path / f"v{c}.avi")
        w = cv2.VideoWriter(p, cv2.VideoWriter_fourcc(*"FFV1"), 10, (48, 40), False)
        assert w.isOpened()
        for f in frames[c]:
            w.write(f)
        w.release()
        paths.append(p)
        for k, f in enumerate(frames[c]):
            cv2.imwrite(str(tmp_path / f"i{c}_{k}.png"), f)
    v = VideoSource(paths, ["l", "r"], start_ns=0, grey=True)
    v.open()
    got = []
    while (fr := v.read()) is not None:
        got.append(fr)
    v.close()
    assert len(got) == 5 and [f.stamp_ns for f in got[2]] == [200 * MS, 200 * MS]
    for k, fr in enumerate(got):
        for c, f in enumerate(fr):
            np.testing.assert_array_equal(f.image, frames[c][k])      # FFV1 is lossless
    im = ImageSource([str(tmp_path / "i0_*.png"), str(tmp_path / "i1_*.png")], fps=20, start_ns=0, grey=True)
    im.open()
    n = 0
    while (fr := im.read()) is not None:
        np.testing.assert_array_equal(fr[1].image, frames[1][n])
        assert fr[0].stamp_ns == n * 50 * MS
        n += 1
    assert n == 5
    with pytest.raises(CaptureError, match="not found"):
        VideoSource([str(tmp_path / "missing.avi")]).open()
    (tmp_path / "i1_9.png").write_bytes(cv2.imencode(".png", frames[1][0])[1].tobytes())
    with pytest.raises(CaptureError, match="different numbers"):
        ImageSource([str(tmp_path / "i0_*.png"), str(tmp_path / "i1_*.png")]).open()


# ---- V4L2 ----------------------------------------------------------------------------------
def test_v4l2_missing_device_is_capture_error():
    with pytest.raises(CaptureError, match="does not exist"):
        V4L2Source(["/dev/video97"]).open()
    with pytest.raises(CaptureError, match="does not open"):
        V4L2Source([97]).open()
    with pytest.raises(CaptureError, match="no V4L2 devices"):
        V4L2Source([])


class FakeCapture:
    """A VideoCapture-like camera: honours only the modes in ``modes``; ``fail_after`` grabs."""

    def __init__(self, modes=((640, 480, "MJPG"),), fail_after=None, msec_start=1000.0):
        self.modes, self.fail_after = modes, fail_after
        self.props = {cv2.CAP_PROP_FRAME_WIDTH: 320, cv2.CAP_PROP_FRAME_HEIGHT: 240,
                      cv2.CAP_PROP_FOURCC: cv2.VideoWriter_fourcc(*"YUYV"), cv2.CAP_PROP_FPS: 30}
        self.want = dict(self.props)
        self.grabs, self.msec, self.released = 0, msec_start, False

    def isOpened(self):
        return True

    def set(self, prop, value):
        self.want[prop] = value
        w, h = int(self.want[cv2.CAP_PROP_FRAME_WIDTH]), int(self.want[cv2.CAP_PROP_FRAME_HEIGHT])
        fcc = int(self.want[cv2.CAP_PROP_FOURCC])
        for mw, mh, mf in self.modes:
            if (w, h) == (mw, mh) and fcc == cv2.VideoWriter_fourcc(*mf):
                self.props.update({cv2.CAP_PROP_FRAME_WIDTH: w, cv2.CAP_PROP_FRAME_HEIGHT: h,
                                   cv2.CAP_PROP_FOURCC: fcc})
        return True

    def get(self, prop):
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.msec
        return float(self.props.get(prop, 0))

    def grab(self):
        if self.fail_after is not None and self.grabs >= self.fail_after:
            return False
        self.grabs += 1
        self.msec += 33.0
        return True

    def retrieve(self):
        w, h = int(self.props[cv2.CAP_PROP_FRAME_WIDTH]), int(self.props[cv2.CAP_PROP_FRAME_HEIGHT])
        return True, np.full((h, w, 3), self.grabs, np.uint8)

    def release(self):
        self.released = True


def test_v4l2_format_negotiation_stamps_and_unplug():
    fakes = {0: FakeCapture(), 1: FakeCapture(fail_after=3)}
    src = V4L2Source([0, 1], ["l", "r"], size=(640, 480), fourcc="MJPG", grey=True, opener=lambda d: fakes[d])
    src.open()
    delivered = [src.read(), src.read(), src.read()]
    assert [f.image.shape for f in delivered[0]] == [(480, 640), (480, 640)]
    assert [f.stamp_ns for f in delivered[1]] == [int(1066.0 * MS)] * 2          # V4L2 buffer time
    with pytest.raises(CaptureError, match=r"'r'.*stopped delivering"):
        src.read()
    assert [int(f.image[0, 0]) for fr in delivered for f in fr] == [1, 1, 2, 2, 3, 3]  # earlier frames intact
    src.close()
    assert fakes[0].released and fakes[1].released
    strict = V4L2Source([0], size=(1920, 1080), strict_format=True, opener=lambda d: FakeCapture())
    with pytest.raises(CaptureError, match=r"delivers size 320×240 instead of 1920×1080, format .YUYV."):
        strict.open()
    lax = V4L2Source([0], size=(1920, 1080), opener=lambda d: FakeCapture())
    lax.open()
    assert lax.read()[0].image.shape == (240, 320, 3)      # the mode it fell back to


def test_v4l2_rate_the_camera_does_not_deliver_is_said(caplog):
    # the double keeps 30 fps whatever is asked (as a webcam whose mode has no 60 fps)
    fast = V4L2Source([0], size=(640, 480), fps=60.0, strict_format=True, opener=lambda d: FakeCapture())
    with pytest.raises(CaptureError, match=r"delivers 30 fps instead of 60 — pick a mode"):
        fast.open()
    V4L2Source([0], size=(640, 480), fps=30.0, strict_format=True, opener=lambda d: FakeCapture()).open()
    caplog.set_level(logging.WARNING)
    V4L2Source([0], size=(640, 480), fps=60.0, opener=lambda d: FakeCapture()).open()
    assert "30 fps instead of 60" in caplog.text


# ---- DepthAI (host-side, no device) --------------------------------------------------------
def test_depthai_without_device_is_capture_error():
    from streamer.capture.depthai import DepthAISource, available_devices
    if available_devices():
        pytest.skip("a DepthAI device is attached")
    with pytest.raises(CaptureError, match="no DepthAI device"):
        DepthAISource().open()


def test_depthai_replay_through_sync_node(tmp_path):
    from streamer.capture.depthai import DepthAISource
    paths = {}
    for c, name in enumerate(("left", "right")):
        p = str(tmp_path / f"{name}.avi")
        w = cv2.VideoWriter(p, cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 96), False)
        for k in range(8):
            w.write(np.full((96, 160), 20 * k + 5 * c, np.uint8))
        w.release()
        paths[name] = p
    src = DepthAISource(replay=paths, fps=15, sync_ms=30)   # host-timed replay: leave slack for a loaded machine
    src.open()
    sets = []
    try:
        while (fr := src.read(timeout_s=1.0)) is not None:
            if fr:
                sets.append(fr)
    finally:
        src.close()
    assert len(sets) == 8
    for k, fr in enumerate(sets):
        assert [f.camera for f in fr] == ["left", "right"]
        assert fr[0].seq == fr[1].seq == k                                    # one synced set per frame
        assert abs(fr[0].stamp_ns - fr[1].stamp_ns) <= 30 * MS
        for c, f in enumerate(fr):
            assert f.image.shape[:2] == (96, 160) and abs(float(f.image.mean()) - (20 * k + 5 * c)) < 3
    with pytest.raises(CaptureError, match="not found"):
        DepthAISource(replay={"left": str(tmp_path / "nope.avi")}).open()
    (tmp_path / "notes.avi").write_text("not a video")
    with pytest.raises(CaptureError, match=r"replay video .*notes\.avi.* for camera 'left' does not decode"):
        DepthAISource(replay={"left": str(tmp_path / "notes.avi"), "right": paths["right"]}).open()
    for cams in (["left"], ["left", "right", "third"]):       # not one name per video
        with pytest.raises(CaptureError, match=r"2 replay videos for \d camera names"):
            make_source("depthai", paths=list(paths.values()), cameras=cams)


# ---- the camera node -----------------------------------------------------------------------
def test_camera_node_pairs_a_recording(tmp_path):
    p = tmp_path / "s.mcap"
    imgs = _write_session(p, n=12, drop_b=(5,))
    node = CameraNode("camera", {"source": "recording", "path": str(p), "speed": 0.0, "slop_ms": 10.0,
                                 "encoding": "gray8"}, NodeContext.for_tests(config_dir=tmp_path))
    node.open()
    try:
        out = [o for o in node.produce() if o is not None]   # None: a read that completed no set
    finally:
        node.close()
    assert [o for o, _ in out] == ["frames"] * 11
    sets = [r for _, r in out]
    assert [s.frame_index for s in sets] == list(range(11))
    assert node.stats["sync_dropped_cam_0"] == 1 and node.stats["sync_matched"] == 11
    src_k = [k for k in range(12) if k != 5]
    for s, k in zip(sets, src_k):
        assert isinstance(s, FrameSet) and s.cameras == ("cam_0", "cam_1")
        assert s.stamp_ns == imgs["cam_0", k][0] and s.stamps_ns[1] == imgs["cam_1", k][0]
        for c, im in enumerate(frameset_images(s)):
            np.testing.assert_array_equal(im, imgs[f"cam_{c}", k][1])


def test_camera_node_config_errors(tmp_path):
    ctx = NodeContext.for_tests(config_dir=tmp_path)
    with pytest.raises(ConfigError, match="unknown"):
        CameraNode("c", {"source": "webcam"}, ctx).open()
    with pytest.raises(CaptureError, match="does not exist"):
        CameraNode("c", {"source": "v4l2", "devices": ["/dev/video98"], "cameras": ["a"]}, ctx).open()
    with pytest.raises(CaptureError, match="needs paths"):
        CameraNode("c", {"source": "video"}, ctx).open()
    with pytest.raises(CaptureError, match=r"video file .*a\.avi.* not found — check the path"):
        CameraNode("c", {"source": "video", "paths": ["a.avi"]}, ctx).open()
    with pytest.raises(ConfigError, match=r"param 'path': file .*s\.mcap' does not exist"):
        CameraNode("c", {"source": "recording", "path": "s.mcap"}, ctx).open()
    with pytest.raises(CaptureError, match=r"no files match .*l_\*\.png.* — quote the glob"):
        CameraNode("c", {"source": "images", "paths": ["l_*.png"]}, ctx).open()
    cv2.imwrite(str(tmp_path / "c0.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(ConfigError, match="'encoding' = 'bmp' is unknown"):   # refused by plan already
        CameraNode("c", {"source": "images", "paths": ["c*.png"], "encoding": "bmp"}, ctx).open()
    with pytest.raises(CaptureError, match="encoding"):
        FrameSetAssembler(["a"], 10, encoding="bmp")


def test_assembler_hardware_synced_passes_sets_through():
    img = np.zeros((4, 6), np.uint8)
    asm = FrameSetAssembler(["left", "right"], 10, encoding="gray8", hardware_synced=True)
    a = asm.update([Frame("left", 100, img, 7), Frame("right", 160, img, 7)])    # 60 ns apart: not re-paired
    b = asm.update([Frame("right", 200, img, 8)])                                # left lost on the device
    assert [s.frame_index for s in a + b] == [0, 1]
    assert a[0].stamp_ns == 100 and a[0].stamps_ns.tolist() == [100, 160]
    assert b[0].images[0] == b"" and b[0].stamp_ns == 200
    sw = FrameSetAssembler(["left", "right"], 0.0001, encoding="gray8")            # 100 ns slop
    assert sw.update([Frame("left", 100, img), Frame("right", 160, img)])[0].stamps_ns.tolist() == [100, 160]
    assert sw.update([Frame("left", 300, img), Frame("right", 500, img)]) == []
    assert sw.stats()["sync_matched"] == 1


def test_a_missing_camera_says_what_a_container_needs(monkeypatch):
    """`streamer run` on a host (or in a container) without the cameras: the error names the
    passthrough the container lacks, as `streamer devices` does (it said only 'check udev rules')."""
    from streamer.capture import depthai, v4l2
    monkeypatch.setattr(v4l2, "available_devices", lambda: [])
    with pytest.raises(CaptureError, match=r"/dev/video0 does not exist — .*in a container pass --device /dev/video0"):
        v4l2.check_present("cam_0", 0)
    monkeypatch.setattr(depthai, "available_devices", lambda: [])
    with pytest.raises(CaptureError) as ei:
        depthai.find_device()
    assert all(p in str(ei.value) for p in ("no DepthAI device found", "80-movidius.rules", "-v /dev/bus/usb",
                                            "--device-cgroup-rule='c 189:* rmw'"))


def test_depthai_pipeline_that_does_not_start_is_a_capture_error(tmp_path, monkeypatch):
    """depthai raises RuntimeError from build/start (a socket the device lacks, a mode it cannot
    deliver): open() let it escape, so ReconnectingSource did not retry and the node died with a
    traceback. Injected here into a real host-side replay pipeline's start()."""
    dai = pytest.importorskip("depthai")
    from streamer.capture.depthai import DepthAISource
    p = str(tmp_path / "v.avi")
    w = cv2.VideoWriter(p, cv2.VideoWriter_fourcc(*"MJPG"), 30, (32, 16), False)
    w.write(np.zeros((16, 32), np.uint8))
    w.release()

    def refuse(self):
        raise RuntimeError("Camera CAM_D is not available")
    monkeypatch.setattr(dai.Pipeline, "start", refuse)
    src = DepthAISource(replay={"left": p, "right": p})
    with pytest.raises(CaptureError, match=r"DepthAI pipeline does not start on replay: Camera CAM_D .* — check "
                                           r"that sockets \['CAM_B', 'CAM_C'\] exist"):
        src.open()
    assert src._p is None and src._q is None


def test_depthai_sets_the_node_did_not_read_in_time_are_counted(tmp_path):
    """A camera node slower than its DepthAI source: sets were lost in depthai's queues without a
    count (a 20-frame replay read at 10 sets/s delivered 7, nothing said). A replay now waits for
    its reader (blocking queues), and what is still lost is counted from the sensor seq gaps."""
    import time
    for name in ("a", "b"):
        w = cv2.VideoWriter(str(tmp_path / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (32, 16), False)
        for k in range(20):
            w.write(np.full((16, 32), 10 * k, np.uint8))
        w.release()
    node = CameraNode("camera", {"source": "depthai", "paths": ["a.avi", "b.avi"], "cameras": ["a", "b"],
                                 "fps": 40.0, "slop_ms": 30.0, "encoding": "gray8"},
                      NodeContext.for_tests(config_dir=tmp_path))
    node.open()
    try:
        sets = 0
        for item in node.produce():
            if item is not None:
                sets += 1
                time.sleep(0.05)                  # the node is busy (pose, encoding, a loaded host)
        node.flush()
    finally:
        node.close()
    assert sets + node.stats["device_dropped_sets"] == 20 and sets >= 8

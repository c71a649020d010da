"""``streamer devices``: V4L2 enumeration against a test double of the kernel driver (the real
sysfs walk, ioctl calls and struct parsing run; only the kernel's answers are simulated), the
ioctl numbers against linux/videodev2.h, and the command itself on this machine."""
from __future__ import annotations

import ctypes
import errno
import json
import struct
import subprocess
import sys

import pytest

from streamer.capture import discovery as dv
from streamer.commands.devices import format_depthai, format_v4l2

# from linux/videodev2.h (x86-64 and arm64 alike): _IOR('V', 0, 104 bytes), _IOWR('V', 2, 64), _IOWR('V', 74, 44),
# _IOWR('V', 75, 52)
KERNEL = {"QUERYCAP": 0x80685600, "ENUM_FMT": 0xC0405602, "ENUM_FRAMESIZES": 0xC02C564A,
          "ENUM_FRAMEINTERVALS": 0xC034564B}


def fourcc(s: str) -> int:
    return struct.unpack("<I", s.encode())[0]


class FakeDriver:
    """Test double of the V4L2 kernel side: answers the four ioctls for fake file descriptors,
    writing the bytes at the offsets of linux/videodev2.h (independently of discovery.py's ctypes)."""

    def __init__(self, nodes):
        self.nodes = nodes            # path → dict(card, driver, bus, caps, formats=[(fcc, desc, {(w, h): [fps]})])
        self.fds: dict[int, str] = {}
        self.closed: list[int] = []

    def open(self, path):
        n = self.nodes.get(path)
        if n is None:
            raise FileNotFoundError(errno.ENOENT, "no such file", path)
        if n.get("eacces"):
            raise PermissionError(errno.EACCES, "permission denied", path)
        fd = 100 + len(self.fds)
        self.fds[fd] = path
        return fd

    def close(self, fd):
        self.closed.append(fd)

    def ioctl(self, fd, req, buf):
        n = self.nodes[self.fds[fd]]
        mem = (ctypes.c_char * ctypes.sizeof(buf)).from_buffer(buf)
        assert ctypes.sizeof(buf) == (req >> 16) & 0x3FFF          # the size the request number encodes
        fmts = n.get("formats", [])
        if req == KERNEL["QUERYCAP"]:
            if n.get("not_v4l2"):
                raise OSError(errno.ENOTTY, "Inappropriate ioctl for device")
            struct.pack_into("<16s32s32sIII", mem, 0, n["driver"].encode(), n["card"].encode(), n["bus"].encode(),
                             0x060800, n["caps"] | 0x80000000, n["caps"])
        elif req == KERNEL["ENUM_FMT"]:
            i, typ = struct.unpack_from("<II", mem, 0)
            if typ != 1 or i >= len(fmts):
                raise OSError(errno.EINVAL, "Invalid argument")
            struct.pack_into("<I32sI", mem, 8, 0, fmts[i][1].encode(), fourcc(fmts[i][0]))
        elif req == KERNEL["ENUM_FRAMESIZES"]:
            i, pix = struct.unpack_from("<II", mem, 0)
            f = next(f for f in fmts if fourcc(f[0]) == pix)
            if f[2] == "stepwise":
                if i > 0:
                    raise OSError(errno.EINVAL, "Invalid argument")
                struct.pack_into("<I6I", mem, 8, 3, 160, 1920, 16, 120, 1080, 8)
                return 0
            sizes = list(f[2])
            if i >= len(sizes):
                raise OSError(errno.EINVAL, "Invalid argument")
            struct.pack_into("<III", mem, 8, 1, *sizes[i])
        elif req == KERNEL["ENUM_FRAMEINTERVALS"]:
            i, pix, w, h = struct.unpack_from("<IIII", mem, 0)
            f = next(f for f in fmts if fourcc(f[0]) == pix)
            rates = f[2][(w, h)]
            if rates == "continuous":
                if i > 0:
                    raise OSError(errno.EINVAL, "Invalid argument")
                struct.pack_into("<I6I", mem, 16, 2, 1, 60, 1, 5, 1, 1)   # 1/60 s … 1/5 s
                return 0
            if i >= len(rates):
                raise OSError(errno.EINVAL, "Invalid argument")
            struct.pack_into("<III", mem, 16, 1, 1, rates[i])             # interval 1/fps s
        else:
            raise OSError(errno.ENOTTY, "Inappropriate ioctl for device")
        return 0


def test_ioctl_numbers_and_struct_sizes_match_the_kernel_header():
    for name, number in KERNEL.items():
        assert getattr(dv, f"VIDIOC_{name}") == number, name
    assert dv.fourcc_str(fourcc("MJPG")) == "MJPG" and dv.fourcc_str(fourcc("YUYV")) == "YUYV"


@pytest.fixture
def rig(tmp_path):
    sysfs, dev = tmp_path / "sys", tmp_path / "dev"
    names = {"video0": "HD Webcam C920", "video1": "HD Webcam C920", "video2": "Other Cam", "video3": "Locked",
             "video10": "Stepwise"}
    for n, label in names.items():
        (sysfs / "class" / "video4linux" / n).mkdir(parents=True)
        (sysfs / "class" / "video4linux" / n / "name").write_text(label + "\n")
    drv = FakeDriver({
        str(dev / "video0"): {"card": "HD Pro Webcam C920", "driver": "uvcvideo", "bus": "usb-0000:00:14.0-1",
                              "caps": 0x04200001,
                              "formats": [("YUYV", "YUYV 4:2:2", {(640, 480): [30, 15], (1280, 720): [10]}),
                                          ("MJPG", "Motion-JPEG", {(640, 480): [30, 24], (1920, 1080): [30]})]},
        str(dev / "video1"): {"card": "HD Pro Webcam C920", "driver": "uvcvideo", "bus": "usb-0000:00:14.0-1",
                              "caps": 0x04A00000},                       # metadata node: no VIDEO_CAPTURE bit
        str(dev / "video2"): {"card": "Other Cam", "driver": "uvcvideo", "bus": "usb-2", "caps": 0x04200001,
                              "formats": [("GREY", "8-bit Greyscale", {(640, 400): "continuous"})]},
        str(dev / "video3"): {"eacces": True},
        str(dev / "video10"): {"card": "Stepwise", "driver": "vivid", "bus": "platform:vivid", "caps": 0x1,
                               "formats": [("YUYV", "YUYV 4:2:2", "stepwise")]},
    })
    return sysfs, dev, drv


def test_v4l2_enumeration_through_a_test_double_of_the_driver(rig):
    sysfs, dev, drv = rig
    devs = dv.list_v4l2(sysfs, dev, ioctl=drv.ioctl, opener=drv.open, closer=drv.close)
    assert [d.path for d in devs] == [str(dev / f"video{k}") for k in (0, 1, 2, 3, 10)]   # numeric order
    c920 = devs[0]
    assert (c920.name, c920.driver, c920.bus, c920.capture) == ("HD Pro Webcam C920", "uvcvideo",
                                                                 "usb-0000:00:14.0-1", True)
    assert [(f.fourcc, f.description) for f in c920.formats] == [("YUYV", "YUYV 4:2:2"), ("MJPG", "Motion-JPEG")]
    assert c920.formats[0].sizes == {(640, 480): [30.0, 15.0], (1280, 720): [10.0]}
    assert c920.formats[1].sizes == {(640, 480): [30.0, 24.0], (1920, 1080): [30.0]}
    assert not devs[1].capture and not devs[1].formats and not devs[1].error
    assert devs[2].formats[0].sizes == {(640, 400): []} and devs[2].formats[0].ranges == ["640x400 @ 5–60 fps"]
    assert "permission denied" in devs[3].error and "'video' group" in devs[3].error
    assert devs[4].formats[0].ranges == ["160x120 to 1920x1080 (step 16x8)"]
    assert sorted(drv.closed) == sorted(drv.fds)                          # every opened node closed again
    text = "\n".join(format_v4l2(devs))
    assert "V4L2 cameras: 3 (and 2 other video nodes)" in text
    assert "MJPG (Motion-JPEG):" in text and "1920x1080 @ 30 fps" in text and "640x480 @ 30, 15 fps" in text
    assert "no video capture" in text and "hint" not in text


def test_no_devices_gives_empty_lists_and_hints(tmp_path):
    assert dv.list_v4l2(tmp_path / "sys", tmp_path / "dev") == []
    text = "\n".join(format_v4l2([]) + format_depthai([]))
    assert "V4L2 cameras: 0" in text and "DepthAI devices: 0" in text
    assert text.count("hint:") == 2 and "/dev/video" in text and "udev" in text


def test_streamer_devices_command_exits_0():
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "devices"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "V4L2 cameras:" in r.stdout and "DepthAI devices:" in r.stdout
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "devices", "--json", "--no-depthai"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and isinstance(json.loads(r.stdout)["v4l2"], list)


def test_a_metadata_node_in_devices_is_refused_in_one_line(rig, monkeypatch):
    """devices = [0, 1] on one webcam: /dev/video1 is its metadata node. It passed `streamer run`'s
    check (the file exists) and the node then failed with 'does not open with V4L2 — check that it
    exists and is not in use'. Same for a node without permission."""
    from streamer.capture.v4l2 import check_present
    from streamer.errors import CaptureError
    sysfs, dev, drv = rig
    dev.mkdir()
    for k in (0, 1, 3):
        (dev / f"video{k}").touch()
    real = dv.list_v4l2
    monkeypatch.setattr(dv, "list_v4l2", lambda: real(sysfs, dev, ioctl=drv.ioctl, opener=drv.open, closer=drv.close))
    check_present("cam_0", str(dev / "video0"))
    with pytest.raises(CaptureError, match=r"video1 is not a camera node \(no video capture: a webcam has a second "
                                           r"node for metadata\) — use one that `streamer devices` lists with "
                                           r"formats: .*video0, .*video2, .*video10$"):
        check_present("cam_1", str(dev / "video1"))
    with pytest.raises(CaptureError, match=r"video3 is not a camera node \(permission denied \(add yourself"):
        check_present("cam_1", str(dev / "video3"))

"""Which cameras are attached: V4L2 devices (sysfs + the V4L2 ioctls) and DepthAI devices.

V4L2: every ``/sys/class/video4linux/videoN`` (else every ``/dev/videoN``) is opened
read-only, non-blocking, and asked ``VIDIOC_QUERYCAP`` (driver, card, bus, capabilities); a
node that can capture video is asked ``VIDIOC_ENUM_FMT`` → ``VIDIOC_ENUM_FRAMESIZES`` →
``VIDIOC_ENUM_FRAMEINTERVALS`` for its pixel formats, sizes and rates. Nothing is streamed
and no format is set, so a camera in use by another program is listed too. The structures
mirror ``linux/videodev2.h`` (their sizes are part of the ioctl numbers, checked at import).
USB webcams usually have a second node for metadata: it is listed with ``capture = False``.

DepthAI: ``dai.Device.getAllAvailableDevices()`` (≈ 0.5 s, no device opened).

The ``ioctl`` and ``root`` arguments exist so tests can stand in for the kernel.
"""
from __future__ import annotations

import ctypes
import errno
import fcntl
import logging
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

IoctlFn = Callable[[int, int, Any], Any]


class _Cap(ctypes.Structure):          # struct v4l2_capability
    _fields_ = [("driver", ctypes.c_char * 16), ("card", ctypes.c_char * 32), ("bus_info", ctypes.c_char * 32),
                ("version", ctypes.c_uint32), ("capabilities", ctypes.c_uint32), ("device_caps", ctypes.c_uint32),
                ("reserved", ctypes.c_uint32 * 3)]


class _FmtDesc(ctypes.Structure):      # struct v4l2_fmtdesc
    _fields_ = [("index", ctypes.c_uint32), ("type", ctypes.c_uint32), ("flags", ctypes.c_uint32),
                ("description", ctypes.c_char * 32), ("pixelformat", ctypes.c_uint32),
                ("mbus_code", ctypes.c_uint32), ("reserved", ctypes.c_uint32 * 3)]


class _FrmSize(ctypes.Structure):      # struct v4l2_frmsizeenum (union as 6 u32)
    _fields_ = [("index", ctypes.c_uint32), ("pixel_format", ctypes.c_uint32), ("type", ctypes.c_uint32),
                ("u", ctypes.c_uint32 * 6), ("reserved", ctypes.c_uint32 * 2)]


class _FrmIval(ctypes.Structure):      # struct v4l2_frmivalenum (union as 6 u32)
    _fields_ = [("index", ctypes.c_uint32), ("pixel_format", ctypes.c_uint32), ("width", ctypes.c_uint32),
                ("height", ctypes.c_uint32), ("type", ctypes.c_uint32), ("u", ctypes.c_uint32 * 6),
                ("reserved", ctypes.c_uint32 * 2)]


def _ioc(direction: int, nr: int, size: int) -> int:
    return (direction << 30) | (size << 16) | (ord("V") << 8) | nr


_R, _RW = 2, 3
VIDIOC_QUERYCAP = _ioc(_R, 0, ctypes.sizeof(_Cap))
VIDIOC_ENUM_FMT = _ioc(_RW, 2, ctypes.sizeof(_FmtDesc))
VIDIOC_ENUM_FRAMESIZES = _ioc(_RW, 74, ctypes.sizeof(_FrmSize))
VIDIOC_ENUM_FRAMEINTERVALS = _ioc(_RW, 75, ctypes.sizeof(_FrmIval))
BUF_TYPE_VIDEO_CAPTURE = 1
CAP_VIDEO_CAPTURE, CAP_VIDEO_CAPTURE_MPLANE, CAP_DEVICE_CAPS = 0x1, 0x1000, 0x80000000
DISCRETE, CONTINUOUS, STEPWISE = 1, 2, 3
MAX_ENUM = 256                         # a driver that never says EINVAL must not hang us


@dataclass
class V4L2Format:
    """One pixel format: ``sizes`` (w, h) → frame rates (fps), or a description of a range."""

    fourcc: str
    description: str
    sizes: dict[tuple[int, int], list[float]] = field(default_factory=dict)
    ranges: list[str] = field(default_factory=list)


@dataclass
class V4L2Device:
    path: str
    name: str
    driver: str = ""
    bus: str = ""
    capture: bool = False
    formats: list[V4L2Format] = field(default_factory=list)
    error: str = ""


@dataclass
class DepthAIDevice:
    device_id: str
    name: str
    state: str
    protocol: str = ""
    platform: str = ""


def fourcc_str(v: int) -> str:
    return "".join(chr((v >> (8 * k)) & 0xFF) for k in range(4)).rstrip("\0 ") or "?"


def _text(b: bytes) -> str:
    return b.split(b"\0", 1)[0].decode("utf-8", "replace").strip()


def _enum(fd: int, ioctl: IoctlFn, request: int, make: Callable[[int], ctypes.Structure]) -> list[ctypes.Structure]:
    """Call an ENUM ioctl with index 0, 1, … until the driver says EINVAL."""
    out = []
    for i in range(MAX_ENUM):
        s = make(i)
        try:
            ioctl(fd, request, s)
        except OSError as e:
            if e.errno != errno.EINVAL:
                log.debug("ioctl %#x index %d: %s", request, i, e)
            break
        out.append(s)
    return out


def _rates(fd: int, ioctl: IoctlFn, pixfmt: int, w: int, h: int) -> tuple[list[float], str]:
    ivals = _enum(fd, ioctl, VIDIOC_ENUM_FRAMEINTERVALS,
                  lambda i: _FrmIval(index=i, pixel_format=pixfmt, width=w, height=h))
    rates: list[float] = []
    for iv in ivals:
        if iv.type == DISCRETE and iv.u[0] and iv.u[1]:
            rates.append(round(iv.u[1] / iv.u[0], 3))          # interval num/den s → fps den/num
        elif iv.type in (CONTINUOUS, STEPWISE) and iv.u[0] and iv.u[2]:
            # stepwise: min interval (u0/u1 s) → highest rate, max interval (u2/u3 s) → lowest rate
            return rates, f"{iv.u[3] / iv.u[2]:g}–{iv.u[1] / iv.u[0]:g} fps"
    return sorted(set(rates), reverse=True), ""


def _formats(fd: int, ioctl: IoctlFn) -> list[V4L2Format]:
    out = []
    for fd_ in _enum(fd, ioctl, VIDIOC_ENUM_FMT, lambda i: _FmtDesc(index=i, type=BUF_TYPE_VIDEO_CAPTURE)):
        f = V4L2Format(fourcc_str(fd_.pixelformat), _text(fd_.description))
        for s in _enum(fd, ioctl, VIDIOC_ENUM_FRAMESIZES, lambda i, p=fd_.pixelformat: _FrmSize(index=i,
                                                                                               pixel_format=p)):
            if s.type == DISCRETE:
                w, h = int(s.u[0]), int(s.u[1])
                rates, rng = _rates(fd, ioctl, fd_.pixelformat, w, h)
                f.sizes[(w, h)] = rates
                if rng:
                    f.ranges.append(f"{w}x{h} @ {rng}")
            else:                       # stepwise/continuous: min_w, max_w, step_w, min_h, max_h, step_h
                u = list(s.u)
                f.ranges.append(f"{u[0]}x{u[3]} to {u[1]}x{u[4]} (step {u[2]}x{u[5]})")
                break
        out.append(f)
    return out


def _nodes(root: Path, dev_root: Path) -> list[tuple[str, str]]:
    """(device path, sysfs name) of every video node, in numeric order."""
    def key(name: str) -> int:
        m = re.search(r"(\d+)$", name)
        return int(m.group(1)) if m else 1 << 30

    sys_dir = root / "class" / "video4linux"
    if sys_dir.is_dir():
        names = sorted((p.name for p in sys_dir.iterdir() if p.name.startswith("video")), key=key)
        out = []
        for n in names:
            try:
                label = (sys_dir / n / "name").read_text().strip()
            except OSError:
                label = ""
            out.append((str(dev_root / n), label))
        return out
    if not dev_root.is_dir():
        return []
    return [(str(dev_root / n), "") for n in sorted((p.name for p in dev_root.glob("video*")), key=key)]


def _open_ro(path: str) -> int:
    return os.open(path, os.O_RDONLY | os.O_NONBLOCK)


def list_v4l2(root: str | Path = "/sys", dev_root: str | Path = "/dev", ioctl: IoctlFn = fcntl.ioctl,
              opener: Callable[[str], int] = _open_ro, closer: Callable[[int], None] = os.close) -> list[V4L2Device]:
    """Every V4L2 node with its capabilities and (for capture nodes) formats, sizes, rates.

    ``root``/``dev_root``: where sysfs and the device files are; ``ioctl``/``opener``/``closer``:
    the kernel calls (tests pass a test double of the driver).
    """
    out = []
    for path, label in _nodes(Path(root), Path(dev_root)):
        dev = V4L2Device(path, label)
        try:
            fd = opener(path)
        except OSError as e:
            dev.error = {errno.EACCES: "permission denied (add yourself to the 'video' group, then log in again)",
                         errno.ENOENT: "listed in sysfs but has no device file",
                         errno.EBUSY: "busy"}.get(e.errno, e.strerror or str(e))
            out.append(dev)
            continue
        try:
            cap = _Cap()
            ioctl(fd, VIDIOC_QUERYCAP, cap)
            caps = cap.device_caps if cap.capabilities & CAP_DEVICE_CAPS else cap.capabilities
            dev.name = _text(cap.card) or label
            dev.driver, dev.bus = _text(cap.driver), _text(cap.bus_info)
            dev.capture = bool(caps & CAP_VIDEO_CAPTURE)
            if dev.capture:
                dev.formats = _formats(fd, ioctl)
            elif caps & CAP_VIDEO_CAPTURE_MPLANE:
                dev.error = "multi-planar capture only (not supported by OpenCV's V4L2 backend)"
        except OSError as e:
            dev.error = f"not a V4L2 device ({e.strerror or e})"
        finally:
            closer(fd)
        out.append(dev)
    return out


def list_depthai() -> list[DepthAIDevice]:
    """DepthAI devices seen on USB/network (none opened). Raises nothing: errors are logged."""
    from streamer.capture.depthai import available_devices
    try:
        devs = available_devices()
    except Exception as e:   # depthai's own errors (no USB access in a container, …) are not fatal here
        log.warning("DepthAI discovery failed: %s", e)
        return []
    out = []
    for d in devs:
        state = str(getattr(d, "state", "")).rsplit(".", 1)[-1].removeprefix("X_LINK_")
        out.append(DepthAIDevice(d.getDeviceId(), d.name, state.lower(),
                                 str(getattr(d, "protocol", "")).rsplit(".", 1)[-1].removeprefix("X_LINK_"),
                                 str(getattr(d, "platform", "")).rsplit(".", 1)[-1].removeprefix("X_LINK_")))
    return out

"""What the live view shows, built from records: the newest *state* and the *timeline events*.

:class:`ViewState` turns records (Joints3D, ActionLabel, BehaviourLabel, LimbSegment, FrameSet,
Heartbeat) into JSON-ready dicts for the page (no sockets here; :mod:`streamer.view.server` ships them):

* the **state** — one dict holding the newest of everything (skeleton pictures, current label
  and posterior, latency, node states). Only the newest state matters: a page that is behind
  skips to it (keep-latest), so it is rebuilt, not queued;
* **events** — timeline entries that must not be skipped: final labels (``k = "label"``), final
  behaviour units (``k = "beh"``) and
  limb segments with their primitive (``k = "seg"``; a provisional segment is replaced by later
  records of the same limb and index). ``{"k": "reset"}`` starts a new timeline (time went back:
  a replay loop or a restarted upstream).

Times on the page are seconds since the first stamp seen (``t``), stamps themselves travel as
decimal strings (``stamp``: JavaScript numbers cannot hold an epoch in ns exactly).

Latency (``lat_ms``): record capture stamp → arrival here, when the stamps are live (within
``LIVE_S`` of this machine's clock). A replayed recording carries its old stamps; then, if
camera frames are subscribed, the latency is measured from the replayed frame's arrival (the
replayer publishes each frame on time: ``arrival − stamp`` of the newest frame is the replay
clock offset), else it is unknown (``None``).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from streamer.messages import ActionLabel, BehaviourLabel, FrameSet, Heartbeat, Joints3D, LimbSegment
from streamer.skeleton import BONES, JOINT_NAMES, LIMB_INDEX, LIMB_NAMES
from streamer.view.scene import Scene

LIVE_S = 10.0        # stamps within this of the wall clock are live captures
STALE_S = 3.0        # a node whose last heartbeat is older than this is shown as silent
BACK_S = 1.0         # a stamp this far before the newest one starts a new timeline
_IMAGE_TYPES = {"jpeg": "image/jpeg", "png": "image/png"}


def _num(x: float, nd: int = 4) -> float | None:
    return round(float(x), nd) if math.isfinite(x) else None


def _pts(a: np.ndarray) -> list[list[float | None]]:
    return [[_num(u), _num(v)] for u, v in a]


def static_info() -> dict[str, Any]:
    """The skeleton the page draws: joint names, bones (index pairs) and limb names."""
    return {"joints": list(JOINT_NAMES), "bones": [list(b) for b in BONES], "limbs": list(LIMB_NAMES)}


class ViewState:
    """Records in, page payloads out (see the module docstring).

    ``update_*`` methods take a record and its arrival time ``recv_ns`` (wall clock, ns) and
    return the new timeline events (a list, often empty); :meth:`state` is the newest state.
    """

    def __init__(self, frames_hz: float = 5.0, nodes: tuple[str, ...] | list[str] = ()):
        self.frames_hz = float(frames_hz)
        self.scene = Scene()
        self.reset()
        self.nodes: dict[str, dict[str, Any]] = {
            n: {"state": "not seen yet", "pid": 0, "dropped": 0, "errors": 0, "restarts": 0} for n in nodes}
        self._hb_seen: dict[str, int] = {}

    def reset(self) -> None:
        self.scene.reset()
        self.t0_ns: int | None = None
        self.newest_ns: int | None = None
        self.skeleton: dict[str, Any] | None = None
        self.label: dict[str, Any] | None = None
        self.behaviour: dict[str, Any] | None = None
        self.replay_offset_ns: int | None = None
        self.frame_index = -1
        self._next_image_ns = 0

    # ---- time --------------------------------------------------------------------------------
    def _t(self, stamp_ns: int) -> float:
        return round((stamp_ns - (self.t0_ns or 0)) / 1e9, 4)

    def _clock(self, stamp_ns: int) -> list[dict[str, Any]]:
        """Place ``stamp_ns`` on the timeline; a jump back starts a new one (returns its event)."""
        out: list[dict[str, Any]] = []
        if self.newest_ns is not None and stamp_ns < self.newest_ns - BACK_S * 1e9:
            self.reset()
            out.append({"k": "reset"})
        if self.t0_ns is None:
            self.t0_ns = int(stamp_ns)
        if self.newest_ns is None or stamp_ns > self.newest_ns:
            self.newest_ns = int(stamp_ns)
        return out

    def latency_ms(self, stamp_ns: int, recv_ns: int) -> float | None:
        """Capture → arrival here (ms), see the module docstring; None when unknown."""
        age = recv_ns - stamp_ns
        if abs(age) < LIVE_S * 1e9:
            return round(age / 1e6, 2)
        if self.replay_offset_ns is not None:
            return round((age - self.replay_offset_ns) / 1e6, 2)
        return None

    # ---- records -----------------------------------------------------------------------------
    def update_joints(self, rec: Joints3D, recv_ns: int) -> list[dict[str, Any]]:
        ev = self._clock(rec.stamp_ns)
        pic = self.scene.update(rec.joints, rec.valid)
        self.frame_index = int(rec.frame_index)
        self.skeleton = {"stamp": str(rec.stamp_ns), "ts": self._t(rec.stamp_ns), "fi": self.frame_index,
                         "recv_ms": round(recv_ns / 1e6, 3), "lat_ms": self.latency_ms(rec.stamp_ns, recv_ns),
                         "front": _pts(pic.front), "side": _pts(pic.side),
                         "ok": [bool(v) for v in rec.valid], "flags": [int(f) for f in rec.flags],
                         "box": [round(b, 3) for b in pic.box]}
        return ev

    def update_label(self, rec: ActionLabel, recv_ns: int) -> list[dict[str, Any]]:
        ev = self._clock(rec.stamp_ns)
        post = [_num(p, 4) for p in np.asarray(rec.posterior, np.float64)]
        p = max((x for x in post if x is not None), default=None)
        lag = None if self.newest_ns is None else round((self.newest_ns - rec.end_ns) / 1e9, 3)
        self.label = {"label": rec.label, "final": bool(rec.final), "unit": int(rec.unit_index),
                      "classes": list(rec.classes), "p": post, "t0": self._t(rec.start_ns),
                      "t1": self._t(rec.end_ns), "lat_ms": self.latency_ms(rec.stamp_ns, recv_ns)}
        if rec.final:
            ev.append({"k": "label", "i": int(rec.unit_index), "t0": self._t(rec.start_ns),
                       "t1": self._t(rec.end_ns), "label": rec.label, "p": p, "lag_s": lag})
        return ev

    def update_behaviour(self, rec: BehaviourLabel, recv_ns: int) -> list[dict[str, Any]]:
        """The behaviour under way (state) and, when final, a timeline event."""
        ev = self._clock(rec.stamp_ns)
        self.behaviour = {"name": rec.name, "final": bool(rec.final), "p": _num(rec.probability, 3),
                          "matched": int(rec.matched), "length": int(rec.length), "units": list(rec.units),
                          "t0": self._t(rec.start_ns), "t1": self._t(rec.end_ns)}
        if rec.final:
            ev.append({"k": "beh", "i": int(rec.occurrence), "t0": self._t(rec.start_ns), "t1": self._t(rec.end_ns),
                       "name": rec.name, "p": _num(rec.probability, 3)})
        return ev

    def update_segment(self, rec: LimbSegment, recv_ns: int) -> list[dict[str, Any]]:
        if rec.limb not in LIMB_INDEX:
            return []
        ev = self._clock(rec.stamp_ns)
        ev.append({"k": "seg", "limb": LIMB_INDEX[rec.limb], "i": int(rec.seg_index), "t0": self._t(rec.start_ns),
                   "t1": self._t(rec.end_ns), "prim": int(rec.primitive), "prov": bool(rec.provisional)})
        return ev

    def update_frames(self, rec: FrameSet, recv_ns: int) -> dict[str, Any] | None:
        """Note the replay clock; return an image header (with ``blobs``) at most ``frames_hz``
        times a second, else None. Cameras that delivered nothing are left out."""
        age = recv_ns - rec.stamp_ns
        self.replay_offset_ns = None if abs(age) < LIVE_S * 1e9 else int(age)
        if self.frames_hz <= 0 or recv_ns < self._next_image_ns:
            return None
        self._next_image_ns = recv_ns + int(1e9 / self.frames_hz)
        cams, blobs = [], []
        for name, img, size in zip(rec.cameras, rec.images, rec.sizes):
            if not img:
                continue
            data, mime = _as_image(rec.encoding, img, (int(size[0]), int(size[1])))
            if data is None:
                continue
            cams.append({"name": name, "mime": mime, "bytes": len(data), "w": int(size[0]), "h": int(size[1])})
            blobs.append(data)
        if not blobs:
            return None
        return {"t": "image", "stamp": str(rec.stamp_ns), "fi": int(rec.frame_index), "cams": cams, "blobs": blobs}

    def update_heartbeat(self, rec: Heartbeat, recv_ns: int) -> None:
        st = rec.stats
        self.nodes[rec.node] = {
            "state": rec.state, "pid": int(rec.pid),
            "dropped": sum(v for k, v in st.items() if k.startswith(("dropped_", "superseded_", "gap_"))),
            "errors": sum(v for k, v in st.items() if k.startswith(("error_", "bad_"))),
            "restarts": sum(v for k, v in st.items() if k.startswith("restart_"))}
        self._hb_seen[rec.node] = recv_ns

    # ---- payload -----------------------------------------------------------------------------
    def state(self, now_ns: int) -> dict[str, Any]:
        """The newest state (the page's ``state`` message without ``seq``)."""
        nodes = {}
        for nid, info in self.nodes.items():
            seen = self._hb_seen.get(nid)
            age = None if seen is None else (now_ns - seen) / 1e9
            nodes[nid] = dict(info, age_s=None if age is None else round(age, 1),
                              silent=age is not None and age > STALE_S)
        return {"t": "state", "skeleton": self.skeleton, "label": self.label, "behaviour": self.behaviour, "nodes": nodes,
                "replay": self.replay_offset_ns is not None}


def _as_image(encoding: str, img: bytes, size: tuple[int, int]) -> tuple[bytes | None, str]:
    """A browser-ready image: JPEG/PNG pass through; ``gray8`` is JPEG-encoded here."""
    if encoding in _IMAGE_TYPES:
        return bytes(img), _IMAGE_TYPES[encoding]
    if encoding == "gray8":
        import cv2
        w, h = size
        if len(img) != w * h:
            return None, ""
        ok, buf = cv2.imencode(".jpg", np.frombuffer(img, np.uint8).reshape(h, w), [cv2.IMWRITE_JPEG_QUALITY, 80])
        return (buf.tobytes(), "image/jpeg") if ok else (None, "")
    return None, ""

"""Write a synthetic multi-camera session of a marker-wearing performer as an MCAP recording.

Topics (see :mod:`streamer.io.recording`):

- ``<cam>/frames`` (e.g. ``cam_0/frames``): one :class:`~streamer.messages.FrameSet` per frame of
  that camera alone (``cameras = (cam,)``), stamped with the camera's own capture time
  (offset/jitter of :class:`~streamer.synth.rig.CameraClock`); lost frames are absent. Feed these
  to the camera node's synchroniser (``streamer/capture/sync.py``).
- ``camera/frames``: a ready-made synchronised stream, one FrameSet with all cameras per
  reference-camera (camera 0) frame, ``stamp_ns`` = the reference camera's stamp; each other
  camera contributes its frame nearest in time (within half a period, else ``b""`` with stamp 0).
  Replay it straight into the pose node.
- ``truth/joints``: :class:`~streamer.messages.TruthJoints` per reference frame (the pose at the
  reference camera's capture instant, same ``stamp_ns`` and ``frame_index`` as ``camera/frames``).
- ``truth/units``: :class:`~streamer.messages.TruthUnit` per action unit, published at its end.

Attachments: ``calibration.toml`` (the true rig, aniposelib layout), ``synth.json`` (every
generation parameter, seed, marker size and joint → marker id map) and ``truth_markers.npz``
(per camera and frame: ``state`` (n_cams, T, 16) int8 marker states of
:mod:`streamer.synth.visibility`, −1 = frame lost, with ``state_names``; ``uv`` (n_cams, T, 16, 2)
float32 true distorted projections of the joints, px; ``stamps_ns`` (n_cams, T) capture times) —
the oracle for scoring a marker detector. Metadata ``streamer``:
fps, resolution, seed, frame count, cameras. Each camera image shows the motion linearly
interpolated at that camera's capture instant. Messages are written in publish order.
"""
from __future__ import annotations

import io
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from streamer.errors import ConfigError
from streamer.geometry.camera import Camera, dumps_calibration
from streamer.io.recording import RecordingWriter
from streamer.messages import FrameSet, TruthJoints, TruthUnit
from streamer.skeleton import DEFAULT_MARKER_IDS, JOINT_NAMES, N_JOINTS
from streamer.synth.render import DEFAULT_MARKER_M, CameraRenderer, MarkerTextures
from streamer.synth.rig import CameraClock, make_clocks
from streamer.synth.visibility import DRAWN_STATES, STATE_NAMES, VISIBLE, occluder_track, smooth_orientations

log = logging.getLogger(__name__)
DEFAULT_START_NS = 1_700_000_000_000_000_000  # 2023-11-14T22:13:20Z; any base works


@dataclass
class SessionSummary:
    """What :func:`write_session` wrote (counts per camera in camera order)."""

    path: str
    n_frames: int
    fps: float
    cameras: list[str]
    frames_written: list[int]   # frames each camera delivered (rendered; on <cam>/frames if per_camera)
    frames_dropped: list[int]
    sets_written: int
    units_written: int
    visible_rate: list[float]   # VISIBLE markers / markers worn, per camera
    drawn_rate: list[float]     # drawn at all (visible, partly covered or under an occluder)
    render_ms: float            # mean CPU time to render one image (ms, excl. JPEG)
    bytes: int = 0
    marker_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, N_JOINTS), np.int8), repr=False)
    extra: dict[str, Any] = field(default_factory=dict)

    def joint_visible_rate(self) -> np.ndarray:
        """(n_cams, 16) fraction of delivered frames in which each joint's marker was VISIBLE."""
        got = self.marker_states[:, :, :1] >= 0
        return (self.marker_states == VISIBLE).sum(1) / np.maximum(1, got.sum(1))


def interpolate(joints: np.ndarray, frame: float) -> np.ndarray:
    """Joints (T, 16, 3) linearly interpolated at fractional frame index (clamped)."""
    f = float(np.clip(frame, 0, len(joints) - 1))
    i = min(int(f), len(joints) - 2) if len(joints) > 1 else 0
    a = f - i
    return joints[i] if a == 0 or len(joints) == 1 else (1 - a) * joints[i] + a * joints[i + 1]


def _match(ref: np.ndarray, other: np.ndarray, ok: np.ndarray, tol: float) -> np.ndarray:
    """Index into ``other`` of the delivered frame nearest each ``ref`` stamp within ``tol`` (−1 = none)."""
    idx = np.flatnonzero(ok)
    out = np.full(len(ref), -1)
    if idx.size == 0:
        return out
    s = other[idx]
    j = np.clip(np.searchsorted(s, ref), 1, len(s) - 1) if len(s) > 1 else np.zeros(len(ref), int)
    cand = np.stack([j - 1, j]) if len(s) > 1 else np.stack([j, j])
    best = cand[np.argmin(np.abs(s[cand] - ref[None]), axis=0), np.arange(len(ref))]
    good = np.abs(s[best] - ref) <= tol
    out[good] = idx[best[good]]
    return out


def camera_frameset(cam: Camera, stamp_ns: int, frame_index: int, jpeg: bytes) -> FrameSet:
    """One camera's JPEG image alone as a FrameSet (a ``<cam>/frames`` message)."""
    return FrameSet(stamp_ns=int(stamp_ns), frame_index=int(frame_index), cameras=(cam.name,), encoding="jpeg",
                    images=(jpeg,), stamps_ns=np.array([stamp_ns], np.int64), sizes=np.array([cam.size], np.int32))


def attach_rig(w: RecordingWriter, cams: Sequence[Camera], info: dict[str, Any]) -> None:
    """The true rig as ``calibration.toml`` and the generation parameters as ``synth.json``."""
    w.attach("calibration.toml", dumps_calibration(list(cams), {"source": "streamer synth (true rig)"}).encode(),
             "application/toml")
    w.attach("synth.json", json.dumps(info, indent=1, default=str).encode(), "application/json")


def write_session(path: str | Path, joints: np.ndarray, fps: float, cams: Sequence[Camera],
                  rng: np.random.Generator, *, units: Sequence[tuple[int, int, str]] = (),
                  clocks: Sequence[CameraClock] | None = None, clock_offset_ms: float | Sequence[float] = 0.0,
                  clock_jitter_ms: float = 0.0, frame_drop: float = 0.0, jpeg_quality: int = 90,
                  noise: float = 4.0, blur: float = 0.8, dropout: float = 0.0, brightness: float = 0.05,
                  occluders: float = 0.0, marker_m: float | Sequence[float] = DEFAULT_MARKER_M,
                  marker_ids: Sequence[int] = DEFAULT_MARKER_IDS, max_tilt_deg: float = 30.0,
                  max_roll_deg: float = 20.0,
                  draw_body: bool = True, per_camera: bool = True, synced: bool = True,
                  start_ns: int = DEFAULT_START_NS, seed: int | None = None,
                  params: dict[str, Any] | None = None,
                  progress: Callable[[int, int], None] | None = None) -> SessionSummary:
    """Render ``joints`` with ``cams`` and write the recording (topics: module docstring).

    Parameters
    ----------
    path : output ``.mcap`` (overwritten).
    joints : (T, 16, 3) float, metres, world frame; sampled at ``fps`` (Hz).
    cams : the rig (camera 0 = reference).  rng : the only source of randomness.
    units : ground-truth action units (start, end, label), frames [start, end).
    clocks : per-camera clocks; default ``make_clocks(len(cams), fps, offset_ms=clock_offset_ms,
        jitter_ms=clock_jitter_ms, drop=frame_drop)``.
    jpeg_quality : 1–100.  noise : image noise σ (grey levels).  blur : Gaussian σ (px).
    dropout : probability a marker is missing in a frame.  brightness : relative gain variation.
    occluders : rate (1/s per camera) of random objects crossing the view.
    marker_m : black-square side (m), scalar or (16,) per joint; see :mod:`streamer.synth.render`.
    max_tilt_deg : markers' normals deviate from the camera ray by up to this.
    max_roll_deg : markers turn about their normal by up to this (worn roughly upright).
    per_camera, synced : write the ``<cam>/frames`` streams / the ``camera/frames`` stream (each
        alone halves the file; JPEGs dominate its size, ≈ 55 KB per 640×480 image at q90).
    seed, params : recorded in ``synth.json`` / metadata (the caller's generation parameters).
    progress : called as ``progress(images rendered, images in all)`` after each image.
    """
    J = np.asarray(joints, np.float64)
    if J.ndim != 3 or J.shape[1:] != (N_JOINTS, 3) or len(J) == 0:
        raise ConfigError(f"synth: joints must be (T, 16, 3) with T ≥ 1, got {J.shape}")
    if not cams:
        raise ConfigError("synth: no cameras", "build a rig with streamer.synth.rig.make_rig")
    if not 1 <= int(jpeg_quality) <= 100:
        raise ConfigError(f"synth: jpeg_quality must be in 1..100, got {jpeg_quality}")
    T, nc = len(J), len(cams)
    clocks = list(clocks) if clocks is not None else make_clocks(nc, fps, offset_ms=clock_offset_ms,
                                                                 jitter_ms=clock_jitter_ms, drop=frame_drop)
    if len(clocks) != nc:
        raise ConfigError(f"synth: {len(clocks)} clocks for {nc} cameras")
    crng = rng.spawn(nc)
    stamps = [c.capture_times(T, r, start_ns) for c, r in zip(clocks, crng)]
    delivered = [~c.dropped(T, r) for c, r in zip(clocks, crng)]
    period = clocks[0].period_ns
    match = [np.arange(T)] + [_match(stamps[0], stamps[i], delivered[i], period / 2) for i in range(1, nc)]
    for m in match[1:]:
        m[~delivered[0]] = -1  # no set for a lost reference frame
    if not (per_camera or synced):
        raise ConfigError("synth: nothing to write (per_camera and synced both off)", "enable one of them")
    textures = MarkerTextures(marker_ids)
    rends = [CameraRenderer(c, r, marker_m=marker_m, marker_ids=marker_ids, draw_body=draw_body, noise=noise,
                            textures=textures) for c, r in zip(cams, crng)]
    orient = [smooth_orientations(r, T, fps, max_tilt_deg, max_roll_deg) for r in crng]
    occl = [occluder_track(r, T, fps, c.size, occluders) for c, r in zip(cams, crng)]
    gains = [1 + brightness * np.sin(2 * np.pi * r.uniform(0.05, 0.3) * np.arange(T) / fps + r.uniform(0, 6.3))
             + r.normal(0, brightness / 5, T) for r in crng]
    # events: (publish time, priority, kind, a, b); priority orders equal times: frames, sets, truth, units
    ev: list[tuple[int, int, str, int, int]] = []
    for i in range(nc):
        ev += [(int(stamps[i][k]), 0, "frame", i, k) for k in range(T) if delivered[i][k]]
    for k in range(T):
        if delivered[0][k] and synced:
            ev.append((max(int(stamps[i][match[i][k]]) for i in range(nc) if match[i][k] >= 0), 1, "set", k, 0))
        ev.append((int(stamps[0][k]), 2, "truth", k, 0))
    ends = sorted(range(len(units)), key=lambda u: units[u][1])
    for u in ends:
        s, e, _ = units[u]
        if not 0 <= s < e <= T:
            raise ConfigError(f"synth: unit {units[u]!r} is outside frames [0, {T})")
        ev.append((int(stamps[0][e - 1]), 3, "unit", u, 0))
    ev.sort()

    def ref_ns(k):
        return int(stamps[0][k]) if k < T else int(stamps[0][T - 1]) + (k - T + 1) * period
    names = tuple(c.name for c in cams)
    pending: dict[tuple[int, int], bytes] = {}
    need = [np.bincount(m[m >= 0], minlength=T) * synced for m in match]
    states = np.full((nc, T, N_JOINTS), -1, np.int8)  # -1 = frame lost
    uvs = np.full((nc, T, N_JOINTS, 2), np.nan, np.float32)
    render_s, n_img, written, sets = 0.0, 0, [0] * nc, 0
    n_total = int(sum(int(d.sum()) for d in delivered))
    enc = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
    with RecordingWriter(path, flush_every=64) as w:
        for t_pub, _, kind, a, b in ev:
            if kind == "frame":
                i, k = a, b
                cam = cams[i]
                pose = interpolate(J, (int(stamps[i][k]) - start_ns) * fps / 1e9)
                t0 = time.process_time()
                res = rends[i].render(pose, crng[i], tilt=orient[i][0][k], roll=orient[i][1][k], dropout=dropout,
                                      blur=blur, gain=float(gains[i][k]), occluders=occl[i][k])
                render_s += time.process_time() - t0
                n_img += 1
                if progress is not None:
                    progress(n_img, n_total)
                states[i, k], uvs[i, k] = res.state, res.uv
                _ok, buf = cv2.imencode(".jpg", res.image, enc)
                jpg = buf.tobytes()
                if need[i][k]:
                    pending[(i, k)] = jpg
                if per_camera:
                    w.write(f"{cam.name}/frames", camera_frameset(cam, int(stamps[i][k]), k, jpg), sent_ns=t_pub)
                written[i] += 1
            elif kind == "set":
                k = a
                imgs, st = [], []
                for i in range(nc):
                    m = int(match[i][k])
                    if m < 0:
                        imgs.append(b""), st.append(0)
                        continue
                    imgs.append(pending[(i, m)]), st.append(int(stamps[i][m]))
                    need[i][m] -= 1
                    if need[i][m] == 0:
                        del pending[(i, m)]
                w.write("camera/frames", FrameSet(
                    stamp_ns=int(stamps[0][k]), frame_index=k, cameras=names, encoding="jpeg", images=tuple(imgs),
                    stamps_ns=np.array(st, np.int64), sizes=np.array([c.size for c in cams], np.int32)),
                    sent_ns=t_pub)
                sets += 1
            elif kind == "truth":
                k = a
                pose = interpolate(J, (int(stamps[0][k]) - start_ns) * fps / 1e9)
                w.write("truth/joints", TruthJoints(stamp_ns=int(stamps[0][k]), frame_index=k,
                                                    joints=pose.astype(np.float32)), sent_ns=t_pub)
            else:
                s, e, label = units[a]
                w.write("truth/units", TruthUnit(stamp_ns=int(stamps[0][e - 1]), start_frame=int(s), end_frame=int(e),
                                                 start_ns=ref_ns(int(s)), end_ns=ref_ns(int(e)), label=str(label)),
                        sent_ns=t_pub)
        info = {
            "generator": "streamer.synth.session", "seed": seed, "fps": fps, "n_frames": T,
            "resolution": list(cams[0].size), "cameras": list(names), "reference_camera": names[0],
            "start_ns": int(start_ns), "marker_m": np.asarray(marker_m, float).tolist(),
            "marker_dictionary": "DICT_4X4_50",
            "marker_ids": {JOINT_NAMES[j]: int(m) for j, m in enumerate(marker_ids)},
            "jpeg_quality": int(jpeg_quality), "noise": noise, "blur": blur, "dropout": dropout,
            "brightness": brightness, "occluders_per_s": occluders, "max_tilt_deg": max_tilt_deg,
            "max_roll_deg": max_roll_deg,
            "draw_body": draw_body, "per_camera": per_camera, "synced": synced, "clocks": [asdict(c) for c in clocks],
            "units": [[int(s), int(e), str(lab)] for s, e, lab in units], **(params or {})}
        buf = io.BytesIO()
        np.savez_compressed(buf, state=states, uv=uvs, stamps_ns=np.array(stamps), cameras=np.array(names),
                            state_names=np.array(STATE_NAMES))
        w.attach("truth_markers.npz", buf.getvalue(), "application/x-npz")
        attach_rig(w, cams, info)
        w.metadata({"fps": fps, "resolution": "x".join(map(str, cams[0].size)), "seed": seed, "n_frames": T,
                    "cameras": ",".join(names), "marker_m": np.asarray(marker_m, float).tolist(),
                    "generator": "streamer synth"})
    worn = int(((np.asarray(marker_ids) >= 0) & (np.broadcast_to(marker_m, (N_JOINTS,)) > 0)).sum())

    def rate(i: int, which: Sequence[int]) -> float:
        return float(np.isin(states[i], which).sum() / max(1, int((states[i, :, 0] >= 0).sum()) * worn))

    return SessionSummary(str(path), T, float(fps), list(names), written, [int((~d).sum()) for d in delivered], sets,
                          len(units), [rate(i, (VISIBLE,)) for i in range(nc)],
                          [rate(i, DRAWN_STATES) for i in range(nc)], 1e3 * render_s / max(1, n_img),
                          Path(path).stat().st_size, states)

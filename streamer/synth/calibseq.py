"""A synthetic calibration recording: a ChArUco board moved in front of the rig.

Same layout as :mod:`streamer.synth.session` (per-camera ``<cam>/frames`` streams plus the
synchronised ``camera/frames``), one frame per board pose; the board images come from
:func:`streamer.synth.charuco.render_charuco_views`. Attachments: ``calibration.toml`` (the true
rig, to score a calibration against) and ``synth.json`` (board spec, poses, seed). The board is
static during each frame, so all cameras share the reference stamps (clock offsets would only
shift the stamps).
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from streamer.errors import ConfigError
from streamer.geometry.camera import Camera
from streamer.io.recording import RecordingWriter
from streamer.messages import FrameSet
from streamer.synth.charuco import DEFAULT_BOARD, random_board_poses, render_charuco_views
from streamer.synth.session import DEFAULT_START_NS, attach_rig, camera_frameset


def write_calibration_session(path: str | Path, cams: Sequence[Camera], n_views: int, rng: np.random.Generator, *,
                              fps: float = 30.0, board: Any = DEFAULT_BOARD, noise: float = 2.0, blur: float = 0.5,
                              jpeg_quality: int = 95, start_ns: int = DEFAULT_START_NS, seed: int | None = None,
                              params: dict[str, Any] | None = None) -> int:
    """Render ``n_views`` random board poses seen by all ``cams`` and write them to ``path``.

    Returns the number of frame sets written.
    """
    if n_views < 1:
        raise ConfigError(f"calibration sequence needs ≥ 1 view, got {n_views}")
    try:
        poses = random_board_poses(cams, n_views, rng, board)
    except ValueError as e:
        raise ConfigError(f"calibration sequence: {e}", "bring the cameras closer together or reduce --separation") \
            from None
    views = render_charuco_views(cams, board, poses, rng, noise=noise, blur=blur)
    period = int(round(1e9 / fps))
    names = tuple(c.name for c in cams)
    sizes = np.array([c.size for c in cams], np.int32)
    enc = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
    with RecordingWriter(path, flush_every=64) as w:
        for k, imgs in enumerate(views):
            t = start_ns + k * period
            jpgs = [cv2.imencode(".jpg", im, enc)[1].tobytes() for im in imgs]
            for c, j in zip(cams, jpgs):
                w.write(f"{c.name}/frames", camera_frameset(c, t, k, j))
            w.write("camera/frames", FrameSet(stamp_ns=t, frame_index=k, cameras=names, encoding="jpeg",
                                              images=tuple(jpgs), stamps_ns=np.full(len(cams), t, np.int64),
                                              sizes=sizes))
        info = {"generator": "streamer.synth.calibseq", "seed": seed, "fps": fps, "n_views": n_views,
                "board": board.to_toml_dict(), "noise": noise, "blur": blur, "jpeg_quality": jpeg_quality,
                "start_ns": start_ns, "cameras": list(names),
                "poses": [{"R": np.asarray(R).tolist(), "t": np.asarray(t).tolist()} for R, t in poses],
                **(params or {})}
        attach_rig(w, cams, info)
        w.metadata({"fps": fps, "resolution": "x".join(map(str, cams[0].size)), "seed": seed, "n_frames": n_views,
                    "cameras": ",".join(names), "content": "calibration board", "generator": "streamer synth"})
    return len(views)

"""``streamer calibrate``: cameras' intrinsics and extrinsics from views of a ChArUco board or a
chessboard, written in the aniposelib TOML layout (with ``rms_px`` per camera).

Inputs (frames must be time-aligned across cameras):
  --recording CAL.mcap       FrameSet messages: one topic per camera (``cam_0/frames``…) paired
                             by stamps within --slop-ms, or else one topic with all cameras per message
  --videos a.mp4 b.mp4 …     one video per camera, frame k of each taken together
  --images 'l*.jpg' 'r*.jpg' one glob per camera, the sorted files paired in order
  --from-depthai [JSON]      no board: an OAK's factory calibration, read from the device (or from
                             a depthai calibration JSON), converted for --sockets at --size
                             (:mod:`streamer.capture.oak_calibration`; world = camera 0 held level)
"""
from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from streamer.calib import MODELS, BoardDetector, BoardSpec, CalibrationError, calibrate_rig, load_board
from streamer.calib.board import board_from_dict
from streamer.calib.detect import EMPTY
from streamer.calib.rig import ASPECT, REFINE
from streamer.capture import ImageSource, RecordingSource, VideoSource, frameset_images, source_images
from streamer.commands._common import Progress, phase
from streamer.errors import ConfigError
from streamer.geometry.camera import save_calibration
from streamer.io.atomic import keep_previous, refuse_overwrite
from streamer.io.recording import RecordingReader

HELP = "calibrate cameras from ChArUco/chessboard views (recording, videos or images) → calibration TOML"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--recording", help="MCAP recording with FrameSet messages")
    src.add_argument("--videos", nargs="+", help="one video file per camera")
    src.add_argument("--images", nargs="+", help="one quoted glob per camera")
    src.add_argument("--from-depthai", nargs="?", const="device", metavar="JSON",
                     help="an OAK's factory calibration: from the attached device, or from a depthai calibration "
                          "JSON (eepromToJsonFile)")
    p.add_argument("--sockets", nargs="+", default=["CAM_B", "CAM_C"],
                   help="--from-depthai: board sockets in camera order (default CAM_B CAM_C, the mono pair)")
    p.add_argument("--size", default="640x480", help="--from-depthai: WIDTHxHEIGHT the camera node delivers")
    p.add_argument("--device-id", help="--from-depthai: which device (default: the first found)")
    p.add_argument("--board", choices=("charuco", "chessboard"), default="charuco")
    p.add_argument("--board-file", help="board TOML (ours or caliscope's charuco.toml); flags below override it")
    p.add_argument("--columns", type=int, help="ChArUco: squares across; chessboard: inner corners across")
    p.add_argument("--rows", type=int, help="ChArUco: squares down; chessboard: inner corners down")
    p.add_argument("--square-m", type=float, help="square side (metres)")
    p.add_argument("--marker-m", type=float, help="ChArUco marker side (metres)")
    p.add_argument("--dictionary", help="ArUco dictionary, e.g. DICT_4X4_50")
    p.add_argument("--legacy", action="store_true", help="ChArUco layout of OpenCV < 4.6 / calib.io")
    p.add_argument("--inverted", action="store_true", help="board printed white on black")
    p.add_argument("--slop-ms", type=float, default=5.0,
                   help="--recording with per-camera streams: pair frames within this many ms (default 5)")
    p.add_argument("--every", type=int, default=1, help="use every N-th frame (default 1)")
    p.add_argument("--names", nargs="+", help="camera names (default cam_0, cam_1, …)")
    p.add_argument("--model", choices=sorted(MODELS), default="k3", help="distortion model (default k3)")
    p.add_argument("--refine", choices=REFINE, default="all",
                   help="final joint refinement: all (default: intrinsics and poses of all cameras together), "
                        "extrinsics (poses only), none")
    p.add_argument("--aspect", choices=ASPECT, default="free",
                   help="pixel aspect: free (default: fx and fy) or square (fy = fx, for weak data)")
    p.add_argument("--fix-principal-point", action="store_true",
                   help="keep the principal point at the image centre (views that cover little of the image)")
    p.add_argument("--world", default="camera0",
                   help="world frame: camera0 (default, not z-up), camera0-level (z-up if camera 0 is level) "
                        "or board:FRAME (the board lies on the floor in that frame)")
    p.add_argument("--min-views", type=int, default=4, help="views per camera needed (default 4)")
    p.add_argument("--min-corners", type=int, default=6, help="corners per view needed (default 6)")
    p.add_argument("--out", required=True, help="output calibration TOML")


def board_spec(args: argparse.Namespace) -> BoardSpec:
    raw: dict = {}
    if args.board_file:
        raw = load_board(args.board_file).to_toml_dict()
    raw.setdefault("kind", args.board)
    if not args.board_file:
        raw["kind"] = args.board
    for key, val in (("columns", args.columns), ("rows", args.rows), ("square_m", args.square_m),
                     ("marker_m", args.marker_m), ("dictionary", args.dictionary)):
        if val is not None:
            raw[key] = val
    if args.legacy:
        raw["legacy_pattern"] = True
    if args.inverted:
        raw["inverted"] = True
    missing = [k for k in ("columns", "rows", "square_m") if k not in raw]
    if missing:
        raise ConfigError(f"board {', '.join(missing)} not given",
                          "pass --board-file or --columns --rows --square-m (and --marker-m for ChArUco)")
    return board_from_dict(raw, "board")


def _video_frames(paths: list[str]) -> Iterator[list[np.ndarray | None]]:
    """Frame k of every video together (a camera whose video ended: None)."""
    src = VideoSource(paths)
    src.open()
    return source_images(src)


def _image_frames(patterns: list[str]) -> Iterator[list[np.ndarray | None]]:
    """The sorted files of every glob, paired in order, as grey images."""
    src = ImageSource(patterns, grey=True)
    src.open()
    return source_images(src)


def _recording_frames(path: str, slop_ms: float) -> tuple[list[str], Iterator[list[np.ndarray | None]]]:
    """Stream a recording's frames: the per-camera ``<cam>/frames`` streams paired by stamps
    (``slop_ms``), or else the first multi-camera FrameSet topic as it is."""
    src = RecordingSource(path, grey=True)
    src.open()                                 # raises CaptureError naming a missing/corrupt/frameless file
    if src.synced_topic is None:
        return list(src.cameras), source_images(src, slop_ms)
    topic, names = src.synced_topic, list(src.cameras)   # no per-camera streams: the synchronised sets as they are
    src.close()

    def synced() -> Iterator[list[np.ndarray | None]]:
        for m in RecordingReader(path):
            if m.topic == topic:
                yield frameset_images(m.record, grey=True)
    return names, synced()


def from_depthai(args: argparse.Namespace) -> int:
    """``--from-depthai``: convert an OAK's factory calibration (no board needed)."""
    from streamer.capture.depthai import read_device_calibration
    from streamer.capture.oak_calibration import cameras_from_depthai, load_handler
    try:
        w, h = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size {args.size!r} is not WIDTHxHEIGHT", "e.g. --size 640x480") from None
    if args.from_depthai == "device":
        device, handler = read_device_calibration(args.device_id)
    else:
        device, handler = f"file {args.from_depthai}", load_handler(args.from_depthai)
    names = args.names or [f"cam_{i}" for i in range(len(args.sockets))]
    cams = cameras_from_depthai(handler, args.sockets, names, (w, h))
    meta = {"tool": "streamer calibrate --from-depthai",
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "source": f"depthai factory calibration ({device})", "sockets": list(args.sockets), "size": [w, h],
            "world": "camera0-level"}
    kept = keep_previous(args.out)
    save_calibration(args.out, cams, meta)
    for c, s in zip(cams, args.sockets):
        print(f"{c.name} ({s}): f = ({c.K[0, 0]:.1f}, {c.K[1, 1]:.1f}) px at {w}x{h}, "
              f"centre {np.round(c.center, 4).tolist()} m")
    print(f"wrote {Path(args.out)} (world: camera 0 = {args.sockets[0]} held level, z up)"
          + (f"; the calibration it replaces is kept as {kept}" if kept else ""))
    return 0


def run(args: argparse.Namespace) -> int:
    if args.from_depthai:
        return from_depthai(args)
    import glob
    inputs = [args.recording, args.board_file, *(args.videos or ())]
    inputs += [f for g in args.images or () for f in glob.glob(g)]
    refuse_overwrite(args.out, [i for i in inputs if i])
    spec = board_spec(args)
    names = args.names
    if args.recording:
        rec_names, frames = _recording_frames(args.recording, args.slop_ms)
        names = names or rec_names
        source = f"recording {args.recording}"
    elif args.videos:
        frames, source = _video_frames(args.videos), "videos " + " ".join(args.videos)
    else:
        frames, source = _image_frames(args.images), "images " + " ".join(args.images)
    det = BoardDetector(spec, min_corners=args.min_corners)
    dets: list[list] = []
    sizes: list[tuple[int, int] | None] = []
    t0 = time.monotonic()
    with Progress("detecting the board", None, "frames", every=50) as bar:
        for k, row in enumerate(frames):
            if k % max(1, args.every):
                continue
            if not dets:
                dets = [[] for _ in row]
                sizes = [None] * len(row)
            for c, img in enumerate(row):
                if img is not None and sizes[c] is None:
                    sizes[c] = (img.shape[1], img.shape[0])
                dets[c].append(det.detect(img) if img is not None else EMPTY)
            bar.update()
    if not dets:
        raise CalibrationError(f"{source}: no frames", "check that the files hold images OpenCV can decode")
    n_cams = len(dets)
    names = names or [f"cam_{i}" for i in range(n_cams)]
    if len(names) != n_cams:
        raise ConfigError(f"--names gives {len(names)} names for {n_cams} cameras", "give one name per camera")
    if any(s is None for s in sizes):
        empty = [n for n, sz in zip(names, sizes) if sz is None]
        raise CalibrationError(f"camera {', '.join(empty)} delivered no images at all ({source})",
                               "check its input file(s)")
    seen = [sum(len(d) >= args.min_corners for d in dc) for dc in dets]
    log.info("detected the board in %s of %d frames (%.1f s)", seen, len(dets[0]), time.monotonic() - t0)
    with phase("solving the rig (intrinsics, stereo pairs, bundle adjustment)"):
        res = calibrate_rig(dets, spec, sizes, names, model=args.model, min_corners=args.min_corners,
                            min_views=args.min_views, world=args.world, refine=args.refine, aspect=args.aspect,
                            fix_principal_point=args.fix_principal_point)
    meta = {"tool": "streamer calibrate", "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "source": source, "board": spec.kind, "board_columns": spec.columns, "board_rows": spec.rows,
            "board_square_m": spec.square_m, "board_marker_m": spec.marker_m, "board_dictionary": spec.dictionary,
            "board_inverted": spec.inverted, "model": args.model, "refine": args.refine, "aspect": args.aspect,
            "fix_principal_point": args.fix_principal_point,
            "world": args.world,
            "frames": len(dets[0]), "views_detected": seen, "views_used": [len(i.views) for i in res.intrinsics],
            "intrinsic_rms_px": [round(i.rms, 4) for i in res.intrinsics],
            "intrinsic_std_px": [[round(float(v), 3) for v in sd] for sd in res.info["intrinsic_std"]],
            "views_dropped_before_bundle": len(res.info.get("bundle_dropped_views", [])),
            "pairs": [f"{k} rms {v['rms_px']:.3f} px, {v['views']} views" for k, v in res.info["pairs"].items()]}
    kept = keep_previous(args.out)
    save_calibration(args.out, res.cameras, meta)
    for c in res.cameras:
        print(f"{c.name}: f = ({c.K[0, 0]:.1f}, {c.K[1, 1]:.1f}) px, rms {c.rms_px:.3f} px, "
              f"centre {np.round(c.center, 3).tolist()} m")
    print("stereo pairs (cameras a-b): " + "; ".join(meta["pairs"]))
    print(f"wrote {Path(args.out)}" + (f" (the calibration it replaces is kept as {kept})" if kept else ""))
    if args.world == "camera0":
        print("note: world = camera 0's optical frame (y down, not z up): fine for geometry, wrong for "
              "recognition — for a capture rig pass --world camera0-level (camera 0 level) or --world board:F "
              "(the board flat on the floor in frame F)")
    return 0

"""``streamer synth OUT.mcap``: render a synthetic two-camera session of a marker-wearing performer.

Writes per-camera streams ``cam_<i>/frames``, the synchronised ``camera/frames``, ground truth
``truth/joints`` and ``truth/units``, and the true rig as the ``calibration.toml`` attachment
(see :mod:`streamer.synth.session`). Markers are ArUco DICT_4X4_50, id = joint index, with a
``--marker-m`` black square (default 0.14 m ≈ 28 px at 3 m and 640×480; use ≈ 0.08 m at 1280×720).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from streamer.commands._common import Progress
from streamer.errors import ConfigError
from streamer.io.atomic import atomic_path, ensure_dir, refuse_overwrite
from streamer.skeleton import JOINT_INDEX, JOINT_NAMES
from streamer.synth.motion import ACTIONS, Motion, generate_session, random_performer, random_script
from streamer.synth.render import DEFAULT_MARKER_M, MARKER_LAYOUTS, marker_sizes
from streamer.synth.rig import make_rig, performer_target
from streamer.synth.session import write_session

HELP = "render a synthetic two-camera ArUco-marker session (with ground truth) to an MCAP recording"


def _range(s: str) -> float | tuple[float, float]:
    """``3`` or ``2.5:4`` → a value or a (low, high) range."""
    try:
        if ":" in s:
            a, b = s.split(":", 1)
            return (float(a), float(b))
        return float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or LOW:HIGH, got {s!r}") from None


def _resolution(s: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in s.lower().split("x"))
        if w > 0 and h > 0:
            return (w, h)
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"resolution must be WIDTHxHEIGHT, e.g. 640x480, got {s!r}")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("out", help="output recording (.mcap)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed → same file content)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--script", help=f"comma-separated actions ({', '.join(ACTIONS)}, rest); bend → bend_up, "
                   "squat → squat_up")
    g.add_argument("--units", type=int, help="number of random action units (default 8)")
    p.add_argument("--seconds", type=float, help="crop the session to this length; units cut by the crop are "
                   "dropped from the ground truth (alone: enough random units to fill it)")
    p.add_argument("--fps", type=float, default=30.0, help="camera frame rate (30 or 60)")
    p.add_argument("--resolution", type=_resolution, default=(640, 480), help="WIDTHxHEIGHT (640x480, 1280x720)")
    p.add_argument("--cameras", type=int, default=2, help="number of cameras")
    p.add_argument("--distance", type=_range, default=3.0, help="camera distance from the performer, m (or LOW:HIGH)")
    p.add_argument("--separation", type=_range, default=60.0, help="angle between cameras, degrees (or LOW:HIGH)")
    p.add_argument("--cam-height", type=_range, default=(1.2, 1.8), help="camera height, m (or LOW:HIGH)")
    p.add_argument("--hfov", type=_range, help="horizontal field of view, degrees (default: 52:60 for 4:3, 62:70 "
                   "for 16:9)")
    p.add_argument("--height", type=float, help="performer height, m (default: random 1.50–1.95)")
    p.add_argument("--speed", type=float, default=1.0, help="play the motion this many times faster")
    p.add_argument("--marker-m", type=float, default=DEFAULT_MARKER_M, help="marker black-square side, m")
    p.add_argument("--marker-layout", choices=tuple(MARKER_LAYOUTS), default="compact",
                   help="compact (default, like a real suit): smaller hip/neck/chest markers and no pelvis marker, "
                   "so the torso cards overlap less (the pose stage infers the pelvis); uniform: every marker "
                   "--marker-m (torso markers then hide each other)")
    p.add_argument("--joint-marker-m", action="append", default=[], metavar="JOINT=M",
                   help="marker size for one joint, e.g. pelvis=0.08 (repeatable)")
    p.add_argument("--max-tilt", type=float, default=30.0, help="markers tilt away from their camera by ≤ this, deg")
    p.add_argument("--noise", type=float, default=4.0, help="image noise σ, grey levels")
    p.add_argument("--blur", type=float, default=0.8, help="Gaussian blur σ, px")
    p.add_argument("--dropout", type=float, default=0.0, help="probability a marker is missing in a frame")
    p.add_argument("--occluders", type=float, default=0.0, help="random objects crossing each view, per second")
    p.add_argument("--brightness", type=float, default=0.05, help="relative brightness variation")
    p.add_argument("--clock-offset-ms", type=float, default=0.0, help="capture offset of camera i = i × this")
    p.add_argument("--clock-jitter-ms", type=float, default=0.0, help="capture time jitter σ per frame")
    p.add_argument("--frame-drop", type=float, default=0.0, help="probability a camera frame is lost")
    p.add_argument("--jpeg-quality", type=int, default=90, help="JPEG quality 1–100")
    p.add_argument("--streams", choices=("both", "per-camera", "synced"), default="both",
                   help="write cam_<i>/frames, camera/frames or both (each alone halves the file)")
    p.add_argument("--no-body", action="store_true", help="draw markers only (no stick-figure limbs)")
    p.add_argument("--calibration-sequence", type=int, metavar="N",
                   help="also write N views of a ChArUco board moved in front of the rig to --calibration-out")
    p.add_argument("--calibration-out", help="calibration recording path (default: OUT with suffix _calib.mcap)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT (and the calibration recording) if it "
                   "exists (default: refuse, so a real recording is never rendered over)")


_INF = float("inf")


def _in(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    """A range test and its wording, e.g. ``_in(0, 1, hi_open=True)`` → "in [0, 1)"."""
    def ok(v: float) -> bool:
        return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if hi == _INF:
        return ok, f"{'>' if lo_open else '≥'} {lo:g}"
    return ok, f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


#: option → (attribute, range); range-valued options (LOW:HIGH) are checked at both ends
_CHECKS = {"--cameras": ("cameras", _in(1, 64)), "--distance": ("distance", _in(0, _INF, lo_open=True)),
           "--separation": ("separation", _in(0, 180)),
           "--hfov": ("hfov", _in(0, 180, True, True)), "--height": ("height", _in(0.5, 2.5)),
           "--marker-m": ("marker_m", _in(0, 1, lo_open=True)), "--max-tilt": ("max_tilt", _in(0, 90, hi_open=True)),
           "--noise": ("noise", _in(0, 255)), "--blur": ("blur", _in(0, 50)),
           "--dropout": ("dropout", _in(0, 1, hi_open=True)), "--occluders": ("occluders", _in(0, _INF)),
           "--brightness": ("brightness", _in(0, 1, hi_open=True)),
           "--clock-jitter-ms": ("clock_jitter_ms", _in(0, _INF)), "--frame-drop": ("frame_drop", _in(0, 1, hi_open=True)),
           "--jpeg-quality": ("jpeg_quality", _in(1, 100)), "--calibration-sequence": ("calibration_sequence",
                                                                                       _in(1, 100_000))}


def check_options(args: argparse.Namespace) -> None:
    """Raise ConfigError naming the first option whose value is out of range, and the range."""
    for opt, (attr, (ok, want)) in _CHECKS.items():
        v = getattr(args, attr, None)
        if v is None:
            continue
        for x in (v if isinstance(v, tuple) else (v,)):
            if not ok(x):
                raise ConfigError(f"{opt} {x:g} is out of range", f"give a value {want}")


def build_motion(rng: np.random.Generator, *, script: list[str] | None, n_units: int | None, seconds: float | None,
                 fps: float, speed: float, height: float | None) -> tuple[Motion, object]:
    """The performer's motion for the CLI options (speed by resampling; crop to ``seconds``)."""
    if speed <= 0 or fps <= 0 or (seconds is not None and seconds <= 0):
        raise ConfigError(f"--speed, --fps and --seconds must be > 0, got {speed}, {fps}, {seconds}")
    perf = random_performer(rng, height=height)
    gen_fps = fps / speed  # frames generated at fps/speed and played at fps → speed× faster
    if script is None:
        n = n_units if n_units is not None else (max(1, math.ceil(seconds * speed / 2.0)) if seconds else 8)
        while True:
            m = generate_session(random_script(rng, n), perf, rng, fps=gen_fps)
            if seconds is None or n_units is not None or m.n_frames >= seconds * fps:
                break
            n *= 2
    else:
        m = generate_session(script, perf, rng, fps=gen_fps)
    m.fps = fps
    if seconds is not None:
        T = max(1, int(round(seconds * fps)))
        m.joints = m.joints[:T]
        m.units = [u for u in m.units if u[1] <= T]
    return m, perf


def joint_marker_sizes(default: float, layout: str, overrides: list[str]) -> float | list[float]:
    """``--marker-m`` / ``--marker-layout`` with ``--joint-marker-m NAME=M`` overrides → metres."""
    if not overrides and layout == "uniform":
        return default
    sizes = marker_sizes(default, layout).tolist()
    for o in overrides:
        name, _, val = o.partition("=")
        try:
            sizes[JOINT_INDEX[name.strip()]] = float(val)
        except (KeyError, ValueError):
            raise ConfigError(f"--joint-marker-m {o!r}: expected JOINT=METRES with JOINT one of "
                              f"{', '.join(JOINT_INDEX)}") from None
    return sizes


def refuse_existing(path: str | Path, flag: str, overwrite: bool) -> None:
    """ConfigError when ``path`` exists and ``overwrite`` was not given (it may be a real recording)."""
    if not overwrite and Path(path).is_file():
        raise ConfigError(f"{flag} {str(path)!r} already exists: not rendering over it",
                          "choose another name, or delete it / pass --overwrite")


def _calibration_out(args: argparse.Namespace) -> Path:
    return Path(args.calibration_out or Path(args.out).with_name(Path(args.out).stem + "_calib.mcap"))


def run(args: argparse.Namespace) -> int:
    check_options(args)
    refuse_overwrite(args.out, [], "out")
    refuse_existing(args.out, "OUT", args.overwrite)
    if args.calibration_sequence:
        refuse_overwrite(_calibration_out(args), [args.out], "--calibration-out")
        refuse_existing(_calibration_out(args), "--calibration-out", args.overwrite)
    ensure_dir(Path(args.out).resolve().parent)        # before the rendering, not after it
    rng = np.random.default_rng(args.seed)
    msize = joint_marker_sizes(args.marker_m, args.marker_layout, args.joint_marker_m)
    script = [s.strip() for s in args.script.split(",") if s.strip()] if args.script else None
    if args.units is not None and args.units < 1:
        raise ConfigError(f"--units must be ≥ 1, got {args.units}")
    m, perf = build_motion(rng, script=script, n_units=args.units, seconds=args.seconds, fps=args.fps,
                           speed=args.speed, height=args.height)
    target = tuple(float(x) for x in performer_target(m.joints))
    cams = make_rig(rng, args.cameras, distance_m=args.distance, separation_deg=args.separation,
                    resolution=args.resolution, hfov_deg=args.hfov, height_m=args.cam_height, target=target)
    params = {"command": "streamer synth", "script": script, "n_units": args.units, "seconds": args.seconds,
              "speed": args.speed, "marker_layout": args.marker_layout,
              "performer": {"name": perf.name, "height": perf.height, "dims": perf.dims},
              "rig": {"distance_m": args.distance, "separation_deg": args.separation, "hfov_deg": args.hfov,
                      "cam_height_m": args.cam_height, "target": target}, "frame_drop": args.frame_drop}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    bar = Progress(f"rendering {Path(args.out).name}", None, "images")

    def show(i: int, n: int) -> None:
        if bar.total is None:
            bar.set_total(n)
        bar.update()

    with bar, atomic_path(args.out) as tmp:
        s = write_session(tmp, m.joints, args.fps, cams, rng, units=m.units, jpeg_quality=args.jpeg_quality,
                          noise=args.noise, blur=args.blur, dropout=args.dropout, brightness=args.brightness,
                          occluders=args.occluders, marker_m=msize, max_tilt_deg=args.max_tilt,
                          draw_body=not args.no_body, clock_offset_ms=args.clock_offset_ms,
                          clock_jitter_ms=args.clock_jitter_ms, frame_drop=args.frame_drop, seed=args.seed,
                          params=params,
                          per_camera=args.streams != "synced", synced=args.streams != "per-camera",
                          progress=show)
    print(f"wrote {args.out}: {s.n_frames} frames at {s.fps:g} fps ({s.n_frames / s.fps:.1f} s), "
          f"{len(cams)} cameras {cams[0].size[0]}x{cams[0].size[1]}, {s.bytes / 1e6:.1f} MB")
    print(f"  performer {perf.name} {perf.height:.2f} m; {s.units_written} units: "
          + " ".join(lab for _, _, lab in m.units))
    for i, c in enumerate(cams):
        d = float(np.linalg.norm(c.center - np.asarray(target)))
        px = c.K[0, 0] * args.marker_m / d
        print(f"  {c.name}: {d:.2f} m, f {c.K[0, 0]:.0f} px, marker ≈ {px:.0f} px; frames {s.frames_written[i]} "
              f"(lost {s.frames_dropped[i]}); markers visible {100 * s.visible_rate[i]:.0f} %, "
              f"drawn {100 * s.drawn_rate[i]:.0f} %" + ("  (small: < 20 px, detection will suffer)" if px < 20 else ""))
    vr = s.joint_visible_rate().max(0)
    worn = np.broadcast_to(np.asarray(msize, float), vr.shape) > 0
    rare = [f"{JOINT_NAMES[j]} {100 * vr[j]:.0f} %" for j in np.argsort(vr) if vr[j] < 0.5 and worn[j]]
    if rare:
        print(f"  rarely visible in any camera (overlapping cards at this marker size): {', '.join(rare)}")
    topics = [c.name + "/frames" for c in cams] if args.streams != "synced" else []
    topics += [f"camera/frames ({s.sets_written})"] if args.streams != "per-camera" else []
    print(f"  topics: {', '.join(topics)}, truth/joints, truth/units; render {s.render_ms:.1f} ms CPU/image")
    from streamer.synth.charuco import DEFAULT_BOARD as B
    board = (f"--board charuco --columns {B.columns} --rows {B.rows} --square-m {B.square_m:g} --marker-m {B.marker_m:g} "
             f"--dictionary {B.dictionary}")
    print(f"  calibration: the true rig is the recording's calibration.toml (pose: calibration_from_recording = "
          f"\"{args.out}\")")
    if args.calibration_sequence:
        from streamer.synth.calibseq import write_calibration_session
        out = _calibration_out(args)
        out.parent.mkdir(parents=True, exist_ok=True)
        refuse_overwrite(out, [args.out], "--calibration-out")
        with atomic_path(out) as tmp:
            n = write_calibration_session(tmp, cams, args.calibration_sequence, rng, fps=args.fps, seed=args.seed,
                                          params={"command": "streamer synth --calibration-sequence"})
        print(f"wrote {out}: {n} views of a ChArUco board, {B.columns}x{B.rows} squares of {100 * B.square_m:g} cm, "
              f"markers {100 * B.marker_m:g} cm, {B.dictionary} (true rig in its calibration.toml attachment)")
        print(f"  calibrate from it: streamer calibrate --recording {out} {board} --world camera0-level "
              f"--out {Path(out).with_name(Path(out).stem + '.toml')}")
    else:
        print(f"  to practise calibrating add --calibration-sequence 40: views of a ChArUco board ({board}), "
              "then streamer calibrate --recording OUT_calib.mcap with those options")
    return 0

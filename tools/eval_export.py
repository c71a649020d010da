"""Check `streamer export` against independent readers over whole sessions.

For each source (a recording with joints, a clip), export BVH (with and without stretch
channels), TRC, C3D and ELAN into a temporary directory and read them back with libraries that
share no code with streamer: bvhio (BVH with position channels), pybvh (rigid BVH), OpenSim's
own TRC reader, ezc3d (C3D) and pympi-ling (ELAN). Prints, per source, the largest distance
between what each reader sees and the session's joints (over every frame whose joints were
measured), and the ELAN tier count.

``--synth SECONDS`` first renders a synthetic two-camera session (``streamer synth``) and runs
the real pose stage over it offline (``streamer label`` with a replayer → pose config), so the
BVH is checked on pose-stage output (bone lengths held by the IK, not exactly constant).

    python tools/eval_export.py --synth 20 --seed 4
    python tools/eval_export.py ../shared/data/...clip.npz recording.mcap
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from streamer.cli import main as cli
from streamer.export import export_session, load_session
from streamer.export.bvh import HIERARCHY, TO_FILE, solve_bvh
from streamer.export.mocap import TRC_FROM_WORLD

POSE_CONFIG = """
[pipeline]
name = "eval-export"
[[nodes]]
id = "camera"
kind = "replayer"
params = {{ path = "{rec}", topics = ["camera/frames"], speed = 0.0 }}
[[nodes]]
id = "pose"
kind = "pose"
params = {{ calibration_from_recording = "{rec}" }}
inputs = {{ frames = "camera/frames" }}
"""


def _bvhio(path: Path, F: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import bvhio
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    out = np.full((F, 16, 3), np.nan)
    for f in range(F):
        root.loadPose(f)
        for name, j, parent, rest in HIERARCHY:
            if rest is not None or parent is None:
                w = joints[name].PositionWorld
                out[f, j] = (w.x, w.y, w.z)
    return out @ TO_FILE


def _pybvh(path: Path) -> np.ndarray:
    import pybvh
    b = pybvh.read_bvh_file(str(path))
    Q, names = b.joint_positions(), list(b.joint_names)
    out = np.full((Q.shape[0], 16, 3), np.nan)
    for name, j, parent, rest in HIERARCHY:
        if rest is not None or parent is None:
            out[:, j] = Q[:, names.index(name)]
    return out @ TO_FILE


def _opensim(path: Path) -> np.ndarray:
    import opensim
    tab = opensim.TimeSeriesTableVec3(str(path))
    A = np.array([[tab.getDependentColumnAtIndex(j)[i].to_numpy() for j in range(16)]
                  for i in range(tab.getNumRows())])
    return A @ TRC_FROM_WORLD                                # back to the world frame


def _ezc3d(path: Path) -> np.ndarray:
    import ezc3d
    return np.transpose(ezc3d.c3d(str(path))["data"]["points"][:3], (2, 1, 0)) / 1000.0


def check(src: str, out: Path) -> None:
    s = load_session([src])
    X = s.joints
    measured = np.isfinite(X).all(-1)
    filled = solve_bvh(X, s.fps).filled
    ok = measured & ~filled

    def err(P: np.ndarray, mask: np.ndarray = ok) -> str:
        return f"{1000 * float(np.linalg.norm(P - X, axis=-1)[mask].max()):.4f} mm"

    res = export_session(s, out / "a", ["bvh", "trc", "c3d", "eaf"] if s.intervals else ["bvh", "trc", "c3d"])
    rigid = export_session(s, out / "r", ["bvh"], bvh_rigid=True)
    stem = Path(src).stem
    print(f"{src}: {s.n_frames} frames at {s.fps:.4g} fps, {int(measured.all(-1).sum())} with all 16 joints, "
          f"{int(ok.sum())} of {ok.size} joint samples measured and not filled")
    print(f"  BVH (stretch) via bvhio: max {err(_bvhio(out / 'a' / f'{stem}.bvh', len(X)))}")
    print(f"  BVH (rigid) via pybvh:   max {err(_pybvh(rigid.files[0]))} (bone-length variation)")
    print(f"  TRC via OpenSim:         max {err(_opensim(out / 'a' / f'{stem}.trc'), measured)}")
    print(f"  C3D via ezc3d:           max {err(_ezc3d(out / 'a' / f'{stem}.c3d'), measured)}")
    if s.intervals:
        from pympi.Elan import Eaf
        eaf = Eaf(str(out / "a" / f"{stem}.eaf"))
        n = sum(len(eaf.get_annotation_data_for_tier(t)) for t in eaf.get_tier_names())
        print(f"  ELAN via pympi:          {len(eaf.get_tier_names())} tiers, {n} annotations")
    for n in res.notes:
        print(f"  ({n})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", nargs="*", help="recordings with joints or clips")
    ap.add_argument("--synth", type=float, metavar="SECONDS", help="render a session and run the pose stage first")
    ap.add_argument("--seed", type=int, default=4)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        srcs = list(a.src)
        if a.synth:
            rec = t / "session.mcap"
            if cli(["synth", str(rec), "--seconds", str(a.synth), "--seed", str(a.seed), "--streams", "synced"]):
                return 2
            (t / "pose.toml").write_text(POSE_CONFIG.format(rec=rec))
            if cli(["label", str(rec), "--config", str(t / "pose.toml"), "--out", str(t / "joints.mcap")]):
                return 2
            srcs.append(str(t / "joints.mcap"))
        if not srcs:
            ap.error("give sources or --synth")
        for src in srcs:
            check(src, t / Path(src).stem)
    return 0


if __name__ == "__main__":
    sys.exit(main())

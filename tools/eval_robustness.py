"""Real performers unlike the training ones: validation folds with the held-out clips transformed.

For the isolated-action sets of ``tools/eval_real.py`` (``msr`` AS1–3, ``hdm05``,
``utkinect-units``), leave-one-training-subject-out folds (the test subjects are not read): a
``frames`` model trained on each fold's clips with ``streamer train``'s defaults (or
``--proportions as-seen``; plus ``--either-hand``), then every held-out clip classified as recorded and
transformed:

* ``child``: a child's proportions — each bone kept in its direction and rescaled (thigh and
  shin × 0.82, forearm and upper arm × 0.92, head × 1.35, hips and shoulders × 0.9), the whole
  body × 0.65 (:func:`child`);
* ``faster``: the performance played 1.3 × faster (the same fps, fewer frames);
* ``noise``: 15 mm Gaussian noise per coordinate and frame;
* ``mirrored``: left ↔ right (``streamer.skeleton.mirrored``): a performer of the other hand;
* ``child+faster+noise``: all three at once.
* ``dropouts``: each elbow, hand, knee and foot missing (NaN) in spans of 0.15–0.5 s covering
  15 % of the frames (a Kinect losing track of the limb ends);
* ``glitches``: 2 % of the (frame, limb-end joint) entries thrown 0.3 m away;
* ``swaps``: the left and right knee + foot swapped in such spans (a Kinect's leg confusion).
* ``idle``: the clip not trimmed — 2 s of standing before and after it (its first and last pose
  held, with a slow sway and 8 mm of per-frame jitter: :func:`idle`).

``--transforms recorded,swaps`` runs some of them only.

    python tools/eval_robustness.py --dataset msr
    python tools/eval_robustness.py --dataset msr --proportions as-seen    # the performers' own proportions
    python tools/eval_robustness.py --dataset hdm05 --either-hand
    python tools/eval_robustness.py --dataset msr --transforms recorded,idle --no-trim-still-ends   # clips whole

Prints per transform the accuracy per split and their mean; last line ``<dataset>: recorded X
child Y ...``.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: per child joint: the bone-length factor of a child (about 7 years old) against an adult, for the torso
CHILD_BONES = {"head": 1.35, "l_elbow": 0.92, "l_hand": 0.92, "r_elbow": 0.92, "r_hand": 0.92, "l_knee": 0.82,
               "l_foot": 0.82, "r_knee": 0.82, "r_foot": 0.82, "l_hip": 0.9, "r_hip": 0.9, "l_shoulder": 0.9,
               "r_shoulder": 0.9}
TRANSFORMS = ("recorded", "child", "faster", "noise", "mirrored", "child+faster+noise", "dropouts", "glitches",
              "swaps", "idle")
#: the limb-end joints a Kinect loses or confuses most: elbows, hands, knees, feet
_ENDS = ("l_elbow", "l_hand", "r_elbow", "r_hand", "l_knee", "l_foot", "r_knee", "r_foot")


def child(joints: np.ndarray, overall: float = 0.65) -> np.ndarray:
    """(T, 16, 3) m → the same motion with a child's proportions (:data:`CHILD_BONES`), × ``overall``
    about the floor (the lowest joint of the clip)."""
    from streamer.skeleton import JOINT_INDEX, N_JOINTS, rescaled
    k = np.ones(N_JOINTS)
    for n, f in CHILD_BONES.items():
        k[JOINT_INDEX[n]] = f
    out = rescaled(joints, k)
    floor = np.nanmin(out[..., 2])
    out = out * overall
    out[..., 2] += floor * (1 - overall)
    return out


def _spans(rng, T: int, share: float, fps: float) -> np.ndarray:
    """(T,) bool: random spans of 0.15–0.5 s covering about ``share`` of ``T`` frames."""
    out = np.zeros(T, bool)
    while out.mean() < share:
        n = int(rng.integers(max(1, round(0.15 * fps)), max(2, round(0.5 * fps)) + 1))
        a = int(rng.integers(0, max(1, T - n)))
        out[a:a + n] = True
    return out


def dropouts(joints: np.ndarray, fps: float, rng) -> np.ndarray:
    """Each limb-end joint (:data:`_ENDS`) missing (NaN) in spans covering 15 % of the frames."""
    from streamer.skeleton import JOINT_INDEX
    out = joints.copy()
    for n in _ENDS:
        out[_spans(rng, len(out), 0.15, fps), JOINT_INDEX[n]] = np.nan
    return out


def glitches(joints: np.ndarray, rng) -> np.ndarray:
    """2 % of (frame, limb-end joint) entries thrown 0.3 m in a random direction (tracking glitches)."""
    from streamer.skeleton import JOINT_INDEX
    out = joints.copy()
    idx = [JOINT_INDEX[n] for n in _ENDS]
    hit = rng.random((len(out), len(idx))) < 0.02
    d = rng.normal(size=(len(out), len(idx), 3))
    d *= 0.3 / np.linalg.norm(d, axis=-1, keepdims=True)
    out[:, idx] += np.where(hit[..., None], d, 0.0)
    return out


def swaps(joints: np.ndarray, fps: float, rng) -> np.ndarray:
    """The left and right knee + foot swapped in spans covering 15 % of the frames (a Kinect's
    leg confusion when the performer stands side-on)."""
    from streamer.skeleton import JOINT_INDEX as J
    out = joints.copy()
    on = _spans(rng, len(out), 0.15, fps)
    for a, b in (("l_knee", "r_knee"), ("l_foot", "r_foot")):
        out[on, J[a]], out[on, J[b]] = joints[on, J[b]], joints[on, J[a]]
    return out


def idle(joints: np.ndarray, fps: float, rng, seconds: float = 2.0) -> np.ndarray:
    """``seconds`` of standing before and after the clip: its first and last pose held, the whole
    body swaying (1 cm at 0.25 Hz, random phase) and every joint jittering 8 mm per coordinate."""
    n = max(1, round(seconds * fps))
    t = np.arange(n) / fps

    def stand(pose):
        sway = 0.01 * np.sin(2 * np.pi * 0.25 * t + rng.uniform(0, 2 * np.pi))
        out = np.repeat(pose[None], n, 0)
        out[..., 0] += sway[:, None]
        return out + rng.normal(0.0, 0.008, out.shape)
    return np.concatenate([stand(joints[0]), joints, stand(joints[-1])])


def transformed(joints: np.ndarray, fps: float, rng, which=TRANSFORMS) -> dict[str, np.ndarray]:
    """The transforms ``which`` (of :data:`TRANSFORMS`) of one clip (T, 16, 3) at ``fps``."""
    from streamer.io.clips import resample
    from streamer.skeleton import mirrored
    make = {"recorded": lambda: joints, "child": lambda: child(joints),
            "faster": lambda: resample(joints, fps * 1.3, fps),
            "noise": lambda: joints + rng.normal(0.0, 0.015, joints.shape), "mirrored": lambda: mirrored(joints),
            "child+faster+noise": lambda: (f := resample(child(joints), fps * 1.3, fps)) + rng.normal(0.0, 0.015,
                                                                                                        f.shape),
            "dropouts": lambda: dropouts(joints, fps, rng), "glitches": lambda: glitches(joints, rng),
            "swaps": lambda: swaps(joints, fps, rng),
            # its own draws: adding it leaves the other transforms' draws as they were
            "idle": lambda: idle(joints, fps, np.random.default_rng([len(joints), 1]))}
    return {t: make[t]() for t in which}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", required=True, choices=("msr", "hdm05", "utkinect-units"))
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"), help="the shared data folder")
    ap.add_argument("--proportions", choices=("training", "as-seen"), default="training",
                    help="streamer train --proportions (default training, as streamer train)")
    ap.add_argument("--either-hand", action="store_true", help="train with --either-hand")
    ap.add_argument("--trim-still-ends", action=argparse.BooleanOptionalAction, default=True,
                    help="classify with the still ends left out (default, as streamer evaluate; "
                         "--no-trim-still-ends: each clip whole)")
    ap.add_argument("--transforms", default=",".join(TRANSFORMS),
                    help=f"comma-separated, of {', '.join(TRANSFORMS)} (default: all)")
    a = ap.parse_args(argv)
    which = tuple(t for t in a.transforms.split(",") if t)
    if not which or set(which) - set(TRANSFORMS):
        ap.error(f"--transforms: unknown {sorted(set(which) - set(TRANSFORMS)) or 'none given'}; "
                 f"valid: {', '.join(TRANSFORMS)}")
    import importlib.util
    spec = importlib.util.spec_from_file_location("eval_real", ROOT / "tools" / "eval_real.py")
    er = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(er)
    from streamer.io.clips import expand_clip_paths, resample
    from streamer.io.splits import load_split, select_clips
    from streamer.recognise.frames.recognizer import classify
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    data = Path(a.data)
    if not data.is_dir():
        print(f"error: {data} not found — pass --data (the shared data folder)")
        return 2
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "streamer" / "real" / a.dataset
    cache.mkdir(parents=True, exist_ok=True)
    fd, log_name = tempfile.mkstemp(prefix=f"eval-robust-{a.dataset}-", suffix=".log")   # the import's output
    os.close(fd)
    with open(log_name, "w") as log:        # kept only when the import fails (its message names it)
        er.import_data(a.dataset, data, cache, "modified", log, 0.0 if a.dataset == "utkinect-units" else None)
    os.unlink(log_name)
    paths = expand_clip_paths([str(cache)])
    params = FramesTrainParams(proportions=a.proportions == "training")
    print(f"{er.SETS[a.dataset]['title']}\nVALIDATION folds, held-out clips transformed; proportions "
          f"{'of the training clips' if params.proportions else 'as seen'}{'; either hand' if a.either_hand else ''}"
          f"{'; still ends trimmed' if a.trim_still_ends else '; clips scored whole'}")
    acc = {}
    for name, f in er.SETS[a.dataset]["splits"].items():
        split = er.SPLITS / f
        hits = dict.fromkeys(which, 0)
        n = 0
        for k in range(1, len(load_split(split, "train").subjects) + 1):
            t = time.monotonic()
            train = select_clips(paths, load_split(split, "train", k)).clips
            test = select_clips(paths, load_split(split, "test", k)).clips
            m = train_frames(train, train[0].fps, params)
            m.either_hand = a.either_hand
            rng = np.random.default_rng(k)
            for c in test:
                j = resample(c.joints, c.fps, m.fps)
                for tn, x in transformed(j, m.fps, rng, which).items():
                    hits[tn] += classify(m, x, trim=a.trim_still_ends)[0] == c.label
                n += 1
            print(f"  {name} fold {k}: " + " ".join(f"{tn} {hits[tn]}" for tn in which) + f" of {n} "
                  f"({time.monotonic() - t:.0f} s)", flush=True)
        acc[name] = {tn: hits[tn] / n for tn in which}
    print("\n| held-out clips | " + " | ".join(acc) + " | mean |\n|---|" + "---|" * (len(acc) + 1))
    for tn in which:
        v = [acc[s][tn] for s in acc]
        print(f"| {tn} | " + " | ".join(f"{x:.1%}" for x in v) + f" | {np.mean(v):.1%} |")
    print(f"\n{a.dataset}: " + " ".join(f"{tn} {np.mean([acc[s][tn] for s in acc]):.3f}" for tn in which))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

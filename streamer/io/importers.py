"""Importers: public skeleton data sets → :class:`~streamer.io.clips.Clip` in our 16-joint skeleton.

Output joints are in the world frame of DESIGN §5 — right-handed, metres, z up, the performer's
own left/right — with the performer roughly at the origin (median pelvis x, y subtracted).

* MSR Action3D (``aXX_sYY_eZZ_skeleton3D.txt``, Kinect v1 real-world coordinates, 15 fps) and
  UTKinect-Action3D (``joints_sNN_eMM.txt`` + ``actionLabel.txt``): Kinect camera space is x to
  the sensor's left, y up, z out of the sensor, so world = (−x, z, y): the sensor sits at the
  origin looking along world +y and a performer facing it faces −y (like ``facing_deg = 0`` of
  the synthetic data). The floor is unknown: z is shifted so that the lower ankle's 5th
  percentile height is ``KINECT_ANKLE_M``; the sensor's pitch is undone from the first second
  (:func:`level_pitch`, the performer stands at the start). Kinect "wrist" and
  "ankle" joints become our ``*_hand`` and ``*_foot``. Both sets label sides as the performer's
  (checked: one-arm MSR actions, done with the right arm as instructed, move the "right" wrist).
* HDM05 / CMU ASF/AMC (:mod:`.asfamc`): y-up → z-up (world = (x, −z, y)), the floor stays z = 0;
  decimated from 120 fps to ``fps`` when that divides evenly.

:data:`SEED_EQUIVALENT` maps data-set labels to the seed's action names where they match.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from streamer.errors import SchemaError
from streamer.io.asfamc import forward_kinematics, read_amc, read_asf
from streamer.io.clips import Clip
from streamer.skeleton import JOINT_INDEX, N_JOINTS

MSR_ACTIONS: tuple[str, ...] = (
    "high_arm_wave", "horizontal_arm_wave", "hammer", "hand_catch", "forward_punch", "high_throw",
    "draw_x", "draw_tick", "draw_circle", "hand_clap", "two_hand_wave", "side_boxing", "bend",
    "forward_kick", "side_kick", "jogging", "tennis_swing", "tennis_serve", "golf_swing", "pick_up_throw")
#: data-set label -> the seed's action unit(s) it contains
SEED_EQUIVALENT: dict[str, tuple[str, ...]] = {
    "forward_punch": ("punch",), "bend": ("bend", "bend_up"), "forward_kick": ("kick",),
    "squat1Reps": ("squat", "squat_up"), "kickLFront1Reps": ("kick",), "depositFloorR": ("bend", "bend_up"),
}
KINECT_ANKLE_M = 0.08

# our joint <- source joint index (0-based)
_MSR_MAP = {"pelvis": 6, "chest": 3, "neck": 2, "head": 19, "l_shoulder": 0, "l_elbow": 7, "l_hand": 9,
            "r_shoulder": 1, "r_elbow": 8, "r_hand": 10, "l_hip": 4, "l_knee": 13, "l_foot": 15,
            "r_hip": 5, "r_knee": 14, "r_foot": 16}
# Kinect SDK v1 order: HipCenter Spine ShoulderCenter Head ShoulderL ElbowL WristL HandL ShoulderR
# ElbowR WristR HandR HipL KneeL AnkleL FootL HipR KneeR AnkleR FootR
_KINECT_MAP = {"pelvis": 0, "chest": 1, "neck": 2, "head": 3, "l_shoulder": 4, "l_elbow": 5, "l_hand": 6,
               "r_shoulder": 8, "r_elbow": 9, "r_hand": 10, "l_hip": 12, "l_knee": 13, "l_foot": 14,
               "r_hip": 16, "r_knee": 17, "r_foot": 18}
_KINECT_TO_WORLD = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
_ASF_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _select(src: np.ndarray, mapping: dict[str, int]) -> np.ndarray:
    out = np.empty(src.shape[:1] + (N_JOINTS, 3))
    for name, i in mapping.items():
        out[:, JOINT_INDEX[name]] = src[:, i]
    return out


def level_pitch(j: np.ndarray, fps: float, seconds: float = 1.0, max_deg: float = 20.0,
                first_seen: bool = False) -> tuple[np.ndarray, float]:
    """Undo a sensor's pitch: rotate about world x so that the mean neck − mid-ankle direction of
    the first ``seconds`` (the performer stands still at the start) is vertical; with
    ``first_seen``, the first ``seconds`` from the first frame that shows it (a recording that
    starts before the performer is tracked).

    Returns the rotated joints and the applied angle (degrees; 0 if unmeasurable or > max_deg)."""
    n = max(1, int(round(seconds * fps)))
    v = j[:, JOINT_INDEX["neck"]] - 0.5 * (j[:, JOINT_INDEX["l_foot"]] + j[:, JOINT_INDEX["r_foot"]])
    seen = np.isfinite(v).all(axis=1)
    k0 = int(np.argmax(seen)) if first_seen else 0
    v = v[k0:k0 + n][seen[k0:k0 + n]]
    if not len(v):
        return j, 0.0
    m = v.mean(axis=0)
    a = float(np.arctan2(m[1], m[2]))          # lean of the body axis towards +y
    if abs(np.degrees(a)) > max_deg:
        return j, 0.0
    c, s = np.cos(a), np.sin(a)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])   # rotates (0, sin a, cos a) to z
    return j @ R.T, float(np.degrees(a))


def _finish(j: np.ndarray, floor: str) -> np.ndarray:
    """Centre the median pelvis x, y at the origin; put the floor at z = 0 (``kinect``) or keep it."""
    j = np.array(j, np.float64)
    pel = j[:, JOINT_INDEX["pelvis"], :2]
    pel = pel[np.isfinite(pel).all(axis=1)]
    if len(pel):
        j[..., :2] -= np.median(pel, axis=0)
    if floor == "kinect":
        feet = np.fmin(j[:, JOINT_INDEX["l_foot"], 2], j[:, JOINT_INDEX["r_foot"], 2])
        feet = feet[np.isfinite(feet)]
        if len(feet):
            j[..., 2] += KINECT_ANKLE_M - np.percentile(feet, 5)
    return j


def uniform_grid(t_src: np.ndarray, values: np.ndarray, fps: float, max_gap_s: float,
                 on_grid_before_gap: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``values`` (N, C) at increasing times ``t_src`` (N,) seconds from 0 → (n, C) on the
    grid k / fps; each column linearly interpolated between its finite samples, NaN where those
    around a grid point are more than ``max_gap_s`` apart (a grid point on a sample is that
    sample); and (n,) the index of the source row nearest each grid point.
    ``on_grid_before_gap = False``: a sample on the grid that such a gap follows is NaN too (the
    UTKinect importer's behaviour, with which its figures were measured; see load_utkinect)."""
    values = np.asarray(values, np.float64)
    if len(t_src) == 1:
        return values[:1].copy(), np.zeros(1, np.int64)
    n = int(np.floor(t_src[-1] * fps + 0.01)) + 1      # (a last row 1 % of a frame early still counts)
    t = np.arange(n) / fps
    res = np.full((n, values.shape[1]), np.nan)
    for c in range(values.shape[1]):
        ok = np.isfinite(values[:, c])
        ts = t_src[ok]
        if len(ts) < 2:
            continue
        res[:, c] = np.interp(t, ts, values[ok, c])
        k = np.clip(np.searchsorted(ts, t, side="right"), 1, len(ts) - 1)
        far = (ts[k] - ts[k - 1]) > max_gap_s + 1e-9
        if on_grid_before_gap:
            far &= np.minimum(np.abs(ts[k] - t), np.abs(t - ts[k - 1])) > 1e-9     # a grid point on a sample is it
        far |= (t < ts[0] - 0.5 / fps) | (t > ts[-1] + 0.5 / fps)     # before the first / after the last sample
        res[far, c] = np.nan
    k = np.clip(np.searchsorted(t_src, t, side="right"), 1, len(t_src) - 1)
    near = np.where(np.abs(t_src[k] - t) < np.abs(t - t_src[k - 1]), k, k - 1)
    return res, near


def _numbers(path: str | Path, what: str) -> np.ndarray:
    """A whitespace-separated text table → (rows, columns) float64; SchemaError names the file."""
    try:
        return np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as ex:
        raise SchemaError(f"{what} {path}: cannot parse ({ex})") from None


def load_msr_action3d(path: str | Path, fps: float = 15.0, level: bool = True) -> Clip:
    """One MSR Action3D ``aXX_sYY_eZZ_skeleton3D.txt`` file (rows ``x y z c``, 20 per frame).

    All-zero joints (the data set's "not tracked") become NaN. Label: :data:`MSR_ACTIONS` name.
    ``level``: undo the sensor pitch (:func:`level_pitch`; the sets' sensors lean 5–11°)."""
    path = str(path)
    m = re.search(r"a(\d+)_s(\d+)_e(\d+)", Path(path).name)
    if not m:
        raise SchemaError(f"MSR file {path}: name is not aXX_sYY_eZZ_skeleton3D.txt")
    a, s, e = (int(x) for x in m.groups())
    if not 1 <= a <= len(MSR_ACTIONS):
        raise SchemaError(f"MSR file {path}: action a{a:02d} outside 1..20")
    raw = _numbers(path, "MSR file")
    if raw.shape[1] != 4 or raw.shape[0] % 20 or raw.shape[0] == 0:
        raise SchemaError(f"MSR file {path}: expected 20·T rows of 4 numbers, got {raw.shape}")
    xyz = raw[:, :3].reshape(-1, 20, 3)
    xyz[np.all(xyz == 0.0, axis=-1)] = np.nan
    j, tilt = level_pitch(_select(xyz @ _KINECT_TO_WORLD.T, _MSR_MAP), fps) if level else (
        _select(xyz @ _KINECT_TO_WORLD.T, _MSR_MAP), 0.0)
    j = _finish(j, "kinect")
    return Clip(joints=j.astype(np.float32), fps=fps, label=MSR_ACTIONS[a - 1], subject=f"s{s:02d}",
                path=path, extra={"dataset": "msr-action3d", "action_index": a, "repetition": e,
                                  "tilt_deg": tilt})


def read_utkinect_labels(path: str | Path) -> dict[str, list[tuple[str, int, int]]]:
    """``actionLabel.txt`` → sequence key (``s01_e01``) -> [(action, start, end)] in Kinect frame
    numbers (inclusive); entries with NaN are dropped."""
    out: dict[str, list[tuple[str, int, int]]] = {}
    cur = None
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SchemaError(f"UTKinect labels {path}: not a readable text file ({e})",
                          "use the data set's actionLabel.txt (plain text)") from None
    for line in text.splitlines():
        line = line.strip()
        if re.fullmatch(r"s\d+_e\d+", line):
            cur = line
            out[cur] = []
        elif ":" in line and cur is not None:
            name, rest = line.split(":", 1)
            v = rest.split()
            if len(v) == 2 and all(x.lstrip("-").isdigit() for x in v):
                out[cur].append((name.strip(), int(v[0]), int(v[1])))
    return out


def load_utkinect(path: str | Path, labels: str | Path | None = None, fps: float = 15.0,
                  kinect_fps: float = 30.0, max_gap_s: float = 0.3, level: bool = True) -> Clip:
    """One continuous UTKinect ``joints_sNN_eMM.txt`` (frame number + 20 × xyz per line).

    Frames are numbered at ``kinect_fps`` with gaps and repeats; they are resampled onto a
    uniform ``fps`` grid by linear interpolation across gaps up to ``max_gap_s`` (longer gaps →
    NaN). ``labels`` (default: ``actionLabel.txt`` next to the file) give the segments."""
    path = Path(path)
    m = re.search(r"(s\d+)_(e\d+)", path.name)
    if not m:
        raise SchemaError(f"UTKinect file {path}: name is not joints_sNN_eMM.txt")
    key = f"{m.group(1)}_{m.group(2)}"
    raw = _numbers(path, "UTKinect file")
    if raw.shape[1] != 61:
        raise SchemaError(f"UTKinect file {path}: expected 61 numbers per line, got {raw.shape[1]}")
    fr = raw[:, 0]
    keep = np.append(np.diff(fr) > 0, True)          # of repeated frame numbers keep the last
    fr, xyz = fr[keep], raw[keep, 1:].reshape(-1, 20, 3)
    # the figures of docs/real-data.md were measured with the on-grid sample before a gap left out
    # (66 of 33,652 frames); keeping it moved the validation folds 92.0 → 89.3 % over 3 seeds
    res, _ = uniform_grid((fr - fr[0]) / kinect_fps, xyz.reshape(len(fr), -1), fps, max_gap_s,
                          on_grid_before_gap=False)
    n = len(res)
    res = res.reshape(n, 20, 3)
    j, tilt = _select(res @ _KINECT_TO_WORLD.T, _KINECT_MAP), 0.0
    if level:
        j, tilt = level_pitch(j, fps)
    j = _finish(j, "kinect")
    lab_path = Path(labels) if labels is not None else path.parent / "actionLabel.txt"
    rows = read_utkinect_labels(lab_path).get(key, []) if lab_path.is_file() else []
    segs, names = [], []
    for name, a, b in sorted(rows, key=lambda r: r[1]):
        s = int(np.clip(np.rint((a - fr[0]) / kinect_fps * fps), 0, n - 1))
        e = int(np.clip(np.rint((b - fr[0]) / kinect_fps * fps) + 1, s + 1, n))
        segs.append((s, e))
        names.append(name)
    clip = Clip(joints=j.astype(np.float32), fps=fps, subject=m.group(1), path=str(path),
                extra={"dataset": "utkinect-action3d", "sequence": key, "first_kinect_frame": int(fr[0]),
                       "tilt_deg": tilt})
    if segs:
        clip.segments, clip.segment_labels = np.array(segs, np.int64), tuple(names)
    else:
        clip.label = "unlabelled"
    return clip


# our joint <- (bone, where): end of a bone, or "mid" of it
_ASF_MAP = {"pelvis": ("root", "end"), "chest": ("upperback", "end"), "neck": ("thorax", "end"),
            "head": ("head", "mid"), "l_shoulder": ("lclavicle", "end"), "l_elbow": ("lhumerus", "end"),
            "l_hand": ("lradius", "end"), "r_shoulder": ("rclavicle", "end"), "r_elbow": ("rhumerus", "end"),
            "r_hand": ("rradius", "end"), "l_hip": ("lhipjoint", "end"), "l_knee": ("lfemur", "end"),
            "l_foot": ("ltibia", "end"), "r_hip": ("rhipjoint", "end"), "r_knee": ("rfemur", "end"),
            "r_foot": ("rtibia", "end")}


def load_asf_amc(amc: str | Path, asf: str | Path | None = None, fps: float | None = 30.0,
                 source_fps: float = 120.0) -> Clip:
    """An Acclaim motion (HDM05 ``HDM_<actor>_<class>_<idx>_120.amc``) with its ASF skeleton
    (default: the one ``HDM_<actor>.asf`` or the only ``*.asf`` in the same folder).

    ``fps`` = output rate (decimation by an integer factor of ``source_fps``), None = native."""
    amc = Path(amc)
    m = re.match(r"HDM_([a-z]+)_(.+?)_(\d+)_(\d+)\.amc$", amc.name)
    if asf is None:
        cand = [amc.parent / f"HDM_{m.group(1)}.asf"] if m else []
        cand += sorted(amc.parent.glob("*.asf"))
        asf = next((c for c in cand if c.is_file()), None)
        if asf is None:
            raise SchemaError(f"AMC {amc}: no ASF skeleton next to it", "pass asf= explicitly")
    if m:
        source_fps = float(m.group(4))
    skel = read_asf(asf)
    missing = {b for b, _ in _ASF_MAP.values()} - set(skel.bones)
    if missing:
        raise SchemaError(f"ASF {asf}: lacks bones {sorted(missing)} needed for the 16-joint skeleton")
    fk = forward_kinematics(skel, read_amc(amc))
    T = fk["root"][0].shape[0]
    j = np.empty((T, N_JOINTS, 3))
    for name, (bone, where) in _ASF_MAP.items():
        s, e = fk[bone]
        j[:, JOINT_INDEX[name]] = e if where == "end" else 0.5 * (s + e)
    step = 1
    if fps is not None:
        r = source_fps / fps
        if abs(r - round(r)) > 1e-6 or r < 1:
            raise SchemaError(f"AMC {amc}: cannot decimate {source_fps} fps to {fps} fps",
                              "use an integer divisor of the source rate, or fps=None")
        step = int(round(r))
    j = _finish(j[::step] @ _ASF_TO_WORLD.T, "keep")
    return Clip(joints=j.astype(np.float32), fps=source_fps / step, label=m.group(2) if m else amc.stem,
                subject=m.group(1) if m else "", path=str(amc),
                extra={"dataset": "hdm05" if m else "asf/amc", "asf": str(asf)})

"""Where does live accuracy go?  Pose vs segment/recognise on rendered two-camera sessions.

For each session (``streamer synth`` recording with camera/frames, truth/joints, truth/units)
this runs, offline and deterministically, the demo pipeline's stages in-process
(:class:`streamer.runtime.inline.InlineGraph` on the config of
:func:`streamer.commands.demo.write_config`) and scores the final labels against truth/units
with :func:`streamer.recognise.evaluation.match_units` (as ``tools/eval_live.py`` does):

- ``pose``: pose node on camera/frames → segment → recognise (== ``streamer label`` on the
  demo config). Pose output is cached next to the recording (``<rec>.pose.npz``; ``--fresh``
  recomputes it).
- ``truth``: truth/joints (valid = True, flags = 0) → the same segment → recognise.
- ``truth+2mm``: truth joints + iid Gaussian noise σ = 2 mm per coordinate (like the training
  clips of ``streamer synth-clips --noise-mm 2``), ``--noise-seed``.
- extra variants of the segment input/params via ``--variant NAME:key=val,key=val`` (segment
  node params, e.g. ``invalid_as_missing=false``), applied to the pose joints.

Also printed: per-joint pose error vs truth (MPJPE, p95, max, mm; share of frames valid and
per flag 0 triangulated / 1 one view / 2 predicted / 3 missing).

    python tools/diagnose_live.py --render 101 102 103 --dir /tmp/diag     # render + diagnose
    python tools/diagnose_live.py /tmp/diag/s101.mcap /tmp/diag/s102.mcap  # reuse recordings
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from nodes import KINDS
from streamer.commands.demo import default_model, write_config
from streamer.config import load_pipeline
from streamer.io.recording import RecordingReader
from streamer.messages import Joints3D
from streamer.recognise.evaluation import match_units
from streamer.recognise.labels import settled
from streamer.runtime.inline import InlineGraph
from streamer.runtime.plan import validate
from streamer.skeleton import JOINT_NAMES, N_JOINTS

SYNTH_ARGS = ["--streams", "synced", "--marker-layout", "compact", "--jpeg-quality", "85",
              "--resolution", "640x480", "--fps", "30", "--noise", "4"]   # as tools/eval_live.py


def render(out: Path, units: int, seed: int) -> None:
    subprocess.run([sys.executable, "-m", "streamer.cli", "synth", str(out), "--units", str(units),
                    "--seed", str(seed), *SYNTH_ARGS], capture_output=True, text=True, check=True)


def read_truth(rec: Path):
    """(units [(start, end, label)], {frame_index: (stamp_ns, joints (16, 3))})."""
    units, joints = [], {}
    for m in RecordingReader(rec):
        if m.topic == "truth/units":
            units.append((m.record.start_frame, m.record.end_frame, m.record.label))
        elif m.topic == "truth/joints":
            joints[m.record.frame_index] = (m.record.stamp_ns, np.asarray(m.record.joints, np.float64))
    return units, joints


def config(tmp: Path, rec: Path, model: Path, seg_params: dict | None = None, ik: dict | None = None) -> Path:
    cfg = write_config(tmp / f"diag-{abs(hash(repr((seg_params, ik)))) % 10**8}.toml", rec.resolve(), model)
    if ik:
        txt = cfg.read_text()
        extra = "ik = { " + ", ".join(f"{k} = {_toml(v)}" for k, v in ik.items()) + " }\n"
        txt = re.sub(r'(id = "pose"\nkind = "pose"\n\[nodes.params\]\n)', lambda m: m.group(1) + extra, txt)
        cfg.write_text(txt)
    if seg_params:
        txt = cfg.read_text()
        extra = "".join(f"{k} = {_toml(v)}\n" for k, v in seg_params.items())
        txt = re.sub(r'(id = "segment"\nkind = "segment"\n\[nodes.params\]\n)', lambda m: m.group(1) + extra, txt)
        cfg.write_text(txt)
    return cfg


def _toml(v) -> str:
    return str(v).lower() if isinstance(v, bool) else repr(v) if not isinstance(v, str) else f'"{v}"'


def pose_joints(rec: Path, cfg: Path, fresh: bool = False, tag: str = "") -> list[Joints3D]:
    """Pose node output over every recorded frame set (cached in ``<rec>.pose<tag>.npz``)."""
    cache = rec.with_suffix(f".pose{tag}.npz")
    if cache.is_file() and not fresh:
        z = np.load(cache)
        return [Joints3D(stamp_ns=int(s), frame_index=int(f), joints=j, valid=v, flags=fl, reproj_px=r)
                for s, f, j, v, fl, r in zip(z["stamp"], z["frame"], z["joints"], z["valid"], z["flags"], z["reproj"])]
    plan = validate(load_pipeline(cfg), kinds=KINDS)
    out = []
    with InlineGraph(plan, ["pose"]) as g:
        for m in RecordingReader(rec):
            if m.topic == "camera/frames":
                out += [r for t, r in g.feed(m.topic, m.record) if t == "pose/joints"]
        out += [r for t, r in g.flush() if t == "pose/joints"]
    np.savez_compressed(cache, stamp=[r.stamp_ns for r in out], frame=[r.frame_index for r in out],
                        joints=np.stack([r.joints for r in out]), valid=np.stack([r.valid for r in out]),
                        flags=np.stack([r.flags for r in out]), reproj=np.stack([r.reproj_px for r in out]))
    return out


def label(records: list[Joints3D], cfg: Path) -> list[tuple[int, int, str]]:
    """Final labels of segment → recognise fed ``records`` on pose/joints."""
    plan = validate(load_pipeline(cfg), kinds=KINDS)
    outs = []
    with InlineGraph(plan, ["segment", "recognise"]) as g:
        for r in records:
            outs += g.feed("pose/joints", r)
        outs += g.flush()
    return [(r.start_frame, r.end_frame, r.label) for r in settled(r for t, r in outs if t == "recognise/labels")]


def truth_records(tj: dict, sigma_m: float = 0.0, rng=None) -> list[Joints3D]:
    out = []
    for f in sorted(tj):
        s, j = tj[f]
        if sigma_m > 0:
            j = j + rng.normal(0.0, sigma_m, j.shape)
        out.append(Joints3D(stamp_ns=s, frame_index=f, joints=j.astype(np.float32), valid=np.ones(N_JOINTS, bool),
                            flags=np.zeros(N_JOINTS, np.uint8), reproj_px=np.full(N_JOINTS, np.nan, np.float32)))
    return out


def swap_truth(recs: list[Joints3D], tj: dict, joints: list[int]) -> list[Joints3D]:
    """Pose records with ``joints`` replaced by the true ones (valid, flag 0): which joints cost accuracy."""
    out = []
    for r in recs:
        j, v, f = np.array(r.joints), np.array(r.valid), np.array(r.flags)
        if r.frame_index in tj:
            j[joints], v[joints], f[joints] = tj[r.frame_index][1][joints], True, 0
        out.append(r.replace(joints=j, valid=v, flags=f))
    return out


def drop_flags(recs: list[Joints3D], min_flag: int) -> list[Joints3D]:
    """Pose records with joints flagged ``>= min_flag`` marked invalid (segment: NaN → gap filling)."""
    return [r.replace(valid=np.asarray(r.valid) & (np.asarray(r.flags) < min_flag)) for r in recs]


def pose_errors(recs: list[Joints3D], tj: dict) -> dict[str, np.ndarray]:
    """Per joint: err (frames, 16) mm (NaN where no estimate), valid/flags (frames, 16)."""
    fr = [r for r in recs if r.frame_index in tj]
    est = np.stack([np.asarray(r.joints, np.float64) for r in fr])
    tru = np.stack([tj[r.frame_index][1] for r in fr])
    return {"err": np.linalg.norm(est - tru, axis=-1) * 1e3, "valid": np.stack([r.valid for r in fr]),
            "flags": np.stack([r.flags for r in fr])}


def format_errors(e: dict[str, np.ndarray]) -> str:
    err, valid, flags = e["err"], e["valid"], e["flags"]
    lines = [f"{'joint':<11}{'mean':>7}{'med':>7}{'p95':>7}{'max':>8}{'valid%':>8}{'f0%':>6}{'f1%':>6}"
             f"{'f2%':>6}{'f3%':>6}{'mean|f0':>9}{'mean|f1':>9}{'mean|f2':>9}"]
    for k, n in enumerate(JOINT_NAMES):
        x = err[:, k]
        fin = np.isfinite(x)
        def m(sel, x=x, fin=fin):
            s = sel & fin
            return f"{np.mean(x[s]):9.1f}" if s.any() else f"{'-':>9}"
        lines.append(f"{n:<11}{np.nanmean(x):7.1f}{np.nanmedian(x):7.1f}{np.nanpercentile(x, 95):7.1f}"
                     f"{np.nanmax(x):8.1f}{100 * valid[:, k].mean():8.1f}"
                     + "".join(f"{100 * (flags[:, k] == f).mean():6.1f}" for f in range(4))
                     + m(flags[:, k] == 0) + m(flags[:, k] == 1) + m(flags[:, k] == 2))
    return "\n".join(lines)


def parse_variant(s: str) -> tuple[str, dict]:
    name, _, kv = s.partition(":")
    params = {}
    for item in filter(None, kv.split(",")):
        k, _, v = item.partition("=")
        v = v.strip()
        params[k.strip()] = {"true": True, "false": False}.get(v.lower()) if v.lower() in ("true", "false") \
            else (int(v) if re.fullmatch(r"-?\d+", v) else float(v))
    return name, params


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recordings", nargs="*", type=Path)
    ap.add_argument("--render", nargs="*", type=int, default=[], help="render these seeds first (into --dir)")
    ap.add_argument("--dir", type=Path, default=Path("/tmp/diag"))
    ap.add_argument("--units", type=int, default=20)
    ap.add_argument("--model", type=Path, default=default_model())
    ap.add_argument("--noise-seed", type=int, default=0)
    ap.add_argument("--fresh", action="store_true", help="recompute the cached pose output")
    ap.add_argument("--variant", action="append", default=[], help="NAME:segparam=v,... on pose joints")
    ap.add_argument("--swap", action="append", default=[],
                    help="condition: pose joints with these joints (comma-separated names) from truth")
    ap.add_argument("--drop-flag", action="append", type=int, default=[],
                    help="condition: pose joints flagged >= this marked invalid")
    ap.add_argument("--ik", default="", help="pose IK overrides for every condition: key=val,... (IKParams)")
    ap.add_argument("--no-truth", action="store_true", help="skip the truth / truth+2mm conditions")
    ap.add_argument("--errors", action="store_true", help="print per-joint pose errors per session")
    a = ap.parse_args(argv)
    recs = list(a.recordings)
    for s in a.render:
        a.dir.mkdir(parents=True, exist_ok=True)
        out = a.dir / f"s{s}.mcap"
        if not out.is_file():
            render(out, a.units, s)
        recs.append(out)
    variants = [parse_variant(v) for v in a.variant]
    ik = parse_variant(":" + a.ik)[1]
    tag = "".join(f"-{k}={v}" for k, v in sorted(ik.items()))
    tmp = Path(tempfile.mkdtemp(prefix="diag-"))
    config(tmp, recs[0], a.model)
    conds = ["pose"] + ([] if a.no_truth else ["truth", "truth+2mm"]) + [n for n, _ in variants] \
        + [f"swap:{w}" for w in a.swap] + [f"flag>={f}" for f in a.drop_flag]
    tot = {c: [0, 0, 0] for c in conds}   # correct, units, insertions
    all_err = []
    print(f"{'session':<14}" + "".join(f"{c[:15]:>16}" for c in conds))
    for rec in recs:
        cfg = config(tmp, rec, a.model, ik=ik)
        units, tj = read_truth(rec)
        pj = pose_joints(rec, cfg, a.fresh, tag)
        inputs = {"pose": (pj, cfg)}
        if not a.no_truth:
            inputs["truth"] = (truth_records(tj), cfg)
            inputs["truth+2mm"] = (truth_records(tj, 2e-3, np.random.default_rng(a.noise_seed)), cfg)
        for n, p in variants:
            inputs[n] = (pj, config(tmp, rec, a.model, p, ik))
        for w in a.swap:
            inputs[f"swap:{w}"] = (swap_truth(pj, tj, [JOINT_NAMES.index(n) for n in w.split(",")]), cfg)
        for f in a.drop_flag:
            inputs[f"flag>={f}"] = (drop_flags(pj, f), cfg)
        row = f"{rec.stem:<14}"
        for c in conds:
            sc = match_units(units, label(*inputs[c]))
            tot[c][0] += sc.correct
            tot[c][1] += sc.n
            tot[c][2] += sc.insertions
            row += f"{f'{sc.correct}/{sc.n} ({sc.insertions})':>16}"
        print(row, flush=True)
        e = pose_errors(pj, tj)
        all_err.append(e)
        if a.errors:
            print(format_errors(e))
    print(f"{'pooled':<14}" + "".join(f"{f'{100 * c / max(n, 1):.1f}% ({i})':>16}" for c, n, i in tot.values()))
    print("(cells: correct/units (insertions))")
    pooled = {k: np.concatenate([e[k] for e in all_err]) for k in all_err[0]}
    print("\nper-joint pose error vs truth (mm), pooled over sessions; f0 triangulated, f1 one view, "
          "f2 predicted, f3 missing")
    print(format_errors(pooled))
    return 0


if __name__ == "__main__":
    sys.exit(main())

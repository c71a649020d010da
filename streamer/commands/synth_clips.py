"""``streamer synth-clips OUTDIR``: synthetic skeleton clips with ground truth (DESIGN §4.7).

Writes ``<action>_<nnn>.npz`` single-unit clips (``--per-class`` of each action, performers
drawn round-robin from a pool of ``--performers``) and ``session_<nnn>.npz`` continuous clips
(``--continuous K`` sessions of ``--units U`` random action units), plus ``synth_manifest.json``
with the parameters and the performers. Deterministic for a given ``--seed``. With ``--plant``
the sessions hold planted behaviours (:mod:`streamer.synth.planted`) and the manifest lists every
true behaviour occurrence per session (``behaviours``: file → [name, start frame, end frame]).
OUTDIR must hold no clips yet (no ``*.npz``, no manifest): two data sets are never mixed.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from streamer.errors import ConfigError
from streamer.io.atomic import atomic_write
from streamer.io.clips import save_clip

HELP = "generate synthetic skeleton clips (the seed's eight actions) with ground truth"
#: samples per class in the seed's experiment (table 1)
SEED_COUNTS = {"bend": 43, "bend_up": 43, "squat": 40, "squat_up": 40, "kick": 41, "punch": 66,
               "uppercut": 42, "march": 50}
log = logging.getLogger(__name__)


def add_arguments(p) -> None:
    p.add_argument("outdir", help="output directory: new or without clips (created)")
    p.add_argument("--per-class", default="45",
                   help="single-unit clips per action (default 45), or 'seed' for the seed's table 1 "
                        "counts (bend 43, bend_up 43, squat 40, squat_up 40, kick 41, punch 66, "
                        "uppercut 42, march 50; 365 in all)")
    p.add_argument("--performers", type=int, default=8, help="size of the performer pool (default 8)")
    p.add_argument("--continuous", type=int, default=0, metavar="K", help="continuous sessions to write (default 0)")
    p.add_argument("--units", type=int, default=15, metavar="U", help="action units per session (default 15)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--noise-mm", type=float, default=0.0, help="Gaussian joint noise σ in mm (default 0)")
    p.add_argument("--dropout", type=float, default=0.0, help="fraction of joints missing, NaN (default 0)")
    p.add_argument("--actions", default="", help="comma-separated subset of actions (default all eight)")
    p.add_argument("--rest-prob", type=float, default=0.0,
                   help="sessions: chance of a still 'rest' (not a unit) after a unit (default 0)")
    p.add_argument("--fidget", type=float, default=0.0,
                   help="sessions: chance of a small arm movement in a still gap/rest ≥ 0.6 s (default 0)")
    p.add_argument("--turn-deg", type=float, default=0.0,
                   help="sessions: the performer may turn on the spot between units, within ±this (default 0)")
    p.add_argument("--plant", action="append", default=[], metavar="SPEC",
                   help="sessions: plant a behaviour, 'a,b,c' or 'NAME=a,b,c' (repeatable); 'default' = "
                        "punch,uppercut,kick and march,bend,bend_up")
    p.add_argument("--plant-prob", type=float, default=0.35,
                   help="sessions with --plant: chance that the next item is a planted behaviour (default 0.35)")
    p.add_argument("--rest-s", type=float, nargs=2, default=(0.1, 0.4), metavar=("LO", "HI"),
                   help="still time before/after each single clip, uniform in [LO, HI] s (default 0.1 0.4)")


def _empty_outdir(out: Path) -> Path:
    """``out``, created; refused when it is a file or already holds clips (two data sets would mix:
    some clips overwritten, others kept, and a manifest that describes only the new ones)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"OUTDIR {str(out)!r} is a file, not a directory",
                          "give the path of a new or empty directory for the clips")
    old = sorted(p.name for p in out.glob("*.npz")) + (["synth_manifest.json"] if (out / "synth_manifest.json").exists()
                                                       else [])
    if old:
        raise ConfigError(f"OUTDIR {str(out)!r} already holds clips ({len(old)} files: {', '.join(old[:3])}"
                          f"{', …' if len(old) > 3 else ''})",
                          "write into a new or empty directory, or delete its .npz clips and synth_manifest.json first")
    out.mkdir(parents=True, exist_ok=True)
    return out


def run(args) -> int:
    from streamer.synth.motion import (
        ACTIONS,
        corrupt,
        generate_action,
        generate_session,
        random_performer,
        random_script,
        random_variation,
    )
    from streamer.synth.planted import parse_plants, planted_script

    actions = tuple(a.strip() for a in args.actions.split(",") if a.strip()) or ACTIONS
    bad = [a for a in actions if a not in ACTIONS]
    if bad:
        raise ConfigError(f"--actions: unknown {', '.join(bad)}", f"choose from {', '.join(ACTIONS)}")
    if str(args.per_class) == "seed":
        counts = {a: SEED_COUNTS[a] for a in actions}
    else:
        try:
            counts = dict.fromkeys(actions, int(args.per_class))
        except ValueError:
            raise ConfigError(f"--per-class {args.per_class!r} is not a number", "give N or 'seed'") from None
    for opt, v, lo in (("--per-class", min(counts.values()), 0), ("--continuous", args.continuous, 0),
                       ("--performers", args.performers, 1), ("--units", args.units, 1)):
        if v < lo:
            raise ConfigError(f"{opt} {v} is out of range", f"give a value >= {lo}")
    if not (args.fps > 0):
        raise ConfigError(f"--fps {args.fps} must be > 0", "use 30 or 60")
    if not 0.0 <= args.dropout < 1.0:
        raise ConfigError(f"--dropout {args.dropout} is out of range", "give a fraction in [0, 1)")
    if args.noise_mm < 0:
        raise ConfigError(f"--noise-mm {args.noise_mm} is negative", "give a σ >= 0 (millimetres)")
    if not any(counts.values()) and not args.continuous:
        raise ConfigError(f"--per-class {args.per_class} and no --continuous: nothing to write",
                          "give --per-class N (N >= 1) and/or --continuous K")
    plants = parse_plants(args.plant) if args.plant else {}
    if plants and args.rest_prob > 0:
        raise ConfigError("--rest-prob cannot be combined with --plant", "drop one of them")
    out = _empty_outdir(Path(args.outdir))
    root = np.random.SeedSequence(args.seed)
    s_perf, s_clips, s_sess = root.spawn(3)
    prng = np.random.default_rng(s_perf)
    perfs = [random_performer(prng, name=f"S{i + 1:02d}") for i in range(args.performers)]
    t0 = time.perf_counter()
    n = 0

    def write(path: Path, m, rng) -> None:
        clip = m.to_clip()
        if args.noise_mm > 0 or args.dropout > 0:
            clip.joints = corrupt(clip.joints, rng, args.noise_mm, args.dropout).astype(np.float32)
        save_clip(path, clip)

    for ai, a in enumerate(actions):
        for i in range(counts[a]):
            rng = np.random.default_rng(s_clips.spawn(1)[0])
            perf = perfs[(i + ai) % len(perfs)]
            sp, amp = random_variation(rng)
            lo, hi = args.rest_s
            m = generate_action(a, perf, rng, fps=args.fps, speed=sp, amplitude=amp,
                                rest_before_s=rng.uniform(lo, hi), rest_after_s=rng.uniform(lo, hi),
                                position=(rng.normal(0, 0.1), rng.normal(0, 0.1), 0.0),
                                facing_deg=rng.normal(0, 10))
            write(out / f"{a}_{i:03d}.npz", m, rng)
            n += 1
    truth: dict[str, list] = {}
    for k in range(args.continuous):
        rng = np.random.default_rng(s_sess.spawn(1)[0])
        perf = perfs[k % len(perfs)]
        if plants:
            script, occ = planted_script(rng, args.units, plants, args.plant_prob)
        else:
            script, occ = random_script(rng, args.units, args.rest_prob), []
        m = generate_session(script, perf, rng, fps=args.fps,
                             position=(rng.normal(0, 0.1), rng.normal(0, 0.1), 0.0), facing_deg=rng.normal(0, 10),
                             fidget=args.fidget, turn_deg=args.turn_deg)
        write(out / f"session_{k:03d}.npz", m, rng)
        if plants:
            truth[f"session_{k:03d}.npz"] = [[name, m.units[a][0], m.units[b][1]] for name, a, b in occ]
        n += 1
    dt = time.perf_counter() - t0
    manifest = {"generator": "streamer.synth.motion", "seed": args.seed, "fps": args.fps,
                "per_class": counts, "actions": list(actions), "continuous": args.continuous,
                "units": args.units, "rest_prob": args.rest_prob, "fidget": args.fidget, "turn_deg": args.turn_deg,
                "noise_mm": args.noise_mm, "dropout": args.dropout,
                "plants": {k: list(v) for k, v in plants.items()}, "plant_prob": args.plant_prob if plants else 0.0,
                "behaviours": truth,
                "performers": [{"name": p.name, "height": round(p.height, 4), "dominant": p.dominant,
                                "bone_lengths": [round(float(x), 5) for x in p.bone_lengths]} for p in perfs]}
    atomic_write(out / "synth_manifest.json", json.dumps(manifest, indent=1))
    log.info("wrote %d clips to %s in %.2f s", n, out, dt)
    print(f"wrote {n} clips to {out} in {dt:.2f} s")
    return 0

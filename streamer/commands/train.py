"""``streamer train``: clips → one model file (primitives + one HMM/MFS per class).

The shipped default model ``configs/model-default.npz`` is made with::

    streamer synth-clips /tmp/sd/train --per-class 40 --performers 8 --noise-mm 2 --seed 0
    streamer train --clips /tmp/sd/train --out configs/model-default.npz

(defaults: clusters 10,10,7,7, feature set ``descriptor``, 5 states, λ = 3, connected decoder).
"""
from __future__ import annotations

import argparse
import sys
import time

from streamer.commands._common import Progress, add_split, warm_numba
from streamer.errors import ConfigError, SchemaError
from streamer.io.atomic import refuse_overwrite
from streamer.io.clips import expand_clip_paths
from streamer.io.splits import select_clips, split_from_args
from streamer.recognise.hmm_train import TOPOLOGIES, TrainParams
from streamer.recognise.model import save_model
from streamer.recognise.params import DECODERS, DecoderParams
from streamer.recognise.units import UnitParams

HELP = "train a recognition model (motion primitives + HMM/MFS per class) from clip files"


def _clusters(text: str) -> list[int]:
    try:
        v = [int(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 4 or min(v) < 1:
        raise argparse.ArgumentTypeError(f"--clusters {text!r}: need 4 positive integers LH,RH,LL,RL (e.g. 10,10,7,7)")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clips", nargs="+", required=True, metavar="PATH", help="clip files, directories or globs")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.npz)")
    p.add_argument("--clusters", type=_clusters, default=[10, 10, 7, 7],
                   help="primitives per limb LH,RH,LL,RL (default: the seed's best 10,10,7,7)")
    p.add_argument("--states", type=int, default=5, help="HMM states per class (default 5)")
    p.add_argument("--iters", type=int, default=50, help="max Baum-Welch iterations (default 50)")
    p.add_argument("--restarts", type=int, default=4, help="Baum-Welch random restarts (default 4)")
    p.add_argument("--topology", choices=TOPOLOGIES, default="left-right")
    p.add_argument("--lambda", dest="lam", type=int, default=3, help="sampling interval λ, frames (default 3)")
    p.add_argument("--fps", type=float, default=None, help="model frame rate (default: the first clip's)")
    p.add_argument("--decoder", choices=DECODERS, default="connected", help="default decoder stored in the model")
    p.add_argument("--feature-set", choices=("descriptor", "seed"), default="descriptor",
                   help="primitive features: + the kinematic segment descriptor (default) or the seed's "
                        "plane and [β1 f1 β2 f2] only")
    p.add_argument("--plane-fraction", type=float, default=None,
                   help="share of each limb's primitives given to plane clusters (default: per feature set)")
    p.add_argument("--seed", type=int, default=0)
    add_split(p)


def run(args: argparse.Namespace) -> int:
    from streamer.recognise.training import segment, train_model
    if args.states < 1 or args.iters < 0 or args.lam < 1:
        raise ConfigError(f"--states {args.states}, --iters {args.iters}, --lambda {args.lam} out of range",
                          "use --states ≥ 1, --iters ≥ 0, --lambda ≥ 1")
    paths = expand_clip_paths(args.clips)
    refuse_overwrite(args.out, paths)
    t0 = time.time()
    sel = select_clips(paths, split_from_args(args, "train"))
    clips = sel.clips
    if sel.not_selected:
        print(f"training on {len(clips)} clips of the split ({sel.not_selected} others left out)", file=sys.stderr)
    fps = float(args.fps or clips[0].fps)
    warm_numba(fps)
    seg = []
    with Progress("segmenting", len(clips), "clips") as bar:
        for c in clips:
            seg.append(segment(c, fps))
            bar.update()
    n_units = sum(len(s.truth) for s in seg)
    if n_units == 0:
        raise SchemaError("no labelled units in the clips", "clips need 'label' or 'segments'")
    params = TrainParams(n_states=args.states, topology=args.topology, n_iter=args.iters,
                         n_restarts=args.restarts, seed=args.seed)
    with Progress("training HMMs", None, "classes", every=1) as bar:
        model = train_model(seg, args.clusters, fps, units=UnitParams(lam=args.lam), params=params, seed=args.seed,
                            decoder=DecoderParams(decoder=args.decoder),
                            progress=lambda m: bar.update(note=m),
                            feature_set=args.feature_set, plane_fraction=args.plane_fraction)
    model.train_params["command"] = "streamer train " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else ""
    model.train_params["n_clips"] = len(clips)
    save_model(args.out, model)
    print(f"wrote {args.out}: {len(model.classes)} classes {', '.join(model.classes)}; {n_units} units from "
          f"{len(clips)} clips; primitives {model.primitives.n_labels().tolist()}; {time.time() - t0:.1f} s",
          file=sys.stderr)
    return 0

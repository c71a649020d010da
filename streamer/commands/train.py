"""``streamer train``: clips → one model file (primitives + one HMM/MFS per class).

The shipped models ``configs/model-default.npz`` (frames) and ``configs/model-descriptor.npz``
(segment-based) are made as :mod:`streamer.recognise.model` says (descriptor defaults: clusters
10,10,7,7, 5 states, λ = 3, connected decoder).

``--feature-set`` picks the recogniser: ``frames`` (the default: per-frame features, per-stream
LDA, multi-stream Gaussian HMMs with pooled variances and MMI, a background model from the
unlabelled frames of continuous clips; :mod:`streamer.recognise.frames`), or the discrete
segment-based HMM/MFS over motion primitives: ``descriptor`` (primitives from the plane, the
AR features and the kinematic segment descriptor) or ``seed`` (the seed's plane and
[β1 f1 β2 f2] only).

Clips of one action are refused (the model would label every movement as it), unless continuous
clips with unlabelled time give a frames model a background to tell it from: a detector of that
action (a warning says so).
"""
from __future__ import annotations

import argparse
import logging
import sys
import time

import numpy as np

from streamer.commands._common import Progress, add_split, warm_numba
from streamer.errors import ConfigError, SchemaError
from streamer.io.atomic import refuse_overwrite, refuse_unwritable
from streamer.io.clips import expand_clip_paths
from streamer.io.splits import select_clips, split_from_args
from streamer.recognise.hmm_train import TOPOLOGIES, TrainParams
from streamer.recognise.model import save_model
from streamer.recognise.params import DECODERS, DecoderParams
from streamer.recognise.units import UnitParams

HELP = "train a recognition model (multi-stream HMM per class) from clip files"
FEATURE_SETS = ("frames", "descriptor", "seed")
log = logging.getLogger(__name__)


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
    p.add_argument("--states", type=int, default=None, help="HMM states per class (default 16 frames, 5 otherwise)")
    p.add_argument("--iters", type=int, default=None, help="max Baum-Welch iterations (default frames 15, otherwise 50)")
    p.add_argument("--restarts", type=int, default=4, help="Baum-Welch random restarts (default 4)")
    p.add_argument("--topology", choices=TOPOLOGIES, default="left-right")
    p.add_argument("--lambda", dest="lam", type=int, default=3, help="sampling interval λ, frames (default 3)")
    p.add_argument("--fps", type=float, default=None, help="model frame rate (default: the first clip's)")
    p.add_argument("--decoder", choices=DECODERS, default="connected", help="default decoder stored in the model")
    p.add_argument("--feature-set", choices=FEATURE_SETS, default="frames",
                   help="frames (default): per-frame Gaussian multi-stream HMMs; descriptor / seed: the "
                        "discrete segment-based HMM/MFS, primitives with the kinematic segment descriptor "
                        "or the seed's plane and [β1 f1 β2 f2] only")
    p.add_argument("--mmi-iters", type=int, default=6, help="frames: MMI iterations (0 = maximum likelihood only)")
    p.add_argument("--lda-dims", type=int, default=10, help="frames: LDA dimensions per stream (default 10)")
    p.add_argument("--speed-tolerance", type=float, default=1.0, metavar="X",
                   help="frames: a class's chain still fits a performer X times faster than its 10th-percentile "
                        "training unit (default 1: no faster than that; docs/frames.md)")
    p.add_argument("--either-hand", action="store_true",
                   help="frames: score as recorded and mirrored (left ↔ right) — isolated clips the better per "
                        "class, streams over mirrored chain copies — left-handed performers of actions trained "
                        "right-handed (docs/frames.md)")
    p.add_argument("--proportions", choices=("training", "as-seen"), default=None,
                   help="frames: map every performer onto the training clips' median body proportions, each "
                        "bone to within ±10 %% (training, the default: children and adults alike) or use them "
                        "as seen (as-seen; docs/frames.md)")
    p.add_argument("--lag", type=int, default=None, help="decision lag of the connected decoder, observations "
                                                         "(default: frames 30 = the bound, otherwise 2)")
    p.add_argument("--repeats-one-unit", action="store_true",
                   help="decoder: a class re-entering itself directly goes on as one unit (a repeated wave)")
    p.add_argument("--merge-gap", type=int, default=0, metavar="OBS",
                   help="decoder: a unit of the last finalised class starting within OBS observations of "
                        "it is that action resumed, no new label (default 0 = off)")
    p.add_argument("--plane-fraction", type=float, default=None,
                   help="share of each limb's primitives given to plane clusters (default: per feature set)")
    p.add_argument("--seed", type=int, default=0)
    add_split(p)


def run(args: argparse.Namespace) -> int:
    from streamer.recognise.training import segment, train_model
    frames = args.feature_set == "frames"
    states = args.states if args.states is not None else (16 if frames else 5)
    args.iters = args.iters if args.iters is not None else (15 if frames else 50)
    if not (1 <= states <= 1000 and 0 <= args.iters <= 10_000 and args.lam >= 1 and 0 <= args.mmi_iters <= 1000
            and (args.lag is None or 0 <= args.lag <= 10_000) and 1 <= args.lda_dims <= 1000
            and 0 <= args.merge_gap <= 10_000 and 1 <= args.speed_tolerance <= 10):
        raise ConfigError(f"--states {states}, --iters {args.iters}, --lambda {args.lam}, --mmi-iters "
                          f"{args.mmi_iters}, --lag {args.lag}, --merge-gap {args.merge_gap} or --speed-tolerance "
                          f"{args.speed_tolerance} out of range",
                          "use --states 1…1000, --iters 0…10000, --lambda ≥ 1, --mmi-iters 0…1000, --lag 0…10000, "
                          "--lda-dims 1…1000, --merge-gap 0…10000, --speed-tolerance 1…10")
    if args.fps is not None and not 1 <= args.fps <= 1000:
        raise ConfigError(f"--fps {args.fps} out of range", "use a frame rate in 1…1000 Hz")
    paths = expand_clip_paths(args.clips)
    refuse_overwrite(args.out, paths)
    refuse_unwritable(args.out)                # before the training, not after it
    t0 = time.time()
    sel = select_clips(paths, split_from_args(args, "train"))
    clips = sel.clips
    if sel.not_selected:
        print(f"training on {len(clips)} clips of the split ({sel.not_selected} others left out)", file=sys.stderr)
    fps = float(args.fps or clips[0].fps)
    rates = sorted({float(c.fps) for c in clips})
    if args.fps is None and len(rates) > 1:
        log.warning("the clips' frame rates differ (%s fps): every clip is resampled to the first one's, %g fps "
                    "(--fps to choose the model's rate)", ", ".join(f"{r:g}" for r in rates), fps)
    _warn_case_twins(clips)
    if frames:
        return _run_frames(args, clips, fps, states, t0)
    if args.either_hand or args.proportions:
        flag = "--either-hand" if args.either_hand else "--proportions"
        raise ConfigError(f"{flag} needs a frames model", f"drop --feature-set or {flag}")
    _one_class(clips, frames=False)
    warm_numba(fps)
    seg = []
    with Progress("segmenting", len(clips), "clips") as bar:
        for c in clips:
            seg.append(segment(c, fps))
            bar.update()
    n_units = sum(len(s.truth) for s in seg)
    if n_units == 0:
        raise SchemaError("no labelled units in the clips", "clips need 'label' or 'segments'")
    params = TrainParams(n_states=states, topology=args.topology, n_iter=args.iters,
                         n_restarts=args.restarts, seed=args.seed)
    with Progress("training HMMs", None, "classes", every=1) as bar:
        model = train_model(seg, args.clusters, fps, units=UnitParams(lam=args.lam), params=params, seed=args.seed,
                            decoder=DecoderParams(decoder=args.decoder, **_decoder_args(args)),
                            progress=lambda m: bar.update(note=m),
                            feature_set=args.feature_set, plane_fraction=args.plane_fraction)
    model.train_params["command"] = "streamer train " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else ""
    model.train_params["n_clips"] = len(clips)
    save_model(args.out, model)
    print(f"wrote {args.out}: {len(model.classes)} classes {', '.join(model.classes)}; {n_units} units from "
          f"{len(clips)} clips at {fps:g} fps; primitives {model.primitives.n_labels().tolist()}; {time.time() - t0:.1f} s",
          file=sys.stderr)
    return 0


def _decoder_args(args) -> dict:
    """The decoder settings given on the command line (the rest keep their defaults)."""
    return {**({} if args.lag is None else {"lag": args.lag}), "repeats_one_unit": bool(args.repeats_one_unit),
            "merge_gap": int(args.merge_gap)}


def _warn_case_twins(clips) -> None:
    """Warn when class names differ only in case or spaces (``Walk``, ``walk ``): they train as
    separate classes, each with part of the units."""
    names = {c.label for c in clips if not c.is_continuous} | {x for c in clips if c.is_continuous
                                                             for x in c.segment_labels}
    groups: dict[str, list[str]] = {}
    for n in sorted(names):
        groups.setdefault(n.strip().casefold(), []).append(n)
    twins = [", ".join(map(repr, g)) for g in groups.values() if len(g) > 1]
    if twins:
        log.warning("class names differ only in case or spaces (%s): they train as separate classes — "
                    "rename them in the clips' source (import-clips --label / --pattern) to one name",
                    "; ".join(twins))


def _run_frames(args, clips, fps: float, states: int, t0: float) -> int:
    from streamer.recognise.frames.model import FRAMES_LAG
    from streamer.recognise.frames.recognizer import warm_up
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    if args.decoder != "connected":
        raise ConfigError(f"--decoder {args.decoder} needs a segment-based model",
                          "use --feature-set descriptor or seed with --decoder units")
    cls = _one_class(clips, frames=True)
    warm_up()
    params = FramesTrainParams(n_states=states, n_iter=args.iters, mmi_iters=args.mmi_iters, lda_dims=args.lda_dims,
                               speed=args.speed_tolerance, seed=args.seed, proportions=args.proportions != "as-seen")
    decoder = DecoderParams(**{"lag": FRAMES_LAG, "min_obs": 3, **_decoder_args(args)})
    with Progress("training frames HMMs", None, "steps", every=1) as bar:
        model = train_frames(clips, fps, params, decoder=decoder, progress=lambda m: bar.update(note=m))
    if cls and not model.has_background:          # unlabelled time too short for a background
        raise _one_class_error(cls, True)
    model.either_hand = bool(args.either_hand)
    model.train_params["command"] = "streamer train " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else ""
    model.train_params["n_clips"] = len(clips)
    save_model(args.out, model)
    print(f"wrote {args.out}: {len(model.classes)} classes {', '.join(model.classes)}; {len(clips)} clips; "
          f"frames model at {fps:g} fps, {states} states, {model.means.shape[2]} LDA dims, background "
          f"{'yes' if model.has_background else 'no (no unlabelled frames)'}"
          f"{'; either hand' if model.either_hand else ''}"
          f"{'; training proportions' if model.features.bones else ''}; {time.time() - t0:.1f} s",
          file=sys.stderr)
    return 0


def _unlabelled(clip) -> bool:
    """Whether a continuous clip has frames outside its labelled units (a background to learn)."""
    inside = np.zeros(len(clip.joints), bool)
    for a, b in clip.segments:
        inside[max(int(a), 0):max(int(b), 0)] = True
    return bool(clip.is_continuous and not inside.all())


def _one_class(clips, frames: bool) -> str | None:
    """The class, when the clips label one only; refused unless a frames model can learn a
    background from unlabelled time of continuous clips (then a detector of that class: a
    warning). Otherwise every movement would be labelled as that class."""
    classes = {c.label for c in clips if not c.is_continuous} | {x for c in clips if c.is_continuous
                                                                  for x in c.segment_labels}
    if len(classes) != 1:
        return None                       # several, or none (the trainers say so)
    (cls,) = classes
    if not (frames and any(_unlabelled(c) for c in clips if c.is_continuous)):
        raise _one_class_error(cls, frames)
    log.warning("the training clips hold one class only (%r): the model is a detector of it against the "
                "background learned from the continuous clips' unlabelled time", cls)
    return cls


def _one_class_error(cls: str, frames: bool) -> ConfigError:
    how = ("or add continuous clips with unlabelled time (a background: a detector of one action)" if frames else
           "or train a frames model (the default --feature-set) on continuous clips with unlabelled time")
    return ConfigError(f"the training clips hold one class only ({cls!r}) and nothing to tell it from: "
                       f"the model would label every movement {cls!r}", f"train on clips of two or more actions, {how}")

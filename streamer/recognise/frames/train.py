"""Training of the ``frames`` recogniser: clips → :class:`~streamer.recognise.frames.model.FramesModel`.

1. per-frame features of every clip from its first frame (:func:`clip_observations`: the same
   causal code as live), one observation every λ frames (``obs_hz``);
2. per class a left-to-right Gaussian HMM by Baum-Welch with per-state variances, whose mean
   variance is then tied across all classes and states (pooled) and the HMMs re-fitted with it
   (broad classes no longer win every odd sequence);
3. per stream, LDA to ``lda_dims`` dimensions with the (class, state) of each frame in the HMM
   alignment as target (background frames one more target), and 2. again in the projection;
4. MMI (extended Baum-Welch) refinement of the means;
5. the background: a Gaussian mixture (the tied variances) on the frames of continuous clips
   outside every labelled unit (rest and unlabelled motion), when there are any.
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, replace

import numpy as np

from streamer.errors import SchemaError
from streamer.io.clips import Clip, clip_units, resample
from streamer.recognise.frames.baumwelch import ClassHMM, fit_class, fit_mixture, pooled_variance
from streamer.recognise.frames.discriminative import mmi, stream_lda
from streamer.recognise.frames.features import FeatureParams, clip_features, observation_frames, stream_columns
from streamer.recognise.frames.model import DEFAULT_WEIGHTS, FRAMES_LAG, FramesModel
from streamer.recognise.frames.proportions import reference_bones
from streamer.recognise.params import DecoderParams

log = logging.getLogger(__name__)
PROPORTIONS_WINDOW_S = 12.0     # running-median window with reference proportions
PROPORTIONS_TOLERANCE = 0.1     # bones within ± 10 % of the reference are left as seen (docs/frames.md)


@dataclass(frozen=True)
class FramesTrainParams:
    """n_states per class; lda_dims per stream; n_iter Baum-Welch iterations; var_floor × the
    global variance; mmi_iters, kappa (posterior scale), tau (I-smoothing, frames), E (EBW
    constant) of MMI; bg_components of the background mixture; weights per stream; speed: how
    much faster than its 10th-percentile training unit a class's chain can still be traversed
    (:func:`class_states`); proportions: map every performer onto the training clips' median body
    proportions, each bone to within ± 10 % (:mod:`.proportions`; running medians over 12 s), else
    use them as seen."""

    n_states: int = 16
    lda_dims: int = 10
    n_iter: int = 15
    var_floor: float = 0.05
    mmi_iters: int = 6
    kappa: float = 0.002
    tau: float = 10.0
    E: float = 1.0
    bg_components: int = 16
    weights: tuple[float, ...] = DEFAULT_WEIGHTS
    speed: float = 1.0
    seed: int = 0
    proportions: bool = True

    def to_dict(self) -> dict:
        return {**asdict(self), "weights": list(self.weights)}


def clip_observations(clip: Clip, fps: float, fp: FeatureParams) -> tuple[np.ndarray, np.ndarray, int]:
    """(features of the observation frames (n, D), those frames (n,), frames at ``fps``)."""
    j = resample(clip.joints, clip.fps, fps)
    f = clip_features(j, fps, fp)
    frames = observation_frames(len(j), fp.windows(fps)[3])
    return f[frames], frames, len(j)


def training_data(clips: list[Clip], fps: float, fp: FeatureParams):
    """Observation sequences of every true unit by class, and the background observations."""
    seqs: dict[str, list[np.ndarray]] = {}
    bg = []
    for clip in clips:
        X, frames, n = clip_observations(clip, fps, fp)
        inside = np.zeros(len(frames), bool)
        for s, e, lab in clip_units(clip, fps, n):
            m = (frames >= s) & (frames < e)
            inside |= m
            if m.sum() >= 2:
                seqs.setdefault(lab, []).append(X[m])
        if clip.is_continuous:
            bg.append(X[~inside])
    return seqs, (np.concatenate(bg) if bg else np.zeros((0, X.shape[1] if clips else 0)))


def _fit_all(seqs, p: FramesTrainParams):
    """Per class: Baum-Welch with per-state variances (floored at ``var_floor`` × the class's
    own variance), then again with the variances pooled over every state of every class."""
    floor = {c: p.var_floor * (np.concatenate(s).var(0) + 1e-9) for c, s in seqs.items()}
    n = {c: class_states(s, p.n_states, p.speed) for c, s in seqs.items()}
    hmms = {c: fit_class(s, n[c][0], floor[c], n_iter=p.n_iter, skip=n[c][1]) for c, s in seqs.items()}
    pooled = pooled_variance(list(hmms.values()))
    return {c: fit_class(s, n[c][0], floor[c], pooled, n_iter=p.n_iter, skip=n[c][1]) for c, s in seqs.items()}, pooled


def class_states(seqs: list[np.ndarray], n_states: int, speed: float = 1.0) -> tuple[int, bool]:
    """(states, skips) of a class's chain: ``n_states`` states without skips, unless the 10th
    percentile of the class's sequence lengths divided by ``speed`` (a performer that much faster),
    p, is shorter (a chain without skips cannot produce a sequence shorter than itself): then a
    chain with one-state skips of up to 2p − 1 states (its shortest sequence is p observations),
    at least 3. Skips only where needed: they let a chain produce short spurious units (UTKinect
    validation: more insertions)."""
    p = float(np.percentile([len(x) for x in seqs], 10)) / speed
    if p >= n_states:
        return n_states, False
    return int(np.clip(2 * p - 1, 3, n_states)), True


def padded(h, N: int) -> ClassHMM:
    """``h`` as an N-state chain: unreachable states in front (the last state stays N − 1, where
    every class ends)."""
    k = N - h.n_states
    if k == 0:
        return h
    A = np.zeros((N, N))
    A[k:, k:] = h.transmat
    A[np.arange(k), np.arange(k)] = 1.0        # never entered
    pi = np.zeros(N)
    pi[k:] = h.startprob

    def pad(a):
        return np.concatenate([np.repeat(a[:1], k, 0), a])
    return ClassHMM(pad(h.means), pad(h.var), A, np.concatenate([np.zeros(k), h.exitprob]), pi)


def train_frames(clips: list[Clip], fps: float, params: FramesTrainParams | None = None,
                 features: FeatureParams | None = None, decoder: DecoderParams | None = None,
                 progress=None) -> FramesModel:
    """Fit a :class:`FramesModel` on labelled clips (single-action or continuous) at ``fps``."""
    p, fp = params or FramesTrainParams(), features or FeatureParams()
    say = progress or (lambda m: None)
    if p.proportions and not fp.bones:     # bone lengths need the longer window (docs/frames.md)
        fp = replace(fp, bones=reference_bones(clips), size_window_s=max(fp.size_window_s, PROPORTIONS_WINDOW_S),
                     bone_tolerance=PROPORTIONS_TOLERANCE)
    say("features")
    seqs, bg = training_data(clips, fps, fp)
    if not seqs:
        raise SchemaError("the training clips hold no labelled unit of ≥ 2 observations",
                          f"train on labelled clips longer than {2 / fp.obs_hz:.2f} s")
    classes = tuple(sorted(seqs))
    X = np.concatenate([x for c in classes for x in seqs[c]])
    say(f"Baum-Welch, {len(classes)} classes, {sum(map(len, seqs.values()))} units")
    hmms, _ = _fit_all(seqs, p)
    say("per-stream LDA")
    P = stream_lda(seqs, hmms, stream_columns(), p.lda_dims, extra=bg)
    seqs = {c: [x @ P for x in v] for c, v in seqs.items()}
    bg = bg @ P
    Z = X @ P
    say("Baum-Welch in the projection")
    hmms, pooled = _fit_all(seqs, p)
    widths = [int((np.abs(P[cols]).sum(0) > 0).sum()) for cols in stream_columns()]
    stream_of = np.repeat(np.arange(len(widths)), widths)
    weights = np.asarray(p.weights, np.float64)
    if p.mmi_iters:
        say(f"MMI, {p.mmi_iters} iterations")
        mmi(seqs, hmms, pooled, stream_of, weights, p.mmi_iters, p.kappa, p.tau, p.E)
    if len(bg) >= p.bg_components:
        bg_means, bg_logw = fit_mixture(bg, p.bg_components, pooled, seed=p.seed)
    else:
        bg_means, bg_logw = np.zeros((0, Z.shape[1])), np.zeros(0)
    hs = [padded(hmms[c], p.n_states) for c in classes]
    return FramesModel(classes=classes, fps=float(fps), proj=P, stream_of=stream_of, weights=weights,
                       means=np.stack([h.means for h in hs]), var=pooled,
                       startprob=np.stack([h.startprob for h in hs]), transmat=np.stack([h.transmat for h in hs]),
                       exitprob=np.stack([h.exitprob for h in hs]), bg_means=bg_means, bg_logw=bg_logw,
                       features=fp, decoder=decoder or DecoderParams(lag=FRAMES_LAG, min_obs=3),
                       train_params={**p.to_dict(), "feature_set": "frames", "n_bg_obs": int(len(bg))})

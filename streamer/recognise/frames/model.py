"""The trained parameters of a ``frames`` recogniser and their (de)serialisation as arrays.

Stored in the same ``.npz`` model file as the discrete recogniser (:mod:`streamer.recognise.model`
writes the container, the format version and the metadata; this module the ``frames_*`` arrays).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from streamer.recognise.frames.features import N_FEATURES, STREAMS, FeatureParams
from streamer.recognise.frames.kernels import emission_weights, gauss_logb_batch
from streamer.recognise.params import DecoderParams
from streamer.skeleton import JOINT_NAMES

#: default stream weights (hands counted twice: validated on MSR/HDM05 training folds)
DEFAULT_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 2.0)
#: default decision-lag bound of the frames decoder, observations (2 s at 15 Hz; decisions come as
#: soon as the surviving Viterbi paths agree, usually much earlier)
FRAMES_LAG = 30
ARRAYS = ("proj", "stream_of", "weights", "means", "var", "startprob", "transmat", "exitprob",
          "bg_means", "bg_logw")


@dataclass
class FramesModel:
    """Per-stream LDA projection + one left-to-right Gaussian HMM per class (+ background).

    proj (N_FEATURES, Dz): block-diagonal, z = f @ proj (per-stream LDA); stream_of (Dz,) int;
    weights (S,) stream weights; means (C, N, Dz); var (Dz,) tied variances; startprob (C, N);
    transmat (C, N, N) and exitprob (C, N) (each row of transmat plus its exit sums to 1);
    bg_means (B, Dz), bg_logw (B,): the background (rest / unlabelled motion) mixture, B = 0
    when none was learnt; bg_exit: probability per observation of leaving the background;
    either_hand: scored as recorded and mirrored (left ↔ right): isolated clips the better of the
    two per class (:func:`~streamer.recognise.frames.recognizer.classify`), streams over a mirrored
    copy of every class chain (:mod:`~streamer.recognise.frames.decoder`).
    """

    classes: tuple[str, ...]
    fps: float
    proj: np.ndarray
    stream_of: np.ndarray
    weights: np.ndarray
    means: np.ndarray
    var: np.ndarray
    startprob: np.ndarray
    transmat: np.ndarray
    exitprob: np.ndarray
    bg_means: np.ndarray
    bg_logw: np.ndarray
    bg_exit: float = 0.05
    either_hand: bool = False
    features: FeatureParams = field(default_factory=FeatureParams)
    decoder: DecoderParams = field(default_factory=lambda: DecoderParams(lag=FRAMES_LAG, min_obs=3))
    train_params: dict = field(default_factory=dict)
    joint_names: tuple[str, ...] = JOINT_NAMES
    feature_set: str = "frames"

    def __post_init__(self) -> None:
        C, N, Dz = self.means.shape
        if len(self.classes) != C or self.proj.shape != (N_FEATURES, Dz) or self.var.shape != (Dz,) \
                or self.stream_of.shape != (Dz,) or self.weights.shape != (len(STREAMS),) \
                or self.startprob.shape != (C, N) or self.transmat.shape != (C, N, N) \
                or self.exitprob.shape != (C, N) or self.bg_means.shape[1:] != (Dz,) \
                or self.bg_logw.shape != self.bg_means.shape[:1]:
            raise ValueError("frames model arrays have inconsistent shapes")
        rows = self.transmat.sum(2) + self.exitprob
        if not (np.all(np.isfinite(self.means)) and np.all(self.var > 0) and np.allclose(rows, 1, atol=1e-6)):
            raise ValueError("frames model: non-finite means, non-positive variances or transition rows "
                             "that do not sum to 1")
        with np.errstate(divide="ignore"):
            self.log_start, self.log_trans = np.log(self.startprob), np.log(self.transmat)
            self.log_end = np.log(self.exitprob)
        self.wiv, self.c = emission_weights(self.var, self.stream_of, self.weights)
        self.flat_means = np.ascontiguousarray(self.means.reshape(C * N, Dz))

    @property
    def n_states(self) -> int:
        return int(self.means.shape[1])

    @property
    def lam(self) -> int:
        """Observation interval in frames (model fps / obs_hz)."""
        return self.features.windows(self.fps)[3]

    def state_logb(self, Z: np.ndarray) -> np.ndarray:
        """Stream-weighted log b of every class state for observations Z (n, Dz) → (n, C, N)."""
        C, N, _ = self.means.shape
        lb = np.empty((len(Z), C * N))
        gauss_logb_batch(np.ascontiguousarray(Z), self.flat_means, self.wiv, self.c, lb)
        return lb.reshape(len(Z), C, N)

    @property
    def has_background(self) -> bool:
        return len(self.bg_logw) > 0

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {f"frames_{k}": np.asarray(getattr(self, k)) for k in ARRAYS}

    def meta(self) -> dict:
        return {"features": self.features.to_dict(), "bg_exit": float(self.bg_exit),
                "either_hand": bool(self.either_hand)}

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict, classes, fps, decoder, train_params, joint_names) -> FramesModel:
        a = {k: np.asarray(arrays[f"frames_{k}"], np.int64 if k == "stream_of" else np.float64) for k in ARRAYS}
        fm = meta.get("frames", {})
        return cls(classes=tuple(classes), fps=float(fps), **a, bg_exit=float(fm.get("bg_exit", 0.05)),
                   either_hand=bool(fm.get("either_hand", False)),
                   features=FeatureParams.from_dict(dict(fm.get("features", {}))), decoder=decoder,
                   train_params=train_params, joint_names=tuple(joint_names))

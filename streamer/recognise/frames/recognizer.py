"""The ``frames`` recogniser: skeletons in, ActionLabels out (the design's HMM/MFS recogniser
with continuous multi-stream emissions).

Per frame, :class:`~streamer.recognise.frames.features.FrameFeatures`; every λ frames one
observation z = f · P (per-stream LDA). Two uses:

* **isolated clips** (:func:`classify`): the forward log-likelihood of the whole clip under
  every class HMM (ending in its last state) between two filler states, so idling or other
  motion before and after the action costs nothing (:mod:`~streamer.recognise.frames.filler`),
  and, if asked (``trim``), the still frames at either end not scored
  (:mod:`~streamer.recognise.frames.endpoints`),
  label = argmax;
* **streams** (:class:`FramesRecognizer`, live and continuous clips): the
  :class:`~streamer.recognise.decoders.ConnectedDecoder` strategy over a grammar HMM of every
  class's states plus one background state (a Gaussian mixture learnt from unlabelled/idle
  frames), with a uniform class grammar: a class exits from its last state (trained exit
  probability) into the first state of any class or the background with equal weight; the
  background stays with 1 − ``bg_exit`` and leaves into any class with equal weight. One
  Viterbi step per observation; a step is committed as soon as every surviving path (within
  ``BEAM`` of the best) agrees on it — the decision full Viterbi would take — and at the
  latest ``lag`` observations later (the bound on the decision lag). A unit = a run of one
  class's committed states; the incremental forward algorithm scores the open unit under
  every class (provisional labels with posteriors as it grows); its final label is published
  when the committed path enters the class's last state (``early_final``). A unit whose path
  never reached its last state (an abandoned start) gets no label (``incomplete_units``).
  The decoder is :mod:`~streamer.recognise.frames.decoder`.

A model trained ``either_hand`` is scored both ways in either use: an isolated clip as recorded
and mirrored (the better per class), a stream over chain copies fed the mirror image's features
as well, so a left-handed performance of an action trained right-handed keeps its class live.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from streamer.errors import ModelError, SchemaError
from streamer.messages import ActionLabel
from streamer.recognise.frames.decoder import FramesDecoder
from streamer.recognise.frames.endpoints import StillEnds, action_span
from streamer.recognise.frames.features import FrameFeatures, clip_features, joints_array, observation_frames
from streamer.recognise.frames.filler import filler_loglik
from streamer.recognise.frames.kernels import forward_loglik
from streamer.recognise.frames.kernels import warm_up as kernels_warm_up
from streamer.recognise.frames.model import FramesModel
from streamer.recognise.grammar import predecessors, viterbi_step_sparse
from streamer.recognise.labels import settled
from streamer.recognise.params import DecoderParams
from streamer.skeleton import N_JOINTS, mirrored

#: a frame more than this many seconds after the last one starts a new stream
MAX_JUMP_S = 10.0
#: a clip's span between its still ends is scored if it holds this many observations, else the whole clip
MIN_SPAN_OBS = 3


def observations(model: FramesModel, joints: np.ndarray, span: tuple[int, int] | None = None) -> np.ndarray:
    """Projected observations z (n, Dz) of a clip at the model's fps, from a fresh stream; with
    ``span`` (frames [a, b)) those inside it only, if there are ``MIN_SPAN_OBS`` (the features
    are computed over the whole clip either way: their running medians see all of it)."""
    f = clip_features(joints, model.fps, model.features)
    frames = observation_frames(len(f), model.lam)
    if span is not None:
        inside = frames[(frames >= span[0]) & (frames < span[1])]
        frames = inside if len(inside) >= MIN_SPAN_OBS else frames
    return f[frames] @ model.proj


def class_loglik(model: FramesModel, Z: np.ndarray) -> np.ndarray:
    """log P(z_1..z_n | λ_c) per class (C,), stream-weighted; a sequence shorter than the
    left-to-right chain is scored without the end constraint (else every class is −inf)."""
    out = np.full(len(model.classes), -np.inf)
    if len(Z) == 0:
        return out
    lb = model.state_logb(Z)
    forward_loglik(lb, model.log_trans, model.log_start, model.log_end, out)
    if not np.isfinite(out).any():
        forward_loglik(lb, model.log_trans, model.log_start, np.zeros_like(model.log_end), out)
    return out


def classify(model: FramesModel, joints: np.ndarray, filler: bool = True,
             either_hand: bool | None = None, trim: bool = False) -> tuple[str, np.ndarray]:
    """Label of an isolated clip (joints (T, 16, 3) at the model's fps) and its (C,) log-likelihoods;
    ``filler``: the class chains between filler states (an untrimmed clip), else the chains alone
    (a clip shorter than the chains falls back to :func:`class_loglik`); ``either_hand`` (default:
    the model's): per class the better of the clip and its mirror image, so a left-handed
    performance of an action trained right-handed keeps its class; ``trim``: the still frames at
    either end are not scored (:func:`~streamer.recognise.frames.endpoints.action_span`)."""
    span = action_span(joints, model.fps) if trim else None
    ll = _clip_loglik(model, joints, filler, span)
    if model.either_hand if either_hand is None else either_hand:
        ll = np.maximum(ll, _clip_loglik(model, mirrored(joints), filler, span))
    return model.classes[int(np.argmax(ll))], ll


def _clip_loglik(model: FramesModel, joints: np.ndarray, filler: bool, span: tuple[int, int] | None) -> np.ndarray:
    Z = observations(model, joints, span)
    ll = filler_loglik(model, Z) if filler else np.full(len(model.classes), -np.inf)
    if not np.isfinite(ll).any():
        ll = class_loglik(model, Z)
    return ll


def _integer(v, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer):
        raise SchemaError(f"FramesRecognizer.update: {what} must be an integer, got {v!r}",
                          "pass the frame's index in the stream and its capture time in ns")
    return int(v)


class FramesRecognizer:
    """``update(joints, frame, stamp_ns) -> [ActionLabel]``, ``flush()``, ``reset()``.

    ``joints`` (16, 3) metres (NaN = missing) at the model's fps, ``frame`` its index in the
    stream. A frame index that goes back, or jumps more than :data:`MAX_JUMP_S` ahead, starts a
    new stream (the open unit is closed; counted ``frame_restart`` / ``frame_jumps``); frames
    skipped upstream (``frame_gaps``) are interpolated between their neighbours
    (``interpolated_frames``; a joint missing in either is missing). ``stats``: the node's counter.
    """

    def __init__(self, model: FramesModel, params: DecoderParams | None = None, *, provisional: bool = True,
                 stats: Counter | None = None, **overrides):
        if not isinstance(model, FramesModel):
            raise ModelError(f"FramesRecognizer takes a frames model, got {type(model).__name__}",
                             "recognise a segment-based model (configs/model-descriptor.npz) with "
                             "streamer.recognise.recognizer.Recognizer, fed the segment node's LimbSegments")
        self.model = model
        self.params = (params or model.decoder).with_overrides(**overrides)
        self.stats = stats if stats is not None else Counter()
        self.dec = FramesDecoder(model, self.params, provisional, self.stats)
        self.feat = FrameFeatures(model.fps, model.features)
        # either hand: the mirror image's features too (the decoder's mirrored chain copies)
        self.feat_m = FrameFeatures(model.fps, model.features) if model.either_hand else None
        self.lam = model.lam
        self.max_jump = max(1, int(MAX_JUMP_S * model.fps))
        self.ends = StillEnds(model.fps) if self.params.trim_still_ends else None
        self.reset()

    @property
    def decoder(self) -> str:
        return "connected"

    def reset(self) -> None:
        self.dec.reset()
        self.feat.reset()
        if self.feat_m is not None:
            self.feat_m.reset()
        if self.ends is not None:
            self.ends.reset()
        self.last_frame: int | None = None

    def update(self, joints: np.ndarray, frame: int, stamp_ns: int = 0) -> list[ActionLabel]:
        out: list[ActionLabel] = []
        j = joints_array(joints, (N_JOINTS, 3), "FramesRecognizer.update")
        frame, stamp_ns = _integer(frame, "frame"), _integer(stamp_ns, "stamp_ns")
        if self.last_frame is not None:
            step = frame - self.last_frame
            if step <= 0 or step > self.max_jump:
                self.stats["frame_restart" if step <= 0 else "frame_jumps"] += 1
                out = self.flush()
                index = self.dec.unit_index
                self.reset()
                self.dec.unit_index = index       # unit indices keep increasing
            elif step > 1:                        # frames lost upstream: interpolate them (causal: the
                self.stats["frame_gaps"] += 1     # new frame is here), so the time base stays true
                self.stats["interpolated_frames"] += step - 1
                f0, s0, j0 = self.last_frame, self.last_stamp, self.last_joints   # _frame moves them on
                per = (int(stamp_ns) - s0) / step
                for k in range(1, step):
                    w = k / step
                    out += self._frame((1 - w) * j0 + w * j, f0 + k, int(s0 + k * per))
        return out + self._frame(j, frame, int(stamp_ns))

    def _frame(self, j: np.ndarray, frame: int, stamp_ns: int) -> list[ActionLabel]:
        self.last_frame, self.last_stamp, self.last_joints = frame, stamp_ns, j
        z = self.feat.update(j)
        zm = None if self.feat_m is None else self.feat_m.update(mirrored(j))
        self.dec.ref, self.dec.stamp = (frame, stamp_ns), stamp_ns
        if self.ends is not None:
            self.ends.add(frame, j)
        if self.feat.n_frames % self.lam == 0:
            P = self.model.proj
            return self._trimmed(self.dec.obs(frame - self.lam + 1,
                                              z @ P if zm is None else np.concatenate([z @ P, zm @ P])))
        return []

    def _trimmed(self, labels: list[ActionLabel]) -> list[ActionLabel]:
        """The decoder's labels, final ones without their still ends (``trim_still_ends``)."""
        if self.ends is None:
            return labels
        out = [t for t in map(self.ends.trim, labels) if t is not None]
        if len(out) < len(labels):        # revisions whose trimmed extent was out already: not published
            self.stats["revised_labels"] -= len(labels) - len(out)
            self.stats["unchanged_revisions"] += len(labels) - len(out)
        return out

    def flush(self) -> list[ActionLabel]:
        return self._trimmed(self.dec.flush())


def recognise_stream(model: FramesModel, joints: np.ndarray, decoder_overrides: dict | None = None,
                     provisional: bool = False) -> list[ActionLabel]:
    """Labels of a whole recording (T, 16, 3) at the model's fps, replayed frame by frame
    (stamp = frame time): every record with ``provisional``, else the final labels with their
    revisions applied (:func:`streamer.recognise.labels.settled`)."""
    rec = FramesRecognizer(model, provisional=provisional, **(decoder_overrides or {}))
    out: list[ActionLabel] = []
    for t, j in enumerate(joints):
        out += rec.update(j, t, int(t * 1e9 / model.fps))
    out += rec.flush()
    return out if provisional else settled(out)


def warm_up(model: FramesModel | None = None) -> None:
    """Compile/load every kernel of the frames recogniser (a node's open())."""
    kernels_warm_up()
    FrameFeatures(30.0).batch(np.zeros((3, 16, 3)))
    d = np.zeros(3)
    viterbi_step_sparse(d, *predecessors(np.zeros((3, 3))), np.zeros(3), np.zeros(3), True, np.zeros(3, np.int64))
    if model is not None:
        rec = FramesRecognizer(model, provisional=True)
        for t in range(3 * model.lam):
            rec.update(np.zeros((16, 3)), t, 0)
        rec.flush()

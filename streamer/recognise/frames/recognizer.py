"""The ``frames`` recogniser: skeletons in, ActionLabels out (the design's HMM/MFS recogniser
with continuous multi-stream emissions).

Per frame, :class:`~streamer.recognise.frames.features.FrameFeatures`; every λ frames one
observation z = f · P (per-stream LDA). Two uses:

* **isolated clips** (:func:`classify`): the forward log-likelihood of the whole clip under
  every class HMM (ending in its last state) between two filler states, so idling or other
  motion before and after the action costs nothing (:mod:`~streamer.recognise.frames.filler`),
  label = argmax;
* **streams** (:class:`FramesRecognizer`, live and continuous clips): the
  :class:`~streamer.recognise.decoders.ConnectedDecoder` strategy over a grammar HMM of every
  class's states plus one background state (a Gaussian mixture learnt from unlabelled/idle
  frames), with a uniform class grammar: a class exits from its last state (trained exit
  probability) into the first state of any class or the background with equal weight; the
  background stays with 1 − ``bg_exit`` and leaves into any class with equal weight. One
  Viterbi step per observation; a step is committed as soon as every surviving path (within
  :data:`BEAM` of the best) agrees on it — the decision full Viterbi would take — and at the
  latest ``lag`` observations later (the bound on the decision lag). A unit = a run of one
  class's committed states; the incremental forward algorithm scores the open unit under
  every class (provisional labels with posteriors as it grows); its final label is published
  when the committed path enters the class's last state (``early_final``). A unit whose path
  never reached its last state (an abandoned start) gets no label (``incomplete_units``).
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from streamer.messages import ActionLabel
from streamer.recognise.decoders import ConnectedDecoder
from streamer.recognise.frames.features import FrameFeatures, clip_features, observation_frames
from streamer.recognise.frames.filler import filler_loglik
from streamer.recognise.frames.kernels import finish, forward_loglik, forward_step, gauss_logb, mixture_logb
from streamer.recognise.frames.kernels import warm_up as kernels_warm_up
from streamer.recognise.frames.model import FramesModel
from streamer.recognise.grammar import viterbi_step
from streamer.recognise.params import DecoderParams
from streamer.skeleton import mirrored

#: survivors of the Viterbi search: states within this many nats of the best
BEAM = 200.0
#: a frame more than this many seconds after the last one starts a new stream
MAX_JUMP_S = 10.0


def observations(model: FramesModel, joints: np.ndarray) -> np.ndarray:
    """Projected observations z (n, Dz) of a clip at the model's fps, from a fresh stream."""
    f = clip_features(joints, model.fps, model.features)
    return f[observation_frames(len(f), model.lam)] @ model.proj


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
             either_hand: bool | None = None) -> tuple[str, np.ndarray]:
    """Label of an isolated clip (joints (T, 16, 3) at the model's fps) and its (C,) log-likelihoods;
    ``filler``: the class chains between filler states (an untrimmed clip), else the chains alone
    (a clip shorter than the chains falls back to :func:`class_loglik`); ``either_hand`` (default:
    the model's): per class the better of the clip and its mirror image, so a left-handed
    performance of an action trained right-handed keeps its class."""
    ll = _clip_loglik(model, joints, filler)
    if model.either_hand if either_hand is None else either_hand:
        ll = np.maximum(ll, _clip_loglik(model, mirrored(joints), filler))
    return model.classes[int(np.argmax(ll))], ll


def _clip_loglik(model: FramesModel, joints: np.ndarray, filler: bool) -> np.ndarray:
    Z = observations(model, joints)
    ll = filler_loglik(model, Z) if filler else np.full(len(model.classes), -np.inf)
    if not np.isfinite(ll).any():
        ll = class_loglik(model, Z)
    return ll


class FramesForward:
    """Incremental forward algorithm of every class over one unit (``update(z) -> (C,)``
    log-likelihoods of the prefix, ``reset()``): the provisional labels' posteriors."""

    def __init__(self, model: FramesModel):
        self.m = model
        C, N, _ = model.means.shape
        self.alpha = np.zeros((C, N))
        self.logb = np.zeros(C * N)
        self.loglik = np.zeros(C)
        self.t = 0

    def reset(self) -> None:
        self.alpha[:] = 0.0
        self.loglik[:] = 0.0
        self.t = 0

    def update(self, z: np.ndarray) -> np.ndarray:
        m = self.m
        gauss_logb(z, m.flat_means, m.wiv, m.c, self.logb)
        forward_step(self.alpha, m.log_trans, m.log_start, self.logb.reshape(self.alpha.shape), self.t == 0)
        finish(self.alpha, np.zeros_like(m.log_end), self.loglik)     # the unit may go on: no end constraint
        self.t += 1
        return self.loglik.copy()


def super_emissions(m: FramesModel, n: int, tmp: np.ndarray, z: np.ndarray, out: np.ndarray) -> None:
    """log b of the n class states and the background state (if any) → out."""
    gauss_logb(z, m.flat_means, m.wiv, m.c, out[:n])
    if len(out) > n:
        out[n] = mixture_logb(z, m.bg_means, m.bg_logw, m.wiv, m.c, tmp)


class FramesDecoder(ConnectedDecoder):
    """:class:`ConnectedDecoder` over the Gaussian class HMMs + the background state."""

    def forward_state(self):
        return FramesForward(self.model)

    def grammar(self):
        m = self.model
        C, N, _ = m.means.shape
        B = 1 if m.has_background else 0
        M = C * N + B
        self.n_states = N
        entry = np.zeros(M)
        first = np.arange(C) * N + np.argmax(m.startprob, 1)               # each class's first state
        entry[first] = np.exp(-float(self.p.switch_penalty))               # uniform class grammar
        if B:
            entry[C * N] = 1.0
        entry /= entry.sum()
        A = np.zeros((M, M))
        exits = np.zeros(M)
        for c in range(C):
            sl = slice(c * N, (c + 1) * N)
            A[sl, sl] = m.transmat[c]
            A[sl] += m.exitprob[c][:, None] * entry[None]
            exits[sl] = m.exitprob[c]
        if B:
            A[C * N, C * N] = 1.0 - m.bg_exit
            A[C * N, first] = m.bg_exit / C
            exits[C * N] = 1.0
        A /= A.sum(1, keepdims=True)
        self._tmp = np.zeros(max(1, len(m.bg_logw)))
        with np.errstate(divide="ignore"):
            return np.log(entry), np.log(A), np.log(np.maximum(exits, 1e-12))

    def restart(self) -> None:
        super().restart()
        self.complete = False         # the open unit's committed path reached its last state

    def obs(self, t: int, z: np.ndarray) -> list[ActionLabel]:
        """One observation: a Viterbi step, then commit every buffered step on which all
        surviving paths (within ``BEAM`` of the best) agree — exact Viterbi decisions — and
        any step older than ``lag`` observations (the bound on the decision lag)."""
        self.viterbi(t, z)
        out: list[ActionLabel] = []
        while self.backs and (len(self.backs) > self.p.lag or self._converged()):
            out += self.decide()
        return out

    def _converged(self) -> bool:
        """Whether every surviving state traces back to one state at the oldest buffered step."""
        if len(self.backs) < 2:
            return False
        idx = np.flatnonzero(self.delta > np.max(self.delta) - BEAM)
        for _, _, back in reversed(list(self.backs)[1:]):
            idx = np.unique(back[idx])
            if len(idx) == 1:
                return True
        return False

    def close(self, end: int) -> list[ActionLabel]:
        """Close the open unit: a final label only if its decided path reached the class's last
        state (a complete action); an abandoned one is counted ``incomplete_units``."""
        if not self.finalised and self.unit_start is not None and not self.complete and self.fs.t > 0:
            self.stats["incomplete_units"] += 1
            self.fs.reset()
            self.unit_start = None
            return []
        self.complete = False
        return super().close(end)

    def emissions(self, z: np.ndarray, out: np.ndarray) -> None:
        super_emissions(self.model, self.n_class_states, self._tmp, z, out)

    def decide(self, final_flush: bool = False, end_state: int | None = None) -> list[ActionLabel]:
        """Commit the oldest buffered step (as :class:`ConnectedDecoder`); note whether the open
        unit reached its class's last state."""
        out = super().decide(final_flush, end_state)
        N = self.n_states
        if 0 <= self.decided < self.n_class_states and self.decided % N == N - 1:
            self.complete = True
        return out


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
        self.model = model
        self.params = (params or model.decoder).with_overrides(**overrides)
        self.stats = stats if stats is not None else Counter()
        self.dec = FramesDecoder(model, self.params, provisional, self.stats)
        self.feat = FrameFeatures(model.fps, model.features)
        self.lam = model.lam
        self.max_jump = max(1, int(MAX_JUMP_S * model.fps))
        self.reset()

    @property
    def decoder(self) -> str:
        return "connected"

    def reset(self) -> None:
        self.dec.reset()
        self.feat.reset()
        self.last_frame: int | None = None

    def update(self, joints: np.ndarray, frame: int, stamp_ns: int = 0) -> list[ActionLabel]:
        out: list[ActionLabel] = []
        frame = int(frame)
        j = np.asarray(joints, np.float64).reshape(16, 3)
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
                per = (int(stamp_ns) - self.last_stamp) / step
                for k in range(1, step):
                    w = k / step
                    out += self._frame((1 - w) * self.last_joints + w * j, self.last_frame + k,
                                       int(self.last_stamp + k * per))
        return out + self._frame(j, frame, int(stamp_ns))

    def _frame(self, j: np.ndarray, frame: int, stamp_ns: int) -> list[ActionLabel]:
        self.last_frame, self.last_stamp, self.last_joints = frame, stamp_ns, j
        z = self.feat.update(j)
        self.dec.ref, self.dec.stamp = (frame, stamp_ns), stamp_ns
        if self.feat.n_frames % self.lam == 0:
            return self.dec.obs(frame - self.lam + 1, z @ self.model.proj)
        return []

    def flush(self) -> list[ActionLabel]:
        return self.dec.flush()


def recognise_stream(model: FramesModel, joints: np.ndarray, decoder_overrides: dict | None = None,
                     provisional: bool = False) -> list[ActionLabel]:
    """Labels of a whole recording (T, 16, 3) at the model's fps, replayed frame by frame
    (stamp = frame time); final labels only unless ``provisional``."""
    rec = FramesRecognizer(model, provisional=provisional, **(decoder_overrides or {}))
    out: list[ActionLabel] = []
    for t, j in enumerate(joints):
        out += rec.update(j, t, int(t * 1e9 / model.fps))
    out += rec.flush()
    return out if provisional else [lab for lab in out if lab.final]


def warm_up(model: FramesModel | None = None) -> None:
    """Compile/load every kernel of the frames recogniser (a node's open())."""
    kernels_warm_up()
    FrameFeatures(30.0).batch(np.zeros((3, 16, 3)))
    d = np.zeros(3)
    viterbi_step(d, np.zeros((3, 3)), np.zeros(3), np.zeros(3), True, np.zeros(3, np.int64))
    if model is not None:
        rec = FramesRecognizer(model, provisional=True)
        for t in range(3 * model.lam):
            rec.update(np.zeros((16, 3)), t, 0)
        rec.flush()

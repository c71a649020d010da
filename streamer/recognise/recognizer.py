"""Online action recogniser: LimbSegments in, ActionLabels out (seed §3.4, made online).

Two decoders share the observation stream of :class:`streamer.recognise.units.UnitTracker`:

``units`` — the seed's method: a body action unit closes where the limbs' primitive ends
coincide; every class's forward variables advance by one step per observation
(:class:`streamer.recognise.hmm.ForwardState`), a provisional label (argmax, softmax posterior) is
published as the unit grows and a final one when it closes.

``connected`` — our improvement for continuous streams: the class HMMs are joined into one
"grammar" HMM (from each state of class c, with its trained exit probability, into the entry
states of any class, including c itself) and decoded online by fixed-lag Viterbi, so the
class models themselves decide where units begin and end. A unit = a maximal run of
decided states of one class entered once; its posterior is the softmax of the per-class
forward log-likelihoods of the unit's observations. With ``early_final`` the final label is
published as soon as the decided path enters the last state of its class (the class of the
unit can no longer change; its end_frame is then the decision frame, the unit's remaining
observations get no further label) instead of when the next unit begins.

``rest_final`` (both decoders; the default model's setting): when the segmenter reports every
limb at rest (provisional segments, :class:`streamer.recognise.units.UnitTracker` "rest" events) for
``rest_obs`` observations, the open unit is over: the buffered Viterbi steps are decided along
the best path that ends a unit there (state exit probabilities), its final label is published
at once, and the rest itself is no unit (the decoder restarts at the next moving observation).
Units with fewer than ``min_obs`` observations (fragments at boundaries) get no final label.
Measured on rendered sessions (pose output, other seeds than tools/eval_live.py): final-label
latency median 10 frames after the unit's end instead of 42, unit accuracy unchanged.
"""
from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from streamer.messages import ActionLabel, LimbSegment
from streamer.recognise.grammar import connected_hmm, log_emissions, viterbi_step
from streamer.recognise.hmm import ForwardState, softmax
from streamer.recognise.model import Model
from streamer.recognise.units import UnitTracker
from streamer.skeleton import LIMB_INDEX

DECODERS = ("connected", "units")


class Recognizer:
    """``update(segment) -> [ActionLabel]``, ``flush() -> [ActionLabel]``, ``reset()``."""

    def __init__(self, model: Model, decoder: str | None = None, lag: int | None = None,
                 switch_penalty: float | None = None, provisional: bool = True, exit_last: int | None = None,
                 early_final: bool | None = None, rest_final: bool | None = None,
                 rest_obs: int | None = None):
        self.model = model
        self.decoder = decoder or model.decoder.get("decoder", "connected")
        if self.decoder not in DECODERS:
            raise ValueError(f"decoder {self.decoder!r} not in {DECODERS}")
        self.lag = int(model.decoder.get("lag", 6) if lag is None else lag)
        exit_last = int(model.decoder.get("exit_last", 0) if exit_last is None else exit_last)
        pen = model.decoder.get("switch_penalty", 0.0) if switch_penalty is None else switch_penalty
        self.provisional = provisional
        self.early_final = bool(model.decoder.get("early_final", False) if early_final is None else early_final)
        self.rest_final = bool(model.decoder.get("rest_final", False) if rest_final is None else rest_final)
        self.min_obs = max(1, int(model.decoder.get("min_obs", 1)))   # shorter units get no final label
        self.rest_obs = int(model.decoder.get("rest_obs", 2) if rest_obs is None else rest_obs)
        self.bank = model.bank()
        self.classes = tuple(model.classes)
        self.fs = ForwardState(self.bank)
        self.log_start, self.log_trans = connected_hmm(model, float(pen), exit_last)
        self.n_states = self.bank.startprob.shape[1]
        N = self.n_states
        ex = np.concatenate([h.exitprob if h.exitprob is not None else np.full(N, 1.0 / N) for h in model.hmms])
        with np.errstate(divide="ignore"):
            self.log_exit = np.log(np.maximum(ex, 1e-12))    # (M,) log P(unit ends | state)
        self.reset()

    def reset(self) -> None:
        self.tracker = UnitTracker(dataclasses.replace(self.model.units))
        self.fs.reset()
        self.unit_index = 0
        self.unit_start: int | None = None
        self.last_t = 0
        self.ref = (0, 0)          # (frame, ns) of the latest segment end, for frame → ns
        self.stamp = 0
        M = self.log_start.shape[0]
        self.delta = np.zeros(M)
        self.logb = np.zeros(M)
        self.backs: deque = deque()   # (t, obs, back (M,)) of the last lag+1 steps
        self.vt = 0
        self.prev_state = -1
        self.finalised = False      # the open unit's final label was already published
        self.short_units = 0        # units dropped as shorter than min_obs observations
        self.rest_buf: list = []    # (t, obs) of the current run of rest observations
        self.silent = False         # resting after a unit closed at a rest

    # ---- public --------------------------------------------------------------------------
    def update(self, seg: LimbSegment) -> list[ActionLabel]:
        limb = LIMB_INDEX.get(seg.limb)
        if limb is None:
            return []
        prim = self.model.primitives.assign(seg.limb, seg.plane, seg.features, seg.descriptor)
        self.ref, self.stamp = (seg.end_frame, seg.end_ns), seg.stamp_ns
        return self._events(self.tracker.add(limb, seg.start_frame, seg.end_frame, prim, seg.provisional))

    def flush(self) -> list[ActionLabel]:
        out = self._events(self.tracker.flush())
        if self.rest_buf:              # the stream ends resting: the open unit ended there
            out += self._rest(self.rest_buf[0][0])
            self.rest_buf = []
        if self.decoder == "connected":
            while self.backs:      # decide the last lag steps from the final best path
                out += self._decide(final_flush=True)
            out += self._close(self.last_t + self.model.lam)
        return out

    # ---- internals -----------------------------------------------------------------------
    def _ns(self, frame: int) -> int:
        f0, ns0 = self.ref
        return int(ns0 + (frame - f0) * 1e9 / self.model.fps)

    def _label(self, start: int, end: int, label: str, final: bool, ll: np.ndarray) -> ActionLabel:
        return ActionLabel(stamp_ns=int(self.stamp), unit_index=self.unit_index, start_frame=int(start),
                           end_frame=int(end), start_ns=self._ns(start), end_ns=self._ns(end), label=label,
                           final=final, classes=self.classes, posterior=softmax(ll),
                           log_likelihood=np.asarray(ll, np.float64).copy())

    def _events(self, events) -> list[ActionLabel]:
        out: list[ActionLabel] = []
        rest = False
        for kind, t, obs in events:
            if kind == "rest":
                rest = self.rest_final
                continue
            if kind == "obs":
                if rest:                  # every limb rests at t
                    rest = False
                    if self.silent:       # a rest after a closed unit: no unit
                        continue
                    self.rest_buf.append((t, obs))
                    if len(self.rest_buf) >= self.rest_obs:
                        out += self._rest(self.rest_buf[0][0])   # the open unit is over
                        self.rest_buf, self.silent = [], True
                    continue
                self.silent = False
                held, self.rest_buf = self.rest_buf, []      # a pause inside a unit: decode it
                for th, oh in held:
                    out += self._obs(th, oh)
                out += self._obs(t, obs)
            elif self.decoder == "units":
                out += self._close(t)
        return out

    def _obs(self, t: int, obs: np.ndarray) -> list[ActionLabel]:
        return self._unit_obs(t, obs) if self.decoder == "units" else self._viterbi(t, obs)

    def _rest(self, t: int) -> list[ActionLabel]:
        """A rest observation (``rest_final``): decide the buffered steps, close the open
        unit at t, restart the decoder at the next moving observation."""
        out: list[ActionLabel] = []
        if self.decoder == "connected":
            end = int(np.argmax(self.delta + self.log_exit))   # the path must end a unit here
            while self.backs:
                out += self._decide(final_flush=True, end_state=end)
            self.vt, self.prev_state = 0, -1
        return out + self._close(t)

    def _unit_obs(self, t: int, obs: np.ndarray) -> list[ActionLabel]:
        if self.unit_start is None:
            self.unit_start = t
        ll = self.fs.update(obs)
        self.last_t = t
        if not self.provisional:
            return []
        return [self._label(self.unit_start, t + self.model.lam, self.classes[int(np.argmax(ll))], False, ll)]

    def _close(self, end: int) -> list[ActionLabel]:
        if self.finalised:
            self.finalised = False
            self.fs.reset()
            self.unit_start = None
            return []
        if self.unit_start is None or self.fs.t < self.min_obs:
            if self.unit_start is not None and self.fs.t > 0:
                self.short_units += 1      # a fragment (< min_obs observations): no final label
                self.fs.reset()
            self.unit_start = None
            return []
        ll = self.fs.loglik.copy()
        lab = self._label(self.unit_start, max(end, self.unit_start + 1), self._unit_class(ll), True, ll)
        self.unit_index += 1
        self.fs.reset()
        self.unit_start = None
        return [lab]

    def _unit_class(self, ll: np.ndarray) -> str:
        if self.decoder == "connected" and self.prev_state >= 0:
            return self.classes[self.prev_state // self.n_states]
        return self.classes[int(np.argmax(ll))]

    def _viterbi(self, t: int, obs: np.ndarray) -> list[ActionLabel]:
        b = self.bank
        log_emissions(b.emis, b.n_symbols, np.ascontiguousarray(obs, np.int64), b.floor, self.logb)
        back = np.empty(self.delta.shape[0], np.int64)
        viterbi_step(self.delta, self.log_trans, self.log_start, self.logb, self.vt == 0, back)
        self.vt += 1
        self.backs.append((t, obs, back))
        self.last_t = t
        out: list[ActionLabel] = []
        if len(self.backs) > self.lag:
            out += self._decide()
        return out

    def _decide(self, final_flush: bool = False, end_state: int | None = None) -> list[ActionLabel]:
        """Trace back from the current best state (or ``end_state``) to the oldest buffered
        step and commit it."""
        s = int(np.argmax(self.delta)) if end_state is None else end_state
        path = [s]
        for _, _, back in reversed(list(self.backs)[1:]):
            s = int(back[s])
            path.append(s)
        state = path[-1]
        t, obs, _ = self.backs.popleft()
        out: list[ActionLabel] = []
        N = self.n_states
        prev = self.prev_state
        new_unit = prev < 0 or state // N != prev // N or state % N < prev % N
        if new_unit and prev >= 0:
            out += self._close(t)
        self.prev_state = state
        if self.unit_start is None:
            self.unit_start = t
        ll = self.fs.update(obs)
        if self.finalised:
            return out
        if self.early_final and self.fs.t >= self.min_obs and state % N == N - 1:
            out.append(self._label(self.unit_start, t + self.model.lam, self.classes[state // N], True, ll))
            self.unit_index += 1
            self.finalised = True
        elif self.provisional and not final_flush:
            out.append(self._label(self.unit_start, t + self.model.lam, self.classes[state // N], False, ll))
        return out


def warm_up(model: Model) -> None:
    """Compile/load every kernel the recogniser uses (call from a node's open())."""
    from streamer.recognise.hmm import warm_up as hw
    hw()
    r = Recognizer(model)
    b = r.bank
    log_emissions(b.emis, b.n_symbols, np.zeros(b.emis.shape[1], np.int64), b.floor, r.logb)
    viterbi_step(r.delta, r.log_trans, r.log_start, r.logb, True, np.empty(len(r.delta), np.int64))

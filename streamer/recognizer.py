"""Online action recogniser: LimbSegments in, ActionLabels out (seed §3.4, made online).

Two decoders share the observation stream of :class:`streamer.units.UnitTracker`:

``units`` — the seed's method: a body action unit closes where the limbs' primitive ends
coincide; every class's forward variables advance by one step per observation
(:class:`streamer.hmm.ForwardState`), a provisional label (argmax, softmax posterior) is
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
"""
from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
from numba import njit

from .hmm import ForwardState, softmax
from .messages import ActionLabel, LimbSegment
from .model import Model
from .skeleton import LIMB_INDEX
from .units import UnitTracker

DECODERS = ("connected", "units")


@njit(cache=True)
def viterbi_step(delta, log_trans, log_start, logb, first, back):
    """One Viterbi step over M states (in place): δ_t(j) = max_i δ_{t-1}(i) + log a_ij + log b_j.

    delta (M,) float64 in/out; log_trans (M, M); log_start (M,); logb (M,);
    back (M,) int64 out — argmax predecessor (−1 at the first step). Returns max δ_t.
    """
    M = delta.shape[0]
    new = np.empty(M)
    for j in range(M):
        if first:
            new[j] = log_start[j] + logb[j]
            back[j] = -1
            continue
        best, arg = -np.inf, 0
        for i in range(M):
            v = delta[i] + log_trans[i, j]
            if v > best:
                best, arg = v, i
        new[j] = best + logb[j]
        back[j] = arg
    m = np.max(new)
    for j in range(M):
        delta[j] = new[j] - m      # keep δ bounded (argmax unchanged)
    return m


@njit(cache=True)
def log_emissions(emis, n_symbols, obs, floor, out):
    """out[c*N + j] = log b_j^c(O_t) for all classes (emis (C, S, N, K))."""
    C, S, N, _ = emis.shape
    for c in range(C):
        for j in range(N):
            acc = 0.0
            for s in range(S):
                o = obs[s]
                if o < 0:
                    continue
                p = floor
                if o < n_symbols[s]:
                    p = max(emis[c, s, j, o], floor)
                acc += np.log(p)
            out[c * N + j] = acc


def connected_hmm(model: Model, switch_penalty: float = 0.0, exit_last: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(log start (M,), log transitions (M, M)) of the grammar HMM over all class models.

    a[(c,i) → (c,j)] = (1 − e_ci) a^c_ij;  a[(c,i) → (d,j)] += e_ci · π^d_j / C · exp(−penalty).
    """
    bank = model.bank()
    C, N = bank.startprob.shape
    M = C * N
    trans = np.zeros((M, M))
    start = (bank.startprob / C).reshape(-1)
    for c, h in enumerate(model.hmms):
        e = h.exitprob.copy() if h.exitprob is not None else np.full(N, 1.0 / N)
        if exit_last > 0:      # units leave only from their last states (a minimum duration)
            e[:N - exit_last] = 0.0
            e[N - exit_last:] = np.maximum(e[N - exit_last:], 1e-3)
        sl = slice(c * N, (c + 1) * N)
        trans[sl, sl] = (1 - e)[:, None] * h.transmat
        trans[sl, :] += e[:, None] * start[None, :] * np.exp(-switch_penalty)
    trans /= trans.sum(1, keepdims=True)
    with np.errstate(divide="ignore"):
        return np.log(start), np.log(trans)


class Recognizer:
    """``update(segment) -> [ActionLabel]``, ``flush() -> [ActionLabel]``, ``reset()``."""

    def __init__(self, model: Model, decoder: str | None = None, lag: int | None = None,
                 switch_penalty: float | None = None, provisional: bool = True, exit_last: int | None = None,
                 early_final: bool | None = None, final_conf: float | None = None,
                 final_min_obs: int | None = None, rest_final: bool | None = None,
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
        self.final_conf = float(model.decoder.get("final_conf", 0.0) if final_conf is None else final_conf)
        self.rest_final = bool(model.decoder.get("rest_final", False) if rest_final is None else rest_final)
        self.rest_margin = float(model.decoder.get("rest_margin", np.inf))
        self.exit_weight = float(model.decoder.get("exit_weight", 1.0))
        self.rest_obs = int(model.decoder.get("rest_obs", 2) if rest_obs is None else rest_obs)
        self.final_min_obs = int(model.decoder.get("final_min_obs", 4) if final_min_obs is None else final_min_obs)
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
                    if len(self.rest_buf) >= self.rest_obs and self._can_end():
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

    def _can_end(self) -> bool:
        """Whether a unit may end now: always for ``units``; for ``connected`` when the best
        path ending a unit here is within ``rest_margin`` (log) of the best path at all (a
        pause inside a unit — a held pose — is not its end)."""
        if self.decoder != "connected" or self.vt == 0:
            return True
        return bool(np.max(self.delta + self.log_exit) >= np.max(self.delta) - self.rest_margin)

    def _rest(self, t: int) -> list[ActionLabel]:
        """A rest observation (``rest_final``): decide the buffered steps, close the open
        unit at t, restart the decoder at the next moving observation."""
        out: list[ActionLabel] = []
        if self.decoder == "connected":
            end = int(np.argmax(self.delta + self.exit_weight * self.log_exit))   # the path must end a unit here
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
        if self.unit_start is None or self.fs.t == 0:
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

    def _certain(self, state: int, ll: np.ndarray) -> bool:
        """Early final: the decided path is in its class's last state, or (``final_conf`` > 0)
        that class's posterior over the unit's observations so far reached ``final_conf``
        after at least ``final_min_obs`` observations."""
        N = self.n_states
        if state % N == N - 1:
            return True
        if self.final_conf <= 0 or self.fs.t < self.final_min_obs:
            return False
        return bool(softmax(ll)[state // N] >= self.final_conf)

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
        if self.early_final and self._certain(state, ll):
            out.append(self._label(self.unit_start, t + self.model.lam, self.classes[state // N], True, ll))
            self.unit_index += 1
            self.finalised = True
        elif self.provisional and not final_flush:
            out.append(self._label(self.unit_start, t + self.model.lam, self.classes[state // N], False, ll))
        return out


def warm_up(model: Model) -> None:
    """Compile/load every kernel the recogniser uses (call from a node's open())."""
    from .hmm import warm_up as hw
    hw()
    r = Recognizer(model)
    b = r.bank
    log_emissions(b.emis, b.n_symbols, np.zeros(b.emis.shape[1], np.int64), b.floor, r.logb)
    viterbi_step(r.delta, r.log_trans, r.log_start, r.logb, True, np.empty(len(r.delta), np.int64))

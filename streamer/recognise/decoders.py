"""The two unit decoders of :class:`streamer.recognise.recognizer.Recognizer` and their settings.

Both turn the observation stream of :class:`streamer.recognise.units.UnitTracker` into
:class:`~streamer.messages.ActionLabel` records, and share :class:`UnitLabels` (the open unit's
forward scores, its start, unit numbering, the ``min_obs`` rule, label construction):

:class:`UnitsDecoder` — the seed's method: a body action unit closes where the limbs' primitive
ends coincide (a tracker ``close`` event); every class's forward variables advance by one step
per observation (:class:`streamer.recognise.hmm.ForwardState`), a provisional label (argmax,
softmax posterior) is published as the unit grows and a final one when it closes.

:class:`ConnectedDecoder` — for continuous streams: the class HMMs joined into one grammar HMM
(:func:`streamer.recognise.grammar.connected_hmm`) decoded online by fixed-lag Viterbi, so the
class models decide where units begin and end. A unit = a maximal run of decided states of one
class entered once; its posterior is the softmax of the per-class forward log-likelihoods of the
unit's observations. With ``early_final`` the final label is published as soon as the decided
path enters the last state of its class (its end_frame is then the decision frame).
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import replace

import numpy as np

from streamer.messages import ActionLabel
from streamer.recognise.grammar import connected_hmm, log_emissions, predecessors, viterbi_step_sparse
from streamer.recognise.hmm import ForwardState, softmax
from streamer.recognise.params import DECODERS, DecoderParams


class UnitLabels:
    """What both decoders share: the open unit (forward scores, start), unit numbering,
    the ``min_obs`` rule and label construction. ``ref``/``stamp`` are set by the recogniser
    from the latest segment (frame → ns mapping, capture stamp)."""

    def __init__(self, model, params: DecoderParams, provisional: bool, stats: Counter | None):
        self.model, self.p, self.provisional = model, params, provisional
        self.stats = stats if stats is not None else Counter()
        self.classes = tuple(model.classes)
        self.fs = self.forward_state()
        self.min_obs = max(1, params.min_obs)
        self.reset()

    def reset(self) -> None:
        self.fs.reset()
        self.unit_index = 0
        self.unit_start: int | None = None
        self.last_t = 0
        self.ref = (0, 0)          # (frame, ns) of the latest segment end
        self.stamp = 0
        self.finalised = False      # the open unit's final label was already published
        self.last_label: ActionLabel | None = None   # the last final label (revised when its unit closes)

    def forward_state(self):
        """The per-unit forward scorer (``update(obs) -> (C,) log-likelihoods``, ``reset()``,
        ``t``, ``loglik``): the discrete HMM/MFS bank's."""
        self.bank = self.model.bank()
        return ForwardState(self.bank)

    def ns(self, frame: int) -> int:
        f0, ns0 = self.ref
        return int(ns0 + (frame - f0) * 1e9 / self.model.fps)

    def label(self, start: int, end: int, label: str, final: bool, ll: np.ndarray) -> ActionLabel:
        lab = ActionLabel(stamp_ns=int(self.stamp), unit_index=self.unit_index, start_frame=int(start),
                          end_frame=int(end), start_ns=self.ns(start), end_ns=self.ns(end), label=label,
                          final=final, classes=self.classes, posterior=softmax(ll),
                          log_likelihood=np.asarray(ll, np.float64).copy())
        if final:
            self.last_label = lab
        return lab

    def revise(self, end: int) -> list[ActionLabel]:
        """The last final label again with its unit's end ``end`` (``revise_end``), if that is
        later than the end it was published with (counted ``revised_labels``)."""
        last = self.last_label
        if not self.p.revise_end or last is None or end <= last.end_frame:
            return []
        self.last_label = replace(last, stamp_ns=int(self.stamp), end_frame=int(end), end_ns=self.ns(end))
        self.stats["revised_labels"] += 1
        return [self.last_label]

    def unit_class(self, ll: np.ndarray) -> str:
        return self.classes[int(np.argmax(ll))]

    def close(self, end: int) -> list[ActionLabel]:
        """Close the open unit at frame ``end``: its final label unless already published or
        shorter than ``min_obs`` observations (counted ``short_units``)."""
        if self.finalised:             # published early (or a resumed unit): its end now
            self.finalised = False
            self.fs.reset()
            self.unit_start = None
            return self.revise(end)
        if self.unit_start is None or self.fs.t < self.min_obs:
            if self.unit_start is not None and self.fs.t > 0:
                self.stats["short_units"] += 1
                self.fs.reset()
            self.unit_start = None
            return []
        ll = self.fs.loglik.copy()
        lab = self.label(self.unit_start, max(end, self.unit_start + 1), self.unit_class(ll), True, ll)
        self.unit_index += 1
        self.fs.reset()
        self.unit_start = None
        return [lab]

    # the decoder interface: observation, tracker unit boundary, rest (rest_final), end of stream
    def obs(self, t: int, obs: np.ndarray) -> list[ActionLabel]:
        raise NotImplementedError

    def boundary(self, t: int) -> list[ActionLabel]:
        return []

    def rest(self, t: int) -> list[ActionLabel]:
        return self.close(t)

    def flush(self) -> list[ActionLabel]:
        return []


class UnitsDecoder(UnitLabels):
    """The seed's unit rule: units close at the tracker's coinciding limb ends."""

    def obs(self, t: int, obs: np.ndarray) -> list[ActionLabel]:
        if self.unit_start is None:
            self.unit_start = t
        ll = self.fs.update(obs)
        self.last_t = t
        if not self.provisional:
            return []
        return [self.label(self.unit_start, t + self.model.lam, self.classes[int(np.argmax(ll))], False, ll)]

    def boundary(self, t: int) -> list[ActionLabel]:
        return self.close(t)


class ConnectedDecoder(UnitLabels):
    """Fixed-lag Viterbi over the grammar HMM of all classes; units where the path changes class."""

    def __init__(self, model, params: DecoderParams, provisional: bool, stats: Counter | None):
        super().__init__(model, params, provisional, stats)
        self.log_start, self.log_trans, self.log_exit = self.grammar()
        self.preds = predecessors(self.log_trans)           # the grammar's finite transitions
        self.n_class_states = self.n_chains * self.n_states   # states beyond: background (no unit)
        M = self.log_start.shape[0]
        self.delta, self.logb = np.zeros(M), np.zeros(M)
        self.restart()

    def grammar(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(log start (M,), log transitions (M, M), log P(unit ends | state) (M,)) of the grammar
        HMM; sets ``n_states`` (states per chain) and ``n_chains`` (class chains: one per class)."""
        model, params = self.model, self.p
        log_start, log_trans = connected_hmm(model, float(params.switch_penalty), params.exit_last)
        self.n_states = N = self.bank.startprob.shape[1]
        self.n_chains = len(self.classes)
        ex = np.concatenate([h.exitprob if h.exitprob is not None else np.full(N, 1.0 / N) for h in model.hmms])
        with np.errstate(divide="ignore"):
            return log_start, log_trans, np.log(np.maximum(ex, 1e-12))

    def emissions(self, obs: np.ndarray, out: np.ndarray) -> None:
        """log b_m(obs) of every grammar state → out (M,)."""
        b = self.bank
        log_emissions(b.emis, b.n_symbols, np.ascontiguousarray(obs, np.int64), b.floor, out)

    def restart(self) -> None:
        """Restart the Viterbi recursion (stream start, after a rest)."""
        self.backs: deque = deque()   # (t, obs, back (M,)) of the last lag+1 steps
        self.vt = 0
        self.prev_state = -1
        self.decided = -1             # the last decided state (background included)

    def reset(self) -> None:
        super().reset()
        self.last_final = (-1, 0)     # (class, frame of its last decided step) of the last final label
        if hasattr(self, "delta"):
            self.restart()

    def resumes(self, c: int, t: int) -> bool:
        """Whether a unit of class ``c`` opening at frame ``t`` is the last finalised unit's
        action resumed (``merge_gap``): it then gets no label of its own."""
        g = self.p.merge_gap
        return g > 0 and self.last_final[0] == c and t - self.last_final[1] <= g * self.model.lam

    def close(self, end: int) -> list[ActionLabel]:
        out = super().close(end)
        if out:                       # a final label at the unit's end (no early_final)
            self.last_final = (self.classes.index(out[-1].label), out[-1].end_frame - self.model.lam)
        return out

    def class_of(self, state: int) -> int:
        """The class index of a class state of the grammar HMM."""
        return state // self.n_states

    def unit_class(self, ll: np.ndarray) -> str:
        if self.prev_state >= 0:
            return self.classes[self.class_of(self.prev_state)]
        return super().unit_class(ll)

    def viterbi(self, t: int, obs: np.ndarray) -> None:
        """One Viterbi step on observation ``obs`` at frame ``t``; its back-pointers are buffered."""
        self.emissions(obs, self.logb)
        back = np.empty(self.delta.shape[0], np.int64)
        viterbi_step_sparse(self.delta, *self.preds, self.log_start, self.logb, self.vt == 0, back)
        self.vt += 1
        self.backs.append((t, obs, back))
        self.last_t = t

    def obs(self, t: int, obs: np.ndarray) -> list[ActionLabel]:
        self.viterbi(t, obs)
        return self.decide() if len(self.backs) > self.p.lag else []

    def rest(self, t: int) -> list[ActionLabel]:
        """Every limb rests: decide the buffered steps along the best path that ends a unit
        here, close the open unit at t, restart at the next moving observation."""
        out: list[ActionLabel] = []
        end = int(np.argmax(self.delta + self.log_exit))
        while self.backs:
            out += self.decide(final_flush=True, end_state=end)
        self.restart()
        return out + self.close(t)

    def flush(self) -> list[ActionLabel]:
        out: list[ActionLabel] = []
        while self.backs:      # decide the last lag steps from the final best path
            out += self.decide(final_flush=True)
        return out + self.close(self.last_t + self.model.lam)

    def best_end(self) -> int:
        """The state whose best path decides the oldest buffered step: the best state now."""
        return int(np.argmax(self.delta))

    def decide(self, final_flush: bool = False, end_state: int | None = None) -> list[ActionLabel]:
        """Trace back from the current best state (or ``end_state``) to the oldest buffered
        step and commit it."""
        s = self.best_end() if end_state is None else end_state
        path = [s]
        for _, _, back in reversed(list(self.backs)[1:]):
            s = int(back[s])
            path.append(s)
        state = path[-1]
        t, obs, _ = self.backs.popleft()
        out: list[ActionLabel] = []
        N, prev = self.n_states, self.prev_state
        self.decided = state
        if state >= self.n_class_states:      # background: no unit; the open one (if any) ends here
            if prev >= 0:
                out += self.close(t)
            self.prev_state = -1
            return out
        c = self.class_of(state)
        new_unit = prev < 0 or c != self.class_of(prev) or (state % N < prev % N and not self.p.repeats_one_unit)
        if new_unit and prev >= 0:
            out += self.close(t)
        self.prev_state = state
        if self.unit_start is None:
            self.unit_start = t
            self.finalised = self.resumes(c, t)   # the same action going on: labelled already
        ll = self.fs.update(obs)
        if self.finalised:
            self.last_final = (c, t)
            return out
        if self.p.early_final and self.fs.t >= self.min_obs and state % N == N - 1:
            out.append(self.label(self.unit_start, t + self.model.lam, self.classes[c], True, ll))
            self.unit_index += 1
            self.finalised = True
            self.last_final = (c, t)
        elif self.provisional and not final_flush:
            out.append(self.label(self.unit_start, t + self.model.lam, self.classes[c], False, ll))
        return out


#: decoder name (DecoderParams.decoder) → strategy class
STRATEGIES = {"connected": ConnectedDecoder, "units": UnitsDecoder}
__all__ = ["DECODERS", "STRATEGIES", "ConnectedDecoder", "DecoderParams", "UnitLabels", "UnitsDecoder"]

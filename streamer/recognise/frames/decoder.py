"""The ``frames`` recogniser's online decoder: the grammar HMM of every class chain and the
background, decoded by fixed-lag Viterbi (:class:`FramesDecoder`), and the open unit's
incremental forward scores (:class:`FramesForward`).

A model trained ``either_hand`` is decoded over two copies of every class chain: one scores the
observation of the skeleton as recorded, the other that of its mirror image (left ↔ right,
:func:`streamer.skeleton.mirrored`), both copies carrying the class's name; the background
scores the better of the two. A left-handed performance of an action trained right-handed then
takes the mirrored copy, and a recording and its mirror image get the same labels. The
observation handed to the decoder is then ``[z, z_mirrored]`` (2 Dz,).
"""
from __future__ import annotations

import numpy as np

from streamer.messages import ActionLabel
from streamer.recognise.decoders import ConnectedDecoder
from streamer.recognise.frames.kernels import finish, forward_step, gauss_logb, mixture_logb
from streamer.recognise.frames.model import FramesModel

#: survivors of the Viterbi search: states within this many nats of the best
BEAM = 200.0


def copies(model: FramesModel) -> int:
    """Chains per class in the decoder: 2 for an ``either_hand`` model (as recorded, mirrored), else 1."""
    return 2 if model.either_hand else 1


class FramesForward:
    """Incremental forward algorithm of every class over one unit (``update(z) -> (C,)``
    log-likelihoods of the prefix, ``reset()``): the provisional labels' posteriors. ``z``:
    (Dz,), or (2 Dz,) = [as recorded, mirrored] for an ``either_hand`` model, whose score per
    class is the better of the two."""

    def __init__(self, model: FramesModel):
        self.m = model
        C, N, _ = model.means.shape
        self.k = k = copies(model)
        self.log_trans = np.ascontiguousarray(np.concatenate([model.log_trans] * k))
        self.log_start = np.ascontiguousarray(np.concatenate([model.log_start] * k))
        self.no_end = np.zeros((k * C, N))
        self.alpha = np.zeros((k * C, N))
        self.logb = np.zeros(k * C * N)
        self.chain_ll = np.zeros(k * C)
        self.loglik = np.zeros(C)
        self.t = 0

    def reset(self) -> None:
        self.alpha[:] = 0.0
        self.loglik[:] = 0.0
        self.t = 0

    def update(self, z: np.ndarray) -> np.ndarray:
        m, n = self.m, self.m.flat_means.shape[0]
        zs = z.reshape(self.k, -1)
        for h in range(self.k):
            gauss_logb(zs[h], m.flat_means, m.wiv, m.c, self.logb[h * n:(h + 1) * n])
        forward_step(self.alpha, self.log_trans, self.log_start, self.logb.reshape(self.alpha.shape), self.t == 0)
        finish(self.alpha, self.no_end, self.chain_ll)     # the unit may go on: no end constraint
        self.loglik[:] = self.chain_ll.reshape(self.k, -1).max(0)
        self.t += 1
        return self.loglik.copy()


def super_emissions(m: FramesModel, n: int, tmp: np.ndarray, z: np.ndarray, out: np.ndarray) -> None:
    """log b of the class states (n = chains × states: ``z`` holds one observation per copy) and
    the background state (if any; the better over the copies) → out."""
    zs = z.reshape(-1, m.flat_means.shape[1])
    per = m.flat_means.shape[0]
    for h in range(len(zs)):
        gauss_logb(zs[h], m.flat_means, m.wiv, m.c, out[h * per:(h + 1) * per])
    if len(out) > n:
        out[n] = max(mixture_logb(x, m.bg_means, m.bg_logw, m.wiv, m.c, tmp) for x in zs)


class FramesDecoder(ConnectedDecoder):
    """:class:`ConnectedDecoder` over the Gaussian class HMMs (two copies each for an
    ``either_hand`` model) + the background state."""

    def forward_state(self):
        return FramesForward(self.model)

    def grammar(self):
        m = self.model
        C, N, _ = m.means.shape
        K = copies(m) * C
        B = 1 if m.has_background else 0
        M = K * N + B
        self.n_states, self.n_chains = N, K
        entry = np.zeros(M)
        first = np.arange(K) * N + np.tile(np.argmax(m.startprob, 1), K // C)   # each chain's first state
        entry[first] = np.exp(-float(self.p.switch_penalty))               # uniform class grammar
        if B:
            entry[K * N] = 1.0
        entry /= entry.sum()
        A = np.zeros((M, M))
        exits = np.zeros(M)
        for k in range(K):
            sl = slice(k * N, (k + 1) * N)
            A[sl, sl] = m.transmat[k % C]
            A[sl] += m.exitprob[k % C][:, None] * entry[None]
            exits[sl] = m.exitprob[k % C]
        if B:
            A[K * N, K * N] = 1.0 - m.bg_exit
            A[K * N, first] = m.bg_exit / K
            exits[K * N] = 1.0
        A /= A.sum(1, keepdims=True)
        self._tmp = np.zeros(max(1, len(m.bg_logw)))
        with np.errstate(divide="ignore"):
            return np.log(entry), np.log(A), np.log(np.maximum(exits, 1e-12))

    def class_of(self, state: int) -> int:
        return (state // self.n_states) % len(self.classes)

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

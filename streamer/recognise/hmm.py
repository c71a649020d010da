"""HMM with multiple feature streams (HMM/MFS, seed §3.4.4–3.4.6): kernels and scoring.

A model λ = (π, A, B) has N states; B holds, per state j and per stream s, a categorical
distribution b_j^(s) over the K_s symbols of that stream. The emission of a multi-stream
observation O_t = [O_t^(1) … O_t^(S)] is the product (seed §3.4.6)

    b_j(O_t) = Π_s b_j^(s)(O_t^(s)).

A negative symbol means "unknown" (a limb that delivered nothing): that stream is
marginalised out (factor 1). A symbol ≥ K_s, or one whose probability is below ``floor``, is
floored, so an impossible observation never makes every class −inf at once.

Kernels are numba free functions on arrays (hmmlearn ``_hmmc.forward_scaling`` style);
training (Baum-Welch) lives in :mod:`streamer.recognise.hmm_train`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

#: default floor of a per-stream emission probability at scoring time
FLOOR = 1e-4


@njit(cache=True)
def emission(emis, n_symbols, obs, floor, j):
    """b_j(O_t) = Π_s max(b_j^(s)(O_t^(s)), floor) of one model (seed §3.4.6).

    emis (S, N, K) float64; n_symbols (S,) int64; obs (S,) int64 — a symbol < 0 is unknown
    (marginalised: factor 1), one ≥ K_s impossible (factor ``floor``); j: the state.
    """
    b = 1.0
    for s in range(obs.shape[0]):
        o = obs[s]
        if o < 0:
            continue
        p = floor
        if o < n_symbols[s]:
            p = max(emis[s, j, o], floor)
        b *= p
    return b


@njit(cache=True)
def frame_probs(emis, n_symbols, obs, floor):
    """Per-frame emission probabilities b_j(O_t) of one model.

    Parameters
    ----------
    emis : (S, N, K) float64 — b_j^(s)(k), rows padded with zeros beyond ``n_symbols[s]``.
    n_symbols : (S,) int64 — alphabet size K_s of each stream.
    obs : (T, S) int64 — symbols; < 0 = unknown (marginalised).
    floor : float — lower bound of each per-stream factor (0 = exact).

    Returns
    -------
    (T, N) float64.
    """
    T = obs.shape[0]
    N = emis.shape[1]
    out = np.empty((T, N))
    for t in range(T):
        for j in range(N):
            out[t, j] = emission(emis, n_symbols, obs[t], floor, j)
    return out


@njit(cache=True)
def forward_scaling(startprob, transmat, frameprob):
    """Scaled forward pass (Rabiner 1989, eq. 91–92).

    Parameters
    ----------
    startprob : (N,) float64; transmat : (N, N) float64; frameprob : (T, N) float64.

    Returns
    -------
    log_prob : float — log P(O | λ) = Σ_t log c_t (−inf if O is impossible).
    fwd : (T, N) float64 — normalised α̂_t (rows sum to 1).
    scale : (T,) float64 — c_t = Σ_i α̃_t(i).
    """
    T, N = frameprob.shape
    fwd = np.zeros((T, N))
    scale = np.zeros(T)
    log_prob = 0.0
    for t in range(T):
        tot = 0.0
        for j in range(N):
            if t == 0:
                a = startprob[j]
            else:
                a = 0.0
                for i in range(N):
                    # α̃_t(j) = [Σ_i α̂_{t-1}(i) a_ij] b_j(O_t)
                    a += fwd[t - 1, i] * transmat[i, j]
            fwd[t, j] = a * frameprob[t, j]
            tot += fwd[t, j]
        scale[t] = tot
        if not tot > 0.0:
            return -np.inf, fwd, scale
        for j in range(N):
            fwd[t, j] /= tot
        log_prob += np.log(tot)
    return log_prob, fwd, scale


@njit(cache=True)
def backward_scaling(transmat, frameprob, scale):
    """Scaled backward pass with the forward pass's scale factors: γ_t = α̂_t ⊙ β̂_t.

    Returns (T, N) float64 β̂ with β̂_T = 1 and β̂_t(i) = Σ_j a_ij b_j(O_{t+1}) β̂_{t+1}(j) / c_{t+1}.
    """
    T, N = frameprob.shape
    bwd = np.zeros((T, N))
    for i in range(N):
        bwd[T - 1, i] = 1.0
    for t in range(T - 2, -1, -1):
        for i in range(N):
            acc = 0.0
            for j in range(N):
                acc += transmat[i, j] * frameprob[t + 1, j] * bwd[t + 1, j]
            bwd[t, i] = acc / scale[t + 1]
    return bwd


@njit(cache=True)
def forward_step(startprob, transmat, emis, n_symbols, obs, floor, alpha, loglik, t):
    """Advance every class's scaled forward variables by one observation (in place).

    Parameters
    ----------
    startprob : (C, N); transmat : (C, N, N); emis : (C, S, N, K) float64.
    n_symbols : (S,) int64; obs : (S,) int64 — the observation at step ``t``.
    alpha : (C, N) float64 — α̂_{t-1} (ignored when t == 0), overwritten with α̂_t.
    loglik : (C,) float64 — log P(O_1..O_{t-1}), overwritten with log P(O_1..O_t);
        a class at −inf stays there (out of the race).
    """
    C, N = startprob.shape
    tmp = np.empty(N)
    for c in range(C):
        if t > 0 and loglik[c] == -np.inf:
            continue
        tot = 0.0
        for j in range(N):
            if t == 0:
                a = startprob[c, j]
            else:
                a = 0.0
                for i in range(N):
                    a += alpha[c, i] * transmat[c, i, j]
            tmp[j] = a * emission(emis[c], n_symbols, obs, floor, j)
            tot += tmp[j]
        if not tot > 0.0:
            loglik[c] = -np.inf
            for j in range(N):
                alpha[c, j] = 0.0
            continue
        for j in range(N):
            alpha[c, j] = tmp[j] / tot
        if t == 0:
            loglik[c] = np.log(tot)
        else:
            loglik[c] += np.log(tot)


@dataclass
class MFSHMM:
    """One class's HMM/MFS.

    Attributes
    ----------
    startprob : (N,) float64 π.  transmat : (N, N) float64 A (rows sum to 1).
    emis : (S, N, K) float64 B, K = max K_s, zero-padded.  n_symbols : (S,) int64 K_s.
    exitprob : (N,) float64 — probability of leaving the model from each state after an
        observation (estimated from training ends; used by the connected decoder).
    """

    startprob: np.ndarray
    transmat: np.ndarray
    emis: np.ndarray
    n_symbols: np.ndarray
    exitprob: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        return int(self.startprob.shape[0])

    @property
    def n_streams(self) -> int:
        return int(self.emis.shape[0])

    def frame_probs(self, obs: np.ndarray, floor: float = FLOOR) -> np.ndarray:
        return frame_probs(self.emis, self.n_symbols, _obs2d(obs), float(floor))

    def score(self, obs: np.ndarray, floor: float = FLOOR) -> float:
        """log P(O | λ) of a (T, S) int observation matrix by the scaled forward pass."""
        o = _obs2d(obs)
        if o.shape[0] == 0:
            return 0.0
        return float(forward_scaling(self.startprob, self.transmat, self.frame_probs(o, floor))[0])


def _obs2d(obs: np.ndarray) -> np.ndarray:
    o = np.asarray(obs, dtype=np.int64)
    if o.ndim == 1:
        o = o[:, None]
    return np.ascontiguousarray(o)


class ModelBank:
    """The HMMs of all classes stacked for vectorised scoring (same N, S, K for all)."""

    def __init__(self, models: list[MFSHMM], floor: float = FLOOR):
        if not models:
            raise ValueError("ModelBank needs at least one model")
        n, s = models[0].n_states, models[0].n_streams
        if any(m.n_states != n or m.n_streams != s for m in models):
            raise ValueError("all class models must have the same number of states and streams")
        k = max(m.emis.shape[2] for m in models)
        self.models = list(models)
        self.floor = float(floor)
        self.startprob = np.ascontiguousarray(np.stack([m.startprob for m in models]), dtype=np.float64)
        self.transmat = np.ascontiguousarray(np.stack([m.transmat for m in models]), dtype=np.float64)
        emis = np.zeros((len(models), s, n, k))
        for c, m in enumerate(models):
            emis[c, :, :, :m.emis.shape[2]] = m.emis
        self.emis = emis
        self.n_symbols = np.max(np.stack([m.n_symbols for m in models]), axis=0).astype(np.int64)

    @property
    def n_classes(self) -> int:
        return len(self.models)

    def score(self, obs: np.ndarray) -> np.ndarray:
        """(C,) log-likelihoods of one (T, S) observation matrix."""
        return np.array([m.score(obs, self.floor) for m in self.models])


class ForwardState:
    """Incremental scaled forward algorithm over all classes (seed §3.4.6, made online).

    ``update(obs)`` advances each class's α̂ by one observation in O(N²·C) and returns the
    log-likelihoods of the prefix seen so far; ``reset()`` starts a new unit.
    """

    def __init__(self, bank: ModelBank | list[MFSHMM]):
        self.bank = bank if isinstance(bank, ModelBank) else ModelBank(bank)
        c, n = self.bank.startprob.shape
        self.alpha = np.zeros((c, n))
        self.loglik = np.zeros(c)
        self.t = 0

    def reset(self) -> None:
        self.alpha[:] = 0.0
        self.loglik[:] = 0.0
        self.t = 0

    def update(self, obs: np.ndarray) -> np.ndarray:
        """Feed one observation (S,) int; returns (C,) float64 log P(O_1..O_t | λ_c)."""
        o = np.ascontiguousarray(obs, dtype=np.int64).reshape(-1)
        b = self.bank
        forward_step(b.startprob, b.transmat, b.emis, b.n_symbols, o, b.floor,
                     self.alpha, self.loglik, self.t)
        self.t += 1
        return self.loglik.copy()


def softmax(loglik: np.ndarray) -> np.ndarray:
    """Posterior over classes from log-likelihoods (uniform prior); −inf classes get 0."""
    x = np.asarray(loglik, dtype=np.float64)
    m = np.max(x)
    if not np.isfinite(m):
        return np.full(x.shape, 1.0 / len(x))
    e = np.exp(x - m)
    return e / e.sum()


def warm_up() -> None:
    """Compile (or load from cache) every kernel on tiny inputs."""
    m = MFSHMM(np.array([1.0, 0.0]), np.array([[0.5, 0.5], [0.0, 1.0]]),
               np.full((1, 2, 2), 0.5), np.array([2], dtype=np.int64))
    m.score(np.array([[0], [1]]))
    ForwardState([m]).update(np.array([1]))
    backward_scaling(m.transmat, m.frame_probs(np.array([[0], [1]])), np.ones(2))

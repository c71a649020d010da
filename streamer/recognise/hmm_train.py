"""Baum-Welch training of HMM/MFS on many sequences (Rabiner 1989 §V.B scaling; seed §3.4.6).

Every stream's emissions are re-estimated from the shared state posteriors γ_t(j). Emission,
transition and start probabilities get additive pseudo-counts (Dirichlet priors), which both
keeps every probability > 0 (the "emission floor") and makes EM a MAP-EM whose objective
``log P(O|λ) + log p(λ)`` never decreases. Several random restarts; the best objective wins.

Symbol-noise channel (``TrainParams.symbol_noise`` = ε, default 0 = off): the observed symbol
is the primitive label with probability 1 − ε and a uniformly random one otherwise, i.e.
b'_j(k) = (1 − ε) b_j(k) + ε/K (:func:`mix_uniform`). With ``noise_aware`` the E-step runs
through the channel and the M-step re-estimates the clean b from the expected counts of the
"not substituted" component (EM with the substitution indicator as one more hidden
variable); the returned model emits b' (scores through the channel). Use it only with a
stated noise level of the data to be recognised — tools/reproduce_seed_table.py sets ε = its
``--symbol-noise`` (0.05): validation seeds 1000/2000/3000, protocol (a), n = 20 cells, mean
94.28 → 94.80 %, worst margin to the seed's table −2.47 → −0.80 (posterior-free mixing after EM,
``noise_aware=False``: 94.64 %, −1.47).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from streamer.recognise.hmm import MFSHMM, backward_scaling, forward_scaling, frame_probs

log = logging.getLogger(__name__)

TOPOLOGIES = ("left-right", "ergodic")


@njit(cache=True)
def accumulate(startprob, transmat, emis, n_symbols, obs, s_start, s_trans, s_emis, s_end, s_occ):
    """E-step for one sequence: add expected counts into the ``s_*`` arrays (in place).

    s_start (N,) Σγ_1; s_trans (N, N) Σ_t ξ_t(i, j); s_emis (S, N, K) Σ_t γ_t(j)[O_t^(s) = k];
    s_end (N,) γ_T; s_occ (N,) Σ_t γ_t.  Returns log P(O | λ).
    """
    T, S = obs.shape
    N = startprob.shape[0]
    fp = frame_probs(emis, n_symbols, obs, 0.0)
    lp, fwd, scale = forward_scaling(startprob, transmat, fp)
    if lp == -np.inf:
        return lp
    bwd = backward_scaling(transmat, fp, scale)
    for t in range(T):
        for j in range(N):
            # γ_t(j) = α̂_t(j) β̂_t(j)          (Rabiner eq. 27 with scaling)
            g = fwd[t, j] * bwd[t, j]
            s_occ[j] += g
            if t == 0:
                s_start[j] += g
            if t == T - 1:
                s_end[j] += g
            for s in range(S):
                o = obs[t, s]
                if o >= 0:
                    s_emis[s, j, o] += g
        if t < T - 1:
            for i in range(N):
                for j in range(N):
                    # ξ_t(i,j) = α̂_t(i) a_ij b_j(O_{t+1}) β̂_{t+1}(j) / c_{t+1}   (eq. 37)
                    s_trans[i, j] += fwd[t, i] * transmat[i, j] * fp[t + 1, j] * bwd[t + 1, j] / scale[t + 1]
    return lp


@dataclass
class TrainParams:
    n_states: int = 5
    topology: str = "left-right"
    max_skip: int = 1          # left-right: i → i..i+1+max_skip allowed
    n_iter: int = 50
    tol: float = 1e-4          # stop when the objective gains < tol per observation
    n_restarts: int = 4
    seed: int = 0
    emission_prior: float = 0.1   # pseudo-count per (state, stream, symbol)
    transition_prior: float = 0.1  # pseudo-count per allowed transition
    symbol_noise: float = 0.0      # ε of the symbol-substitution channel (see :func:`mix_uniform`)
    noise_aware: bool = True       # ε inside EM (True) or only mixed in afterwards (False)
    history: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "history"}


def _masks(n: int, p: TrainParams) -> tuple[np.ndarray, np.ndarray]:
    if p.topology == "ergodic":
        return np.ones(n, bool), np.ones((n, n), bool)
    if p.topology != "left-right":
        raise ValueError(f"topology {p.topology!r} not in {TOPOLOGIES}")
    tm = np.zeros((n, n), bool)
    for i in range(n):
        tm[i, i:min(n, i + 2 + p.max_skip)] = True
    sm = np.zeros(n, bool)
    sm[0] = True
    return sm, tm


def _normalise(x: np.ndarray, axis: int = -1) -> np.ndarray:
    s = x.sum(axis=axis, keepdims=True)
    return np.divide(x, s, out=np.zeros_like(x), where=s > 0)


def _init(seqs, n_symbols, n, k, smask, tmask, rng, uniform_segments: bool, p: TrainParams) -> MFSHMM:
    S = len(n_symbols)
    emis = np.zeros((S, n, k))
    if uniform_segments:
        # split every sequence into N equal parts: part j's symbols initialise state j
        for o in seqs:
            st = np.minimum((np.arange(len(o)) * n) // max(len(o), 1), n - 1)
            for s in range(S):
                ok = o[:, s] >= 0
                np.add.at(emis[s], (st[ok], o[ok, s]), 1.0)
        emis += rng.uniform(0.0, 0.2, emis.shape)
    else:
        emis = rng.gamma(1.0, 1.0, emis.shape)
    for s in range(S):
        emis[s, :, n_symbols[s]:] = 0.0
        emis[s, :, :n_symbols[s]] += p.emission_prior
    emis = _normalise(emis)
    mean_t = float(np.mean([len(o) for o in seqs]))
    stay = np.clip(1.0 - n / max(mean_t, 1.0), 0.1, 0.9)
    trans = np.where(tmask, rng.uniform(0.5, 1.5, (n, n)), 0.0)
    if p.topology == "left-right":
        np.fill_diagonal(trans, 0.0)
        trans = _normalise(trans) * (1 - stay) + np.eye(n) * stay
        trans[-1, -1] = 1.0
    trans = _normalise(trans * tmask)
    start = _normalise(np.where(smask, rng.uniform(0.5, 1.5, n), 0.0))
    return MFSHMM(start, trans, emis, np.asarray(n_symbols, np.int64))


def mix_uniform(emis: np.ndarray, n_symbols, eps: float) -> np.ndarray:
    """Emissions seen through a substitution channel: with probability ε a symbol is replaced
    by a uniformly random one, b'_j^(s)(k) = (1 − ε) b_j^(s)(k) + ε / K_s (padding stays 0)."""
    out = np.array(emis, np.float64, copy=True)
    if eps <= 0:
        return out
    for s, K in enumerate(np.asarray(n_symbols)):
        out[s, :, :K] = (1.0 - eps) * out[s, :, :K] + eps / K
        out[s, :, K:] = 0.0
    return out


def _objective(m: MFSHMM, ll: float, smask, tmask, p: TrainParams) -> float:
    """log P(O|λ) + log Dirichlet prior (up to a constant) — what MAP-EM increases."""
    lp = ll
    for s in range(m.n_streams if p.emission_prior > 0 else 0):
        lp += p.emission_prior * np.sum(np.log(m.emis[s, :, :m.n_symbols[s]]))
    if p.transition_prior > 0:
        lp += p.transition_prior * np.sum(np.log(m.transmat[tmask]))
        if smask.sum() > 1:
            lp += p.transition_prior * np.sum(np.log(m.startprob[smask]))
    return float(lp)


def _em(m: MFSHMM, seqs, smask, tmask, p: TrainParams) -> tuple[MFSHMM, float, list[float], np.ndarray]:
    n, S, k = m.n_states, m.n_streams, m.emis.shape[2]
    n_obs = sum(len(o) for o in seqs)
    hist: list[float] = []
    end = np.zeros(n)
    for it in range(p.n_iter + 1):
        s_start, s_trans = np.zeros(n), np.zeros((n, n))
        s_emis, s_end, s_occ = np.zeros((S, n, k)), np.zeros(n), np.zeros(n)
        ll = 0.0
        eps = p.symbol_noise if p.noise_aware else 0.0
        em_e = mix_uniform(m.emis, m.n_symbols, eps)
        for o in seqs:
            ll += accumulate(m.startprob, m.transmat, em_e, m.n_symbols, o,
                             s_start, s_trans, s_emis, s_end, s_occ)
        if eps > 0:
            # expected counts of the clean emission: each observed k came from b (not from the
            # uniform substitution) with posterior (1 − ε) b(k) / b'(k)
            s_emis *= np.divide((1.0 - eps) * m.emis, em_e, out=np.zeros_like(em_e), where=em_e > 0)
        hist.append(_objective(m, ll, smask, tmask, p))
        # exit probability per state: share of a state's occupancy that ends a sequence
        end = np.divide(s_end, s_occ, out=np.zeros(n), where=s_occ > 0)
        if it == p.n_iter or (it > 0 and hist[-1] - hist[-2] < p.tol * n_obs):
            break
        # M-step (Rabiner eq. 40a–c), with pseudo-counts on allowed entries only
        start = s_start + (p.transition_prior if smask.sum() > 1 else 0.0)
        start = _normalise(np.where(smask, start, 0.0))
        trans = _normalise(np.where(tmask, s_trans + p.transition_prior, 0.0))
        for i in range(n):
            if trans[i].sum() == 0:
                trans[i, i] = 1.0
        emis = s_emis.copy()
        for s in range(S):
            emis[s, :, :m.n_symbols[s]] += p.emission_prior
            emis[s, :, m.n_symbols[s]:] = 0.0
        m = MFSHMM(start, trans, _normalise(emis), m.n_symbols)
    return m, hist[-1], hist, end


def fit(seqs: list[np.ndarray], n_symbols, params: TrainParams | None = None) -> MFSHMM:
    """Train one HMM/MFS by Baum-Welch on several (T_i, S) int sequences.

    Symbols must lie in [0, K_s) or be −1 (unknown, ignored). Keeps the best of
    ``params.n_restarts`` runs (the first starts from a uniform segmentation); the objective
    history of the kept run is stored in ``params.history``.
    """
    p = params or TrainParams()
    n_symbols = np.asarray(n_symbols, np.int64)
    seqs = [np.ascontiguousarray(np.asarray(o, np.int64).reshape(len(o), -1)) for o in seqs if len(o)]
    if not seqs:
        raise ValueError("no non-empty training sequences")
    S = len(n_symbols)
    for o in seqs:
        if o.shape[1] != S or np.any(o >= n_symbols[None, :]) or np.any(o < -1):
            raise ValueError(f"training symbols must be in [-1, K_s) with K = {n_symbols.tolist()}")
    n, k = int(p.n_states), int(n_symbols.max())
    smask, tmask = _masks(n, p)
    rng = np.random.default_rng(p.seed)
    best, best_obj = None, -np.inf
    for r in range(max(1, p.n_restarts)):
        m0 = _init(seqs, n_symbols, n, k, smask, tmask, rng, r == 0, p)
        m, obj, hist, end = _em(m0, seqs, smask, tmask, p)
        log.debug("restart %d: objective %.3f after %d iterations", r, obj, len(hist))
        if obj > best_obj:
            best, best_obj = m, obj
            best.exitprob = np.clip(end, 1e-3, 1.0)
            p.history = hist
    assert best is not None
    if p.symbol_noise > 0:
        # score through the same channel as the test data's (documented) symbol noise
        ex = best.exitprob
        best = MFSHMM(best.startprob, best.transmat, mix_uniform(best.emis, best.n_symbols, p.symbol_noise),
                      best.n_symbols)
        best.exitprob = ex
    return best

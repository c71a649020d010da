"""The connected "grammar" HMM over all class models and its Viterbi kernels (numba).

Used by :class:`streamer.recognise.recognizer.Recognizer`'s ``connected`` decoder: the class HMMs are
joined into one HMM — from each state of class c, with its trained exit probability, into
the entry states of any class — and decoded by fixed-lag Viterbi.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from streamer.recognise.hmm import emission
from streamer.recognise.model import Model


def predecessors(log_trans: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The finite entries of ``log_trans`` (M, M) by column, for :func:`viterbi_step_sparse`:
    (indptr (M + 1,), indices (nnz,) predecessor states i in increasing order, values (nnz,)
    log a_ij); predecessors of j are ``indices[indptr[j]:indptr[j + 1]]``."""
    cols = np.ascontiguousarray(log_trans.T)
    ok = np.isfinite(cols)
    indptr = np.concatenate([[0], np.cumsum(ok.sum(1))]).astype(np.int64)
    rows = np.nonzero(ok)
    return indptr, rows[1].astype(np.int64), np.ascontiguousarray(cols[rows], np.float64)


@njit(cache=True)
def viterbi_step_sparse(delta, indptr, indices, values, log_start, logb, first, back):
    """One Viterbi step over M states (in place): δ_t(j) = max_i δ_{t-1}(i) + log a_ij + log b_j,
    over the finite transitions only (:func:`predecessors`; O(nnz) instead of O(M²): a grammar
    HMM is sparse, left-to-right chains joined through their first states).

    delta (M,) float64 in/out (kept bounded: max δ_t subtracted, argmax unchanged); log_start (M,);
    logb (M,); back (M,) int64 out — argmax predecessor, ties to the lowest (−1 at the first
    step). Returns max δ_t.
    """
    M = delta.shape[0]
    new = np.empty(M)
    for j in range(M):
        if first:
            new[j] = log_start[j] + logb[j]
            back[j] = -1
            continue
        best, arg = -np.inf, 0
        for k in range(indptr[j], indptr[j + 1]):
            v = delta[indices[k]] + values[k]
            if v > best:
                best, arg = v, indices[k]
        new[j] = best + logb[j]
        back[j] = arg
    m = np.max(new)
    for j in range(M):
        delta[j] = new[j] - m
    return m


@njit(cache=True)
def log_emissions(emis, n_symbols, obs, floor, out):
    """out[c*N + j] = log b_j^c(O_t) for all classes (emis (C, S, N, K))."""
    C, _, N, _ = emis.shape
    for c in range(C):
        for j in range(N):
            out[c * N + j] = np.log(emission(emis[c], n_symbols, obs, floor, j))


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

"""numba kernels of the multi-stream Gaussian HMMs (``frames`` feature set).

Emissions: diagonal Gaussians, one per state and stream, variances tied across all states
(one variance vector per stream); stream s weighted by w_s (the multi-stream HMM of
audio-visual speech recognition):

    log b_j(z) = Σ_s w_s log N(z_s; μ_js, diag σ²_s)
               = c − ½ Σ_d (w_{s(d)} / σ²_d) (z_d − μ_jd)²,   c = −½ Σ_s w_s (Σ_{d∈s} log σ²_d + |s| log 2π)

so one kernel (:func:`gauss_logb`) with per-dimension weights ``wiv = w_s(d) / σ²_d`` serves all
streams. The class HMMs are left-to-right with an explicit exit (end) probability; the forward
recursion runs in log space (Rabiner 1989, eq. 19–21 with logsumexp instead of scaling).
"""
from __future__ import annotations

import numpy as np
from numba import njit

LOG2PI = float(np.log(2.0 * np.pi))


def emission_weights(var: np.ndarray, stream_of: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, float]:
    """(wiv (D,), c) of :func:`gauss_logb` from the tied variances ``var`` (D,), the stream
    index of each dimension ``stream_of`` (D,) int and the stream weights (S,)."""
    w = np.asarray(weights, np.float64)[np.asarray(stream_of)]
    var = np.asarray(var, np.float64)
    return w / var, float(-0.5 * np.sum(w * (np.log(var) + LOG2PI)))


@njit(cache=True)
def gauss_logb(z, mu, wiv, c, out):
    """out[j] = c − ½ Σ_d wiv_d (z_d − μ_jd)²  for every state j; z (D,), mu (S, D), wiv (D,), out (S,)."""
    for j in range(mu.shape[0]):
        q = 0.0
        for d in range(z.shape[0]):
            e = z[d] - mu[j, d]
            q += wiv[d] * e * e
        out[j] = c - 0.5 * q


@njit(cache=True)
def gauss_logb_batch(Z, mu, wiv, c, out):
    """:func:`gauss_logb` for every row of Z (T, D) → out (T, S)."""
    for t in range(Z.shape[0]):
        gauss_logb(Z[t], mu, wiv, c, out[t])


@njit(cache=True)
def _lse(v):
    m = -np.inf
    for x in v:
        if x > m:
            m = x
    if m == -np.inf:
        return m
    s = 0.0
    for x in v:
        s += np.exp(x - m)
    return m + np.log(s)


@njit(cache=True)
def mixture_logb(z, mu, logw, wiv, c, tmp):
    """log Σ_k w_k b_k(z) of a Gaussian mixture with the tied variances (the background model)."""
    gauss_logb(z, mu, wiv, c, tmp)
    for k in range(tmp.shape[0]):
        tmp[k] += logw[k]
    return _lse(tmp)


@njit(cache=True)
def forward_step(alpha, log_trans, log_start, logb, first):
    """One log-space forward step of C class HMMs at once (in place).

    α_1(j) = log π_j + log b_j(z_1);  α_t(j) = log Σ_i exp(α_{t−1}(i) + log a_ij) + log b_j(z_t).
    alpha (C, N) in/out; log_trans (C, N, N); log_start (C, N); logb (C, N).
    """
    C, N = alpha.shape
    new = np.empty(N)
    tmp = np.empty(N)
    for c in range(C):
        if first:
            for j in range(N):
                alpha[c, j] = log_start[c, j] + logb[c, j]
            continue
        for j in range(N):
            for i in range(N):
                tmp[i] = alpha[c, i] + log_trans[c, i, j]
            new[j] = _lse(tmp) + logb[c, j]
        for j in range(N):
            alpha[c, j] = new[j]


@njit(cache=True)
def finish(alpha, log_end, out):
    """out[c] = log Σ_j exp(α_T(c, j) + log e_cj): the sequence's log-likelihood per class."""
    C, N = alpha.shape
    tmp = np.empty(N)
    for c in range(C):
        for j in range(N):
            tmp[j] = alpha[c, j] + log_end[c, j]
        out[c] = _lse(tmp)


@njit(cache=True)
def forward_loglik(logb, log_trans, log_start, log_end, out):
    """log P(z_1..z_T | λ_c) for every class: logb (T, C, N) → out (C,)."""
    alpha = np.zeros(logb.shape[1:])
    for t in range(logb.shape[0]):
        forward_step(alpha, log_trans, log_start, logb[t], t == 0)
    finish(alpha, log_end, out)


@njit(cache=True)
def forward_backward(lb, la, lpi, lend, alpha, beta):
    """Log α, β of one sequence of one HMM (lb (T, N), la (N, N), lpi, lend (N,)); returns log P."""
    T, N = lb.shape
    tmp = np.empty(N)
    for j in range(N):
        alpha[0, j] = lpi[j] + lb[0, j]
    for t in range(1, T):
        for j in range(N):
            for i in range(N):
                tmp[i] = alpha[t - 1, i] + la[i, j]
            alpha[t, j] = _lse(tmp) + lb[t, j]
    for j in range(N):
        beta[T - 1, j] = lend[j]
        tmp[j] = alpha[T - 1, j] + lend[j]
    ll = _lse(tmp)
    for t in range(T - 2, -1, -1):
        for i in range(N):
            for j in range(N):
                tmp[j] = la[i, j] + lb[t + 1, j] + beta[t + 1, j]
            beta[t, i] = _lse(tmp)
    return ll


@njit(cache=True)
def expectations(lb, offs, la, lpi, lend, gamma, xi, ends):
    """E-step of Baum-Welch over sequences concatenated in lb (ΣT, N) (``offs`` (Q+1,) bounds):
    state posteriors → gamma (ΣT, N), expected transition counts += xi (N, N), expected exits
    += ends (N,). Sequences the model cannot produce are skipped. Returns Σ log P."""
    N = lb.shape[1]
    tot = 0.0
    for q in range(offs.shape[0] - 1):
        a0, a1 = offs[q], offs[q + 1]
        T = a1 - a0
        alpha, beta = np.empty((T, N)), np.empty((T, N))
        ll = forward_backward(lb[a0:a1], la, lpi, lend, alpha, beta)
        if not np.isfinite(ll):
            for t in range(T):
                gamma[a0 + t] = 0.0
            continue
        tot += ll
        for t in range(T):
            for j in range(N):
                gamma[a0 + t, j] = np.exp(alpha[t, j] + beta[t, j] - ll)
        for j in range(N):
            ends[j] += np.exp(alpha[T - 1, j] + lend[j] - ll)
        for t in range(T - 1):
            for i in range(N):
                for j in range(N):
                    if la[i, j] > -np.inf:
                        xi[i, j] += np.exp(alpha[t, i] + la[i, j] + lb[a0 + t + 1, j] + beta[t + 1, j] - ll)
    return tot


def warm_up() -> None:
    """Compile (or load from the cache) every kernel on tiny inputs."""
    z, mu, out = np.zeros(2), np.zeros((3, 2)), np.zeros(3)
    gauss_logb(z, mu, np.ones(2), 0.0, out)
    gauss_logb_batch(np.zeros((2, 2)), mu, np.ones(2), 0.0, np.zeros((2, 3)))
    mixture_logb(z, mu, np.zeros(3), np.ones(2), 0.0, out)
    la = np.log(np.full((1, 3, 3), 1 / 3))
    alpha = np.zeros((1, 3))
    forward_step(alpha, la, np.zeros((1, 3)), np.zeros((1, 3)), True)
    finish(alpha, np.zeros((1, 3)), np.zeros(1))
    forward_loglik(np.zeros((2, 1, 3)), la, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1))
    expectations(np.zeros((2, 3)), np.array([0, 2]), la[0], np.zeros(3), np.zeros(3), np.zeros((2, 3)),
                 np.zeros((3, 3)), np.zeros(3))


@njit(cache=True)
def ring_slope(ring, out):
    """Least-squares slope per column of ``ring`` (w, n), oldest row first, units per frame."""
    w = ring.shape[0]
    den = 0.0
    for i in range(w):
        t = i - (w - 1) / 2.0
        den += t * t
    out[:] = 0.0
    for i in range(w):
        t = (i - (w - 1) / 2.0) / den
        for k in range(ring.shape[1]):
            out[k] += t * ring[i, k]


@njit(cache=True)
def ring_push(ring, x, first):
    """Append row ``x`` to ``ring`` (w, n), dropping the oldest; ``first``: fill every row with it."""
    if first:
        for i in range(ring.shape[0]):
            ring[i] = x
    else:
        for i in range(ring.shape[0] - 1):
            ring[i] = ring[i + 1]
        ring[-1] = x

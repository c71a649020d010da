"""Baum-Welch for left-to-right Gaussian HMMs with diagonal (optionally fixed, tied) variances,
and EM for the background Gaussian mixture (training only; numpy + the numba E-step)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from streamer.recognise.frames.kernels import LOG2PI, expectations

#: initial transition probabilities of a chain state: stay, skip one state (a chain with skips
#: produces sequences down to ⌈(N − 1)/2⌉ + 1 observations, so a class with short (fast) units keeps
#: the time resolution of a long chain; the last state is never skipped), next state: the rest
SELF_LOOP, SKIP = 0.6, 0.1


@dataclass
class ClassHMM:
    """One class: means (N, D), variances (N, D), transmat (N, N), exitprob (N,), startprob (N,)."""

    means: np.ndarray
    var: np.ndarray
    transmat: np.ndarray
    exitprob: np.ndarray
    startprob: np.ndarray

    @property
    def n_states(self) -> int:
        return self.means.shape[0]

    def logs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with np.errstate(divide="ignore"):
            return np.log(self.transmat), np.log(self.startprob), np.log(self.exitprob)


def diag_logb(X: np.ndarray, means: np.ndarray, var: np.ndarray) -> np.ndarray:
    """log N(x_t; μ_j, diag σ²_j) for X (T, D), means/var (N, D) (or var (D,)) → (T, N)."""
    var = np.broadcast_to(var, means.shape)
    iv = 1.0 / var
    # Σ_d (x−μ)²/σ² = x² · iv − 2 x · (μ iv) + Σ μ² iv
    q = (X * X) @ iv.T - 2.0 * X @ (means * iv).T + np.sum(means * means * iv, 1)[None]
    return -0.5 * (q + np.sum(np.log(var), 1)[None] + X.shape[1] * LOG2PI)


def left_right(n: int, skip: bool = False) -> ClassHMM:
    """Topology only: state i stays or moves to i+1 (with ``skip`` also to i+2, never past the
    last state); the last state stays or exits."""
    A = np.zeros((n, n))
    for i in range(n):
        A[i, i] = SELF_LOOP
        if skip and i + 2 < n:
            A[i, i + 1], A[i, i + 2] = 1 - SELF_LOOP - SKIP, SKIP
        elif i + 1 < n:
            A[i, i + 1] = 1 - SELF_LOOP
    ex = np.zeros(n)
    ex[-1] = 1 - SELF_LOOP
    pi = np.zeros(n)
    pi[0] = 1.0
    return ClassHMM(np.zeros((n, 0)), np.zeros((n, 0)), A, ex, pi)


def fit_class(seqs: list[np.ndarray], n_states: int, var_floor: np.ndarray, fixed_var: np.ndarray | None = None,
              n_iter: int = 15, tol: float = 1e-3, skip: bool = False) -> ClassHMM:
    """Baum-Welch (Rabiner 1989) of one left-to-right class HMM on ``seqs`` [(T_q, D)].

    Initialised by cutting each sequence into ``n_states`` equal parts. ``fixed_var`` (D,): the
    tied variances, kept fixed (only means and transitions are re-estimated); else per-state
    variances floored at ``var_floor`` (D,). ``skip``: the chain may skip one state
    (:func:`left_right`).
    """
    N = n_states
    h = left_right(N, skip)
    X = np.ascontiguousarray(np.concatenate(seqs))
    offs = np.concatenate([[0], np.cumsum([len(x) for x in seqs])]).astype(np.int64)
    g = np.zeros((len(X), N))
    for q in range(len(seqs)):     # uniform segmentation
        b = np.linspace(offs[q], offs[q + 1], N + 1)
        st = np.minimum(np.searchsorted(b[1:-1], np.arange(offs[q], offs[q + 1]) + 0.5), N - 1)
        g[np.arange(offs[q], offs[q + 1]), st] = 1.0
    prev = -np.inf
    for it in range(n_iter + 1):
        occ = g.sum(0)
        ok = occ > 1e-6
        mu = np.where(ok[:, None], (g.T @ X) / np.maximum(occ, 1e-10)[:, None], h.means if it else X.mean(0))
        if fixed_var is None:
            var = (g.T @ (X * X)) / np.maximum(occ, 1e-10)[:, None] - mu * mu
            var = np.maximum(np.where(ok[:, None], var, var_floor), var_floor)
        else:
            var = np.broadcast_to(fixed_var, mu.shape).copy()
        h.means, h.var = mu, var
        if it == n_iter:
            break
        la, lpi, lend = h.logs()
        xi, ends = np.zeros((N, N)), np.zeros(N)
        tot = expectations(diag_logb(X, mu, var), offs, la, lpi, lend, g, xi, ends)
        rows = xi.sum(1) + ends
        keep = rows > 1e-10
        h.transmat[keep] = xi[keep] / rows[keep, None]
        h.exitprob[keep] = ends[keep] / rows[keep]
        if tot - prev < tol * abs(tot):
            break
        prev = tot
    return h


def pooled_variance(hmms: list[ClassHMM]) -> np.ndarray:
    """The variance tied across every state of every class: the mean of their variances (D,)."""
    return np.concatenate([h.var for h in hmms]).mean(0)


def fit_mixture(X: np.ndarray, k: int, var: np.ndarray, n_iter: int = 10, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """EM for a k-component Gaussian mixture with fixed shared diagonal variances ``var`` (D,),
    k-means++-style seeding → (means (k, D), log weights (k,))."""
    rng = np.random.default_rng(seed)
    k = max(1, min(k, len(X)))
    iv = 1.0 / var
    mu = [X[rng.integers(len(X))]]
    for _ in range(1, k):
        d = np.min([((X - m) ** 2 * iv).sum(1) for m in mu], 0)
        mu.append(X[rng.choice(len(X), p=d / d.sum())] if d.sum() > 0 else X[rng.integers(len(X))])
    mu = np.array(mu)
    logw = np.full(k, -np.log(k))
    for _ in range(n_iter):
        lp = diag_logb(X, mu, var) + logw[None]
        lp -= lp.max(1, keepdims=True)
        r = np.exp(lp)
        r /= r.sum(1, keepdims=True)
        n = r.sum(0)
        ok = n > 1e-6
        mu[ok] = (r.T @ X)[ok] / n[ok, None]
        logw = np.log(np.maximum(n / n.sum(), 1e-8))
    return mu, logw

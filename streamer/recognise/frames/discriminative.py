"""Discriminative steps of ``frames`` training: per-stream LDA on HMM state alignments, and MMI
(extended Baum-Welch) refinement of the state means."""
from __future__ import annotations

import numpy as np
import scipy.linalg

from streamer.recognise.frames.baumwelch import ClassHMM
from streamer.recognise.frames.kernels import emission_weights, forward_backward, gauss_logb_batch


def lda(X: np.ndarray, y: np.ndarray, k: int, shrink: float = 1e-3) -> np.ndarray:
    """Fisher LDA: the k directions V (D, k) maximising between-class over within-class scatter
    (generalised eigenproblem S_b v = λ S_w v, S_w shrunk by ``shrink`` × its mean eigenvalue;
    Vᵀ S_w V = I). ``y`` (T,) integer targets."""
    mu = X.mean(0)
    D = X.shape[1]
    Sw, Sb = np.zeros((D, D)), np.zeros((D, D))
    for lab in np.unique(y):
        xl = X[y == lab]
        ml = xl.mean(0)
        d = xl - ml
        Sw += d.T @ d
        Sb += len(xl) * np.outer(ml - mu, ml - mu)
    Sw, Sb = Sw / len(X), Sb / len(X)
    Sw += shrink * np.trace(Sw) / D * np.eye(D)
    _, V = scipy.linalg.eigh(Sb, Sw)
    return V[:, ::-1][:, :min(k, D)]


def alignment(hmm: ClassHMM, x: np.ndarray) -> np.ndarray:
    """Most probable state of each frame (posterior argmax) of one sequence (T,) int."""
    from streamer.recognise.frames.baumwelch import diag_logb
    la, lpi, lend = hmm.logs()
    T, N = len(x), hmm.n_states
    alpha, beta = np.empty((T, N)), np.empty((T, N))
    ll = forward_backward(diag_logb(x, hmm.means, hmm.var), la, lpi, lend, alpha, beta)
    if not np.isfinite(ll):       # too short for the topology: nearest-state rule
        return np.argmin(((x[:, None] - hmm.means[None]) ** 2 / hmm.var[None]).sum(-1), 1)
    return np.argmax(alpha + beta, 1)


def stream_lda(seqs: dict[str, list[np.ndarray]], hmms: dict[str, ClassHMM], columns: list[np.ndarray],
               k: int, extra: np.ndarray | None = None) -> np.ndarray:
    """Block-diagonal projection (D, Σ k_s): per stream, LDA to ``k`` dims with the (class, state)
    of every training frame (HMM alignment) as target; ``extra`` frames (e.g. background) form
    one more target."""
    X, y = [], []
    for ci, c in enumerate(sorted(seqs)):
        for x in seqs[c]:
            X.append(x)
            y.append(ci * 1000 + alignment(hmms[c], x))
    if extra is not None and len(extra):
        X.append(extra)
        y.append(np.full(len(extra), -1))
    X, y = np.concatenate(X), np.concatenate(y)
    blocks = [lda(X[:, cols], y, k) for cols in columns]
    P = np.zeros((X.shape[1], sum(b.shape[1] for b in blocks)))
    col = 0
    for cols, b in zip(columns, blocks):
        P[cols, col:col + b.shape[1]] = b
        col += b.shape[1]
    return P


def mmi(seqs: dict[str, list[np.ndarray]], hmms: dict[str, ClassHMM], var: np.ndarray, stream_of: np.ndarray,
        weights: np.ndarray, iters: int = 6, kappa: float = 0.002, tau: float = 10.0, E: float = 1.0) -> None:
    """Maximum mutual information refinement of the state means (extended Baum-Welch, in place).

    Per iteration, for every training sequence x of class y: the class posteriors
    p(c | x) ∝ exp(κ log P(x | λ_c)) (scores with the stream weights) and the state posteriors
    γ^c of every class give numerator (c = y) and denominator (weighted by p(c | x)) statistics;

        μ_j ← (θ_j^num − θ_j^den + D_j μ_j + τ μ_j^ML) / (γ_j^num − γ_j^den + D_j + τ),
        D_j = max(E γ_j^den, 1),

    with I-smoothing (τ frames of maximum-likelihood statistics). Variances stay tied and fixed.
    """
    classes = sorted(hmms)
    wiv, c0 = emission_weights(var, stream_of, weights)
    ml = {c: hmms[c].means.copy() for c in classes}
    for _ in range(iters):
        num = {c: np.zeros_like(hmms[c].means) for c in classes}
        den = {c: np.zeros_like(hmms[c].means) for c in classes}
        gn = {c: np.zeros(hmms[c].n_states) for c in classes}
        gd = {c: np.zeros(hmms[c].n_states) for c in classes}
        logs = {c: hmms[c].logs() for c in classes}
        for y in classes:
            for x in seqs[y]:
                res = []
                for c in classes:
                    h = hmms[c]
                    lb = np.empty((len(x), h.n_states))
                    gauss_logb_batch(x, h.means, wiv, c0, lb)
                    la, lpi, lend = logs[c]
                    a, b = np.empty_like(lb), np.empty_like(lb)
                    res.append((forward_backward(lb, la, lpi, lend, a, b), a, b))
                lls = np.array([r[0] for r in res])
                p = np.zeros(len(classes))
                ok = np.isfinite(lls)
                if ok.any():
                    v = np.exp(kappa * (lls[ok] - lls[ok].max()))
                    p[ok] = v / v.sum()
                for ci, c in enumerate(classes):
                    ll, a, b = res[ci]
                    if not np.isfinite(ll):
                        continue
                    g = np.exp(a + b - ll)
                    gx = g.T @ x
                    if c == y:
                        num[c] += gx
                        gn[c] += g.sum(0)
                    if p[ci] > 1e-6:
                        den[c] += p[ci] * gx
                        gd[c] += p[ci] * g.sum(0)
        for c in classes:
            D = np.maximum(E * gd[c], 1.0)
            mu = hmms[c].means
            hmms[c].means = ((num[c] + tau * ml[c] - den[c] + D[:, None] * mu)
                             / (gn[c] + tau - gd[c] + D)[:, None])

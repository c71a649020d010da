"""Per-segment AR(2) model fit and damped-oscillation features (seed §3.2.2, §3.3.2).

A segment's angles x(t) (T, 2) are modelled as x(t) = A1 x(t-1) + A2 x(t-2) + e(t). In
companion form X(t) = A X(t-1) + B e(t) with X(t) = [x(t-1); x(t)] and
A = [[0, I], [A2, A1]] (4×4). Each eigenvalue λ of A is a damped oscillation with sampling
period τ = 1/fps: damping β = (1/τ) ln(1/|λ|) (1/s), frequency f = arg(λ)/(2πτ) (Hz).
"""
from __future__ import annotations

import numpy as np
from numba import njit


def fit_ar2(x: np.ndarray, ridge: float = 1e-6) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares AR(2) fit of ``x`` (T, q) (T ≥ 3).

    Returns (A1 (q, q), A2 (q, q), residual) where residual is the RMS one-step prediction
    error (same unit as x). ``ridge`` (relative to the mean regressor energy) keeps the normal
    equations well posed on short or constant segments.
    """
    x = np.asarray(x, np.float64)
    T, q = x.shape
    if T < 3:
        z = np.zeros((q, q))
        return z, z.copy(), 0.0
    phi = np.hstack([x[1:-1], x[:-2]])  # (T-2, 2q): [x(t-1), x(t-2)]
    y = x[2:]
    g = phi.T @ phi
    g += np.eye(2 * q) * (ridge * max(np.trace(g) / (2 * q), 1e-12))
    theta = np.linalg.solve(g, phi.T @ y)  # (2q, q): y ≈ phi @ theta
    res = y - phi @ theta
    resid = float(np.sqrt(np.mean(res * res)))
    return theta[:q].T.copy(), theta[q:].T.copy(), resid


def companion(a1: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """A = [[0, I], [A2, A1]] (2q, 2q) for X(t) = [x(t-1); x(t)]."""
    q = a1.shape[0]
    a = np.zeros((2 * q, 2 * q))
    a[:q, q:] = np.eye(q)
    a[q:, :q] = a2
    a[q:, q:] = a1
    return a


def ar_features(a1: np.ndarray, a2: np.ndarray, fps: float) -> np.ndarray:
    """[β1 f1 β2 f2] from the two dominant eigen-modes of the companion matrix.

    Eigenvalues are sorted by magnitude (descending); a complex conjugate pair counts as one
    mode (the member with arg ≥ 0 is used), so the result is one value per pair. β in 1/s,
    f in Hz (f = 0 for a real positive eigenvalue, fps/2 for a real negative one).
    """
    tau = 1.0 / float(fps)
    lam = np.linalg.eigvals(companion(a1, a2))
    order = np.argsort(-np.abs(lam), kind="stable")
    modes: list[complex] = []
    used = np.zeros(len(lam), bool)
    for i in order:
        if used[i]:
            continue
        used[i] = True
        li = lam[i]
        if abs(li.imag) > 1e-12:
            # mark its conjugate as used
            j = min((j for j in range(len(lam)) if not used[j]),
                    key=lambda j: abs(lam[j] - np.conj(li)), default=None)
            if j is not None and abs(lam[j] - np.conj(li)) < 1e-8 * max(1.0, abs(li)):
                used[j] = True
            li = complex(li.real, abs(li.imag))
        modes.append(complex(li))
        if len(modes) == 2:
            break
    while len(modes) < 2:
        modes.append(0j)
    out = np.empty(4)
    for m, li in enumerate(modes):
        mag = max(abs(li), 1e-12)
        out[2 * m] = np.log(1.0 / mag) / tau  # β = (1/τ) ln(1/|λ|)
        out[2 * m + 1] = np.angle(li) / (2 * np.pi * tau)  # f = arg(λ)/(2πτ)
    return out


@njit(cache=True)
def ar2_fit_ring(hist_x, a, b, ridge, theta):
    """:func:`fit_ar2` of the segment mean-removed rows ``a..b-1`` (frame counts, taken modulo
    len(hist_x)) of the ring buffer ``hist_x`` (H, 2), in numba. Writes ``theta`` (4, 2) with
    x(t) ≈ theta.T @ [x(t-1); x(t-2)] (so A1 = theta[:2].T, A2 = theta[2:].T) and returns the
    RMS residual. Normal equations solved by Cholesky (4×4)."""
    H = hist_x.shape[0]
    T = b - a
    for i in range(4):
        for c in range(2):
            theta[i, c] = 0.0
    if T < 3:
        return 0.0
    m0 = 0.0
    m1 = 0.0
    for t in range(a, b):
        m0 += hist_x[t % H, 0]
        m1 += hist_x[t % H, 1]
    m0 /= T
    m1 /= T
    g = np.zeros((4, 4))
    r = np.zeros((4, 2))
    phi = np.empty(4)
    for t in range(a + 2, b):
        phi[0] = hist_x[(t - 1) % H, 0] - m0
        phi[1] = hist_x[(t - 1) % H, 1] - m1
        phi[2] = hist_x[(t - 2) % H, 0] - m0
        phi[3] = hist_x[(t - 2) % H, 1] - m1
        y0 = hist_x[t % H, 0] - m0
        y1 = hist_x[t % H, 1] - m1
        for i in range(4):
            for j in range(4):
                g[i, j] += phi[i] * phi[j]
            r[i, 0] += phi[i] * y0
            r[i, 1] += phi[i] * y1
    tr = (g[0, 0] + g[1, 1] + g[2, 2] + g[3, 3]) / 4.0
    reg = ridge * max(tr, 1e-12)
    for i in range(4):
        g[i, i] += reg
    L = np.zeros((4, 4))  # Cholesky g = L Lᵀ
    for i in range(4):
        for j in range(i + 1):
            s = g[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(max(s, 1e-300))
            else:
                L[i, j] = s / L[j, j]
    for c in range(2):
        z = np.empty(4)
        for i in range(4):
            s = r[i, c]
            for k in range(i):
                s -= L[i, k] * z[k]
            z[i] = s / L[i, i]
        for i in range(3, -1, -1):
            s = z[i]
            for k in range(i + 1, 4):
                s -= L[k, i] * theta[k, c]
            theta[i, c] = s / L[i, i]
    ss = 0.0
    for t in range(a + 2, b):
        phi[0] = hist_x[(t - 1) % H, 0] - m0
        phi[1] = hist_x[(t - 1) % H, 1] - m1
        phi[2] = hist_x[(t - 2) % H, 0] - m0
        phi[3] = hist_x[(t - 2) % H, 1] - m1
        for c in range(2):
            e = hist_x[t % H, c] - (m0 if c == 0 else m1)
            for i in range(4):
                e -= theta[i, c] * phi[i]
            ss += e * e
    return np.sqrt(ss / (2.0 * (T - 2)))


@njit(cache=True)
def companion_eigvals(theta, lam):
    """Eigenvalues (complex (4,), written to ``lam``) of A = [[0, I], [A2, A1]] from ``theta``
    (4, 2): the roots of det(λ²I − λA1 − A2) (a monic quartic) by Durand–Kerner iteration."""
    p00, p01, p10, p11 = theta[0, 0], theta[1, 0], theta[0, 1], theta[1, 1]  # A1[i, j] = theta[j, i]
    q00, q01, q10, q11 = theta[2, 0], theta[3, 0], theta[2, 1], theta[3, 1]  # A2
    c3 = -(p00 + p11)
    c2 = p00 * p11 - q00 - q11 - p01 * p10
    c1 = p00 * q11 + p11 * q00 - p01 * q10 - q01 * p10
    c0 = q00 * q11 - q01 * q10
    R = 1.0 + max(max(abs(c3), abs(c2)), max(abs(c1), abs(c0)))
    z = complex(0.4, 0.9)
    for k in range(4):
        lam[k] = R * 0.5 * z ** (k + 1)
    for _it in range(500):
        delta = 0.0
        for k in range(4):
            x = lam[k]
            num = (((x + c3) * x + c2) * x + c1) * x + c0
            den = complex(1.0, 0.0)
            for j in range(4):
                if j != k:
                    den *= x - lam[j]
            if den == 0:
                den = complex(1e-300, 0.0)
            step = num / den
            lam[k] = x - step
            delta = max(delta, abs(step))
        if delta < 1e-15 * R:
            break


@njit(cache=True)
def ar_features_theta(theta, fps, out):
    """:func:`ar_features` from ``theta`` (4, 2) (see :func:`ar2_fit_ring`) in numba; writes
    ``out`` (4,) = [β1 f1 β2 f2]."""
    lam = np.empty(4, dtype=np.complex128)
    companion_eigvals(theta, lam)
    scale = 0.0
    for i in range(4):
        scale = max(scale, abs(lam[i]))
    for i in range(4):  # roots of a real polynomial: snap tiny imaginary parts
        if abs(lam[i].imag) < 1e-7 * max(scale, 1e-12):
            lam[i] = complex(lam[i].real, 0.0)
    mags = np.abs(lam)
    order = np.argsort(-mags, kind="mergesort")
    used = np.zeros(4, np.bool_)
    tau = 1.0 / fps
    m = 0
    for ii in range(4):
        i = order[ii]
        if used[i]:
            continue
        used[i] = True
        li = lam[i]
        if li.imag != 0.0:
            best, bd = -1, 1e300
            for j in range(4):
                if not used[j]:
                    d = abs(lam[j] - np.conj(li))
                    if d < bd:
                        best, bd = j, d
            if best >= 0 and bd < 1e-6 * max(1.0, abs(li)):
                used[best] = True
            li = complex(li.real, abs(li.imag))
        mag = max(abs(li), 1e-12)
        out[2 * m] = np.log(1.0 / mag) / tau
        out[2 * m + 1] = np.arctan2(li.imag, li.real) / (2 * np.pi * tau)
        m += 1
        if m == 2:
            break
    while m < 2:
        out[2 * m] = np.log(1.0 / 1e-12) / tau
        out[2 * m + 1] = 0.0
        m += 1

"""Recursive least squares with a forgetting factor (seed §3.2.2.1, eq. 3.2–3.3).

Model: ``y(t) = Θᵀ φ(t) + e(t)`` with regressor φ (p,), output y (q,), parameters Θ (p, q);
all outputs share the regressor, so one gain and one covariance P (p, p) serve them all.
For the limb AR(2) model, φ(t) = [x(t-1); x(t-2)] (4,), y = x(t) (2,), and
Θᵀ = [A1 A2] (2×4).

RLS minimises eq. 3.2, V_t(Θ) = Σ_k λ^(t-k) ‖y(k) − Θᵀ φ(k)‖² + λ^t δ ‖Θ − Θ0‖² (the second
term is the prior from P(0) = I/δ), whose minimiser is eq. 3.3,
Θ(t) = (Σ λ^(t-k) φ φᵀ + λ^t δ I)⁻¹ (Σ λ^(t-k) φ yᵀ + λ^t δ Θ0).

Numerical stability over long runs (DESIGN §8): the textbook update lets P drift away from
symmetric and blow up; here P is re-symmetrised every step, and its trace is capped at
``trace_max`` (covariance wind-up: with λ < 1 and no excitation, e.g. a limb at rest, P grows
as λ^(-t)). The cap never triggers while the data excite the model.
"""
from __future__ import annotations

from numba import njit


@njit(cache=True)
def rls_update(theta, P, phi, y, lam, trace_max, work):
    """One RLS step in place.

    Parameters
    ----------
    theta : (p, q) float64 parameters, updated.
    P : (p, p) float64 inverse weighted information matrix, updated (kept symmetric).
    phi : (p,) regressor. y : (q,) observation.
    lam : forgetting factor λ in (0, 1]. trace_max : cap on trace(P) (anti wind-up).
    work : (p,) float64 scratch.

    Returns the a-priori error norm² ‖y − Θᵀφ‖².
    """
    p, q = theta.shape
    # Pφ and φᵀPφ
    denom = lam
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += P[i, j] * phi[j]
        work[i] = acc
        denom += phi[i] * acc
    err2 = 0.0
    for c in range(q):
        pred = 0.0
        for i in range(p):
            pred += theta[i, c] * phi[i]
        e = y[c] - pred
        err2 += e * e
        # Θ += k eᵀ,  k = Pφ / (λ + φᵀPφ)
        for i in range(p):
            theta[i, c] += work[i] / denom * e
    # P = (P − k φᵀ P) / λ, re-symmetrised; trace capped
    tr = 0.0
    for i in range(p):
        for j in range(i, p):
            v = (P[i, j] - work[i] * work[j] / denom) / lam
            if j > i:
                v = 0.5 * (v + (P[j, i] - work[j] * work[i] / denom) / lam)
            P[i, j] = v
            P[j, i] = v
        tr += P[i, i]
    if tr > trace_max:
        sc = trace_max / tr
        for i in range(p):
            for j in range(p):
                P[i, j] *= sc
    return err2


@njit(cache=True)
def rls1_update(state, y, lam):
    """Scalar RLS estimate of a slowly varying level (the seed's 1-D RLS smoothing of d(t)).

    ``state`` (2,) = [estimate, p] updated in place; returns the new estimate. In steady state
    the gain is 1 − λ (an exponential smoother with time constant 1/(1 − λ) samples).
    """
    k = state[1] / (lam + state[1])
    state[0] += k * (y - state[0])
    state[1] = (1.0 - k) * state[1] / lam
    return state[0]


"""RLS with forgetting (streamer.segment.rls) against least-squares oracles (seed eq. 3.2–3.3)."""
import numpy as np

from streamer.segment.rls import rls1_update, rls_update


def _data(rng, T=200, p=4, q=2, noise=0.1):
    phi = rng.normal(size=(T, p))
    theta = rng.normal(size=(p, q))
    y = phi @ theta + noise * rng.normal(size=(T, q))
    return phi, y


def _run(phi, y, lam, delta, trace_max=1e300):
    """Run the kernel over the rows of phi (T, p), y (T, q); returns Θ, P and Θ(t) (T, p, q)."""
    p, q = phi.shape[1], y.shape[1]
    theta = np.zeros((p, q))
    P = np.eye(p) / delta
    hist, work = np.empty((len(phi), p, q)), np.empty(p)
    for t in range(len(phi)):
        rls_update(theta, P, phi[t], y[t], lam, trace_max, work)
        hist[t] = theta
    return theta, P, hist


def test_lambda_one_equals_lstsq():
    rng = np.random.default_rng(0)
    phi, y = _data(rng)
    delta = 1e-9  # negligible prior
    theta, _, _ = _run(phi, y, 1.0, delta)
    ref = np.linalg.lstsq(phi, y, rcond=None)[0]
    np.testing.assert_allclose(theta, ref, atol=1e-8)


def test_lambda_one_with_prior_equals_ridge_lstsq():
    rng = np.random.default_rng(1)
    phi, y = _data(rng, T=30)
    delta = 0.5
    theta, _, _ = _run(phi, y, 1.0, delta)
    A = np.vstack([phi, np.sqrt(delta) * np.eye(4)])
    b = np.vstack([y, np.zeros((4, 2))])
    np.testing.assert_allclose(theta, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-10)


def test_forgetting_equals_weighted_lstsq():
    """eq. 3.2: weights λ^(t−k) on the data, λ^t δ on the prior."""
    rng = np.random.default_rng(2)
    phi, y = _data(rng, T=150)
    lam, delta = 0.95, 1e-3
    _theta, _, hist = _run(phi, y, lam, delta)
    for t in (10, 70, 149):
        w = lam ** (t - np.arange(t + 1))
        sw = np.sqrt(w)[:, None]
        A = np.vstack([phi[:t + 1] * sw, np.sqrt(lam ** (t + 1) * delta) * np.eye(4)])
        b = np.vstack([y[:t + 1] * sw, np.zeros((4, 2))])
        np.testing.assert_allclose(hist[t], np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-8)


def test_tracks_a_parameter_change():
    rng = np.random.default_rng(3)
    phi, _ = _data(rng, T=400)
    th1, th2 = rng.normal(size=(4, 2)), rng.normal(size=(4, 2))
    y = np.vstack([phi[:200] @ th1, phi[200:] @ th2])
    theta, _, hist = _run(phi, y, 0.9, 1e-2)
    np.testing.assert_allclose(hist[190], th1, atol=1e-6)
    np.testing.assert_allclose(theta, th2, atol=1e-6)


def test_stable_over_20000_steps_with_idle_periods():
    """DESIGN §8: the textbook update blows up after ~3000 steps at λ = 0.99."""
    rng = np.random.default_rng(4)
    T = 20000
    # AR(2)-like regressors, with long stretches of no excitation (a limb at rest)
    x = np.zeros((T + 2, 2))
    for t in range(2, T + 2):
        x[t] = 1.6 * x[t - 1] - 0.8 * x[t - 2] + rng.normal(size=2) * (0.0 if 2500 <= t % 5000 < 4000 else 1.0)
    phi = np.hstack([x[1:-1], x[:-2]])
    y = x[2:]
    _theta, P, hist = _run(phi, y, 0.99, 1e-2, trace_max=1e8)
    assert np.all(np.isfinite(hist))
    assert np.allclose(P, P.T)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    assert np.trace(P) <= 1e8 * (1 + 1e-9)
    # in the last excited stretch (t ≥ 19000, after an idle one) the true A is recovered
    true = np.array([[1.6, 0.0], [0.0, 1.6], [-0.8, 0.0], [0.0, -0.8]])
    np.testing.assert_allclose(hist[-1], true, atol=0.05)


def test_scalar_rls_is_exponential_smoother():
    lam = 0.8
    st = np.array([0.0, 1.0])
    ys = np.random.default_rng(6).normal(size=300)
    for y in ys:
        est = rls1_update(st, y, lam)
    # steady-state gain 1 − λ: replay the last 100 samples as an EMA from the state at t = 200
    st2 = np.array([0.0, 1.0])
    for y in ys[:200]:
        rls1_update(st2, y, lam)
    e = st2[0]
    for y in ys[200:]:
        e += (1 - lam) * (y - e)
    assert abs(est - e) < 1e-6
    np.testing.assert_allclose(st[1], 1 - lam, atol=1e-9)

"""HMM/MFS kernels against oracles: hmmlearn, a product-space HMM, a published example."""
import itertools

import numpy as np
import pytest

from streamer.recognise.hmm import MFSHMM, ForwardState, ModelBank, backward_scaling, forward_scaling, softmax
from streamer.recognise.hmm_train import TrainParams, fit, mix_uniform

hmmlearn = pytest.importorskip("hmmlearn.hmm")


def random_model(rng, n, ks, left_right=False):
    ks = np.asarray(ks, np.int64)
    start = rng.dirichlet(np.ones(n))
    trans = rng.dirichlet(np.ones(n), size=n)
    if left_right:
        trans = np.triu(trans)
        trans /= trans.sum(1, keepdims=True)
        start = np.eye(n)[0]
    emis = np.zeros((len(ks), n, ks.max()))
    for s, k in enumerate(ks):
        emis[s, :, :k] = rng.dirichlet(np.ones(k), size=n)
    return MFSHMM(start, trans, emis, ks)


def sample(rng, m, T):
    q = rng.choice(m.n_states, p=m.startprob)
    out = np.zeros((T, m.n_streams), np.int64)
    for t in range(T):
        for s in range(m.n_streams):
            out[t, s] = rng.choice(m.n_symbols[s], p=m.emis[s, q, :m.n_symbols[s]])
        q = rng.choice(m.n_states, p=m.transmat[q])
    return out


def categorical(m, start, trans, emis):
    h = hmmlearn.CategoricalHMM(n_components=len(start), init_params="", params="")
    h.n_features = emis.shape[1]
    h.startprob_, h.transmat_, h.emissionprob_ = start, trans, emis
    return h


def test_one_stream_equals_hmmlearn_score():
    rng = np.random.default_rng(1)
    for _trial in range(5):
        m = random_model(rng, 4, [6])
        obs = sample(rng, m, 40)
        h = categorical(m, m.startprob, m.transmat, m.emis[0])
        assert m.score(obs, floor=0.0) == pytest.approx(h.score(obs), abs=1e-9)


def test_four_streams_equal_product_space_hmm():
    rng = np.random.default_rng(2)
    ks = [3, 2, 3, 2]
    m = random_model(rng, 3, ks)
    combos = list(itertools.product(*[range(k) for k in ks]))
    prod = np.array([[np.prod([m.emis[s, j, c[s]] for s in range(4)]) for c in combos]
                     for j in range(3)])
    h = categorical(m, m.startprob, m.transmat, prod)
    index = {c: i for i, c in enumerate(combos)}
    for _ in range(3):
        obs = sample(rng, m, 25)
        flat = np.array([[index[tuple(o)]] for o in obs])
        assert m.score(obs, floor=0.0) == pytest.approx(h.score(flat), abs=1e-9)


def test_umbrella_example_wikipedia():
    """Wikipedia, "Forward–backward algorithm", worked example (Russell & Norvig's umbrella
    world): T = [[0.7, 0.3], [0.3, 0.7]], P(umbrella | rain) = 0.9, P(umbrella | no rain) =
    0.2, prior [0.5, 0.5], evidence umbrella, umbrella, no umbrella, umbrella, umbrella.
    Published normalised forward messages f_{0:1..5} and smoothed posteriors (4 decimals)."""
    trans = np.array([[0.7, 0.3], [0.3, 0.7]])
    emis = np.array([[[0.9, 0.1], [0.2, 0.8]]])  # symbol 0 = umbrella
    start = trans.T @ np.array([0.5, 0.5])        # Wikipedia applies T before the first evidence
    m = MFSHMM(start, trans, emis, np.array([2]))
    obs = np.array([[0], [0], [1], [0], [0]])
    lp, fwd, scale = forward_scaling(m.startprob, m.transmat, m.frame_probs(obs, 0.0))
    np.testing.assert_allclose(fwd[:, 0], [0.8182, 0.8834, 0.1907, 0.7308, 0.8673], atol=1e-4)
    gamma = fwd * backward_scaling(m.transmat, m.frame_probs(obs, 0.0), scale)
    np.testing.assert_allclose(gamma[:, 0], [0.8673, 0.8204, 0.3075, 0.8204, 0.8673], atol=1e-4)
    assert lp == pytest.approx(np.sum(np.log(scale)))


def test_incremental_forward_equals_batch_on_every_prefix():
    rng = np.random.default_rng(3)
    models = [random_model(rng, 4, [5, 4, 3, 3], left_right=c % 2 == 0) for c in range(5)]
    obs = sample(rng, models[1], 30)
    bank = ModelBank(models, floor=1e-3)
    fs = ForwardState(bank)
    for t in range(len(obs)):
        ll = fs.update(obs[t])
        np.testing.assert_allclose(ll, [mm.score(obs[:t + 1], 1e-3) for mm in models], rtol=1e-10)
    fs.reset()
    np.testing.assert_allclose(fs.update(obs[0]), [mm.score(obs[:1], 1e-3) for mm in models])


def test_impossible_symbols_do_not_kill_the_stream():
    rng = np.random.default_rng(4)
    m = random_model(rng, 3, [4, 4])
    m.emis[0, :, 2] = 0.0                     # symbol 2 of stream 0 impossible everywhere
    m.emis[0] /= m.emis[0].sum(-1, keepdims=True)
    dead = MFSHMM(np.array([1.0, 0, 0]), np.eye(3), np.zeros((2, 3, 4)), np.array([4, 4]))
    fs = ForwardState(ModelBank([m, dead], floor=0.0))
    ll = fs.update(np.array([2, 1]))         # impossible for both with floor 0
    assert np.all(ll == -np.inf)
    fs = ForwardState(ModelBank([m, dead], floor=1e-4))
    for o in ([2, 1], [99, 0], [-1, 3], [1, -1]):   # zero prob, out of range, unknown limb
        ll = fs.update(np.array(o))
        assert np.all(np.isfinite(ll))
    p = softmax(np.array([0.0, -np.inf, -1.0]))
    assert p[1] == 0 and p.sum() == pytest.approx(1.0)


def test_unknown_symbol_is_marginalised():
    rng = np.random.default_rng(5)
    m = random_model(rng, 3, [4, 4])
    obs = sample(rng, m, 10)
    one = MFSHMM(m.startprob, m.transmat, m.emis[1:], m.n_symbols[1:])
    masked = obs.copy()
    masked[:, 0] = -1
    assert m.score(masked, 0.0) == pytest.approx(one.score(obs[:, 1:], 0.0), abs=1e-12)


@pytest.mark.parametrize("topology,prior,eps", [("ergodic", 0.0, 0.0), ("left-right", 0.0, 0.0),
                                                ("left-right", 0.5, 0.0), ("left-right", 0.1, 0.05)])
def test_baum_welch_objective_never_decreases(topology, prior, eps):
    rng = np.random.default_rng(6)
    true = random_model(rng, 3, [4, 3, 4, 3], left_right=topology == "left-right")
    seqs = [sample(rng, true, int(rng.integers(8, 20))) for _ in range(15)]
    p = TrainParams(n_states=3, topology=topology, n_iter=30, tol=0.0, n_restarts=2, seed=1,
                    emission_prior=prior, transition_prior=prior, symbol_noise=eps)
    m = fit(seqs, true.n_symbols, p)
    h = np.array(p.history)
    assert len(h) > 5 and np.all(np.diff(h) >= -1e-8 * np.abs(h[:-1]))
    assert np.allclose(m.transmat.sum(1), 1) and np.allclose(m.emis.sum(-1), 1)
    if topology == "left-right":
        assert np.all(np.tril(m.transmat, -1) == 0)


def test_baum_welch_learns_discriminative_models():
    rng = np.random.default_rng(7)
    truths = [random_model(rng, 3, [5, 5, 4, 4], left_right=True) for _ in range(3)]
    train = [[sample(rng, t, 12) for _ in range(20)] for t in truths]
    models = [fit(s, truths[0].n_symbols, TrainParams(n_states=3, seed=c)) for c, s in enumerate(train)]
    bank = ModelBank(models)
    correct = 0
    for c, t in enumerate(truths):
        for _ in range(10):
            correct += int(np.argmax(bank.score(sample(rng, t, 12))) == c)
    assert correct >= 27


def test_mix_uniform_is_the_substitution_channel():
    rng = np.random.default_rng(8)
    m = random_model(rng, 3, [4, 2, 3, 4])
    b = mix_uniform(m.emis, m.n_symbols, 0.2)
    for s, K in enumerate(m.n_symbols):
        assert np.allclose(b[s, :, :K], 0.8 * m.emis[s, :, :K] + 0.2 / K)
        assert np.all(b[s, :, K:] == 0)
    assert np.allclose(b.sum(-1), 1)
    assert np.array_equal(mix_uniform(m.emis, m.n_symbols, 0.0), m.emis)


def test_noise_aware_em_is_the_channel_mle():
    # one state, frequencies f = (0.6, 0.3, 0.1, 0): symbol 3 is rarer than the channel's
    # floor ε/K, so the constrained MLE of b' = (1 − ε) b + ε/K has b_3 = 0, b'_3 = ε/K and
    # (KKT, f_k / b'_k equal on the support) b'_k = (1 − ε/K) f_k for k < 3
    rng = np.random.default_rng(9)
    eps, K = 0.3, 4
    seqs = [rng.permutation(np.repeat(np.arange(K), [60, 30, 10, 0]))[:, None] for _ in range(20)]
    p = TrainParams(n_states=1, n_iter=3000, tol=0.0, n_restarts=1, emission_prior=0.0,
                    transition_prior=0.0, symbol_noise=eps)
    got = fit(seqs, [K], p).emis[0, 0]
    assert np.allclose(got, [(1 - eps / K) * 0.6, (1 - eps / K) * 0.3, (1 - eps / K) * 0.1, eps / K], atol=1e-4)
    h = np.array(p.history)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[:-1]))
    plain = fit(seqs, [K], TrainParams(n_states=1, n_restarts=1, emission_prior=0.0, transition_prior=0.0))
    assert np.allclose(plain.emis[0, 0], [0.6, 0.3, 0.1, 0.0], atol=1e-9)

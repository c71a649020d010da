"""tools/baselines.py (the baselines of tools/eval_real.py): the normalisation is invariant to
where the performer stands, which way they face and their size; gaps are filled; both baselines
separate two easy synthetic actions."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def B():
    spec = importlib.util.spec_from_file_location("baselines", REPO / "tools" / "baselines.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _clips(action, n, seed):
    from streamer.synth.motion import generate_action, random_performer
    rng = np.random.default_rng(seed)
    return [(generate_action(action, random_performer(rng), rng).joints, action) for _ in range(n)]


def test_normalise_removes_position_yaw_and_size(B):
    j, _ = _clips("kick", 1, 0)[0]
    a = np.radians(70)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = 1.3 * j @ R.T + np.array([2.0, -1.0, 0.3])
    np.testing.assert_allclose(B.normalise(moved), B.normalise(j), atol=1e-9)
    x = B.normalise(j)
    assert np.abs(x[:, 0]).max() < 1e-12                                  # pelvis at the origin
    from streamer.skeleton import JOINT_INDEX as J
    assert (x[:, J["l_shoulder"], 0] > x[:, J["r_shoulder"], 0]).mean() > 0.9   # left = +x
    assert np.median(np.linalg.norm(x[:, J["neck"]], axis=1)) == pytest.approx(1.0)


def test_fill_missing_takes_the_nearest_observation(B):
    j = np.arange(5 * 16 * 3, dtype=float).reshape(5, 16, 3)
    j[[0, 2, 3], 4] = np.nan
    j[:, 7] = np.nan
    f = B.fill_missing(j)
    assert np.isfinite(f).all() and (f[:, 7] == 0).all()
    np.testing.assert_array_equal(f[[0, 2, 3], 4], j[[1, 1, 4], 4])


def test_both_baselines_tell_two_actions_apart(B):
    train = _clips("kick", 6, 1) + _clips("punch", 6, 2)
    test = _clips("kick", 3, 3) + _clips("punch", 3, 4)
    truth = [y for _, y in test]
    assert B.lr_baseline(train, test) == truth
    assert B.hmm_baseline(train, test, 30.0) == truth
    assert B.lr_features(train[0][0]).shape == (2 * 20 * 45,)


def test_streamed_lr_finds_the_units_of_a_held_out_session(B):
    """The sliding-window logistic regression (the streamed baseline of UTKinect) trained on
    sessions with rests finds a held-out session's units: their classes in order, each label
    overlapping its unit and final after the unit's start, rests left unlabelled."""
    from streamer.synth.motion import generate_session, random_performer
    rng = np.random.default_rng(5)
    script = ["kick", "rest", "punch", "rest", "kick", "rest", "punch", "rest"]

    def session():
        m = generate_session(script, random_performer(rng), rng, rest_s=(2.0, 3.0))
        return m.joints, m.units
    train = [session() for _ in range(4)]
    (test, truth), = [session()]
    units, = B.lr_streamed(train, [test], 30.0, window_s=1.0, hop_s=0.2, smooth=3, min_windows=2)
    assert [c for *_, c, _ in units] == [c for *_, c in truth]
    for (s, e, _, done), (ts, te, _) in zip(units, truth):
        assert min(e, te) - max(s, ts) > 0 and ts < done <= len(test)
    assert B._mode(["a", "b", "b", "a"], "a") == "a" and B._mode(["a", "b", "b"], "a") == "b"

"""Plain baselines for ``tools/eval_real.py``, measured in the same run as ours: what a careful
newcomer would try first on skeleton clips. Both classify given units (a clip, or a true unit
cut out of a continuous recording: they are told the boundaries ours has to find).

Shared normalisation (:func:`normalise`): missing joints filled from their nearest observation
in time; every frame pelvis-centred; the clip turned about z so its mean across-the-body
direction (left minus right hip + shoulder) is +x (the performer then faces −y); scaled by the
clip's median pelvis–neck distance.

* **Logistic regression** (:func:`lr_baseline`): the normalised clip resampled to 20 frames
  (linear in time), its 15 non-pelvis joints (45 numbers a frame) and their frame-to-frame
  differences → 1,800 features, standardised, multinomial L2 logistic regression (C = 1,
  scikit-learn). The issue quotes this at 71.3 % on MSR Action3D AS1–3.
* **Gaussian HMM** (:func:`hmm_baseline`): per-frame features = the 45 normalised coordinates
  and their velocity (per second), standardised over the training frames; one hmmlearn
  ``GaussianHMM`` per class (5 states, diagonal covariances, 25 EM iterations); a unit gets the
  class of the highest log-likelihood.
"""
from __future__ import annotations

import itertools
import logging

import numpy as np

from streamer.skeleton import JOINT_INDEX as J

BODY = [i for i in range(16) if i != J["pelvis"]]


def fill_missing(j: np.ndarray) -> np.ndarray:
    """(T, 16, 3) with NaN joints replaced by their nearest observed value in time (0 if never seen)."""
    j = np.array(j, np.float64)
    t = np.arange(len(j))
    for k in range(j.shape[1]):
        ok = np.isfinite(j[:, k]).all(axis=1)
        if not ok.any():
            j[:, k] = 0.0
        elif not ok.all():
            idx = np.flatnonzero(ok)
            near = idx[np.clip(np.searchsorted(idx, t), 0, len(idx) - 1)]
            prev = idx[np.clip(np.searchsorted(idx, t) - 1, 0, len(idx) - 1)]
            use = np.where(np.abs(prev - t) <= np.abs(near - t), prev, near)
            j[~ok, k] = j[use[~ok], k]
    return j


def normalise(j: np.ndarray) -> np.ndarray:
    """Pelvis-centred, yaw- and size-normalised (T, 16, 3) (module docstring)."""
    j = fill_missing(j)
    x = j - j[:, J["pelvis"]][:, None]
    across = (x[:, J["l_hip"]] - x[:, J["r_hip"]] + x[:, J["l_shoulder"]] - x[:, J["r_shoulder"]]).mean(axis=0)
    a = np.arctan2(across[1], across[0])
    c, s = np.cos(-a), np.sin(-a)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    size = np.median(np.linalg.norm(x[:, J["neck"]], axis=1))
    return x @ R.T / max(float(size), 1e-6)


def lr_features(j: np.ndarray, n: int = 20) -> np.ndarray:
    x = normalise(j)[:, BODY].reshape(len(j), -1)
    src = np.linspace(0.0, 1.0, len(x)) if len(x) > 1 else np.zeros(1)
    dst = np.linspace(0.0, 1.0, n)
    r = np.stack([np.interp(dst, src, x[:, c]) for c in range(x.shape[1])], axis=1)
    return np.concatenate([r.ravel(), np.diff(r, axis=0, prepend=r[:1]).ravel()])


def _fit_lr(X: np.ndarray, y: list[str]):
    """The standardised multinomial L2 logistic regression (C = 1) fitted on (X, y): its predict
    function of a feature matrix."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler
    sc = StandardScaler().fit(X)
    m = LogisticRegression(C=1.0, max_iter=3000).fit(sc.transform(X), y)
    return lambda F: list(m.predict(sc.transform(F))) if len(F) else []


def lr_baseline(train: list[tuple[np.ndarray, str]], test: list[tuple[np.ndarray, str]]) -> list[str]:
    """Predicted labels of ``test`` units ((T, 16, 3) joints, label) after fitting on ``train``."""
    predict = _fit_lr(np.array([lr_features(j) for j, _ in train]), [y for _, y in train])
    return predict(np.array([lr_features(j) for j, _ in test]))


def frame_features(j: np.ndarray, fps: float) -> np.ndarray:
    x = normalise(j)[:, BODY].reshape(len(j), -1)
    return np.concatenate([x, np.diff(x, axis=0, prepend=x[:1]) * fps], axis=1)


def hmm_baseline(train: list[tuple[np.ndarray, str]], test: list[tuple[np.ndarray, str]], fps: float,
                 n_states: int = 5, seed: int = 0) -> list[str]:
    """Predicted labels of ``test`` units by per-class Gaussian HMMs (module docstring)."""
    from hmmlearn.hmm import GaussianHMM
    logging.getLogger("hmmlearn").setLevel(logging.ERROR)   # "not converging" notes at 25 iterations
    feats = [(frame_features(j, fps), y) for j, y in train]
    allf = np.concatenate([f for f, _ in feats])
    mu, sd = allf.mean(axis=0), allf.std(axis=0) + 1e-6
    models = {}
    for c in sorted({y for _, y in feats}):
        seqs = [(f - mu) / sd for f, y in feats if y == c]
        k = max(1, min(n_states, min(len(s) for s in seqs)))
        m = GaussianHMM(n_components=k, covariance_type="diag", n_iter=25, random_state=seed, min_covar=1e-2)
        models[c] = m.fit(np.concatenate(seqs), [len(s) for s in seqs])
    out = []
    for j, _ in test:
        f = (frame_features(j, fps) - mu) / sd
        out.append(max(models, key=lambda c: models[c].score(f)))
    return out


def lr_windows(j: np.ndarray, fps: float, window_s: float, hop_s: float) -> tuple[np.ndarray, np.ndarray]:
    """LR features of the windows ``[e − W, e)`` ending every ``hop_s`` (from the first full
    window) of a recording (T, 16, 3) at ``fps``: (features (n, 1800), window ends (n,) frames)."""
    w, h = max(2, round(window_s * fps)), max(1, round(hop_s * fps))
    ends = np.arange(w, len(j) + 1, h)
    return (np.array([lr_features(j[e - w:e]) for e in ends]) if len(ends) else np.zeros((0, 1800))), ends


def _mode(labels: list[str], own: str) -> str:
    """The most frequent of ``labels``; on a tie ``own`` if it is among the most frequent."""
    return max(sorted(set(labels)), key=lambda c: (labels.count(c), c == own))


def _window_classes(ends: np.ndarray, w: int, units: list[tuple[int, int, str]]) -> list[str]:
    """Training class of each window ``[e − w, e)``: the unit covering at least half of it, else
    ``background``."""
    cover = np.zeros((len(ends), len(units) + 1))
    cover[:, -1] = 0.5                        # background unless a unit covers at least as much
    for k, (s, e, _) in enumerate(units):
        cover[:, k] = np.clip(np.minimum(ends, e) - np.maximum(ends - w, s), 0, None) / w
    names = [c for *_, c in units] + ["background"]
    return [names[k] for k in cover.argmax(1)]


def lr_streamed(train: list[tuple[np.ndarray, list[tuple[int, int, str]]]], test: list[np.ndarray], fps: float,
                window_s: float = 2.0, hop_s: float = 0.2, smooth: int = 1, min_windows: int = 2) -> list[list[tuple]]:
    """The logistic regression run over whole recordings as a streaming recogniser: the same
    features on a sliding window (``window_s``, every ``hop_s``), trained on the training
    recordings' windows (:func:`_window_classes`); each test window gets the most frequent
    prediction of the ``smooth`` windows centred on it (a delay of ``smooth // 2`` hops) and a
    run of ≥ ``min_windows`` windows of one class (not background) is a unit from its first
    window's start to its last window's end, final when the run ends. ``train``: (joints, true
    units as (start, end, class) frames); returns per test recording its units (start, end,
    class, frame at which the label is final)."""
    w, h = max(2, round(window_s * fps)), smooth // 2
    windows = [(lr_windows(j, fps, window_s, hop_s), units) for j, units in train]
    predict = _fit_lr(np.concatenate([f for (f, _), _ in windows]),
                      [c for (_, ends), units in windows for c in _window_classes(ends, w, units)])
    out = []
    for j in test:
        f, ends = lr_windows(j, fps, window_s, hop_s)
        raw = predict(f)
        pred = [_mode(raw[max(0, i - h):i + h + 1], r) for i, r in enumerate(raw)]
        units = []
        for lab, run in itertools.groupby(range(len(pred)), key=pred.__getitem__):
            idx = list(run)
            k, r = idx[0], idx[-1]
            if lab != "background" and len(idx) >= min_windows:
                done = int(ends[min(r + 1 + h, len(ends) - 1)]) if r + 1 < len(ends) else len(j)
                units.append((int(ends[k] - w), int(ends[r]), lab, done))
        out.append(units)
    return out

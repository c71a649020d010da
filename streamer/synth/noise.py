"""Measurement realism for skeleton-level data: joint noise and occlusion dropouts."""
from __future__ import annotations

import numpy as np

from streamer.errors import ConfigError


def corrupt(joints: np.ndarray, rng: np.random.Generator, noise_mm: float = 0.0, dropout: float = 0.0,
            burst_frames: float = 3.0) -> np.ndarray:
    """Measurement realism: isotropic Gaussian noise and NaN dropouts.

    Parameters
    ----------
    joints : (T, 16, 3) metres.  noise_mm : per-coordinate σ in millimetres.
    dropout : expected fraction of missing joint observations, in [0, 1).
    burst_frames : mean length of a dropout run (occlusions last several frames); 1 = independent.

    Returns
    -------
    (T, 16, 3) float64 copy; a dropped joint has all three coordinates NaN.
    """
    if not 0.0 <= dropout < 1.0:
        raise ConfigError(f"dropout = {dropout} must be in [0, 1)")
    if noise_mm < 0:
        raise ConfigError(f"noise_mm = {noise_mm} must be >= 0")
    out = np.array(joints, dtype=np.float64, copy=True)
    if noise_mm > 0:
        out += rng.normal(0.0, noise_mm * 1e-3, size=out.shape)
    if dropout > 0:
        T, J = out.shape[:2]
        burst = max(1.0, float(burst_frames))
        p_off = min(1.0, dropout / (burst * (1.0 - dropout)))   # two-state Markov chain, stationary = dropout
        p_on = 1.0 / burst
        u = rng.random((T, J))
        miss = np.empty((T, J), bool)
        state = rng.random(J) < dropout
        for t in range(T):
            state = np.where(state, u[t] >= p_on, u[t] < p_off)
            miss[t] = state
        out[miss] = np.nan
    return out

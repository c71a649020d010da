"""Isolated clips that are not trimmed: each class chain between two **filler** states.

A single-action clip from a user is rarely cut to the action: the performer stands, walks in or
turns before and after. Scored by a class HMM alone, those frames must be explained by its first
and last states, and a clip can go to the class whose end states look most like the idling.
Here each class's left-to-right chain gets a filler state before it and one after it (the
keyword-spotting construction: filler* → class → filler*), so the clip's log-likelihood under
class c sums over every placement of the action inside the clip.

The filler's emission is an **online garbage** score (Bourlard et al. 1994, as in keyword
spotting): at each observation the log-mean of the ``FILLER_TOP`` best state likelihoods of all
classes, minus ``FILLER_PENALTY`` nats per observation dimension. So the filler explains a frame
only about as well as the best class states, less a margin: frames the action explains go to
the chain, frames no class wants (idling, other motion) go to the filler. Nothing about the
classes is learnt for it. Measured (docs/real-data.md, "UTKinect-Action3D as isolated actions"):
untrimmed clips gain (UTKinect units with ≤ 1.5 s around them 85.9 → 91.9 %), trimmed sets move
within a clip or two (MSR test unchanged, HDM05 test 99 → 98 %, MSR validation −2 of 341).
"""
from __future__ import annotations

import numpy as np

from streamer.recognise.frames.kernels import forward_loglik
from streamer.recognise.frames.model import FramesModel

#: filler margin [nats per observation dimension] below the online-garbage score
FILLER_PENALTY = 1.3
#: the online-garbage score averages this many best state likelihoods
FILLER_TOP = 5
#: probability per observation of leaving the leading filler for the class chain
FILLER_EXIT = 0.05


def filler_chains(model: FramesModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(log_trans (C, N+2, N+2), log_start (C, N+2), log_end (C, N+2)) of every class chain with
    filler state 0 before it and N + 1 after it; a clip may start in either the filler or the
    chain (equal weight) and ends in the class's last state or the trailing filler."""
    C, N, _ = model.means.shape
    M = N + 2
    A, S, E = np.full((C, M, M), -np.inf), np.full((C, M), -np.inf), np.full((C, M), -np.inf)
    A[:, 1:-1, 1:-1] = model.log_trans
    A[:, 0, 0] = np.log1p(-FILLER_EXIT)
    A[:, 0, 1:-1] = np.log(FILLER_EXIT) + model.log_start
    A[:, 1:-1, -1] = model.log_end
    A[:, -1, -1] = 0.0
    S[:, 0] = np.log(0.5)
    S[:, 1:-1] = np.log(0.5) + model.log_start
    E[:, 1:-1] = model.log_end
    E[:, -1] = 0.0
    return A, S, E


def filler_loglik(model: FramesModel, Z: np.ndarray) -> np.ndarray:
    """log P(z_1..z_n | filler* λ_c filler*) per class (C,) for observations Z (n, Dz)."""
    C, N, Dz = model.means.shape
    if len(Z) == 0:
        return np.full(C, -np.inf)
    lb = model.state_logb(Z).reshape(len(Z), C * N)
    k = min(FILLER_TOP, C * N)
    top = -np.sort(-lb, axis=1)[:, :k]
    g = top[:, 0] + np.log(np.mean(np.exp(top - top[:, :1]), axis=1)) - FILLER_PENALTY * Dz
    lbf = np.empty((len(Z), C, N + 2))
    lbf[:, :, 1:-1] = lb.reshape(len(Z), C, N)
    lbf[:, :, 0] = lbf[:, :, -1] = g[:, None]
    out = np.full(C, -np.inf)
    forward_loglik(lbf, *filler_chains(model), out)
    return out

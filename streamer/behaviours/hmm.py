"""The behaviour HMM: every known behaviour as a left-right chain over action units, plus a
background state for units that belong to none, scored by the forward algorithm over the
recogniser's unit posteriors (one step per final action unit).

States: 0 = background; (b, k, j) = behaviour b has matched its first k units (1 ≤ k ≤ L_b)
and j (≤ ``max_insertions``) extra units have followed the k-th one since; (b, L_b, 0) =
behaviour b just completed. At a new unit t starting ``gap`` seconds of still time after the
end of the unit that made k (known exactly from j; the extra units' own time does not count),
from (b, k, j), k < L_b:

- to (b, k + 1, 0) — the unit is b's next unit — with 1 − ι − a, if gap ≤ max_gap_s[k];
- to (b, k, j + 1) — an extra unit inside b (e.g. a recogniser insertion) — with ι, if
  j < max_insertions and gap ≤ max_gap_s[k];
- otherwise b is abandoned (probability a, or all of it when the gap is too long): the mass
  returns to the background, which is where completed behaviours go too.

From the background (mass m): stay with m (1 − Σ ρ), start behaviour b — to (b, 1, 0) — with
m ρ_b (ρ = its prior rate per unit, mined as occurrences / units).

Emissions are scaled likelihoods (hybrid HMM): with q_t the recogniser's posterior over its C
classes and a uniform class prior, P(unit t | true class c) ∝ C q_t(c). A state that expects
class c emits ``(1 − σ) C q_t(c) + σ`` — σ (``substitution``) is the chance that the unit is
something else anyway, so an over-confident wrong label costs a factor σ, not the behaviour —
and the background and insertion states emit Σ_c π_bg(c) C q_t(c), π_bg = the class
frequencies of the units outside every behaviour (the file's ``[background]`` counts + 1 per
class; without them uniform, which makes that emission 1).

Forward (Rabiner 1989 eq. 19–20, scaled): α̃_t = (α_{t−1} A_t) ⊙ e_t, c_t = Σ α̃_t, α_t =
α̃_t / c_t = P(state at t | units 1..t). Backward over a window for fixed-lag smoothing:
β_τ = A_{τ+1} (e_{τ+1} ⊙ β_{τ+1}) / c_{τ+1}, γ_τ ∝ α_τ ⊙ β_τ.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from streamer.behaviours.sets import Behaviour
from streamer.errors import ConfigError


@dataclass(frozen=True)
class TrackerParams:
    """Scoring and decision parameters of the live tracker (see the module docstrings)."""

    p_final: float = 0.5          # smoothed P(b completed at its last unit) to publish it final
    p_provisional: float = 0.3    # P(b under way) to publish a provisional label
    substitution: float = 0.2     # σ
    insertion: float = 0.1        # ι
    max_insertions: int = 1       # extra units tolerated in a row inside a behaviour
    abandon: float = 0.05         # a: a started behaviour is left unfinished, per unit
    open_mass: float = 0.05       # decide a completion once open hypotheses claiming its units weigh less
    merge_repeats: bool = False   # a unit with the previous unit's label extends it (no step)
    decision_lag: int = 1         # otherwise decide a completion after this many more units

    def check(self) -> None:
        for name in ("p_final", "p_provisional", "substitution", "open_mass"):
            v = getattr(self, name)
            if not 0 < v < 1:
                raise ConfigError(f"behaviours: {name} = {v} must be in (0, 1)")
        if not (0 <= self.insertion < 1 and 0 <= self.abandon < 1 and self.insertion + self.abandon < 1):
            raise ConfigError(f"behaviours: insertion {self.insertion} + abandon {self.abandon} must be in [0, 1)")
        if self.decision_lag < 0:
            raise ConfigError(f"behaviours: decision_lag = {self.decision_lag} must be ≥ 0")
        if self.max_insertions < 0:
            raise ConfigError(f"behaviours: max_insertions = {self.max_insertions} must be ≥ 0")


class BehaviourHMM:
    """State layout, transitions and emissions for flat ``behaviours`` (sequences of classes)."""

    def __init__(self, behaviours: list[Behaviour], params: TrackerParams, background: dict[str, int] | None = None):
        params.check()
        self.background = dict(background or {})
        if not behaviours:
            raise ConfigError("no behaviours to track", "give a behaviour file with at least one [[behaviour]]")
        self.behaviours = behaviours
        self.p = params
        self.names = tuple(b.name for b in behaviours)
        rates = np.array([b.rate for b in behaviours])
        if rates.sum() >= 1:
            rates = rates * 0.9 / rates.sum()     # keep room for units outside every behaviour
        self.rates = rates
        beh, pos, skip = [-1], [0], [0]
        for i, b in enumerate(behaviours):
            for k in range(1, len(b.sequence) + 1):
                for j in range(params.max_insertions + 1 if k < len(b.sequence) else 1):
                    beh.append(i)
                    pos.append(k)
                    skip.append(j)
        self.beh, self.pos, self.skip = np.array(beh), np.array(pos), np.array(skip)
        self.n_states = len(beh)
        self.index = {(b, k, j): s for s, (b, k, j) in enumerate(zip(beh, pos, skip)) if b >= 0}
        self.length = np.array([len(b.sequence) for b in behaviours])
        self.done = np.array([s for s in range(1, self.n_states) if self.pos[s] == self.length[self.beh[s]]])
        self.open = np.array([s for s in range(1, self.n_states) if self.pos[s] < self.length[self.beh[s]]])
        self.match = np.array([s for s in range(1, self.n_states) if self.skip[s] == 0])
        self._cls: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}

    def start(self) -> np.ndarray:
        """α before the first unit: all mass in the background."""
        a = np.zeros(self.n_states)
        a[0] = 1.0
        return a

    def transitions(self, gap_after: np.ndarray) -> np.ndarray:
        """(S, S) A_t; ``gap_after[j]`` = still time (s) from the end of the unit j + 1 back to the new
        unit's start, the j units between not counted (inf = no such unit)."""
        S, p = self.n_states, self.p
        A = np.zeros((S, S))
        to_bg = np.zeros(S)
        to_bg[0] = 1.0
        for s in range(1, S):
            b, k, j = self.beh[s], self.pos[s], self.skip[s]
            L = self.length[b]
            if k == L:
                to_bg[s] = 1.0                     # completed: all back to the background
                continue
            ok = gap_after[j] <= self.behaviours[b].max_gap_s[k - 1]
            if ok:
                A[s, self.index[(b, k + 1, 0)]] = 1.0 - p.insertion - p.abandon
                if j < p.max_insertions:
                    A[s, self.index[(b, k, j + 1)]] = p.insertion
            to_bg[s] = 1.0 - A[s].sum()
        first = np.array([self.index[(b, 1, 0)] for b in range(len(self.behaviours))])
        # background branching: stay, or start behaviour b with its rate
        A[:, 0] += to_bg * (1.0 - self.rates.sum())
        A[:, first] += to_bg[:, None] * self.rates[None, :]
        return A

    def emissions(self, classes: tuple[str, ...], posterior: np.ndarray) -> np.ndarray:
        """(S,) e_t for a unit's posterior over ``classes`` (a class the recogniser lacks: q = 0)."""
        got = self._cls.get(classes)
        if got is None:
            where = {c: i for i, c in enumerate(classes)}
            idx = np.array([where.get(self.behaviours[self.beh[s]].sequence[self.pos[s] - 1], -1) if self.beh[s] >= 0
                            else -1 for s in range(self.n_states)])
            n = np.array([self.background.get(c, 0) + 1.0 for c in classes])
            got = self._cls[classes] = (idx, n / n.sum())
        idx, bg = got
        q = np.asarray(posterior, float)
        C = max(len(classes), 1)
        if q.shape != (len(classes),) or len(classes) == 0:
            q, bg_e = np.zeros(len(classes)), 1.0
        else:
            bg_e = float(C * bg @ q)
        qs = np.where(idx >= 0, q[np.maximum(idx, 0)] if len(q) else 0.0, 0.0)
        e = (1.0 - self.p.substitution) * C * qs + self.p.substitution
        e = np.where(self.skip == 0, e, bg_e)      # insertion states: any unit, as the background
        e[0] = bg_e
        return e


def forward_step(alpha: np.ndarray, A: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """One scaled forward step: (α_t, c_t, best predecessor of each state (S,) int64)."""
    contrib = alpha[:, None] * A                   # (S, S): α_{t−1}(i) a_ij
    a = contrib.sum(0) * e
    c = float(a.sum())
    if not c > 0:                                 # impossible unit for every state: restart in background
        out = np.zeros_like(alpha)
        out[0] = 1.0
        return out, 0.0, np.zeros(len(alpha), np.int64)
    return a / c, c, contrib.argmax(0)


def backward(steps: list[tuple[np.ndarray, np.ndarray, float]], last: np.ndarray | None = None) -> np.ndarray:
    """β at the first step of ``steps`` = [(A_{τ+1}, e_{τ+1}, c_{τ+1}), …] (β at the end = ``last`` or 1)."""
    if not steps:
        return np.ones(1) if last is None else last
    beta = np.ones(steps[0][0].shape[0]) if last is None else last.copy()
    for A, e, c in reversed(steps):
        beta = A @ (e * beta) / (c if c > 0 else 1.0)
    return beta

"""Live behaviour recognition: final action units in, :class:`BehaviourLabel` records out.

Each final unit advances the behaviour HMM (:mod:`streamer.behaviours.hmm`) by one forward
step over the unit's posterior. Decisions:

- **final**: a unit τ where some behaviour may have completed (α_τ of a completed state ≥
  ``open_mass``) becomes a candidate. It is decided once the hypotheses still in progress that
  began at or before τ — a longer behaviour that could claim the same units — weigh less than
  ``open_mass`` (usually at τ itself: no wait), else ``decision_lag`` units later (default 1:
  the next unit says whether a longer behaviour goes on): then the completed state with the
  largest smoothed posterior γ_τ (fixed-lag forward-backward over the units since τ) is
  published final if γ_τ ≥ ``p_final``. Its units
  are then taken: hypotheses that use them go back to the background. At the end of the stream
  behaviours still in progress cannot complete (β = 0 there) and pending candidates are decided.
- **repeats**: with ``merge_repeats`` (on when the file was mined so) a final unit with the
  previous unit's label extends that unit instead of stepping (cyclic actions counted per cycle).
- **provisional**: after every unit, and for each provisional ActionLabel of the growing unit (a
  tentative step that is not kept), the behaviour most probably under way — P = Σ α over its
  unfinished states ≥ ``p_provisional`` — is published with the units matched so far, when its
  name, matched count or probability (by ≥ 0.1) changed since the last provisional record.
"""
from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np

from streamer.behaviours.hmm import BehaviourHMM, TrackerParams, backward, forward_step
from streamer.behaviours.sets import Behaviour, BehaviourSet
from streamer.behaviours.timeline import Unit
from streamer.messages import BehaviourLabel

_KEEP_UNITS = 256


class BehaviourTracker:
    """``update(unit, stamp_ns) -> [BehaviourLabel]``, ``provisional(unit, stamp_ns)``,
    ``flush()``, ``reset()``. ``behaviours``: a BehaviourSet or flat :class:`Behaviour` list."""

    def __init__(self, behaviours: BehaviourSet | list[Behaviour], params: TrackerParams | None = None,
                 stats: Counter | None = None):
        flat = behaviours.flat() if isinstance(behaviours, BehaviourSet) else list(behaviours)
        bg = behaviours.background if isinstance(behaviours, BehaviourSet) else None
        self.p = params or TrackerParams()
        self.hmm = BehaviourHMM(flat, self.p, bg)
        self.stats = stats if stats is not None else Counter()
        self.max_lag = self.p.decision_lag
        self._known = tuple(sorted({c for b in flat for c in b.sequence} | set(bg or {})))
        self.reset()

    def reset(self) -> None:
        h = self.hmm
        self.t = 0
        self.alpha = h.start()
        self.paths: list[tuple[int, ...]] = [()] * h.n_states
        self.units: dict[int, Unit] = {}
        self.hist: dict[int, tuple[np.ndarray, list[tuple[int, ...]]]] = {}   # t → (α_t, paths_t)
        self.steps: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}      # t → (A_t, e_t, c_t)
        self.pending: list[int] = []
        self.taken: set[int] = set()
        self.occurrence = 0
        self.stamp_ns = 0
        self._last_prov: tuple[str, int, float] | None = None

    def restart(self) -> None:
        """A new unit stream (the recogniser restarted): afresh, but occurrences numbered on (an
        equal occurrence would read as a revision: :mod:`streamer.recognise.labels`)."""
        occurrence = self.occurrence
        self.reset()
        self.occurrence = occurrence

    # ---- one forward step --------------------------------------------------------------------
    def _step(self, alpha, paths, unit: Unit, t: int):
        h = self.hmm
        gaps = np.full(self.p.max_insertions + 1, np.inf)
        busy = 0.0                                # time the j inserted units take: no still time
        for j in range(len(gaps)):
            prev = self.units.get(t - 1 - j)
            if prev is None:
                break
            gaps[j] = unit.start_s - prev.end_s - busy
            busy += prev.end_s - prev.start_s
        A = h.transitions(gaps)
        classes, post = unit.classes, unit.posterior
        if not classes:                           # a true unit (clip, truth/units): certain of its label
            classes = self._known if unit.label in self._known else self._known + (unit.label,)
            post = tuple(float(c == unit.label) for c in classes)
        e = h.emissions(classes, np.asarray(post, float))
        a, c, bp = forward_step(alpha, A, e)
        new = []
        for s in range(h.n_states):
            if s == 0:
                new.append(())
            elif h.skip[s] == 0:
                new.append((t,) if h.pos[s] == 1 else paths[bp[s]] + (t,))
            else:
                new.append(paths[bp[s]])
        return a, new, A, e, c

    def _repeat(self, unit: Unit) -> bool:
        prev = self.units.get(self.t - 1)
        return self.p.merge_repeats and prev is not None and prev.label == unit.label

    def update(self, unit: Unit, stamp_ns: int) -> list[BehaviourLabel]:
        """A final action unit (in stream order)."""
        t = self.t
        self.stamp_ns = stamp_ns
        if self._repeat(unit):                    # the same label again: the previous unit goes on
            self.revise(unit, stamp_ns)
            self.stats["merged_repeats"] += 1
            return self._provisional(self.alpha, self.paths, stamp_ns)
        self.units[t] = unit
        self.alpha, self.paths, A, e, c = self._step(self.alpha, self.paths, unit, t)
        if c == 0.0:
            self.stats["impossible_unit"] += 1
        self.steps[t] = (A, e, c)
        self.hist[t] = (self.alpha.copy(), list(self.paths))
        self.t += 1
        h = self.hmm
        if h.done.size and self.alpha[h.done].max() >= self.p.open_mass:
            self.pending.append(t)
        out = self._decide(stamp_ns, end=False)
        self._trim()
        return out + self._provisional(self.alpha, self.paths, stamp_ns)

    def revise(self, unit: Unit, stamp_ns: int = 0) -> None:
        """The last unit now ends where ``unit`` ends (a repeat, or a revision of its final label,
        which can also end earlier: :mod:`streamer.recognise.labels`, arriving at ``stamp_ns``);
        later gaps are measured from there."""
        self.stamp_ns = max(self.stamp_ns, int(stamp_ns))
        prev = self.units.get(self.t - 1)
        if prev is not None:
            self.units[self.t - 1] = dataclasses.replace(
                prev, end_s=unit.end_s, end_ns=unit.end_ns, end_frame=unit.end_frame)

    def provisional(self, unit: Unit, stamp_ns: int) -> list[BehaviourLabel]:
        """The growing unit's provisional label: a tentative step, not kept."""
        if self._repeat(unit):
            return self._provisional(self.alpha, self.paths, stamp_ns)
        a, paths, *_ = self._step(self.alpha, self.paths, unit, self.t)
        units = self.units
        self.units = {**units, self.t: unit}
        try:
            return self._provisional(a, paths, stamp_ns)
        finally:
            self.units = units

    def flush(self, stamp_ns: int | None = None) -> list[BehaviourLabel]:
        """End of stream: decide the pending candidates (unfinished behaviours cannot complete);
        ``stamp_ns`` of the records = the last unit's unless given."""
        out = self._decide(self.stamp_ns if stamp_ns is None else stamp_ns, end=True)
        self.pending = []
        return out

    # ---- decisions ---------------------------------------------------------------------------
    def _open_claim(self, tau: int) -> float:
        h = self.hmm
        return float(sum(self.alpha[s] for s in h.open if self.paths[s] and self.paths[s][0] <= tau))

    def _decide(self, stamp_ns: int, end: bool) -> list[BehaviourLabel]:
        out: list[BehaviourLabel] = []
        h = self.hmm
        last = None
        if end:
            last = np.ones(h.n_states)
            last[h.open] = 0.0                    # an unfinished behaviour cannot complete now
        while self.pending:
            tau = self.pending[0]
            if not end and self._open_claim(tau) >= self.p.open_mass and self.t - 1 - tau < self.max_lag:
                break
            self.pending.pop(0)
            alpha, paths = self.hist[tau]
            beta = backward([self.steps[u] for u in range(tau + 1, self.t)], last)
            g = alpha * beta
            if not g.sum() > 0:
                continue
            g = g / g.sum()
            s = int(h.done[np.argmax(g[h.done])])
            if g[s] < self.p.p_final or self.taken.intersection(paths[s]):
                self.stats["behaviour_rejected"] += 1
                continue
            out.append(self._label(s, paths[s], float(g[s]), True, stamp_ns, g))
            self._take(paths[s])
        return out

    def _take(self, units: tuple[int, ...]) -> None:
        """Units of a final behaviour: hypotheses using them go back to the background."""
        self.taken.update(units)
        used = set(units)
        for s in range(1, self.hmm.n_states):
            if used.intersection(self.paths[s]):
                self.alpha[0] += self.alpha[s]
                self.alpha[s] = 0.0
                self.paths[s] = ()
        self.occurrence += 1
        self._last_prov = None

    def _trim(self) -> None:
        keep = min(self.pending, default=self.t - 1)
        for d in (self.hist, self.steps):
            for k in [k for k in d if k < keep]:
                del d[k]
        for k in [k for k in self.units if k < self.t - _KEEP_UNITS]:
            del self.units[k]
        self.taken = {u for u in self.taken if u >= self.t - _KEEP_UNITS}

    # ---- records -----------------------------------------------------------------------------
    def _under_way(self, alpha: np.ndarray) -> np.ndarray:
        """(B,) P(behaviour b under way or just completed)."""
        h = self.hmm
        return np.bincount(h.beh[1:], weights=alpha[1:], minlength=len(h.names))

    def _provisional(self, alpha, paths, stamp_ns: int) -> list[BehaviourLabel]:
        h = self.hmm
        if not h.open.size:
            return []
        per = np.bincount(h.beh[h.open], weights=alpha[h.open], minlength=len(h.names))
        b = int(np.argmax(per))
        if per[b] < self.p.p_provisional:
            self._last_prov = None
            return []
        states = h.open[h.beh[h.open] == b]
        s = int(states[np.argmax(alpha[states])])
        key = (h.names[b], int(h.pos[s]), float(per[b]))
        lp = self._last_prov
        if lp is not None and lp[:2] == key[:2] and abs(lp[2] - key[2]) < 0.1:
            return []
        self._last_prov = key
        return [self._label(s, paths[s], float(per[b]), False, stamp_ns, alpha)]

    def _label(self, s: int, path: tuple[int, ...], prob: float, final: bool, stamp_ns: int,
               dist: np.ndarray) -> BehaviourLabel:
        h = self.hmm
        us = [self.units[u] for u in path if u in self.units]
        first, last = (us[0], us[-1]) if us else (Unit("", 0, 0), Unit("", 0, 0))
        return BehaviourLabel(
            stamp_ns=int(stamp_ns), occurrence=self.occurrence, name=h.names[h.beh[s]], final=final,
            probability=round(prob, 6), matched=int(h.pos[s]), length=int(h.length[h.beh[s]]),
            start_frame=first.start_frame, end_frame=last.end_frame, start_ns=first.start_ns, end_ns=last.end_ns,
            units=tuple(u.label for u in us), behaviours=h.names,
            unit_indices=np.array([u.index for u in us], np.int64), posterior=self._under_way(dist))

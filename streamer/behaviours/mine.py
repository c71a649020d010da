"""Mining behaviours: frequent gap-constrained sequences of action units, ranked and selected by
how much they compress the timelines (minimum description length, as grammar induction does).

**Occurrences.** A sequence (s_1 … s_L) occurs in a timeline at unit positions p_1 < … < p_L
when unit p_m has label s_m, at most ``max_skip`` other units lie between p_m and p_{m+1}, and
the still time from unit p_m's end to unit p_{m+1}'s start (the skipped units' own time not
counted) is at most ``max_gap_s``. Its **support** is the largest number of occurrences whose spans [p_1, p_L] do not overlap (greedy
by earliest end, which is optimal for intervals); extending a sequence never raises it, so the
enumeration (depth first, PrefixSpan-style, from each occurrence's last unit) prunes at once.
With ``adjacent_steps`` (and ``max_skip`` > 0) a skip only *tolerates* an inserted unit, as the
live behaviour HMM's ``max_insertions`` does, and cannot make a step: every step (s_m, s_{m+1})
of a sequence must itself occur with no unit between, at the support (and within the gap).
Without it a skip invents steps — a+c from every a b c — which are no part of a behaviour.

**Standalone gain** (:func:`gain_bits`, the ``[[pattern]]`` ranking): the timelines are coded
symbol by symbol with an optimal code for their symbol frequencies, L(D) = N log2 N − Σ_s n_s
log2 n_s bits. Replacing the k chosen occurrences of a sequence of L symbols by one new symbol
each gives N' = N − k(L − 1) symbols; the model pays for the sequence and its usage count as
:mod:`streamer.behaviours.cover` counts them (SQS's code table), and with ``max_skip`` > 0 each
step of each occurrence pays log2(max_skip + 1) bits to say which unit comes next. The gain is
L(D) − L(D') − those costs: a sequence that recurs more often than its units' frequencies
predict gains, a chance pairing does not.

**Selection** (:mod:`streamer.behaviours.cover`): the behaviours are the set of frequent
sequences that describes the timelines in the fewest bits, longer ones covering first, so a
behaviour inside another (bend bend_up in march bend bend_up) keeps what the longer one leaves;
the file then writes the longer one with a reference (``["march", "bend+bend_up"]``).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from streamer.behaviours.cover import code_bits, cover, select, sequence_bits, spell, universal_bits
from streamer.behaviours.sets import Behaviour, BehaviourSet
from streamer.behaviours.timeline import Timeline, Unit, clean
from streamer.errors import ConfigError

Occurrence = tuple[int, tuple[int, ...]]      # (timeline index, unit positions)


@dataclass(frozen=True)
class MineParams:
    """``min_support``: occurrences (≥ 2), or a fraction in (0, 1) of the timelines;
    ``max_gap_s``: still time allowed between consecutive units (s); ``max_skip``: other units
    allowed between them; ``min_length``/``max_length``: action units per behaviour;
    ``min_confidence``: drop recognised units whose own posterior is lower; ``min_duration_s``:
    drop units shorter than this (a recogniser's fragments); ``merge_repeats``: fuse runs of one
    label into one unit first (cyclic actions counted per cycle); ``max_behaviours``: stop after
    this many; ``adjacent_steps``: with ``max_skip`` > 0, every step of a sequence must also occur
    with no unit between at the support (skips tolerate inserted units, they make no steps)."""

    min_support: float = 3
    max_gap_s: float = 2.0
    max_skip: int = 0
    min_length: int = 2
    max_length: int = 6
    min_confidence: float = 0.0
    min_duration_s: float = 0.0
    merge_repeats: bool = False
    max_behaviours: int = 50
    adjacent_steps: bool = False

    def check(self) -> None:
        ms = self.min_support
        if not ((0 < ms < 1) or (ms >= 2 and float(ms).is_integer())):
            raise ConfigError(f"support {ms:g} is out of range", "give a count ≥ 2 or a fraction of the timelines in (0, 1)")
        if not (self.max_gap_s >= 0 and math.isfinite(self.max_gap_s)):
            raise ConfigError(f"max gap {self.max_gap_s:g} s must be ≥ 0")
        if self.max_skip < 0:
            raise ConfigError(f"max skip {self.max_skip} must be ≥ 0")
        if not 2 <= self.min_length <= self.max_length:
            raise ConfigError(f"lengths {self.min_length}..{self.max_length} are out of range",
                              "give 2 ≤ min length ≤ max length")
        if not 0 <= self.min_confidence <= 1:
            raise ConfigError(f"min confidence {self.min_confidence:g} must be in [0, 1]")
        if not self.min_duration_s >= 0:
            raise ConfigError(f"min duration {self.min_duration_s:g} s must be ≥ 0")

    def support_count(self, n_timelines: int) -> int:
        if self.min_support < 1:
            return max(2, math.ceil(self.min_support * n_timelines))
        return int(self.min_support)


@dataclass
class Pattern:
    """A frequent sequence: ``occurrences`` (all), ``chosen`` (a largest non-overlapping set)."""

    sequence: tuple[str, ...]
    occurrences: list[Occurrence]
    chosen: list[Occurrence] = field(default_factory=list)
    gain_bits: float = 0.0

    @property
    def support(self) -> int:
        return len(self.chosen)

    @property
    def sequences(self) -> int:
        return len({i for i, _ in self.chosen})


def non_overlapping(occ: list[Occurrence]) -> list[Occurrence]:
    """A largest set of occurrences with disjoint spans (greedy by earliest end)."""
    out: list[Occurrence] = []
    last: dict[int, int] = {}
    for i, ps in sorted(occ, key=lambda o: (o[0], o[1][-1], o[1][0])):
        if ps[0] > last.get(i, -1):
            out.append((i, ps))
            last[i] = ps[-1]
    return out


def adjacent_pairs(tls: list[list[Unit]], max_gap_s: float, min_count: int) -> set[tuple[str, str]]:
    """The steps (a, b) that occur with no unit between, within ``max_gap_s``, ≥ ``min_count`` times."""
    occ: dict[tuple[str, str], list[Occurrence]] = {}
    for i, units in enumerate(tls):
        for k in range(len(units) - 1):
            if units[k + 1].start_s - units[k].end_s <= max_gap_s:
                occ.setdefault((units[k].label, units[k + 1].label), []).append((i, (k, k + 1)))
    return {ab for ab, o in occ.items() if len(non_overlapping(o)) >= min_count}


def frequent(tls: list[list[Unit]], p: MineParams, min_count: int, max_patterns: int = 100_000) -> list[Pattern]:
    """Every sequence of ``min_length``..``max_length`` units with support ≥ ``min_count``
    (with ``p.adjacent_steps``: whose every step is an :func:`adjacent_pairs` one)."""
    steps = adjacent_pairs(tls, p.max_gap_s, min_count) if p.adjacent_steps and p.max_skip > 0 else None
    first: dict[str, list[Occurrence]] = {}
    for i, units in enumerate(tls):
        for k, u in enumerate(units):
            first.setdefault(u.label, []).append((i, (k,)))
    out: list[Pattern] = []
    stack = [((lab,), occ) for lab, occ in sorted(first.items()) if len(non_overlapping(occ)) >= min_count]
    while stack and len(out) < max_patterns:
        seq, occ = stack.pop()
        if len(seq) >= p.min_length:
            out.append(Pattern(seq, occ, non_overlapping(occ)))
        ext: dict[str, list[Occurrence]] = {}
        for i, ps in occ:
            units, last = tls[i], ps[-1]
            busy = 0.0                            # skipped units' own time is no still time
            for q in range(last + 1, min(len(units), last + 2 + p.max_skip)):
                if units[q].start_s - units[last].end_s - busy > p.max_gap_s:
                    break
                ext.setdefault(units[q].label, []).append((i, ps + (q,)))
                busy += units[q].end_s - units[q].start_s
        for lab, o in sorted(ext.items()):
            if steps is not None and (seq[-1], lab) not in steps:
                continue
            if len(seq) < p.max_length and len(non_overlapping(o)) >= min_count:
                stack.append((seq + (lab,), o))
    return out


def gain_bits(counts: Counter, pat: Pattern, max_skip: int = 0) -> float:
    """Description-length gain of replacing ``pat.chosen`` by a new symbol (module docstring)."""
    k, L = pat.support, len(pat.sequence)
    after = counts.copy()
    for s in pat.sequence:
        after[s] -= k
    after["\0new"] = k
    model = sequence_bits(pat.sequence, counts) + universal_bits(k + 1)
    where = k * (L - 1) * math.log2(max_skip + 1)        # which unit comes next, when skips are allowed
    return code_bits(counts) - code_bits(after) - model - where


def _quantiles(x: list[float]) -> list[float]:
    return [round(float(v), 3) for v in np.quantile(np.asarray(x, float), [0.1, 0.5, 0.9])] if x else []


def _stats(pat: Pattern, tls: list[list[Unit]], timelines: list[Timeline]) -> dict:
    spans = [(i, tls[i][ps[0]].start_s, tls[i][ps[-1]].end_s) for i, ps in pat.chosen]
    return {"support": pat.support, "sequences": pat.sequences, "gain_bits": round(pat.gain_bits, 2),
            "duration_s": _quantiles([b - a for _, a, b in spans]),
            "occurrences": [[timelines[i].name, round(a - timelines[i].origin_s, 3), round(b - timelines[i].origin_s, 3)]
                            for i, a, b in spans]}


def mine(timelines: list[Timeline], p: MineParams, max_patterns: int = 200) -> BehaviourSet:
    """Mine ``timelines`` (see the module docstring): ``behaviours`` = the selected sequences in
    selection order (rank 1 = first), ``patterns`` = every frequent sequence of the original
    units (best gain first, at most ``max_patterns``), ``mining`` = the parameters and data size."""
    p.check()
    if not timelines:
        raise ConfigError("no timelines to mine", "pass clip files, recordings or label outputs")
    tls = [clean(t, p.min_confidence, p.merge_repeats, p.min_duration_s).units for t in timelines]
    n_units = sum(len(u) for u in tls)
    if n_units == 0:
        raise ConfigError(f"no unit is left after the confidence ≥ {p.min_confidence:g} and duration ≥ "
                          f"{p.min_duration_s:g} s filters", "lower them")
    classes = sorted({u.label for units in tls for u in units})
    min_count = p.support_count(len(tls))
    counts = Counter(u.label for units in tls for u in units)
    patterns = frequent(tls, p, min_count)
    for pat in patterns:
        pat.gain_bits = gain_bits(counts, pat, p.max_skip)
    patterns.sort(key=lambda q: (-q.gain_bits, q.sequence))
    rows = [{"sequence": list(q.sequence), **{k: v for k, v in _stats(q, tls, timelines).items() if k != "occurrences"}}
            for q in patterns[:max_patterns]]
    table, uses, contrib = select(tls, patterns, min_count, p.max_behaviours, p.max_skip)
    taken = cover(tls, table)[1]
    background = Counter(u.label for i, units in enumerate(tls) for q, u in enumerate(units) if q not in taken[i])
    steps = sum(background.values()) + sum(len(u) for u in uses)     # background steps: a unit, or a start
    seqs = [q.sequence for q in table]
    behaviours: list[Behaviour] = []
    for rank, (q, u, g) in enumerate(zip(table, uses, contrib), 1):
        st = _stats(Pattern(q.sequence, q.occurrences, u, g), tls, timelines)
        seq = spell(q.sequence, seqs)
        behaviours.append(Behaviour(_name(q.sequence), seq, (float(p.max_gap_s),) * (len(seq) - 1),
                                    min(max(len(u), 1) / max(steps, 1), 0.5), {**st, "rank": rank}))
    mining = {"timelines": len(tls), "units": n_units, "classes_seen": classes, "support": min_count,
              "max_gap_s": p.max_gap_s, "max_skip": p.max_skip, "min_length": p.min_length, "max_length": p.max_length,
              "min_confidence": p.min_confidence, "min_duration_s": p.min_duration_s, "merge_repeats": p.merge_repeats,
              "adjacent_steps": p.adjacent_steps,
              "seconds": round(sum(u[-1].end_s - u[0].start_s for u in tls if u), 2)}
    return BehaviourSet(behaviours, None, mining, rows, background={c: background.get(c, 0) for c in classes})


def _name(seq: tuple[str, ...]) -> str:
    """A behaviour's name: its action units joined by '+'."""
    return "+".join(seq)

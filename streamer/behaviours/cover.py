"""Choosing behaviours among the frequent sequences: the set that describes the timelines in the
fewest bits (minimum description length, the way Krimp chooses its code table, for sequences).

**Cover.** Given a set of sequences (the *table*), the timelines are covered in the standard
order — longer sequences first, then higher standalone gain — each sequence taking its
occurrences (earliest end first, spans not overlapping one another) whose units no earlier
sequence took; every unit left over is coded as itself. A behaviour inside a longer one
(bend bend_up inside march bend bend_up) keeps the occurrences the longer one leaves it.

**Bits** (as SQS, Tatti & Vreeken 2012, counts them). The cover is a stream of codes (table
sequences and leftover classes) coded with their own frequencies, L(D | T) = N log2 N − Σ u
log2 u (:func:`code_bits`); each sequence in the table costs its length and its classes in the
code of the classes' own frequencies, L_N(|X|) + Σ_x −log2 P(x), and its usage count L_N(u + 1)
(L_N: Rissanen's universal integer code); with skips allowed, log2(max_skip + 1) bits per step
of each use say which unit comes next. Total L(T) + L(D | T).

**Search** (:func:`select`): candidates in order of their standalone gain; a candidate joins
the table when the total drops and it is used at least ``min_count`` times; then every other
sequence whose removal lowers the total, or that is used fewer than ``min_count`` times now,
is pruned. Each chosen behaviour's ``gain_bits`` is what the total grows by without it.
"""
from __future__ import annotations

import math
from collections import Counter
from typing import TYPE_CHECKING

from streamer.behaviours.timeline import Unit

if TYPE_CHECKING:
    from streamer.behaviours.mine import Occurrence, Pattern


def code_bits(counts: Counter) -> float:
    """Bits to code a multiset of symbols with its own optimal code: N log2 N − Σ n log2 n."""
    n = sum(counts.values())
    return (n * math.log2(n) if n else 0.0) - sum(c * math.log2(c) for c in counts.values() if c > 0)


def _order(table: list[Pattern]) -> list[int]:
    return sorted(range(len(table)), key=lambda k: (-len(table[k].sequence), -table[k].gain_bits, table[k].sequence))


def cover(tls: list[list[Unit]], table: list[Pattern]) -> tuple[list[list[Occurrence]], list[set[int]]]:
    """(occurrences each table sequence uses, units taken per timeline) — see the module docstring."""
    taken: list[set[int]] = [set() for _ in tls]
    uses: list[list[Occurrence]] = [[] for _ in table]
    for k in _order(table):
        last: dict[int, int] = {}
        for i, ps in sorted(table[k].occurrences, key=lambda o: (o[0], o[1][-1], o[1][0])):
            if ps[0] > last.get(i, -1) and not taken[i].intersection(ps):
                uses[k].append((i, ps))
                last[i] = ps[-1]
                taken[i].update(ps)
    return uses, taken


def universal_bits(n: int) -> float:
    """Rissanen's universal code length of an integer n ≥ 1: log2 c0 + log2 n + log2 log2 n + …"""
    bits, x = math.log2(2.865064), float(n)
    while (x := math.log2(x)) > 0:
        bits += x
    return bits


def sequence_bits(seq: tuple[str, ...], singles: Counter) -> float:
    """Bits to spell a sequence in a code table: its length, then each class with the code of
    the classes' own frequencies (SQS: L_N(|X|) + Σ_x L(x | singletons))."""
    n = sum(singles.values())
    return universal_bits(len(seq)) + sum(-math.log2(max(singles[x], 1) / n) for x in seq)


def total_bits(tls: list[list[Unit]], table: list[Pattern], singles: Counter, max_skip: int = 0) -> float:
    """L(T) + L(D | T) of the cover of ``tls`` by ``table`` (bits); ``singles`` = class counts."""
    uses, taken = cover(tls, table)
    codes = Counter({("\0table", k): len(u) for k, u in enumerate(uses) if u})
    for i, units in enumerate(tls):
        codes.update(u.label for q, u in enumerate(units) if q not in taken[i])
    model = sum(sequence_bits(p.sequence, singles) + universal_bits(len(u) + 1) for p, u in zip(table, uses))
    where = sum(len(u) * (len(p.sequence) - 1) for p, u in zip(table, uses)) * math.log2(max_skip + 1)
    return code_bits(codes) + model + where


def select(tls: list[list[Unit]], candidates: list[Pattern], min_count: int, max_size: int,
           max_skip: int = 0) -> tuple[list[Pattern], list[list[Occurrence]], list[float]]:
    """The chosen table (best contribution first), each one's uses and contribution (bits)."""
    singles = Counter(u.label for units in tls for u in units)

    def bits(t: list[Pattern]) -> float:
        return total_bits(tls, t, singles, max_skip)

    table: list[Pattern] = []
    best = bits(table)
    for cand in sorted(candidates, key=lambda q: (-q.gain_bits, -len(q.sequence), q.sequence)):
        if len(table) >= max_size:
            break
        trial = table + [cand]
        if len(cover(tls, trial)[0][-1]) < min_count:
            continue
        got = bits(trial)
        if got >= best:
            continue
        table, best = trial, got
        pruned = True
        while pruned:                              # drop what the newcomer made useless
            pruned = False
            uses = cover(tls, table)[0]
            for k, q in enumerate(table):
                if q is cand:
                    continue
                rest = table[:k] + table[k + 1:]
                b = bits(rest)
                if b < best or len(uses[k]) < min_count:
                    table, best, pruned = rest, b, True
                    break
    contrib = [bits(table[:k] + table[k + 1:]) - best for k in range(len(table))]
    order = sorted(range(len(table)), key=lambda k: (-contrib[k], table[k].sequence))
    uses = cover(tls, table)[0]
    return [table[k] for k in order], [uses[k] for k in order], [contrib[k] for k in order]


def spell(seq: tuple[str, ...], others: list[tuple[str, ...]]) -> tuple[str, ...]:
    """``seq`` with each contiguous run equal to a shorter chosen sequence written as that
    behaviour's name (left to right, longest first): march bend bend_up → march, bend+bend_up."""
    parts = sorted({o for o in others if 2 <= len(o) < len(seq)}, key=lambda o: (-len(o), o))
    out: list[str] = []
    i = 0
    while i < len(seq):
        hit = next((o for o in parts if tuple(seq[i:i + len(o)]) == o), None)
        out.append("+".join(hit) if hit else seq[i])
        i += len(hit) if hit else 1
    return tuple(out)

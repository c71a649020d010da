"""Scoring of recognised labels against ground truth (used by ``streamer evaluate`` and tools).

Single-action clips: one true unit spanning the clip; continuous clips: the clip's
``segments``. Each true unit is matched to the final label overlapping it most in time; it
is correct when the classes agree; a true unit with no overlapping label is wrong; final
labels that are no true unit's best match are insertions.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class UnitScore:
    truth: list[str] = field(default_factory=list)     # true class per unit
    pred: list[str] = field(default_factory=list)      # matched predicted class ("" = none)
    insertions: int = 0

    def extend(self, other: UnitScore) -> None:
        self.truth += other.truth
        self.pred += other.pred
        self.insertions += other.insertions

    @property
    def n(self) -> int:
        return len(self.truth)

    @property
    def correct(self) -> int:
        return sum(t == p for t, p in zip(self.truth, self.pred))

    @property
    def accuracy(self) -> float:
        return self.correct / self.n if self.n else 0.0

    def confusion(self, classes: list[str]) -> np.ndarray:
        """(C, C+1) counts: rows true class, columns predicted class, last column = unmatched."""
        idx = {c: i for i, c in enumerate(classes)}
        m = np.zeros((len(classes), len(classes) + 1), np.int64)
        for t, p in zip(self.truth, self.pred):
            if t in idx:
                m[idx[t], idx.get(p, len(classes))] += 1
        return m


def match_units(truth: list[tuple[int, int, str]], labels: list[tuple[int, int, str]]) -> UnitScore:
    """``truth`` and final ``labels`` as (start, end, class) frame intervals [start, end)."""
    sc = UnitScore()
    used: set[int] = set()
    for s, e, c in truth:
        best, arg = 0, -1
        for i, (ls, le, _) in enumerate(labels):
            ov = min(e, le) - max(s, ls)
            if ov > best:
                best, arg = ov, i
        sc.truth.append(c)
        sc.pred.append(labels[arg][2] if arg >= 0 else "")
        if arg >= 0:
            used.add(arg)
    sc.insertions = len(labels) - len(used)
    return sc


def format_confusion(m: np.ndarray, classes: list[str]) -> str:
    w = max(8, max(len(c) for c in classes) + 1)
    head = "true\\pred".ljust(w) + "".join(c[:w - 1].rjust(w) for c in classes) + "none".rjust(w)
    rows = [c.ljust(w) + "".join(str(int(v)).rjust(w) for v in r) for c, r in zip(classes, m)]
    return "\n".join([head] + rows)

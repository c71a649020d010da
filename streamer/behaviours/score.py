"""Scoring behaviours against ground truth (the evaluation tools and tests).

- :func:`f1_counts` (the action level's, reused): behaviour-level segmental F1 at IoU ≥ τ — the action-segmentation
  convention (Lea et al. 2017; MS-TCN's ``f_score``) on interval lists: predictions in time
  order; one is a true positive when the same-class true interval with the largest IoU has
  IoU ≥ τ and was not hit before, else a false positive; unhit truths are false negatives.
- :func:`pattern_scores`: precision and recall of a set of mined sequences against the true ones.
- :func:`true_order_patterns`: the sub-sequences of a true order that a miner with ``max_skip``
  can find (consecutive elements at most ``max_skip`` + 1 apart in the order).
"""
from __future__ import annotations

from itertools import combinations, pairwise

from streamer.recognise.evaluation import f1, f1_counts

__all__ = ["f1", "f1_counts", "pattern_scores", "true_order_patterns"]


def pattern_scores(mined: set[tuple[str, ...]], true: set[tuple[str, ...]]) -> tuple[float, float]:
    """(precision, recall) of ``mined`` sequences against ``true`` ones (exact sequence match)."""
    hit = len(mined & true)
    return (hit / len(mined) if mined else float("nan"), hit / len(true) if true else float("nan"))


def true_order_patterns(order: list[str], min_len: int, max_len: int, max_skip: int = 0) -> set[tuple[str, ...]]:
    """Sub-sequences of ``order`` of ``min_len``..``max_len`` elements whose consecutive elements
    are at most ``max_skip`` + 1 positions apart (``max_skip`` 0: the contiguous ones)."""
    out: set[tuple[str, ...]] = set()
    n = len(order)
    for length in range(min_len, max_len + 1):
        for idx in combinations(range(n), length):
            if all(b - a <= max_skip + 1 for a, b in pairwise(idx)):
                out.add(tuple(order[i] for i in idx))
    return out

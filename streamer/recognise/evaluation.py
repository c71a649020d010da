"""Scoring of recognised labels against ground truth (``streamer evaluate``, the monitor node,
the tools).

Truth and labels are lists of ``(start, end, class)`` frame intervals ``[start, end)``: the
true action units of a clip (one unit spanning the clip for a single-action clip; the clip's
``segments`` for a continuous one) and the recogniser's *final* labels.

**One-to-one matching** (:func:`assign`). Each true unit is matched to at most one label and
each label to at most one unit, maximising the total overlap in frames (a maximum-weight
bipartite assignment, solved by the Hungarian method, :func:`scipy.optimize.linear_sum_assignment`;
pairs that do not overlap are never matched). A unit is *correct* when its matched label has
its class. So a label can be credited once only:

* a **merge** (one label over two true units) credits one of them; the other has no label of
  its own and is an error (``merged``);
* a **split** (two labels inside one true unit) credits the unit once; the second label is an
  insertion (``split``);
* every label matched to no unit is an **insertion** (splits included).

This is how speech recognisers count words (HTK's ``Correct``: substitutions, deletions and
insertions from an alignment), with the alignment by time overlap instead of by edit distance.

**Segmental F1@τ** (:func:`f1_counts`, the action-segmentation convention of Lea et al., CVPR
2017, as implemented in MS-TCN's ``eval.py`` ``f_score``): labels are taken in time order; a label
is a true positive when the same-class true unit with the largest IoU with it has IoU ≥ τ and
was not hit before, else a false positive; unhit units are false negatives. Counts are summed
over clips, then F1 = 2PR / (P + R). One deliberate difference: MS-TCN derives segments from
frame-wise label sequences, where two back-to-back units of one class fuse into one segment;
we score the unit lists themselves, so such a merge still costs a false negative.

**Frame accuracy**: the share of the frames inside true units whose covering final label has the
unit's class (frames outside every true unit are not scored; where labels overlap, the later
one wins). **Final-label latency**: for each matched pair, the time the label was decided minus
the time the true unit ended (callers give both clocks: stream time offline, arrival times live).

**Partial annotation** (``partial=True``; ``streamer evaluate --partial-labels``): when the clips'
labels mark some instances of the actions only (UTKinect marks one of each; a lab may annotate
the takes it cares about), a final label that overlaps no true unit lies in time nobody labelled
and says nothing about the recogniser. It is then left out (counted as ``outside``) instead of
being an insertion and a false positive. A label that overlaps a true unit by one frame is still
scored. The matching is the one of complete scoring (such a label is never matched), so unit
accuracy, latency, splits, merges, frame accuracy and F1's true positives and false negatives
are the same either way; only insertions and false positives lose the labels left out.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

#: IoU thresholds of the segmental F1 scores (Lea et al. / MS-TCN report these three)
IOU_THRESHOLDS: tuple[float, ...] = (0.1, 0.25, 0.5)

Interval = tuple[int, int, str]


def overlaps(truth: list[Interval], labels: list[Interval]) -> np.ndarray:
    """(U, L) int64 frames of overlap between every true unit and every label (≥ 0)."""
    if not truth or not labels:
        return np.zeros((len(truth), len(labels)), np.int64)
    t = np.array([(s, e) for s, e, _ in truth], np.int64)
    lab = np.array([(s, e) for s, e, _ in labels], np.int64)
    ov = np.minimum(t[:, None, 1], lab[None, :, 1]) - np.maximum(t[:, None, 0], lab[None, :, 0])
    return np.maximum(ov, 0)


def _groups(truth: list[Interval], labels: list[Interval]):
    """(unit indices, label indices, their overlap matrix) of each run of intervals that overlap
    one another in time; no interval overlaps one of another run, so runs are matched apart
    (long streams stay cheap)."""
    ev = sorted([(s, e, 0, i) for i, (s, e, _) in enumerate(truth)]
                + [(s, e, 1, k) for k, (s, e, _) in enumerate(labels)])
    run: tuple[list[int], list[int]] = ([], [])
    end = None
    for s, e, kind, i in ev + [(None, None, 0, -1)]:
        if end is not None and (s is None or s >= end):
            ti, li = run
            yield ti, li, overlaps([truth[i] for i in ti], [labels[k] for k in li])
            run, end = ([], []), None
        if s is not None:
            run[kind].append(i)
            end = e if end is None else max(end, e)


def assign(truth: list[Interval], labels: list[Interval]) -> np.ndarray:
    """One-to-one maximum-overlap assignment: (U,) int64, the label index matched to each true
    unit, −1 for none (see the module docstring)."""
    from scipy.optimize import linear_sum_assignment
    out = np.full(len(truth), -1, np.int64)
    for ti, li, ov in _groups(truth, labels):
        if not ov.any():
            continue
        rows, cols = linear_sum_assignment(ov, maximize=True)
        for r, c in zip(rows, cols):
            if ov[r, c] > 0:
                out[ti[r]] = li[c]
    return out


def f1_counts(truth: list[Interval], labels: list[Interval], tau: float = 0.5) -> tuple[int, int, int]:
    """(tp, fp, fn) of the segmental F1 at IoU ≥ ``tau`` (module docstring), one clip."""
    hit = np.zeros(len(truth), bool)
    ts = np.array([s for s, _, _ in truth], np.int64)
    te = np.array([e for _, e, _ in truth], np.int64)
    tc = np.array([c for *_, c in truth], dtype=object)
    tp = fp = 0
    for ls, le, lc in sorted(labels, key=lambda x: (x[0], x[1])):
        if not len(truth):
            fp += 1
            continue
        inter = np.maximum(np.minimum(te, le) - np.maximum(ts, ls), 0)
        iou = inter / np.maximum(np.maximum(te, le) - np.minimum(ts, ls), 1) * (tc == lc)   # no 0/0
        k = int(np.argmax(iou))          # the first of equals, as MS-TCN's argmax
        if iou[k] >= tau and not hit[k]:
            tp += 1
            hit[k] = True
        else:
            fp += 1
    return tp, fp, int(len(truth) - hit.sum())


def frame_counts(truth: list[Interval], labels: list[Interval]) -> tuple[int, int]:
    """(correct, total) frames inside true units (module docstring)."""
    if not truth:
        return 0, 0
    hi = max(max(e for _, e, _ in truth), max((e for _, e, _ in labels), default=0))
    lo = min(min(s for s, _, _ in truth), min((s for s, _, _ in labels), default=0))
    names = sorted({c for *_, c in truth} | {c for *_, c in labels})
    code = {c: i + 1 for i, c in enumerate(names)}
    pred = np.zeros(hi - lo, np.int64)          # 0 = no label
    for s, e, c in labels:
        pred[max(s, lo) - lo:max(e - lo, 0)] = code[c]
    correct = total = 0
    for s, e, c in truth:
        p = pred[s - lo:e - lo]
        correct += int(np.count_nonzero(p == code[c]))
        total += e - s
    return correct, total


def f1(tp: int, fp: int, fn: int) -> float:
    """2PR / (P + R) = 2 tp / (2 tp + fp + fn); NaN when there is nothing at all."""
    return 2.0 * tp / (2 * tp + fp + fn) if tp + fp + fn else float("nan")


@dataclass
class UnitScore:
    """Scores of one or many clips (:meth:`extend` pools them)."""

    truth: list[str] = field(default_factory=list)     # true class per unit
    pred: list[str] = field(default_factory=list)      # class of the matched label ("" = none)
    matched: list[int] = field(default_factory=list)   # index of the matched label per unit (−1 = none), per clip
    insertions: int = 0                                 # labels matched to no unit (splits included)
    merged: int = 0          # units without a label of their own that a label matched elsewhere covers
    split: int = 0           # insertions that lie (partly) inside a true unit matched to another label
    labels: int = 0          # final labels scored
    segmental_units: int = 0                            # units of the clips scored segmentally
    f1: dict[float, list[int]] = field(default_factory=lambda: {t: [0, 0, 0] for t in IOU_THRESHOLDS})
    frames_correct: int = 0
    frames_total: int = 0
    latency_s: list[float] = field(default_factory=list)   # per matched unit (when times were given)
    outside: int = 0         # final labels overlapping no true unit, left out (``partial`` scoring only)

    def extend(self, other: UnitScore) -> None:
        self.truth += other.truth
        self.pred += other.pred
        self.matched += other.matched
        for k in ("insertions", "merged", "split", "labels", "segmental_units", "frames_correct", "frames_total",
                  "outside"):
            setattr(self, k, getattr(self, k) + getattr(other, k))
        for t, c in other.f1.items():
            mine = self.f1.setdefault(t, [0, 0, 0])
            for i in range(3):
                mine[i] += c[i]
        self.latency_s += other.latency_s

    @property
    def n(self) -> int:
        return len(self.truth)

    @property
    def correct(self) -> int:
        return sum(t == p for t, p in zip(self.truth, self.pred))

    @property
    def accuracy(self) -> float:
        """Unit accuracy, one-to-one: correct units / true units."""
        return self.correct / self.n if self.n else 0.0

    def f1_score(self, tau: float = 0.5) -> float:
        """Segmental F1 at IoU ≥ ``tau`` over the clips scored segmentally (NaN if none)."""
        return f1(*self.f1.get(tau, (0, 0, 0)))

    @property
    def frame_accuracy(self) -> float:
        return self.frames_correct / self.frames_total if self.frames_total else float("nan")

    @property
    def insertions_per_unit(self) -> float:
        return self.insertions / self.segmental_units if self.segmental_units else float("nan")

    def latency_quantile(self, q: float) -> float:
        return float(np.quantile(self.latency_s, q)) if self.latency_s else float("nan")

    def confusion(self, classes: list[str]) -> np.ndarray:
        """(C, C+1) counts: rows true class, columns predicted class, last column = unmatched."""
        idx = {c: i for i, c in enumerate(classes)}
        m = np.zeros((len(classes), len(classes) + 1), np.int64)
        for t, p in zip(self.truth, self.pred):
            if t in idx:
                m[idx[t], idx.get(p, len(classes))] += 1
        return m

    def to_dict(self) -> dict:
        """Everything, JSON-able (``streamer evaluate --json`` key ``score``); :meth:`from_dict` inverts it."""
        d = dataclasses.asdict(self)
        d["f1"] = {str(t): c for t, c in self.f1.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> UnitScore:
        d = dict(d)
        d["f1"] = {float(t): list(c) for t, c in d.get("f1", {}).items()}
        return cls(**d)

    def summary(self) -> dict:
        """The headline numbers as a JSON-able dict."""
        return {"units": self.n, "correct": self.correct, "accuracy": self.accuracy, "labels": self.labels,
                "insertions": self.insertions, "merged": self.merged, "split": self.split,
                "segmental_units": self.segmental_units, "insertions_per_unit": self.insertions_per_unit,
                **{f"f1_{round(100 * t):02d}": self.f1_score(t) for t in sorted(self.f1)},
                "frame_accuracy": self.frame_accuracy, "latency_p50_s": self.latency_quantile(0.5),
                "latency_p90_s": self.latency_quantile(0.9), "outside": self.outside}


def match_units(truth: list[Interval], labels: list[Interval], *, segmental: bool = True,
                label_times: list[float] | None = None, truth_times: list[float] | None = None,
                partial: bool = False) -> UnitScore:
    """Score one clip: ``truth`` units and final ``labels`` as (start, end, class) frame intervals.

    ``segmental`` = False scores units only (single-action clips: the clip's label is the
    label covering most of it; no insertions, F1 or frame counts). ``label_times`` (per label)
    and ``truth_times`` (per unit), in seconds on one clock, give the final-label latency of
    every matched unit. ``partial``: the truth marks some instances only; labels that overlap no
    true unit are left out (``outside``) rather than scored as insertions.
    """
    truth = [(int(s), int(e), str(c)) for s, e, c in truth]
    labels = [(int(s), int(e), str(c)) for s, e, c in labels]
    m = assign(truth, labels)
    sc = UnitScore(truth=[c for *_, c in truth], pred=[labels[k][2] if k >= 0 else "" for k in m],
                   matched=m.tolist(), labels=len(labels) if segmental else 0)
    if label_times is not None and truth_times is not None:
        sc.latency_s = [float(label_times[k]) - float(truth_times[i]) for i, k in enumerate(m) if k >= 0]
    if not segmental:
        return sc
    used = np.zeros(len(labels), bool)
    used[m[m >= 0]] = True
    sc.insertions = int((~used).sum())
    for ti, li, ov in _groups(truth, labels):
        sc.split += sum(1 for c, k in enumerate(li) if not used[k] and ov[:, c].any())
        sc.merged += sum(1 for r, i in enumerate(ti) if m[i] < 0 and ov[r].any())
    sc.segmental_units = len(truth)
    for t in IOU_THRESHOLDS:
        sc.f1[t] = list(f1_counts(truth, labels, t))
    sc.frames_correct, sc.frames_total = frame_counts(truth, labels)
    if partial:       # scored as complete, then the labels overlapping no unit taken out of the counts:
        # such a label is never matched, never a split, a false positive at every τ > 0, and covers
        # no frame of a unit, so the matching and everything else stay exactly as they are
        sc.outside = int((overlaps(truth, labels).sum(0) == 0).sum())
        sc.insertions -= sc.outside
        sc.labels -= sc.outside
        for t in sc.f1:
            sc.f1[t][1] -= sc.outside
    return sc


def format_confusion(m: np.ndarray, classes: list[str]) -> str:
    w = max(8, max(len(c) for c in classes) + 1)
    head = "true\\pred".ljust(w) + "".join(c[:w - 1].rjust(w) for c in classes) + "none".rjust(w)
    rows = [c.ljust(w) + "".join(str(int(v)).rjust(w) for v in r) for c, r in zip(classes, m)]
    return "\n".join([head] + rows)


def format_summary(sc: UnitScore) -> list[str]:
    """Human-readable lines of the headline numbers (``streamer evaluate``, tools)."""
    out = [f"units: {sc.n}  correct: {sc.correct}  accuracy: {sc.accuracy:.4f}  (one-to-one)"]
    if sc.segmental_units:
        f1 = "  ".join(f"F1@{t:g} {sc.f1_score(t):.3f}" for t in sorted(sc.f1))
        out.append(f"continuous clips: {sc.segmental_units} units, {sc.labels} final labels: {f1}  "
                   f"frame accuracy {sc.frame_accuracy:.3f}")
        out.append(f"insertions: {sc.insertions} ({sc.insertions_per_unit:.3f} per true unit; {sc.split} inside "
                   f"units labelled already = splits)  merged: {sc.merged} (units whose label was "
                   f"credited to a neighbour)")
        if sc.outside:
            out.append(f"partial labels: {sc.outside} final labels overlap no labelled unit and are not scored")
        if sc.latency_s:
            out.append(f"final-label latency after the true unit's end: median {sc.latency_quantile(0.5):.3f} s, "
                       f"p90 {sc.latency_quantile(0.9):.3f} s ({len(sc.latency_s)} matched units)")
    return out

"""Scoring (streamer.recognise.evaluation): one-to-one matching on hand-worked examples, the
assignment against brute force, segmental F1 against an independent frame-wise implementation
of the MS-TCN convention, frame accuracy and latency."""
import itertools
import json

import numpy as np
import pytest

from streamer.recognise.evaluation import assign, f1_counts, frame_counts, match_units


def test_two_back_to_back_kicks_decoded_as_one_kick_is_one_correct_one_error():
    truth = [(0, 50, "kick"), (50, 100, "kick")]
    sc = match_units(truth, [(0, 100, "kick")])
    assert (sc.n, sc.correct, sc.accuracy) == (2, 1, 0.5)
    assert sorted(sc.pred) == ["", "kick"] and sc.merged == 1 and sc.insertions == 0
    # F1@0.5: the label's IoU with either kick is exactly 0.5 -> one hit, one miss: 2·1 / (2·1 + 0 + 1)
    assert sc.f1[0.5] == [1, 0, 1] and sc.f1_score(0.5) == pytest.approx(2 / 3)
    assert sc.frame_accuracy == 1.0            # every frame is covered by a kick label


def test_split_credits_the_unit_once_and_counts_an_insertion():
    sc = match_units([(0, 100, "punch")], [(0, 40, "punch"), (40, 100, "punch")])
    assert (sc.correct, sc.insertions, sc.split, sc.merged) == (1, 1, 1, 0)
    assert sc.matched == [1]                   # the larger piece
    assert sc.f1[0.5] == [1, 1, 0]             # IoU 0.4 -> fp, 0.6 -> tp
    assert sc.f1[0.25] == [1, 1, 0]            # IoU 0.4 hits first; the second finds the unit taken
    assert sc.insertions_per_unit == 1.0


def test_majority_of_a_unit_labelled_wrong_is_an_error():
    sc = match_units([(0, 100, "a")], [(0, 40, "a"), (40, 100, "b")])
    assert sc.pred == ["b"] and sc.correct == 0 and sc.insertions == 1 and sc.split == 1
    assert sc.frames_correct == 40 and sc.frames_total == 100


def test_assignment_maximises_total_overlap_not_per_unit_greed():
    # greedy per unit would give u1 the big label (8 frames each way) and leave u2 with nothing
    truth = [(0, 10, "a"), (10, 20, "b")]
    labels = [(2, 18, "b"), (0, 3, "a")]
    assert assign(truth, labels).tolist() == [1, 0]
    sc = match_units(truth, labels)
    assert sc.accuracy == 1.0 and sc.insertions == 0


def test_labels_outside_units_are_insertions_and_gaps_are_not_scored():
    truth = [(10, 20, "a"), (40, 50, "b")]
    sc = match_units(truth, [(0, 5, "a"), (10, 20, "a"), (25, 35, "b"), (40, 50, "b")])
    assert (sc.correct, sc.insertions, sc.split, sc.merged) == (2, 2, 0, 0)
    assert sc.frames_total == 20 and sc.frames_correct == 20
    assert sc.f1[0.5] == [2, 2, 0]


def test_partial_labels_leave_out_labels_in_unlabelled_time_only():
    truth = [(10, 20, "a"), (40, 50, "b")]
    labels = [(0, 5, "a"), (10, 20, "a"), (25, 35, "b"), (19, 30, "b"), (40, 50, "b")]
    strict = match_units(truth, labels, label_times=[1, 2, 3, 4, 5], truth_times=[1.5, 4.5])
    sc = match_units(truth, labels, label_times=[1, 2, 3, 4, 5], truth_times=[1.5, 4.5], partial=True)
    # (0, 5) and (25, 35) touch no unit: left out; (19, 30) overlaps unit a by one frame: an insertion
    assert (sc.outside, sc.insertions, sc.split, sc.labels) == (2, 1, 1, 3)
    assert (strict.outside, strict.insertions, strict.labels) == (0, 3, 5)
    assert sc.pred == strict.pred == ["a", "b"] and sc.latency_s == strict.latency_s == [0.5, 0.5]
    assert sc.f1[0.5] == [2, 1, 0] and strict.f1[0.5] == [2, 3, 0]
    assert sc.frames_correct == strict.frames_correct
    assert match_units(truth, labels, segmental=False, partial=True).outside == 0   # single-action: no effect
    total = match_units(truth, labels, partial=True)
    total.extend(sc)
    assert total.outside == 4 and total.summary()["outside"] == 4
    assert type(total).from_dict(json.loads(json.dumps(total.to_dict()))) == total


def test_partial_labels_match_exactly_as_complete_scoring():
    # overlapping labels (a streamed sliding window's units overlap) and tied overlaps: the
    # matching must not change when labels in unlabelled time are left out
    truth = [(7, 8, "b"), (8, 13, "a"), (18, 23, "a")]
    labels = [(3, 6, "b"), (4, 11, "a"), (11, 15, "b"), (15, 17, "a"), (16, 17, "a"), (20, 26, "b")]
    rng = np.random.default_rng(3)
    cases = [(truth, labels)]
    for _ in range(2000):
        truth = _random_intervals(rng, int(rng.integers(0, 5)), length=40)
        starts = rng.integers(0, 38, int(rng.integers(0, 8)))
        labels = [(int(s), int(s + rng.integers(1, 8)), str(rng.choice(list("ab")))) for s in starts]
        cases.append((truth, labels))
    for truth, labels in cases:
        t = [float(k) for k in range(len(labels))]
        a = match_units(truth, labels, label_times=t, truth_times=[0.0] * len(truth))
        b = match_units(truth, labels, label_times=t, truth_times=[0.0] * len(truth), partial=True)
        assert (a.pred, a.matched, a.latency_s, a.split, a.merged) == (b.pred, b.matched, b.latency_s, b.split, b.merged)
        assert a.insertions == b.insertions + b.outside and a.labels == b.labels + b.outside
        assert (a.frames_correct, a.frames_total) == (b.frames_correct, b.frames_total)
        for tau in a.f1:
            assert b.f1[tau] == [a.f1[tau][0], a.f1[tau][1] - b.outside, a.f1[tau][2]]
        assert b.f1[0.1] == list(f1_counts(truth, [x for x in labels if any(x[0] < e and s < x[1]
                                                                              for s, e, _ in truth)], 0.1))


def test_no_labels_and_no_truth():
    sc = match_units([(0, 10, "a")], [])
    assert sc.accuracy == 0.0 and sc.pred == [""] and sc.f1[0.1] == [0, 0, 1] and sc.f1_score(0.1) == 0.0
    sc = match_units([], [(0, 10, "a")])
    assert sc.n == 0 and sc.insertions == 1 and sc.f1[0.5] == [0, 1, 0]


def test_single_action_scoring_ignores_other_labels():
    sc = match_units([(0, 60, "bend")], [(0, 10, "kick"), (10, 55, "bend")], segmental=False)
    assert sc.correct == 1 and sc.insertions == 0 and sc.segmental_units == 0
    assert np.isnan(sc.f1_score(0.5)) and np.isnan(sc.frame_accuracy)


def test_latency_of_matched_units_and_pooling():
    truth = [(0, 30, "a"), (30, 60, "b"), (60, 90, "a")]
    labels = [(0, 25, "a"), (28, 62, "b")]
    sc = match_units(truth, labels, label_times=[1.2, 2.5], truth_times=[1.0, 2.0, 3.0])
    assert sc.latency_s == pytest.approx([0.2, 0.5])
    total = match_units([(0, 10, "a")], [(0, 10, "a")])
    total.extend(sc)
    assert (total.n, total.correct, total.segmental_units) == (4, 3, 4)
    assert total.f1[0.5] == [3, 0, 1]
    assert total.latency_quantile(0.5) == pytest.approx(0.35)
    again = type(total).from_dict(json.loads(json.dumps(total.to_dict())))
    assert again == total and again.f1_score(0.5) == total.f1_score(0.5)


def _brute_force_best_total(ov: np.ndarray) -> int:
    U, L = ov.shape
    best = 0
    for perm in itertools.permutations(range(max(U, L)), U) if U <= L else itertools.permutations(range(U), L):
        if U <= L:
            best = max(best, sum(ov[i, perm[i]] for i in range(U)))
        else:
            best = max(best, sum(ov[perm[k], k] for k in range(L)))
    return best


def _random_intervals(rng, n, length=100, cls="abc"):
    cuts = np.sort(rng.choice(np.arange(1, length), size=2 * n, replace=False))
    return [(int(cuts[2 * i]), int(cuts[2 * i + 1]), str(rng.choice(list(cls)))) for i in range(n)]


def test_assignment_is_one_to_one_and_optimal_against_brute_force():
    rng = np.random.default_rng(0)
    from streamer.recognise.evaluation import overlaps
    for _ in range(200):
        truth = _random_intervals(rng, int(rng.integers(1, 5)))
        labels = _random_intervals(rng, int(rng.integers(1, 5)))
        m = assign(truth, labels)
        used = m[m >= 0]
        assert len(set(used.tolist())) == len(used)
        ov = overlaps(truth, labels)
        assert all(ov[i, k] > 0 for i, k in enumerate(m) if k >= 0)
        assert sum(ov[i, k] for i, k in enumerate(m) if k >= 0) == _brute_force_best_total(ov)


# --- an independent implementation of the MS-TCN convention, on frame-wise label sequences ----------
def _runs(frames):
    """(label, start, end) runs of a frame-wise sequence, background '' dropped."""
    out, start = [], 0
    for i in range(1, len(frames) + 1):
        if i == len(frames) or frames[i] != frames[start]:
            if frames[start] != "":
                out.append((frames[start], start, i))
            start = i
    return out


def _mstcn_f1_counts(truth_frames, pred_frames, tau):
    y, p = _runs(truth_frames), _runs(pred_frames)
    y_lab = np.array([c for c, _, _ in y])
    y_s = np.array([s for _, s, _ in y])
    y_e = np.array([e for _, _, e in y])
    hits = np.zeros(len(y), bool)
    tp = fp = 0
    for c, s, e in p:
        inter = np.minimum(e, y_e) - np.maximum(s, y_s)
        union = np.maximum(e, y_e) - np.minimum(s, y_s)
        iou = inter / union * (y_lab == c)
        k = int(np.argmax(iou)) if len(y) else 0
        if len(y) and iou[k] >= tau and not hits[k]:
            tp, hits[k] = tp + 1, True
        else:
            fp += 1
    return tp, fp, len(y) - int(hits.sum())


def _frames(intervals, n):
    f = [""] * n
    for s, e, c in intervals:
        f[s:e] = [c] * (e - s)
    return f


def _sequence(rng, n_frames, cls="abcd"):
    """Non-overlapping intervals with random gaps; touching neighbours never share a class
    (so the frame-wise and the interval views have the same segments)."""
    out, t, last = [], 0, None
    while True:
        t += int(rng.integers(0, 6))
        d = int(rng.integers(3, 30))
        if t + d > n_frames:
            return out
        c = str(rng.choice([x for x in cls if not (out and out[-1][1] == t and x == last)]))
        out.append((t, t + d, c))
        t, last = t + d, c


def test_segmental_f1_equals_an_independent_frame_wise_implementation():
    rng = np.random.default_rng(1)
    n = 300
    for _ in range(300):
        truth, pred = _sequence(rng, n), _sequence(rng, n)
        for tau in (0.1, 0.25, 0.5):
            assert f1_counts(truth, pred, tau) == _mstcn_f1_counts(_frames(truth, n), _frames(pred, n), tau)
        tf, pf = _frames(truth, n), _frames(pred, n)
        scored = [i for i in range(n) if tf[i] != ""]
        assert frame_counts(truth, pred) == (sum(tf[i] == pf[i] for i in scored), len(scored))


def test_segmental_f1_keeps_back_to_back_units_of_one_class_apart():
    """Where the frame-wise convention fuses two touching kicks into one segment (and would call
    one long kick label perfect), the unit lists keep them two: one hit, one miss."""
    truth = [(0, 50, "kick"), (50, 100, "kick")]
    pred = [(0, 100, "kick")]
    assert _mstcn_f1_counts(_frames(truth, 100), _frames(pred, 100), 0.75) == (1, 0, 0)
    assert f1_counts(truth, pred, 0.75) == (0, 1, 2)

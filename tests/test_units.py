"""Body action units: the seed's end-time rule, λ sampling, online = batch, timeouts."""
import numpy as np

from streamer.recognise.units import (
    UNKNOWN,
    UnitParams,
    UnitTracker,
    sample_observations,
    split_events,
    units_from_segments,
)


def timeline(bounds_per_limb, labels_per_limb):
    segs = []
    for limb, (b, labs) in enumerate(zip(bounds_per_limb, labels_per_limb)):
        for s, e, lab in zip(b[:-1], b[1:], labs):
            segs.append((limb, s, e, lab))
    return segs


# a hand-made figure-5-like timeline: all limbs end near 40 and near 100 (± 2 frames);
# in between, limbs end at unrelated times (20, 30, 60, 75)
BOUNDS = [[0, 20, 41, 70, 100], [0, 39, 60, 101], [0, 30, 40, 99], [0, 42, 75, 100]]
LABELS = [[1, 2, 3, 4], [5, 6, 7], [0, 1, 2], [3, 4, 5]]


def test_units_close_where_limb_ends_coincide():
    p = UnitParams(lam=5, window=4, min_limbs=4, min_len=10, timeout=0)
    units = units_from_segments(timeline(BOUNDS, LABELS), p)
    assert [(u[0], u[1]) for u in units] == [(0, 40), (40, 100)]
    # seed §3.4.2: sample every λ frames, the label each limb holds at that instant
    o = units[0][2]
    assert o.shape == (8, 4)
    np.testing.assert_array_equal(o[:, 0], [1, 1, 1, 1, 2, 2, 2, 2])     # limb 0 switches at 20
    np.testing.assert_array_equal(o[:, 2], [0, 0, 0, 0, 0, 0, 1, 1])     # limb 2 switches at 30
    np.testing.assert_array_equal(np.concatenate([u[2] for u in units]),
                                  sample_observations(timeline(BOUNDS, LABELS), 0, 100, 5))


def test_fewer_coinciding_limbs_or_short_units_do_not_close():
    segs = timeline(BOUNDS, LABELS)
    p = UnitParams(lam=5, window=1, min_limbs=4, min_len=10, timeout=0)
    assert len(units_from_segments(segs, p)) == 1          # ends spread over 4 frames > window
    p = UnitParams(lam=5, window=4, min_limbs=4, min_len=50, timeout=0)
    assert len(units_from_segments(segs, p)) == 1          # the unit at 40 would be too short
    p = UnitParams(lam=5, window=5, min_limbs=2, min_len=5, timeout=0)
    units = units_from_segments(segs, p)                   # 2 limbs suffice: 70 & 75 close one
    assert [(a, b) for a, b, _ in units] == [(0, 40), (40, 72), (72, 100)]


def test_online_interleaved_equals_batch_and_respects_causality():
    segs = timeline(BOUNDS, LABELS)
    p = UnitParams(lam=5, window=4, min_limbs=4, min_len=10, timeout=0)
    rng = np.random.default_rng(0)
    batch = units_from_segments(segs, p)
    for _ in range(5):
        # random interleaving of limbs, each limb's segments in order
        queues = [[s for s in segs if s[0] == l] for l in range(4)]
        tr, ev = UnitTracker(p), []
        while any(queues):
            l = rng.choice([i for i in range(4) if queues[i]])
            seg = queues[l].pop(0)
            new = tr.add(*seg)
            for kind, t, _ in new:   # nothing is emitted beyond what every limb has covered
                assert t < min(tr.progress) or kind == "end"
            ev += new
        ev += tr.flush()
        units = split_events(ev)
        assert [(a, b) for a, b, _ in units] == [(a, b) for a, b, _ in batch]
        for u, v in zip(units, batch):
            np.testing.assert_array_equal(u[2], v[2])


def test_silent_limb_becomes_unknown_after_timeout():
    p = UnitParams(lam=5, window=2, min_limbs=3, min_len=10, timeout=20)
    tr, ev = UnitTracker(p), []
    for e in range(10, 110, 10):      # limbs 0-2 report every 10 frames; limb 3 never
        for l in range(3):
            ev += tr.add(l, e - 10, e, l + e // 10)
    obs = [o for k, t, o in ev if k == "obs"]
    assert len(obs) >= 14             # the others went on without limb 3
    assert all(o[3] == UNKNOWN for o in obs) and all(o[0] != UNKNOWN for o in obs)
    ends = [t for k, t, _ in ev if k == "end"]
    assert ends and all(b % 10 == 0 for b in ends)


def test_max_len_forces_a_boundary_and_out_of_order_is_dropped():
    p = UnitParams(lam=5, window=2, min_limbs=4, min_len=5, max_len=30, timeout=0)
    segs = [(l, 0, 100, l) for l in range(4)]
    units = units_from_segments(segs, p)
    assert [(a, b) for a, b, _ in units] == [(0, 30), (30, 60), (60, 90), (90, 100)]
    tr = UnitTracker(p)
    tr.add(0, 0, 50, 1)
    assert tr.add(0, 10, 40, 2) == [] and tr.dropped == 1


def test_provisional_rest_records_advance_time_and_mark_rest():
    """A resting limb's open segment (provisional) lets observations through without waiting
    for it to close; when every limb rests at t a ("rest", t) event precedes the observation;
    the closed record superseding a provisional one is accepted (same start, end ≥ its end)."""
    tr = UnitTracker(UnitParams(lam=5, window=1, min_limbs=4, min_len=10, timeout=0))
    ev = []
    for limb in range(4):
        ev += tr.add(limb, 0, 40, limb)                      # one move per limb, ending at 40
    for end in (45, 50, 55):                                 # then all rest, published while open
        for limb in range(4):
            ev += tr.add(limb, 40, end, 9, provisional=True)
    assert [t for k, t, _ in ev if k == "obs"] == list(range(0, 55, 5))
    assert [t for k, t, _ in ev if k == "rest"] == [40, 45, 50]
    assert [t for k, t, _ in ev if k == "end"] == [40]       # provisional records end nothing
    o = {t: x for k, t, x in ev if k == "obs"}
    np.testing.assert_array_equal(o[45], [9, 9, 9, 9])
    ev = tr.add(0, 40, 55, 8)                                # closes at the last promised end
    assert tr.dropped == 0 and tr.segs[0][-1] == (40, 55, 8, False, True)
    ev = tr.add(0, 55, 70, 1) + tr.add(1, 40, 70, 9) + tr.add(2, 40, 70, 9) + tr.add(3, 40, 70, 9)
    assert [t for k, t, _ in ev if k == "rest"] == []         # limb 0 moves again from 55
    assert [t for k, t, _ in ev if k == "obs"] == [55, 60, 65]

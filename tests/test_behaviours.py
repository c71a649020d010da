"""Behaviour units (streamer/behaviours): files, mining, the live tracker, scoring — against
hand-computed values, brute-force oracles and planted data."""
from __future__ import annotations

import itertools
import math
from collections import Counter

import numpy as np
import pytest

from streamer.behaviours.cover import code_bits, universal_bits
from streamer.behaviours.hmm import BehaviourHMM, TrackerParams, backward, forward_step
from streamer.behaviours.mine import MineParams, Pattern, gain_bits, mine, non_overlapping
from streamer.behaviours.score import f1_counts, pattern_scores, true_order_patterns
from streamer.behaviours.sets import Behaviour, dumps_behaviours, load_behaviours, parse_behaviours
from streamer.behaviours.timeline import Timeline, Unit, clean
from streamer.behaviours.tracker import BehaviourTracker
from streamer.errors import ConfigError

CLASSES = ("a", "b", "c", "d", "e", "f")


def units(labels, gap=0.2, dur=1.0, post=None):
    """Units back to back (``gap`` s apart); ``post[i]``: posterior dict of unit i (default one-hot)."""
    out, t = [], 0.0
    for i, lab in enumerate(labels):
        p = dict.fromkeys(CLASSES, 0.0)
        p.update((post or {}).get(i, {lab: 1.0}))
        out.append(Unit(lab, t, t + dur, round(t * 30), round((t + dur) * 30), i, CLASSES,
                        tuple(p[c] for c in CLASSES), round(t * 1e9), round((t + dur) * 1e9)))
        t += dur + (gap[i] if isinstance(gap, list) else gap)
    return out


def beh(name, seq, gap=2.0, rate=0.05):
    return Behaviour(name, tuple(seq), (gap,) * (len(seq) - 1), rate)


def run(tracker, us):
    out = []
    for u in us:
        out += tracker.update(u, u.end_ns)
    return out + tracker.flush()


def finals(out):
    return [(b.name, tuple(int(i) for i in b.unit_indices)) for b in out if b.final]


# ---- behaviour files ---------------------------------------------------------------------------
def test_references_expand_with_their_own_gaps():
    bs = parse_behaviours({"max_gap_s": 3.0, "behaviour": [
        {"name": "pick", "sequence": ["bend", "bend_up"], "max_gap_s": 1.0},
        {"name": "combo", "sequence": ["march", "pick", "punch"], "max_gap_s": [2.0, 4.0]},
        {"name": "solo", "sequence": ["kick", "kick"]}]})
    flat = {b.name: b for b in bs.flat()}
    assert flat["combo"].sequence == ("march", "bend", "bend_up", "punch")
    assert flat["combo"].max_gap_s == (2.0, 1.0, 4.0)           # outer, inner (pick's), outer
    assert flat["solo"].max_gap_s == (3.0,)                     # the file's default
    assert bs.unit_classes() == {"march", "bend", "bend_up", "punch", "kick"}


@pytest.mark.parametrize("raw, words", [
    ({"behaviour": [{"name": "x", "sequence": []}]}, "empty sequence"),
    ({"behaviour": [{"name": "x", "sequence": ["y"]}, {"name": "y", "sequence": ["z", "x"]}]}, "cyclic (x → y → x)"),
    ({"behaviour": [{"name": "x", "sequence": ["x", "a"]}]}, "cyclic (x → x)"),
    ({"classes": ["a", "b"], "behaviour": [{"name": "x", "sequence": ["a", "q"]}]}, "unknown class 'q'"),
    ({"behaviour": [{"name": "x", "sequence": ["a", "b"]}, {"name": "x", "sequence": ["b"]}]}, "defined twice"),
    ({"classes": ["a", "b"], "behaviour": [{"name": "a", "sequence": ["a", "b"]}]},
     "behaviour 'a' has the name of a unit class (its classes list knows 'a') — rename the behaviour"),
    ({"behaviour": [{"name": "x", "sequnce": ["a", "b"]}]}, "unknown key 'sequnce'"),
    ({"behaviour": [{"name": "x", "sequence": ["a", "b", "c"], "max_gap_s": [1.0]}]}, "list of 2"),
    ({"behaviour": [{"name": "x", "sequence": ["a", "b"], "max_gap_s": -1}]}, "≥ 0"),
    ({"behaviour": [{"name": "x", "sequence": ["a", "b"], "rate": 2}]}, "rate"),
    ({}, "no [[behaviour]]"),
])
def test_bad_behaviour_files_are_one_line(raw, words):
    with pytest.raises(ConfigError) as e:
        parse_behaviours(raw, "f.toml")
    msg = str(e.value)
    assert words in msg and "f.toml" in msg and "\n" not in msg


def test_check_classes_names_the_behaviour_and_the_known_classes(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text('[[behaviour]]\nname = "pick"\nsequence = ["bend", "bend_upp"]\n')
    with pytest.raises(ConfigError, match=r"behaviour 'pick' names unknown class 'bend_upp' — the model knows: bend, bend_up"):
        load_behaviours(p, ("bend", "bend_up"))
    with pytest.raises(ConfigError, match="not found"):
        load_behaviours(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("[[behaviour]\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_behaviours(tmp_path / "bad.toml")


def test_mined_file_round_trips(tmp_path):
    tls = [Timeline("s0", units(list("abcabcxabc") + list("dxabcd")))]
    bs = mine(tls, MineParams(min_support=3))
    p = tmp_path / "m.toml"
    p.write_text(dumps_behaviours(bs, "test"))
    back = load_behaviours(p)
    assert [(b.name, b.sequence, b.max_gap_s) for b in back.behaviours] == [(b.name, b.sequence, b.max_gap_s) for b in bs.behaviours]
    assert back.background == bs.background and back.behaviours[0].stats["support"] == bs.behaviours[0].stats["support"]
    assert back.patterns[0]["sequence"] == bs.patterns[0]["sequence"]


# ---- mining ------------------------------------------------------------------------------------
def test_support_counts_non_overlapping_occurrences():
    occ = [(0, (k, k + 1)) for k in range(3)]                  # "a a" in "a a a a"
    assert len(non_overlapping(occ)) == 2
    occ = [(0, (0, 2)), (0, (1, 3)), (0, (3, 4)), (1, (0, 1))]
    assert non_overlapping(occ) == [(0, (0, 2)), (0, (3, 4)), (1, (0, 1))]


def test_description_length_is_n_times_entropy():
    c = Counter(a=5, b=3, c=2)
    p = np.array([5, 3, 2]) / 10
    assert code_bits(c) == pytest.approx(-10 * np.sum(p * np.log2(p)))
    # replacing the 3 occurrences of (a, b) by one symbol: hand-computed gain
    pat = Pattern(("a", "b"), [], [(0, (0, 1))] * 3)
    after = Counter(a=2, b=0, c=2, new=3)
    n = 7
    spell = universal_bits(2) - math.log2(5 / 10) - math.log2(3 / 10)      # length, then a and b
    expect = code_bits(c) - (n * math.log2(n) - sum(v * math.log2(v) for v in after.values() if v)) \
        - spell - universal_bits(4)
    assert gain_bits(c, pat) == pytest.approx(expect)
    # Rissanen's universal code: log2 c0 + log2 n + log2 log2 n + … (positive terms)
    assert universal_bits(1) == pytest.approx(math.log2(2.865064))
    assert universal_bits(16) == pytest.approx(math.log2(2.865064) + 4 + 2 + 1)


def test_gaps_and_skips_constrain_occurrences():
    us = units(list("abab"), gap=[0.5, 5.0, 0.5, 0.0])         # a-b close, b…a far, a-b close
    tl = [Timeline("s", us)]
    got = {tuple(r["sequence"]): r["support"] for r in mine(tl, MineParams(min_support=2, max_gap_s=1.0)).patterns}
    assert got == {("a", "b"): 2}                              # "b a" and "a b a b" cross the 5 s gap
    us = units(list("axbaybazb"))
    rows = mine([Timeline("s", us)], MineParams(min_support=3, max_skip=1)).patterns
    assert ("a", "b") in {tuple(r["sequence"]) for r in rows}
    assert not mine([Timeline("s", us)], MineParams(min_support=3)).patterns


def test_adjacent_steps_tolerate_insertions_but_make_no_steps():
    tls = [Timeline(f"s{i}", units(list(s))) for i, s in enumerate(["abc", "axbc", "abc", "abyc", "abc"])]

    def pats(**kw):
        return {tuple(r["sequence"]): r["support"] for r in mine(tls, MineParams(min_support=3, **kw)).patterns}

    assert pats()[tuple("abc")] == 3                             # the two with an inserted unit are lost
    loose = pats(max_skip=1)
    assert loose[tuple("abc")] == 5 and loose[("a", "c")] == 3   # a+c: a skip over b makes a step
    strict = pats(max_skip=1, adjacent_steps=True)
    assert strict == {tuple("abc"): 5, ("a", "b"): 5, ("b", "c"): 5}      # insertions tolerated (a x b), no a+c
    assert pats(adjacent_steps=True) == pats()                   # without skips: nothing changes


def test_adjacent_steps_equal_the_skip_patterns_made_of_adjacent_pairs():
    rng = np.random.default_rng(11)
    tls = [Timeline(f"s{i}", units(_planted(rng, 40, ["abc", "dea"], alphabet="abcdefg"))) for i in range(5)]
    for skip, support in ((1, 4), (2, 6)):
        adjacent = {tuple(r["sequence"]) for r in mine(tls, MineParams(min_support=support, max_length=2)).patterns}
        loose = mine(tls, MineParams(min_support=support, max_skip=skip, max_length=4), max_patterns=10**6).patterns
        oracle = {tuple(r["sequence"]): r["support"] for r in loose
                  if all(pair in adjacent for pair in itertools.pairwise(r["sequence"]))}
        p = MineParams(min_support=support, max_skip=skip, max_length=4, adjacent_steps=True)
        got = {tuple(r["sequence"]): r["support"] for r in mine(tls, p, max_patterns=10**6).patterns}
        assert got == oracle and any(len(s) >= 3 for s in got) and len(oracle) < len(loose)


def _planted(rng, n, plants, p=0.3, alphabet="abcdef"):
    labels = []
    while len(labels) < n:
        if rng.random() < p:
            labels += list(plants[rng.integers(len(plants))])
        labels.append(alphabet[rng.integers(len(alphabet))])
    return labels


def test_mining_finds_planted_sequences_and_nothing_else():
    rng = np.random.default_rng(3)
    plants = ["abc", "dea"]
    tls = [Timeline(f"s{i}", units(_planted(rng, 60, plants))) for i in range(6)]
    bs = mine(tls, MineParams(min_support=6))
    assert {b.sequence for b in bs.flat()} == {tuple("abc"), tuple("dea")}
    b = {x.name: x for x in bs.behaviours}["a+b+c"]
    assert b.stats["support"] >= 6 and b.stats["rank"] in (1, 2) and len(b.stats["occurrences"]) == b.stats["support"]
    assert 0 < b.rate < 0.5 and sum(bs.background.values()) > 0


def test_mining_iid_units_selects_nothing():
    rng = np.random.default_rng(4)
    tls = [Timeline(f"s{i}", units(list(rng.choice(list("abcdef"), 80)))) for i in range(5)]
    bs = mine(tls, MineParams(min_support=4))
    assert bs.patterns                                           # chance pairs are frequent ...
    assert bs.behaviours == []                                   # ... but compress nothing


def test_mining_builds_hierarchical_behaviours():
    rng = np.random.default_rng(5)
    labels = []
    for _ in range(120):                                         # "b c" always together; "a b c" often
        r = rng.random()
        labels += ["a", "b", "c"] if r < 0.3 else (["b", "c"] if r < 0.5 else [str(rng.choice(list("def")))])
    bs = mine([Timeline("s", units(labels))], MineParams(min_support=5))
    names = [b.name for b in bs.behaviours]
    assert names[:2] == ["b+c", "a+b+c"]
    assert bs.behaviours[1].sequence == ("a", "b+c")             # a reference to the first
    assert {b.sequence for b in bs.flat()} >= {("b", "c"), ("a", "b", "c")}


def test_clean_filters_and_merges():
    us = units(list("aabba"), post={1: {"a": 0.4, "b": 0.6}})
    assert [u.label for u in clean(Timeline("s", us), merge_repeats=True).units] == ["a", "b", "a"]
    got = clean(Timeline("s", us), min_confidence=0.5).units
    assert [u.index for u in got] == [0, 2, 3, 4]
    merged = clean(Timeline("s", us), merge_repeats=True).units[0]
    assert (merged.start_s, merged.end_s, merged.end_frame) == (us[0].start_s, us[1].end_s, us[1].end_frame)
    with pytest.raises(ConfigError, match="support"):
        MineParams(min_support=1.5).check()


# ---- the live tracker --------------------------------------------------------------------------
def test_forward_filter_equals_brute_force_path_sum():
    """α_t(s) ∝ Σ over every state path ending in s of Π a · e — the forward recursion, checked
    by enumerating all paths of a small model over 4 units."""
    hmm = BehaviourHMM([beh("ab", "ab"), beh("ca", "ca", rate=0.1)], TrackerParams(max_insertions=1))
    rng = np.random.default_rng(0)
    us = units(list("cabb"), post={i: dict(zip(CLASSES, rng.dirichlet(np.ones(6)))) for i in range(4)})
    steps, alpha = [], hmm.start()
    for t, u in enumerate(us):
        gaps = np.array([u.start_s - us[t - 1 - j].end_s if t - 1 - j >= 0 else np.inf for j in range(2)])
        A, e = hmm.transitions(gaps), hmm.emissions(u.classes, np.array(u.posterior))
        alpha, c, _ = forward_step(alpha, A, e)
        steps.append((A, e))
    for A, _ in steps:
        np.testing.assert_allclose(A.sum(1), 1.0)               # every state goes somewhere
    S = hmm.n_states
    brute = np.zeros(S)
    for path in itertools.product(range(S), repeat=len(us)):
        w, prev = 1.0, 0
        for (A, e), s in zip(steps, path):
            w *= A[prev, s] * e[s]
            prev = s
        brute[path[-1]] += w
    np.testing.assert_allclose(alpha, brute / brute.sum(), rtol=1e-10, atol=1e-15)
    # backward over the window: Σ α_τ β_τ = 1 and γ_0 ∝ Σ over paths through s at unit 0
    a0, _, _ = forward_step(hmm.start(), *steps[0])
    cs, a = [], a0
    for A, e in steps[1:]:
        a, c, _ = forward_step(a, A, e)
        cs.append(c)
    beta = backward([(A, e, c) for (A, e), c in zip(steps[1:], cs)])
    assert float(a0 @ beta) == pytest.approx(1.0)


def test_tracker_labels_every_occurrence_with_its_units():
    tr = BehaviourTracker([beh("abc", "abc"), beh("de", "de")])
    out = run(tr, units(list("fabcfdefabcde")))
    assert finals(out) == [("abc", (1, 2, 3)), ("de", (5, 6)), ("abc", (8, 9, 10)), ("de", (11, 12))]
    f = [b for b in out if b.final]
    assert [b.occurrence for b in f] == [0, 1, 2, 3]
    assert f[0].start_frame == 36 and f[0].end_frame == 36 * 3 + 30 and f[0].units == ("a", "b", "c")
    assert f[0].matched == f[0].length == 3 and f[0].probability >= 0.5 and f[0].behaviours == ("abc", "de")


def test_one_wrong_unit_label_does_not_lose_the_behaviour():
    bset = [beh("abcd", "abcd", rate=0.1)]
    # the argmax of unit 2 is wrong, the posterior still gives the right class some mass
    soft = units(list("xabxd".replace("x", "e", 1).replace("x", "f")), post={3: {"f": 0.6, "c": 0.4}})
    assert finals(run(BehaviourTracker(bset), soft)) == [("abcd", (1, 2, 3, 4))]
    # an over-confident wrong label (posterior 0 on the right class) costs σ, not the behaviour
    hard = units(list("eabfd"))
    assert finals(run(BehaviourTracker(bset), hard)) == [("abcd", (1, 2, 3, 4))]
    # ... unless σ is tiny: then only the posterior could have saved it
    assert finals(run(BehaviourTracker(bset, TrackerParams(substitution=1e-4)), hard)) == []


def test_an_inserted_unit_is_skipped_and_a_long_gap_breaks():
    bset = [beh("abc", "abc", gap=1.0, rate=0.1)]
    p = TrackerParams(insertion=0.25)                 # the 1 s inserted unit is no still time
    assert finals(run(BehaviourTracker(bset, p), units(list("abfc")))) == [("abc", (0, 1, 3))]
    p0 = TrackerParams(insertion=0.25, max_insertions=0)
    assert finals(run(BehaviourTracker(bset, p0), units(list("abfc")))) == []
    far = units(list("abc"), gap=[0.2, 3.0, 0.0])
    assert finals(run(BehaviourTracker(bset, p), far)) == []


def test_a_behaviour_that_a_longer_one_extends_waits_for_the_next_unit():
    bset = [beh("ab", "ab", rate=0.1), beh("abc", "abc", rate=0.1)]
    us = units(list("abc"))
    tr = BehaviourTracker(bset)
    assert finals(tr.update(us[0], 0) + tr.update(us[1], 0)) == []      # "ab" or the start of "abc"?
    assert finals(tr.update(us[2], 0)) == [("abc", (0, 1, 2))]
    tr = BehaviourTracker(bset)
    out = [o for u in units(list("abe")) for o in tr.update(u, 0)]
    assert finals(out) == [("ab", (0, 1))]                               # decided at "e"
    tr = BehaviourTracker(bset)
    assert finals(tr.update(us[0], 0) + tr.update(us[1], 0)) == []
    assert finals(tr.flush()) == [("ab", (0, 1))]                        # the stream ended there


def test_provisional_labels_grow_with_the_prefix():
    tr = BehaviourTracker([beh("abcd", "abcd", rate=0.1)])
    out = run(tr, units(list("eabcd")))
    prov = [(b.matched, b.probability) for b in out if not b.final]
    assert [m for m, _ in prov] == [1, 2, 3]
    assert all(p >= TrackerParams().p_provisional for _, p in prov) and prov[0][1] < prov[-1][1]
    assert [b.final for b in out][-1]
    # a provisional ActionLabel of the growing unit gives a tentative step that is not kept
    tr = BehaviourTracker([beh("abcd", "abcd", rate=0.1)])
    us = units(list("abcd"))
    tr.update(us[0], 0)
    tent = tr.provisional(us[1], 0)
    assert [b.matched for b in tent] == [2] and tr.t == 1


def test_merge_repeats_extends_the_previous_unit():
    bset = [beh("ab", "ab", rate=0.1)]
    out = run(BehaviourTracker(bset, TrackerParams(merge_repeats=True)), units(list("aab")))
    f = [b for b in out if b.final]
    assert finals(out) == [("ab", (0, 2))] and f[0].start_frame == 0


# ---- scoring -----------------------------------------------------------------------------------
def test_f1_counts_by_hand():
    truth = [(0, 100, "x"), (200, 300, "x"), (400, 500, "y")]
    pred = [(10, 100, "x"), (20, 90, "x"), (200, 260, "y"), (420, 500, "y")]
    assert f1_counts(truth, pred, 0.5) == (2, 2, 1)     # 2nd x: no unhit x left; y on an x: fp
    assert f1_counts([], pred, 0.5) == (0, 4, 0) and f1_counts(truth, [], 0.5) == (0, 0, 3)


def test_true_order_patterns_and_scores():
    order = ["walk", "sitDown", "standUp", "pickUp", "carry", "throw", "push", "pull", "waveHands", "clapHands"]
    assert len(true_order_patterns(order, 2, 4)) == 9 + 8 + 7
    assert len(true_order_patterns(list("abcd"), 2, 2, max_skip=1)) == 3 + 2
    assert pattern_scores({("a", "b"), ("b", "a")}, {("a", "b"), ("b", "c")}) == (0.5, 0.5)

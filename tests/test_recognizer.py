"""Online recogniser on hand-made segment streams whose primitive labels follow class HMMs."""
import numpy as np
import pytest

from streamer.messages import LimbSegment
from streamer.recognise.evaluation import match_units
from streamer.recognise.hmm_train import TrainParams, fit
from streamer.recognise.labels import settled, settled_with
from streamer.recognise.model import Model
from streamer.recognise.params import DecoderParams
from streamer.recognise.primitives import LimbPrimitives, PrimitiveModel
from streamer.recognise.recognizer import Recognizer
from streamer.recognise.units import UnitParams, sample_observations
from streamer.skeleton import LIMB_NAMES

K, CLASSES = 6, ("a", "b", "c")


def primitives():
    # label k ⇔ features (10 k, 0, 0, 0): nearest-centroid recovers k exactly
    lp = LimbPrimitives(np.zeros((1, 9)), np.zeros(4), np.ones(4),
                        [np.array([[10.0 * k, 0, 0, 0] for k in range(K)])])
    return PrimitiveModel(dict.fromkeys(LIMB_NAMES, lp))


def unit_segments(rng, c, t0):
    """One unit of class c: 3 phases, limb l's phase changes offset by 4·l − 6 frames, so
    limbs end together only at the unit's end (the seed's unit rule must find it)."""
    d = int(rng.integers(10, 16))
    end = t0 + 3 * d
    segs = []
    for l in range(4):
        off = 4 * l - 6
        b = [t0, t0 + d + off, t0 + 2 * d + off, end]
        for j in range(3):
            sym = (2 * c + j + (rng.random() < 0.1)) % K
            segs.append((l, b[j], b[j + 1], sym))
    return segs, end


def stream(rng, classes):
    segs, truth, t = [], [], 0
    for c in classes:
        s, e = unit_segments(rng, c, t)
        segs += s
        truth.append((t, e, CLASSES[c]))
        t = e
    return segs, truth


def records(segs, fps=30.0):
    out = []
    for i, (l, s, e, k) in enumerate(sorted(segs, key=lambda x: (x[2], x[0]))):
        out.append(LimbSegment(stamp_ns=int(e * 1e9 / fps), limb=LIMB_NAMES[l], seg_index=i, start_frame=s,
                               end_frame=e, start_ns=int(s * 1e9 / fps), end_ns=int(e * 1e9 / fps), primitive=-1,
                               residual=0.0, plane=np.zeros(4, np.float32),
                               features=np.array([10.0 * k, 0, 0, 0], np.float32),
                               descriptor=np.zeros(0, np.float32)))
    return out


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    up = UnitParams(lam=3, window=3, min_limbs=4, min_len=10, timeout=0)
    hmms = []
    for c in range(3):
        seqs = []
        for _ in range(15):
            segs, end = unit_segments(rng, c, 0)
            seqs.append(sample_observations(segs, 0, end, up.lam))
        hmms.append(fit(seqs, [K] * 4, TrainParams(n_states=3, seed=c)))
    return Model(classes=CLASSES, hmms=hmms, primitives=primitives(), fps=30.0, units=up,
                 decoder=DecoderParams(lag=4, early_final=False, rest_final=False, rest_obs=2, min_obs=1))


@pytest.mark.parametrize("decoder", ["units", "connected"])
def test_continuous_stream_is_labelled(model, decoder):
    rng = np.random.default_rng(1)
    order = rng.integers(0, 3, 15)
    segs, truth = stream(rng, order)
    rec = Recognizer(model, decoder=decoder)
    labels = []
    for r in records(segs):
        labels += rec.update(r)
    labels += rec.flush()
    final = [(l.start_frame, l.end_frame, l.label) for l in labels if l.final]
    sc = match_units(truth, final)
    assert sc.accuracy >= 0.9, (decoder, sc.truth, sc.pred)
    assert sc.insertions <= 2
    # provisional labels precede the final label of their unit; indices increase
    idx = [l.unit_index for l in labels]
    assert idx == sorted(idx)
    for l in labels:
        assert l.posterior.sum() == pytest.approx(1.0) and l.classes == CLASSES
        assert l.start_frame < l.end_frame
    if decoder == "units":
        assert [(a, b) for a, b, _ in final] == [(a, b) for a, b, _ in truth]


def test_provisional_posterior_follows_forward_state(model):
    rng = np.random.default_rng(2)
    segs, truth = stream(rng, [1, 2])
    rec = Recognizer(model, decoder="units")
    labels = []
    for r in records(segs):
        labels += rec.update(r)
    labels += rec.flush()
    first = [l for l in labels if l.unit_index == 0]
    assert first[-1].final and not any(l.final for l in first[:-1])
    obs = sample_observations(segs, truth[0][0], truth[0][1], model.lam)
    np.testing.assert_allclose(first[-1].log_likelihood, model.bank().score(obs), rtol=1e-9)
    assert first[-1].label == "b"


def test_silent_limb_does_not_stall_recognition(model):
    rng = np.random.default_rng(3)
    segs, truth = stream(rng, [0, 1, 2, 0, 1, 2])
    segs = [s for s in segs if s[0] != 3]         # right leg never reports
    rec = Recognizer(model, decoder="connected")
    rec.tracker.p.timeout = 20
    labels = []
    for r in records(segs):
        labels += rec.update(r)
    assert any(l.final for l in labels)           # before the flush
    labels += rec.flush()
    final = [(l.start_frame, l.end_frame, l.label) for l in labels if l.final]
    assert match_units(truth, final).accuracy >= 0.8


def test_recognise_node_inline(model, tmp_path):
    from nodes import node_class
    from streamer.errors import ConfigError
    from streamer.recognise.model import save_model
    from streamer.runtime.node import NodeContext, run_inline
    path = tmp_path / "m.npz"
    save_model(path, model)
    cls = node_class("recognise")
    rng = np.random.default_rng(4)
    segs, truth = stream(rng, [0, 1, 2, 1])
    recs = records(segs)
    bad = recs[0].replace(limb="tail")
    node = cls("rec", {"model": str(path), "decoder": "units"}, NodeContext.for_tests())
    out = run_inline(node, [("segments", bad)] + [("segments", r) for r in recs])
    assert all(name == "labels" for name, _ in out)
    final = [(l.start_frame, l.end_frame, l.label) for _, l in out if l.final]
    assert match_units(truth, final).accuracy == 1.0
    assert node.stats["unknown_limb"] == 1 and node.stats["final_labels"] == len(final)
    with pytest.raises(ConfigError):
        cls("rec", {"model": str(tmp_path / "missing.npz")}, NodeContext.for_tests())


def test_early_final_labels_same_units_sooner(model):
    """early_final: one final label per unit, the same classes, each published no later
    (in segments consumed) than without it, and earlier on average; with its revisions the
    same extents as the labels published at the units' ends."""
    rng = np.random.default_rng(4)
    order = rng.integers(0, 3, 12)
    segs, truth = stream(rng, order)
    res = {}
    for ef in (False, True):
        rec = Recognizer(model, decoder="connected", early_final=ef)
        finals = []
        for i, r in enumerate(records(segs)):
            finals += [(i, l) for l in rec.update(r)]
        finals = settled_with(finals + [(len(segs), l) for l in rec.flush()])
        res[ef] = finals
        idx = [l.unit_index for _, l in finals]
        assert idx == list(range(len(finals)))
        assert ef or rec.stats["revised_labels"] == 0
    assert rec.stats["revised_labels"] > 0
    a, b = res[False], res[True]
    assert [(l.label, l.start_frame, l.end_frame) for _, l in a] == [(l.label, l.start_frame, l.end_frame) for _, l in b]
    assert all(ib <= ia for (ia, _), (ib, _) in zip(a, b))
    assert np.mean([ia - ib for (ia, _), (ib, _) in zip(a, b)]) > 0
    assert match_units(truth, [(l.start_frame, l.end_frame, l.label) for _, l in b]).accuracy >= 0.9


def rest_records(t0, t1, first_index, fps=30.0):
    """Every limb rests over [t0, t1): provisional records every 3 frames, then the closed one."""
    out = []
    for end in list(range(t0 + 6, t1, 3)) + [t1]:
        for l in range(4):
            out.append(LimbSegment(stamp_ns=int(end * 1e9 / fps), limb=LIMB_NAMES[l], seg_index=first_index + l,
                                   start_frame=t0, end_frame=end, start_ns=int(t0 * 1e9 / fps),
                                   end_ns=int(end * 1e9 / fps), primitive=-1, residual=0.0,
                                   plane=np.zeros(4, np.float32), features=np.array([50.0, 0, 0, 0], np.float32),
                                   descriptor=np.zeros(0, np.float32), provisional=end < t1))
    return out


def test_rest_final_closes_a_unit_as_soon_as_every_limb_rests(model):
    """rest_final: a unit followed by a rest gets its final label within the first
    observations of the rest — before any segment of the next unit — the rest itself is
    labelled by nobody, and the classes are those decoded without it."""
    rng = np.random.default_rng(5)
    recs, truth, t, unit_of = [], [], 0, []
    for c in rng.integers(0, 3, 8):
        segs, e = unit_segments(rng, int(c), t)
        r = records(segs)
        recs += r
        unit_of += [len(truth)] * len(r)
        truth.append((t, e, CLASSES[int(c)]))
        gap = rest_records(e, e + 15, 1000 * len(truth))
        recs += gap
        unit_of += [len(truth) - 0.5] * len(gap)
        t = e + 15
    rec = Recognizer(model, decoder="connected", rest_final=True)
    finals = []
    for i, r in enumerate(recs):
        finals += [(unit_of[i], l) for l in rec.update(r) if l.final]
    finals += [(None, l) for l in rec.flush() if l.final]
    labs = [(l.start_frame, l.end_frame, l.label) for _, l in finals]
    m = match_units(truth, labs)
    assert m.accuracy >= 0.9 and m.insertions <= 1, (labs, truth)
    for k, (s, e, _) in enumerate(truth):
        mine = [(at, l) for at, l in finals if min(e, l.end_frame) > max(s, l.start_frame)]
        assert mine and all(at == k + 0.5 for at, _ in mine), (k, mine)   # published during its rest
        assert all(l.end_frame <= e + 6 for _, l in mine)                  # and stops where it begins


def test_units_shorter_than_min_obs_get_no_final_label(model):
    """min_obs: a unit needs that many observations for a final label (fragments are dropped
    and counted); with min_obs ≤ the shortest unit nothing changes."""
    rng = np.random.default_rng(6)
    segs, _truth = stream(rng, rng.integers(0, 3, 6))
    got = {}
    for k in (1, 4, 1000):
        rec = Recognizer(model, decoder="connected", min_obs=k)
        fin = [l for r in records(segs) for l in rec.update(r) if l.final] + [l for l in rec.flush() if l.final]
        got[k] = (fin, rec.short_units)
    assert len(got[4][0]) == len(got[1][0]) and got[4][1] == got[1][1] == 0    # units have ≥ 4 obs
    assert got[1000][0] == [] and got[1000][1] == len(got[1][0])


def _observations(rng, model, n_units=6):
    """Multi-stream observations (T, 4) of a random unit sequence, sampled like the tracker does."""
    segs, _ = stream(rng, rng.integers(0, 3, n_units))
    end = max(e for _, _, e, _ in segs)
    return sample_observations(segs, 0, end, model.lam)


def test_connected_viterbi_equals_hmmlearn_on_the_composed_hmm(model):
    """Oracle: our Viterbi kernels (log_emissions + viterbi_step_sparse + traceback) over the grammar
    HMM give hmmlearn's Viterbi path (``hmmlearn._hmmc.viterbi``) on the same start and
    transition probabilities and per-frame log emissions."""
    from hmmlearn import _hmmc

    from streamer.recognise.grammar import connected_hmm, log_emissions, predecessors, viterbi_step_sparse
    rng = np.random.default_rng(11)
    obs = _observations(rng, model)
    bank = model.bank()
    log_start, log_trans = connected_hmm(model, 0.5)
    M = log_start.shape[0]
    frame = np.empty((len(obs), M))
    for t, o in enumerate(obs):
        log_emissions(bank.emis, bank.n_symbols, np.ascontiguousarray(o, np.int64), bank.floor, frame[t])
    delta, backs = np.zeros(M), []
    for t in range(len(obs)):
        backs.append(np.empty(M, np.int64))
        viterbi_step_sparse(delta, *predecessors(log_trans), log_start, frame[t], t == 0, backs[-1])
    path = [int(np.argmax(delta))]
    for b in reversed(backs[1:]):
        path.append(int(b[path[-1]]))
    path = path[::-1]
    _, ref = _hmmc.viterbi(np.exp(log_start), np.exp(log_trans), frame)
    assert len(set(path)) > 3 and path == ref.tolist()


def test_connected_decoder_units_follow_the_viterbi_path(model):
    """With a lag longer than the stream, the connected decoder's final labels are the units of
    the full Viterbi path (a unit = a run of one class entered once), as hmmlearn decodes it."""
    from hmmlearn import _hmmc

    from streamer.recognise.decoders import ConnectedDecoder
    from streamer.recognise.grammar import log_emissions
    rng = np.random.default_rng(12)
    obs = _observations(rng, model, 8)
    p = DecoderParams(lag=10_000, early_final=False, rest_final=False, min_obs=1)
    dec = ConnectedDecoder(model, p, provisional=False, stats=None)
    labels = []
    for t, o in enumerate(obs):
        labels += dec.obs(t * model.lam, o)
    labels += dec.flush()
    frame = np.empty((len(obs), dec.log_start.shape[0]))
    for t, o in enumerate(obs):
        log_emissions(dec.bank.emis, dec.bank.n_symbols, np.ascontiguousarray(o, np.int64), dec.bank.floor, frame[t])
    _, path = _hmmc.viterbi(np.exp(dec.log_start), np.exp(dec.log_trans), frame)
    N = dec.n_states
    units = []
    for t, s in enumerate(path.tolist()):
        if t == 0 or s // N != path[t - 1] // N or s % N < path[t - 1] % N:
            units.append((t * model.lam, CLASSES[s // N]))
    assert len(units) >= 4
    assert [(l.start_frame, l.label) for l in labels if l.final] == units


def _forced(model, path, **kw):
    """(every record, the decoder) of the connected decoder committing the given grammar states
    one by one (early final labels; units of < 3 observations get none)."""
    from streamer.recognise.decoders import ConnectedDecoder
    dec = ConnectedDecoder(model, DecoderParams(lag=10_000, rest_final=False, min_obs=3, **kw), False, None)
    out = []
    for i, s in enumerate(path):
        dec.backs.append((i * model.lam, np.zeros(4, np.int64), np.arange(dec.log_start.shape[0])))
        out += dec.decide(end_state=s)
    return out + dec.close(len(path) * model.lam), dec


def _forced_finals(model, path, **kw):
    """Final labels (class, start observation) of :func:`_forced`, revisions applied."""
    return [(x.label, x.start_frame // model.lam) for x in settled(_forced(model, path, **kw)[0])]


def test_merge_gap_makes_a_resumed_action_one_unit(model):
    """a (to its last state), a 2-observation slip into b (no label: too short), a again:
    two units of a, unless the second starts within merge_gap observations of the first's last
    step; a labelled unit of another class in between always starts a new one."""
    a, b = [0, 1, 2, 2], [3, 4]                   # grammar states: class a = 0..2, b = 3..5
    path = a + b + a                              # the second a opens 3 observations after the first
    assert _forced_finals(model, path) == [("a", 0), ("a", 6)]
    assert _forced_finals(model, path, merge_gap=2) == [("a", 0), ("a", 6)]
    assert _forced_finals(model, path, merge_gap=3) == [("a", 0)]
    assert _forced_finals(model, path + b + a, merge_gap=3) == [("a", 0)]     # chains while it resumes
    assert _forced_finals(model, a + [3, 4, 5] + a, merge_gap=100) == [("a", 0), ("b", 4), ("a", 7)]
    # the same with final labels at the units' ends (no early_final)
    assert _forced_finals(model, path, merge_gap=3, early_final=False) == [("a", 0)]
    assert _forced_finals(model, path, early_final=False) == [("a", 0), ("a", 6)]


def _forced_records(model, path, **kw):
    """Every final record (unit, class, start, end in observations) of :func:`_forced`, and the decoder."""
    out, dec = _forced(model, path, **kw)
    return [(x.unit_index, x.label, x.start_frame // model.lam, x.end_frame // model.lam) for x in out if x.final], dec


def test_revise_end_publishes_the_unit_end_after_an_early_final(model):
    """An early final label (at a's last state, observation 2) is published again when its unit
    closes, with the unit's end: same unit_index, class and start; a unit that ends where its
    final label did gets no revision; revise_end = false publishes none."""
    a, b = [0, 1, 2, 2, 2], [3, 4, 5]
    recs, dec = _forced_records(model, a + b)
    assert recs == [(0, "a", 0, 3), (0, "a", 0, 5), (1, "b", 5, 8)]
    assert dec.stats["revised_labels"] == 1
    assert _forced_records(model, a + b, revise_end=False)[0] == [(0, "a", 0, 3), (1, "b", 5, 8)]
    # a resumed unit (merge_gap) moves the end of the label it resumes: to the end of the stream
    recs, _ = _forced_records(model, a + [3, 4] + a, merge_gap=3)
    assert recs == [(0, "a", 0, 3), (0, "a", 0, 5), (0, "a", 0, 12)]
    kept = [(x.label, x.start_frame, x.end_frame) for x in settled(
        [_label(model, *r) for r in recs])]
    assert kept == [("a", 0, 12 * model.lam)]


def _label(model, index, label, start, end):
    from streamer.messages import ActionLabel
    return ActionLabel(stamp_ns=0, unit_index=index, start_frame=start * model.lam, end_frame=end * model.lam,
                       start_ns=0, end_ns=0, label=label, final=True, classes=tuple(CLASSES),
                       posterior=np.zeros(len(CLASSES)), log_likelihood=np.zeros(len(CLASSES)))


@pytest.mark.parametrize("decoder", ["units", "connected"])
def test_a_far_ahead_segment_costs_bounded_work(model, decoder):
    """Issue 10 case 3: a LimbSegment 10⁶ frames after the previous one cost 28 s and 333k
    labels (one observation per λ frames of the gap); at 2⁶² frames the node hung. A jump
    beyond MAX_JUMP_S of model frames is a gap: what was open is closed, the stream restarts at
    the new segment (counted ``frame_jumps``), and a stream that goes on is labelled as before."""
    from streamer.recognise import recognizer
    max_jump_s = getattr(recognizer, "MAX_JUMP_S", 10.0)
    rng = np.random.default_rng(4)
    segs, _ = stream(rng, [0, 1, 2])
    rec = Recognizer(model, decoder=decoder)
    recs = records(segs)
    assert any(lab.final for r in recs for lab in rec.update(r))
    bound = 2 * max_jump_s * model.fps / model.lam + 10      # observations one message may emit
    for jump in (100_000, 2**50):
        last = recs[-1]
        far = LimbSegment(**{**last.to_dict(), "start_frame": last.start_frame + jump,
                             "end_frame": last.end_frame + jump, "seg_index": last.seg_index + 1})
        out = rec.update(far)
        assert len(out) <= bound, (jump, len(out))
        assert max((lab.end_frame for lab in out), default=0) < 2**63
    assert rec.stats["frame_jumps"] == 2
    # absurd or inverted frame numbers are refused, never fed to the unit tracker's int64 arrays
    for s, e in ((2**62, 2**62 + 9), (2**63 - 1, 2**63 - 1), (50, 40), (-5, 3)):
        assert rec.update(LimbSegment(**{**recs[0].to_dict(), "start_frame": s, "end_frame": e})) == []
    assert rec.stats["bad_frames"] == 4
    # after a gap the recogniser works as on a fresh stream
    rec2 = Recognizer(model, decoder=decoder)
    shift = model.lam * 10**6        # far behind the 2⁵⁰ jump: the numbering restarted; same λ grid
    segs2, truth2 = stream(np.random.default_rng(5), [2, 0, 1])
    again = [lab for r in records([(l, s + shift, e + shift, k) for l, s, e, k in segs2]) for lab in rec.update(r)]
    again += rec.flush()
    ref = [lab for r in records(segs2) for lab in rec2.update(r)] + rec2.flush()
    assert [(lab.label, lab.final, lab.end_frame - shift) for lab in again if lab.final] == \
        [(lab.label, lab.final, lab.end_frame) for lab in ref if lab.final]
    assert truth2


def test_a_model_of_the_other_recogniser_or_a_wrong_record_is_a_typed_error():
    """Recognizer(frames model) and FramesRecognizer(segments model) were AttributeErrors ('bank',
    'means'), Recognizer.update(dict) too ('limb')."""
    from pathlib import Path

    from streamer.errors import ModelError, SchemaError
    from streamer.recognise.frames.recognizer import FramesRecognizer
    from streamer.recognise.model import load_model
    from streamer.recognise.recognizer import Recognizer
    cfg = Path(__file__).parents[1] / "configs"
    frames, segments = load_model(cfg / "model-default.npz"), load_model(cfg / "model-descriptor.npz")
    with pytest.raises(ModelError, match="FramesRecognizer"):
        Recognizer(frames)
    with pytest.raises(ModelError, match="Recognizer"):
        FramesRecognizer(segments)
    with pytest.raises(SchemaError, match="LimbSegment"):
        Recognizer(segments).update({"limb": "l_arm"})

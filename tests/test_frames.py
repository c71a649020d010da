"""The ``frames`` recogniser: kernels against hmmlearn, feature invariances, batch == live,
MMI, the model file, the online decoder."""
from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from streamer.errors import ModelError, SchemaError
from streamer.recognise.frames.baumwelch import fit_class, pooled_variance
from streamer.recognise.frames.discriminative import mmi
from streamer.recognise.frames.features import N_FEATURES, FrameFeatures, clip_features
from streamer.recognise.frames.kernels import emission_weights, finish, forward_loglik, forward_step, gauss_logb, mixture_logb


def _hmm(rng, n, d):
    A = rng.random((n, n)) + 0.1
    A /= A.sum(1, keepdims=True)
    pi = rng.random(n) + 0.1
    return pi / pi.sum(), A, rng.normal(size=(n, d)), rng.random(d) + 0.3


def test_forward_matches_hmmlearn_gaussian_hmm_with_tied_diagonal_variances():
    from hmmlearn.hmm import GaussianHMM
    rng = np.random.default_rng(0)
    n, d, T = 4, 3, 25
    models = [_hmm(rng, n, d) for _ in range(2)]
    X = rng.normal(size=(T, d))
    C = len(models)
    log_trans = np.log(np.stack([m[1] for m in models]))
    log_start = np.log(np.stack([m[0] for m in models]))
    lb = np.empty((T, C * n))
    for c, (_, _, mu, var) in enumerate(models):
        wiv, k = emission_weights(var, np.zeros(d, np.int64), np.ones(1))
        for t in range(T):
            gauss_logb(X[t], mu, wiv, k, lb[t, c * n:(c + 1) * n])
    ours = np.empty(C)
    forward_loglik(lb.reshape(T, C, n), log_trans, log_start, np.zeros((C, n)), ours)
    for c, (pi, A, mu, var) in enumerate(models):
        h = GaussianHMM(n_components=n, covariance_type="diag", init_params="", params="")
        h.startprob_, h.transmat_, h.means_, h.covars_ = pi, A, mu, np.tile(var, (n, 1))
        assert ours[c] == pytest.approx(h.score(X), abs=1e-8)
    # incremental: one forward step per observation gives the same prefix log-likelihoods
    alpha, ll = np.zeros((C, n)), np.zeros(C)
    for t in range(T):
        forward_step(alpha, log_trans, log_start, lb[t].reshape(C, n), t == 0)
    finish(alpha, np.zeros((C, n)), ll)
    np.testing.assert_allclose(ll, ours, atol=1e-9)


def test_stream_weights_scale_each_stream_log_density():
    from scipy.stats import norm
    rng = np.random.default_rng(1)
    z, mu, var = rng.normal(size=4), rng.normal(size=(2, 4)), rng.random(4) + 0.5
    stream_of, w = np.array([0, 0, 1, 1]), np.array([1.0, 2.0])
    wiv, c = emission_weights(var, stream_of, w)
    out = np.empty(2)
    gauss_logb(z, mu, wiv, c, out)
    ref = [sum(w[stream_of[k]] * norm.logpdf(z[k], mu[j, k], np.sqrt(var[k])) for k in range(4)) for j in range(2)]
    np.testing.assert_allclose(out, ref, atol=1e-10)
    logw = np.log([0.3, 0.7])
    tmp = np.empty(2)
    assert mixture_logb(z, mu, logw, wiv, c, tmp) == pytest.approx(np.log(np.sum(np.exp(np.array(ref) + logw))))


def _skeleton_motion(T=90, fps=30.0, seed=0):
    from streamer.synth.motion import generate_action, random_performer
    rng = np.random.default_rng(seed)
    c = generate_action("kick", random_performer(rng), rng).to_clip()
    return np.asarray(c.joints, np.float64)[:T], float(c.fps)


def test_features_invariant_to_yaw_translation_and_scale():
    j, fps = _skeleton_motion()
    a = np.deg2rad(130.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = 1.7 * (j @ R.T) + np.array([2.5, -4.0, 0.8])
    f0, f1 = clip_features(j, fps), clip_features(moved, fps)
    assert f0.shape == (len(j), N_FEATURES) and np.abs(f0).max() > 0.1
    np.testing.assert_allclose(f1, f0, atol=1e-6)


def test_batch_equals_incremental_with_missing_joints():
    j, fps = _skeleton_motion(seed=3)
    j = j.copy()
    j[10:14, 5] = np.nan          # a joint lost for a few frames
    j[30] = np.nan                # a whole frame lost
    j[:3, 9] = np.nan             # a joint not seen at the start
    live = FrameFeatures(fps)
    inc = np.array([live.update(x) for x in j])
    np.testing.assert_array_equal(clip_features(j, fps), inc)
    half = FrameFeatures(fps)     # a batch continues the stream exactly
    np.testing.assert_array_equal(np.concatenate([half.batch(j[:40]), half.batch(j[40:])]), inc)
    assert np.all(np.isfinite(inc))


def _toy(rng, n_per=12, T=14, d=3):
    """Three classes of 2-segment sequences whose means differ slightly (overlapping)."""
    base = {c: rng.normal(scale=0.35, size=(2, d)) for c in "abc"}
    out = {}
    for c, mu in base.items():
        seqs = []
        for _ in range(n_per):
            t1 = rng.integers(4, T - 4)
            seqs.append(np.concatenate([mu[0] + rng.normal(size=(t1, d)), mu[1] + rng.normal(size=(T - t1, d))]))
        out[c] = seqs
    return out


def _accuracy(seqs, hmms, var, weights):
    from streamer.recognise.frames.kernels import gauss_logb_batch
    wiv, c0 = emission_weights(var, np.zeros(len(var), np.int64), weights)
    classes = sorted(hmms)
    ok = n = 0
    for y, xs in seqs.items():
        for x in xs:
            lls = []
            for c in classes:
                h = hmms[c]
                lb = np.empty((len(x), h.n_states))
                gauss_logb_batch(x, h.means, wiv, c0, lb)
                la, lpi, lend = h.logs()
                out = np.empty(1)
                forward_loglik(lb[:, None], la[None], lpi[None], lend[None], out)
                lls.append(out[0])
            ok += classes[int(np.argmax(lls))] == y
            n += 1
    return ok / n


def test_mmi_does_not_lower_training_accuracy():
    rng = np.random.default_rng(4)
    seqs = _toy(rng)
    floor = 0.05 * np.concatenate([x for v in seqs.values() for x in v]).var(0)
    hmms = {c: fit_class(s, 3, floor) for c, s in seqs.items()}
    var = pooled_variance(list(hmms.values()))
    hmms = {c: fit_class(s, 3, floor, var) for c, s in seqs.items()}
    w = np.ones(1)
    before = _accuracy(seqs, hmms, var, w)
    assert before < 1.0                       # the toy problem leaves room
    mmi(seqs, hmms, var, np.zeros(len(var), np.int64), w, iters=6, kappa=0.5, tau=2.0, E=1.0)
    assert _accuracy(seqs, hmms, var, w) >= before


def test_chain_with_skips_fits_short_units_at_its_class_length():
    """A class whose 10th-percentile unit is 6 observations gets an 11-state chain (skips), which
    still produces 6 observations after training, but not 5 (the chain's shortest is 6)."""
    from streamer.recognise.frames.kernels import gauss_logb_batch
    from streamer.recognise.frames.train import class_states
    rng = np.random.default_rng(5)
    d = 2
    ramp = np.linspace(0.0, 4.0, 40)[:, None] * np.ones(d)
    seqs = [ramp[np.linspace(0, 39, n).astype(int)] + 0.1 * rng.normal(size=(n, d)) for n in [6] * 3 + [10] * 17]
    n, skip = class_states(seqs, 16)
    assert (n, skip) == (11, True) and class_states(seqs, 6) == (6, False)
    h = fit_class(seqs, n, np.full(d, 1e-3), skip=skip)
    wiv, c0 = emission_weights(np.full(d, 0.05), np.zeros(d, np.int64), np.ones(1))
    la, lpi, lend = h.logs()

    def loglik(x):
        lb = np.empty((len(x), n))
        gauss_logb_batch(np.ascontiguousarray(x), h.means, wiv, c0, lb)
        out = np.empty(1)
        forward_loglik(lb[:, None], la[None], lpi[None], lend[None], out)
        return out[0]
    assert np.isfinite(loglik(seqs[0])) and np.isfinite(loglik(seqs[-1]))
    assert loglik(seqs[0][:5]) == -np.inf


def test_speed_tolerance_shortens_chains_only_where_the_units_are_short():
    """``speed``: the 10th-percentile length divided by it decides (18 observations at ×1.2 → 15
    < 16 states: skips; 40 observations stay a plain 16-state chain; the default 1 changes nothing)."""
    from streamer.recognise.frames.train import FramesTrainParams, class_states
    short, long = [np.zeros((18, 2))] * 10, [np.zeros((40, 2))] * 10
    assert FramesTrainParams().speed == 1.0
    assert class_states(short, 16) == (16, False) and class_states(short, 16, 1.2) == (16, True)
    assert class_states(long, 16, 1.2) == (16, False) and class_states(long, 16, 3.0) == (16, True)
    assert class_states([np.zeros((8, 2))] * 10, 16, 2.0) == (7, True)


def test_faster_performers_than_any_training_clip_keep_their_class():
    """Clips played twice as fast as they were performed: trained with a speed tolerance of 1.5
    every one keeps its class; chains that cannot be traversed faster than their training
    (speed 1) lose some (the case the tolerance is for)."""
    from streamer.io.clips import resample
    from streamer.recognise.frames.recognizer import classify
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    clips, _ = _synthetic_actions(2, 4)
    test, _ = _synthetic_actions(7, 4)
    fast = [resample(c.joints.astype(float), 60.0, 30.0) for c in test]
    hits = {}
    for speed in (1.0, 1.5):
        m = train_frames(clips, 30.0, FramesTrainParams(n_states=16, lda_dims=4, mmi_iters=0, speed=speed))
        hits[speed] = sum(classify(m, j)[0] == c.label for c, j in zip(test, fast))
    assert hits[1.5] == len(test) and hits[1.0] < len(test), hits


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """A frames model on a few synthetic clips and one continuous clip (for a background)."""
    from streamer.io.clips import Clip
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    from streamer.synth.motion import generate_action, random_performer
    rng = np.random.default_rng(2)
    clips = []
    for _ in range(3):
        perf = random_performer(rng)
        for a in ("kick", "squat", "punch"):
            clips.append(generate_action(a, perf, rng).to_clip())
    j = np.concatenate([clips[0].joints[:1].repeat(40, 0), clips[0].joints, clips[1].joints[:1].repeat(40, 0)])
    clips.append(Clip(joints=j, fps=clips[0].fps, segments=np.array([[40, 40 + len(clips[0].joints)]]),
                      segment_labels=["kick"]))
    return train_frames(clips, 30.0, FramesTrainParams(n_states=4, lda_dims=4, mmi_iters=1, bg_components=2)), clips


def test_model_round_trip(tiny_model, tmp_path):
    from streamer.recognise.frames.recognizer import classify
    from streamer.recognise.model import load_model, model_feature_set, save_model
    m, clips = tiny_model
    assert m.has_background and m.classes == ("kick", "punch", "squat")
    save_model(tmp_path / "f.npz", m)
    back = load_model(tmp_path / "f.npz")
    assert model_feature_set(tmp_path / "f.npz") == "frames" and back.feature_set == "frames"
    for k in ("proj", "means", "var", "transmat", "exitprob", "bg_means", "bg_logw", "weights"):
        np.testing.assert_array_equal(getattr(back, k), getattr(m, k))
    assert back.decoder == m.decoder and back.features == m.features and back.fps == m.fps
    for c in clips[:3]:
        np.testing.assert_array_equal(classify(back, c.joints)[1], classify(m, c.joints)[1])
    assert back.either_hand is False
    m2 = dataclasses.replace(m, either_hand=True)
    save_model(tmp_path / "e.npz", m2)
    assert load_model(tmp_path / "e.npz").either_hand is True


def test_old_and_foreign_model_versions(tmp_path):
    from pathlib import Path

    from streamer.recognise.model import Model, load_model
    default = Path(__file__).resolve().parents[1] / "configs" / "model-descriptor.npz"
    assert isinstance(load_model(default), Model)            # a version-3 (segment-based) model still loads
    with np.load(default) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta["format_version"] = 2
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **arrays)
    with pytest.raises(ModelError) as e:
        load_model(tmp_path / "old.npz")
    msg = str(e.value)
    assert "format version 2" in msg and "streamer train" in msg and "\n" not in msg
    with zipfile.ZipFile(tmp_path / "junk.npz", "w") as z:
        z.writestr("meta.npy", b"nonsense")
    with pytest.raises(ModelError):
        load_model(tmp_path / "junk.npz")


def test_online_recogniser_labels_a_continuous_clip(tiny_model):
    from streamer.recognise.frames.recognizer import FramesRecognizer, recognise_stream
    m, clips = tiny_model
    cont = clips[-1]
    finals = recognise_stream(m, np.asarray(cont.joints, np.float64))
    assert [f.label for f in finals] == ["kick"]
    s, e = cont.segments[0]
    assert finals[0].start_frame < e and finals[0].end_frame > s and finals[0].final
    rec = FramesRecognizer(m, provisional=True)
    out = []
    for t, j in enumerate(cont.joints):
        out += rec.update(j, t, int(t * 1e9 / 30))
    out += rec.flush()
    prov = [x for x in out if not x.final]
    assert prov and all(x.unit_index == finals[0].unit_index for x in prov)
    assert np.allclose([x.posterior.sum() for x in out], 1.0)
    # a frame index going back starts a new stream: counted, nothing raised
    rec.update(cont.joints[0], 0, 0)
    assert rec.stats["frame_restart"] == 1


def test_bad_frames_do_not_break_the_stream(tiny_model):
    from streamer.recognise.frames.recognizer import FramesRecognizer
    m, clips = tiny_model
    rec = FramesRecognizer(m)
    for t in range(20):                       # nothing seen yet: features of an empty body, no crash
        rec.update(np.full((16, 3), np.nan), t)
    for t, j in enumerate(clips[0].joints, start=20):
        rec.update(j, t)
    rec.flush()
    with pytest.raises(SchemaError, match="joints must be"):
        rec.update(np.zeros((15, 3)), 999)


def test_lost_frames_are_interpolated(tiny_model):
    from streamer.recognise.frames.recognizer import FramesRecognizer
    m, clips = tiny_model
    j = np.asarray(clips[-1].joints, np.float64)
    keep = [t for t in range(len(j)) if t % 7 != 3 and not 40 <= t < 45]     # single frames and a run of 5
    gappy = FramesRecognizer(m, provisional=True)
    seen = []
    real = gappy._frame
    gappy._frame = lambda jj, f, ns: seen.append((f, ns)) or real(jj, f, ns)
    out = [x for t in keep for x in gappy.update(j[t], t, t * 1000)]
    assert seen == [(t, t * 1000) for t in range(keep[-1] + 1)]             # every frame once, in order
    full = j.copy()
    for t in set(range(keep[-1])) - set(keep):                             # linear between kept neighbours
        a, b = max(k for k in keep if k < t), min(k for k in keep if k > t)
        full[t] = j[a] + (t - a) / (b - a) * (j[b] - j[a])
    ref = FramesRecognizer(m, provisional=True)
    expect = [x for t in range(keep[-1] + 1) for x in ref.update(full[t], t, t * 1000)]
    assert gappy.stats["interpolated_frames"] == len(set(range(keep[-1])) - set(keep))
    assert [(x.start_frame, x.end_frame, x.label, x.final) for x in out] == \
        [(x.start_frame, x.end_frame, x.label, x.final) for x in expect]


def _synthetic_actions(seed, n_performers, actions=("kick", "squat", "punch")):
    from streamer.synth.motion import generate_action, random_performer
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_performers):
        perf = random_performer(rng)
        out += [generate_action(a, perf, rng).to_clip() for a in actions]
    return out, rng


@pytest.fixture(scope="module")
def isolated_model():
    """A frames model of three synthetic actions trained on trimmed clips (no background)."""
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    clips, _ = _synthetic_actions(2, 4)
    return train_frames(clips, 30.0, FramesTrainParams(n_states=6, lda_dims=4, mmi_iters=0))


def test_untrimmed_isolated_clips_keep_their_class(isolated_model):
    """Three seconds of standing before and after an action: the filler states take them, and so
    does the endpoint detection on its own (the chains alone misplace a third of these clips);
    trimmed clips are classified as before."""
    from streamer.recognise.frames.recognizer import classify
    clips, rng = _synthetic_actions(7, 4)
    ways = {"padded": {"trim": True}, "padded, filler only": {}, "padded, trim only": {"filler": False, "trim": True},
            "padded, neither": {"filler": False}}
    hits = dict.fromkeys(["trimmed", *ways], 0)
    for c in clips:
        j = c.joints.astype(float)
        pad = np.concatenate([j[:1].repeat(90, 0), j, j[-1:].repeat(90, 0)])
        pad = pad + rng.normal(0.0, 0.003, pad.shape)
        hits["trimmed"] += classify(isolated_model, j)[0] == c.label
        for name, kw in ways.items():
            hits[name] += classify(isolated_model, pad, **kw)[0] == c.label
    n = len(clips)
    assert hits["trimmed"] == hits["padded"] == hits["padded, filler only"] == hits["padded, trim only"] == n, hits
    assert hits["padded, neither"] < n, hits          # the case both are for


def test_either_hand_classify_is_mirror_invariant():
    """``either_hand``: a clip and its mirror image get the same scores (max over both), so mirrored
    (left-handed) clips are recognised as well as recorded ones (within a clip), where the plain
    model loses some; the mirror of the mirror is the clip."""
    from streamer.recognise.frames.recognizer import classify
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    from streamer.skeleton import JOINT_INDEX, mirrored
    acts = ("kick", "squat", "punch", "uppercut")
    clips, _ = _synthetic_actions(2, 4, acts)
    model = train_frames(clips, 30.0, FramesTrainParams(n_states=6, lda_dims=4, mmi_iters=0))
    test, _ = _synthetic_actions(7, 4, acts)
    hits = {"recorded": 0, "mirrored": 0, "either hand": 0}
    for c in test:
        j = c.joints.astype(float)
        np.testing.assert_array_equal(mirrored(mirrored(j)), j)
        np.testing.assert_array_equal(mirrored(j)[:, JOINT_INDEX["r_hand"]] * [-1, 1, 1], j[:, JOINT_INDEX["l_hand"]])
        a, b = classify(model, j, either_hand=True), classify(model, mirrored(j), either_hand=True)
        assert a[0] == b[0] and np.array_equal(a[1], b[1])
        assert np.all(a[1] >= classify(model, j)[1])
        hits["recorded"] += classify(model, j)[0] == c.label
        hits["mirrored"] += classify(model, mirrored(j))[0] == c.label
        hits["either hand"] += b[0] == c.label
    assert hits["mirrored"] < hits["recorded"] <= hits["either hand"] + 1, hits
    assert hits["either hand"] > hits["mirrored"], hits


def test_filler_chains_contain_the_plain_chain(isolated_model):
    """Every path of the plain chain is a filler-chain path (started in the chain, weight ½):
    log P_filler ≥ log P_chain + log ½, and a clip shorter than the chains falls back."""
    from streamer.recognise.frames.filler import filler_loglik
    from streamer.recognise.frames.recognizer import class_loglik, classify, observations
    clips, _ = _synthetic_actions(11, 1)
    for c in clips:
        Z = observations(isolated_model, c.joints.astype(float))
        assert np.all(filler_loglik(isolated_model, Z) >= class_loglik(isolated_model, Z) + np.log(0.5) - 1e-6)
    short = clips[0].joints[:4].astype(float)
    label, ll = classify(isolated_model, short)
    assert label in isolated_model.classes and np.isfinite(ll).any()


def test_recognise_node_early_final_false_labels_the_whole_unit(tiny_model, tmp_path):
    """The node's early_final = false: the same class, published later, its end at the unit's end
    (not where the class was decided); the default takes the model's (early), and its revision
    then publishes the same end at the same time as early_final = false."""
    from nodes import node_class
    from streamer.messages import Joints3D
    from streamer.recognise.model import save_model
    from streamer.runtime.node import NodeContext, run_inline
    m, clips = tiny_model
    save_model(tmp_path / "f.npz", m)
    cont = clips[-1]
    recs = [("joints", Joints3D(stamp_ns=round(k * 1e9 / 30), frame_index=k, joints=np.asarray(j, np.float32),
                                valid=np.ones(16, bool), flags=np.zeros(16, np.uint8),
                                reproj_px=np.full(16, np.nan, np.float32))) for k, j in enumerate(cont.joints)]
    finals = {}
    for ef in (None, False):
        params = {"model": str(tmp_path / "f.npz"), **({} if ef is None else {"early_final": ef})}
        node = node_class("recognise")("rec", params, NodeContext.for_tests())
        out = run_inline(node, recs)
        finals[ef] = [lab for _, lab in out if lab.final]
    (early, revision), (whole,) = finals[None], finals[False]
    assert early.label == whole.label == revision.label == "kick" and early.start_frame == whole.start_frame
    e = cont.segments[0][1]
    assert whole.end_frame > early.end_frame and abs(whole.end_frame - e) < abs(early.end_frame - e)
    assert whole.stamp_ns > early.stamp_ns and revision.unit_index == early.unit_index
    assert (revision.end_frame, revision.stamp_ns) == (whole.end_frame, whole.stamp_ns)


def test_evaluate_passes_trim_still_ends_to_classify(tiny_model, tmp_path, monkeypatch, capsys):
    """`streamer evaluate` classifies single-action clips without their still ends by default
    (and with `--trim-still-ends`), whole with `--no-trim-still-ends`; it streams continuous
    clips with the model's `trim_still_ends` unless a flag says otherwise."""
    import streamer.recognise.frames.recognizer as rec
    from streamer.cli import main
    from streamer.io.clips import save_clip
    from streamer.recognise.model import save_model
    m, clips = tiny_model
    save_model(tmp_path / "f.npz", m)
    (tmp_path / "c").mkdir()
    save_clip(tmp_path / "c" / "one.npz", next(c for c in clips if not c.is_continuous))
    save_clip(tmp_path / "c" / "two.npz", next(c for c in clips if c.is_continuous))
    seen, streamed = [], []
    real, real_stream = rec.classify, rec.recognise_stream
    monkeypatch.setattr(rec, "classify", lambda *a, **k: seen.append(k.get("trim", False)) or real(*a, **k))
    monkeypatch.setattr(rec, "recognise_stream", lambda m, j, over=None: streamed.append(over) or real_stream(m, j, over))
    for flag in ([], ["--trim-still-ends"], ["--no-trim-still-ends"]):
        assert main(["evaluate", "--model", str(tmp_path / "f.npz"), "--clips", str(tmp_path / "c"), *flag]) == 0
    assert seen == [True, True, False]
    assert streamed == [None, {"trim_still_ends": True}, {"trim_still_ends": False}]     # None: the model's


def test_a_span_too_short_to_score_falls_back_to_the_whole_clip(isolated_model, monkeypatch):
    import streamer.recognise.frames.recognizer as rec
    clips, _ = _synthetic_actions(8, 1)
    j = clips[0].joints.astype(float)
    whole = rec.classify(isolated_model, j)[1]
    monkeypatch.setattr(rec, "action_span", lambda joints, fps: (0, 1))     # < MIN_SPAN_OBS observations
    np.testing.assert_array_equal(rec.classify(isolated_model, j, trim=True)[1], whole)
    monkeypatch.setattr(rec, "action_span", lambda joints, fps: (0, len(joints) // 2))
    assert not np.array_equal(rec.classify(isolated_model, j, trim=True)[1], whole)


def _standing_stream(seed=7, n=2):
    """(T, 16, 3) the synthetic actions of ``n`` performers, each between 2 s of standing, and the
    true units [(start, end, label)]."""
    clips, rng = _synthetic_actions(seed, n)
    parts, truth, t = [], [], 0
    for c in clips:
        j = c.joints.astype(float)
        for piece in (j[:1].repeat(60, 0), j, j[-1:].repeat(60, 0)):
            parts.append(piece + rng.normal(0.0, 0.003, piece.shape))
        truth.append((t + 60, t + 60 + len(j), c.label))
        t += 120 + len(j)
    return np.concatenate(parts), truth


def test_streamed_labels_leave_out_the_standing_around_the_action(isolated_model):
    """A stream of standing, action, standing, …: each final label starts and ends within a
    third of a second (plus the smoothing) of its action, where without ``trim_still_ends`` the
    model (no background: trained on trimmed clips) gives the standing to the actions."""
    from streamer.recognise.evaluation import match_units
    from streamer.recognise.frames.recognizer import recognise_stream
    stream, truth = _standing_stream()
    scores = {}
    for trim in (True, False):
        labs = recognise_stream(isolated_model, stream, {"trim_still_ends": trim})
        scores[trim] = match_units(truth, [(lab.start_frame, lab.end_frame, lab.label) for lab in labs])
    assert scores[True].accuracy == scores[False].accuracy == 1.0
    hit = {k: v.f1[0.5][0] for k, v in scores.items()}          # units matched at IoU ≥ 0.5
    assert hit[True] == len(truth) and hit[False] <= len(truth) // 2, (scores[True].f1, scores[False].f1)
    labs = recognise_stream(isolated_model, stream)               # the default
    for (s, e, _), k in zip(truth, match_units(truth, [(x.start_frame, x.end_frame, x.label) for x in labs]).matched):
        assert abs(labs[k].start_frame - s) <= 20 and abs(labs[k].end_frame - e) <= 20, (s, e, labs[k])


def test_recognise_node_trims_still_ends_unless_told_not_to(isolated_model, tmp_path):
    """The node publishes what recognise_stream settles to (revisions applied), trimmed by the
    model's default; ``trim_still_ends = false`` keeps the standing (earlier starts)."""
    from nodes import node_class
    from streamer.messages import Joints3D
    from streamer.recognise.frames.recognizer import recognise_stream
    from streamer.recognise.labels import settled
    from streamer.recognise.model import save_model
    from streamer.runtime.node import NodeContext, run_inline
    save_model(tmp_path / "f.npz", isolated_model)
    stream, _ = _standing_stream(n=1)
    recs = [("joints", Joints3D(stamp_ns=round(k * 1e9 / 30), frame_index=k, joints=np.asarray(j, np.float32),
                                valid=np.ones(16, bool), flags=np.zeros(16, np.uint8),
                                reproj_px=np.full(16, np.nan, np.float32))) for k, j in enumerate(stream)]
    got = {}
    for trim in (None, False):
        params = {"model": str(tmp_path / "f.npz"), **({} if trim is None else {"trim_still_ends": trim})}
        node = node_class("recognise")("rec", params, NodeContext.for_tests())
        got[trim] = [(x.start_frame, x.end_frame, x.label) for x in settled([lab for _, lab in run_inline(node, recs)])]
    ref = [(x.start_frame, x.end_frame, x.label) for x in recognise_stream(isolated_model, stream.astype(np.float32))]
    assert got[None] == ref and len(got[False]) == len(ref)
    assert [x[2] for x in got[False]] == [x[2] for x in ref]
    assert sum(a[0] < b[0] for a, b in zip(got[False], ref)) >= 2, (got[False], ref)


@pytest.mark.parametrize("joints, frame, stamp, what", [
    (np.zeros((3, 16)), 0, 0, "shape"),            # transposed: was reshaped into nonsense silently
    (np.zeros((15, 3)), 0, 0, "shape"),
    ("abc", 0, 0, "not numbers"),
    (np.zeros((16, 3)), 1.5, 0, "frame"),
    (np.zeros((16, 3)), 0, float("nan"), "stamp_ns"),
])
def test_update_refuses_a_wrong_frame_with_a_typed_error(joints, frame, stamp, what):
    from streamer.recognise.frames.recognizer import FramesRecognizer
    from streamer.recognise.model import load_model
    rec = FramesRecognizer(load_model(Path(__file__).parents[1] / "configs" / "model-default.npz"))
    with pytest.raises(SchemaError, match=what):
        rec.update(joints, frame, stamp)
    assert rec.last_frame is None


def test_features_refuse_joints_of_another_shape():
    """FrameFeatures.update reshaped a transposed (3, 16) frame into wrong joints; batch took one frame as T = 1."""
    f = FrameFeatures(30.0)
    for bad, call in ((np.zeros((3, 16)), f.update), (np.zeros((15, 3)), f.update), (np.zeros((16, 3)), f.batch),
                      (np.zeros((4, 3, 16)), f.batch)):
        with pytest.raises(SchemaError, match="joints must be"):
            call(bad)
    assert f.n_frames == 0

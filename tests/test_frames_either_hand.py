"""``either_hand`` frames models live: the decoder's mirrored chain copies make a stream and its
mirror image (a left-handed performance of actions trained right-handed) decode alike."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from streamer.io.clips import Clip

ACTS = ("kick", "squat", "punch", "uppercut")


def _actions(seed: int, n_performers: int) -> list[Clip]:
    from streamer.synth.motion import generate_action, random_performer
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_performers):
        perf = random_performer(rng)
        out += [generate_action(a, perf, rng).to_clip() for a in ACTS]
    return out


def _session(clips: list[Clip], rest: int = 45) -> Clip:
    """The clips in a row, each after ``rest`` frames of standing still (and a rest at the end)."""
    parts, segs, t = [], [], 0
    for c in clips:
        j = c.joints.astype(float)
        parts += [j[:1].repeat(rest, 0), j]
        segs.append([t + rest, t + rest + len(j)])
        t += rest + len(j)
    parts.append(parts[-1][-1:].repeat(rest, 0))
    return Clip(joints=np.concatenate(parts), fps=30.0, segments=np.array(segs),
                segment_labels=tuple(c.label for c in clips))


@pytest.fixture(scope="module")
def models():
    from streamer.recognise.frames.train import FramesTrainParams, train_frames
    train = _actions(2, 4)
    plain = train_frames(train + [_session(train[:4])], 30.0,
                         FramesTrainParams(n_states=6, lda_dims=4, mmi_iters=0, bg_components=2))
    return plain, dataclasses.replace(plain, either_hand=True)


def _finals(model, joints):
    from streamer.recognise.frames.recognizer import recognise_stream
    return recognise_stream(model, joints)


def _spans(labels):
    return [(x.start_frame, x.end_frame, x.label) for x in labels]


def test_a_stream_and_its_mirror_image_get_the_same_labels(models):
    from streamer.recognise.evaluation import match_units
    from streamer.skeleton import mirrored
    plain, either = models
    s = _session(_actions(7, 3))
    j = s.joints
    truth = [(int(a), int(b), lab) for (a, b), lab in zip(s.segments, s.segment_labels)]
    rec, mir = _finals(either, j), _finals(either, mirrored(j))
    assert _spans(rec) == _spans(mir)
    for a, b in zip(rec, mir):
        np.testing.assert_allclose(a.log_likelihood, b.log_likelihood, atol=1e-9)
        assert a.classes == plain.classes and a.posterior.shape == (len(plain.classes),)
    # the plain model is not mirror-invariant; either hand finds at least what it finds as recorded
    assert _spans(_finals(plain, j)) != _spans(_finals(plain, mirrored(j)))
    ok = {k: match_units(truth, _spans(v)).correct for k, v in
          (("plain", _finals(plain, j)), ("either", rec))}
    assert ok["either"] >= ok["plain"] - 1 and ok["either"] >= len(truth) - 2, ok


def test_either_hand_provisional_labels_and_restarts(models):
    """Provisional labels carry the model's classes (not the chain copies), and a frame index
    going back restarts both feature passes (the mirrored one too)."""
    from streamer.recognise.frames.recognizer import FramesRecognizer
    _, either = models
    j = _session(_actions(9, 1)[:2]).joints
    rec = FramesRecognizer(either, provisional=True)
    out = [x for t, f in enumerate(j) for x in rec.update(f, t, int(t * 1e9 / 30))] + rec.flush()
    assert any(not x.final for x in out) and all(x.label in either.classes for x in out)
    assert np.allclose([x.posterior.sum() for x in out], 1.0)
    again = [x for t, f in enumerate(j) for x in rec.update(f, t, int(t * 1e9 / 30))] + rec.flush()
    assert rec.stats["frame_restart"] == 1
    assert _spans([x for x in again if x.final]) == _spans([x for x in out if x.final])


def _dense_step(delta, log_trans, log_start, logb, first):
    """The textbook Viterbi step in numpy (np.argmax: ties to the lowest predecessor)."""
    if first:
        new, back = log_start + logb, np.full(len(delta), -1)
    else:
        v = delta[:, None] + log_trans
        new, back = v.max(0) + logb, v.argmax(0)
    return new - new.max(), back


def test_sparse_viterbi_step_equals_the_dense_one(models):
    """The decoders' O(nnz) Viterbi step gives the dense step's δ and back-pointers exactly
    (ties to the lowest predecessor) on the either-hand grammar and on a random matrix with
    impossible transitions and tied entries."""
    from streamer.recognise.frames.decoder import FramesDecoder
    from streamer.recognise.grammar import predecessors, viterbi_step_sparse
    _, either = models
    d = FramesDecoder(either, either.decoder, False, None)
    rng = np.random.default_rng(5)
    R = np.log(rng.integers(1, 4, (40, 40)) / 4.0)         # few distinct values: ties
    R[rng.random(R.shape) < 0.7] = -np.inf
    for log_start, log_trans in ((d.log_start, d.log_trans), (np.log(np.full(40, 1 / 40)), R)):
        M = len(log_start)
        assert predecessors(log_trans)[0][-1] < M * M        # sparse indeed
        a, b = np.zeros(M), np.zeros(M)
        for t in range(25):
            logb = np.round(rng.normal(size=M), 1)          # rounded: ties between predecessors
            bb = np.empty(M, np.int64)
            a, ba = _dense_step(a, log_trans, log_start, logb, t == 0)
            viterbi_step_sparse(b, *predecessors(log_trans), log_start, logb, t == 0, bb)
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(ba, bb)

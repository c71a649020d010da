"""`streamer train` → model file → `streamer evaluate` on a few tiny synthetic clips."""
from pathlib import Path

import numpy as np
import pytest

from streamer.cli import main
from streamer.io.clips import save_clip
from streamer.recognise.model import load_model


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    from streamer.synth.motion import generate_action, generate_session, random_performer
    d = tmp_path_factory.mktemp("clips")
    rng = np.random.default_rng(0)
    perf = random_performer(rng)
    for a in ("kick", "squat", "punch"):
        for i in range(4):
            (d / "train").mkdir(exist_ok=True)
            save_clip(d / "train" / f"{a}_{i}.npz",
                      generate_action(a, perf, rng).to_clip())
    (d / "test").mkdir()
    save_clip(d / "test" / "s.npz", generate_session(["kick", "squat", "squat_up", "punch"], perf, rng).to_clip())
    c = generate_action("kick", perf, rng, fps=60.0).to_clip()
    c.joints[10:14, 5] = np.nan                     # NaN joints and another frame rate
    save_clip(d / "test" / "k60.npz", c)
    return d


def test_train_then_evaluate(clips, tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert main(["train", "--clips", str(clips / "train"), "--out", str(out), "--clusters", "4,4,3,3",
                 "--states", "3", "--iters", "10", "--restarts", "1", "--feature-set", "descriptor"]) == 0
    m = load_model(out)
    assert m.classes == ("kick", "punch", "squat") and m.primitives.n_labels().tolist() == [4, 4, 3, 3]
    assert not m.decoder.repeats_one_unit and m.decoder.merge_gap == 0
    capsys.readouterr()
    assert main(["evaluate", "--model", str(out), "--clips", str(clips / "test"),
                 "--json", str(tmp_path / "r.json")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("accuracy: ")
    acc = float(lines[-1].split()[1])
    assert 0.0 <= acc <= 1.0
    import json
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["units"] == 4 + 1 and r["accuracy"] == pytest.approx(acc, abs=1e-4)
    capsys.readouterr()
    assert main(["evaluate", "--model", str(out), "--clips", str(clips / "test"), "--trim-still-ends"]) == 2
    err = capsys.readouterr().err
    assert "--trim-still-ends: for frames models only" in err and len(err.strip().splitlines()) == 1, err
    assert main(["evaluate", "--model", str(out), "--clips", str(clips / "test"), "--no-trim-still-ends"]) == 0


def test_an_unwritable_out_is_refused_before_the_work(clips, tmp_path, capsys):
    """`train --out nodir/m.npz` trained for minutes, then could not write the model."""
    for fs in ("frames", "descriptor"):
        assert main(["train", "--clips", str(clips / "train"), "--out", str(tmp_path / "nodir" / "m.npz"),
                     "--feature-set", fs]) == 2
        err = capsys.readouterr().err
        assert err.strip().splitlines() == [f"error: cannot write '{tmp_path / 'nodir' / 'm.npz'}': directory "
                                            f"'{tmp_path / 'nodir'}' does not exist — create it first, or choose "
                                            "another path"], err
    model = Path(__file__).resolve().parents[1] / "configs" / "model-default.npz"
    assert main(["evaluate", "--model", str(model), "--clips", str(clips / "test"),
                 "--json", str(tmp_path / "nodir" / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "segmenting" not in err and "evaluating" not in err and "directory" in err and "does not exist" in err
    assert list(tmp_path.iterdir()) == []


def test_one_class_needs_a_background(clips, tmp_path, capsys, caplog):
    """Clips of one action trained a model that labels every movement as it; that is refused unless
    continuous clips give a frames model unlabelled time to learn a background from (a detector)."""
    from streamer.synth.motion import generate_session, random_performer
    kicks = str(clips / "train" / "kick_*.npz")
    for fs in ("frames", "descriptor"):
        assert main(["train", "--clips", kicks, "--out", str(tmp_path / "m.npz"), "--feature-set", fs]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: the training clips hold one class only ('kick')"), err
    rng = np.random.default_rng(5)
    perf = random_performer(rng)
    (tmp_path / "sessions").mkdir()
    for k in range(2):
        save_clip(tmp_path / "sessions" / f"s{k}.npz", generate_session(["kick", "rest", "kick"], perf, rng).to_clip())
    assert main(["train", "--clips", kicks, str(tmp_path / "sessions"), "--out", str(tmp_path / "m.npz"),
                 "--feature-set", "descriptor"]) == 2                 # a segment-based model learns no background
    assert "one class only ('kick')" in capsys.readouterr().err
    assert main(["train", "--clips", kicks, str(tmp_path / "sessions"), "--out", str(tmp_path / "m.npz"),
                 "--states", "3", "--iters", "2", "--mmi-iters", "0", "--lda-dims", "3"]) == 0
    m = load_model(tmp_path / "m.npz")
    assert m.classes == ("kick",) and m.has_background
    assert any(r.levelname == "WARNING" and "one class only ('kick')" in r.getMessage() for r in caplog.records)


def test_decoder_settings_are_stored_in_the_model(clips, tmp_path):
    out = tmp_path / "f.npz"
    assert main(["train", "--clips", str(clips / "train"), "--out", str(out), "--states", "3", "--iters", "2",
                 "--mmi-iters", "0", "--lda-dims", "3", "--repeats-one-unit", "--merge-gap", "12"]) == 0
    d = load_model(out).decoder
    assert d.repeats_one_unit and d.merge_gap == 12 and d.lag == 30 and d.min_obs == 3
    assert main(["train", "--clips", str(clips / "train"), "--out", str(tmp_path / "g.npz"), "--merge-gap", "-1"]) == 2


def test_bad_arguments(clips, tmp_path, capsys):
    assert main(["evaluate", "--model", str(tmp_path / "none.npz"), "--clips", str(clips / "test")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--clips", str(clips / "train"), "--out", str(tmp_path / "m.npz"), "--clusters", "4,4"])


def test_resample_and_concat():
    from streamer.messages import LimbSegment
    from streamer.recognise.training import concat_segments, resample
    t = np.arange(61, dtype=float)
    j = np.repeat(t[:, None, None], 16, 1).repeat(3, 2)       # value = frame index at 60 fps
    j[31, 0] = np.nan
    r = resample(j, 60.0, 30.0)
    assert r.shape == (31, 16, 3)
    np.testing.assert_allclose(r[:, 1, 0], t[::2])            # linear in time
    assert np.isnan(r[15:17, 0]).any() and not np.isnan(r[:, 1]).any()
    assert resample(j[:0], 60.0, 30.0).shape == (0, 16, 3)    # an empty clip (found by tools/fuzz.py)
    seg = LimbSegment(stamp_ns=0, limb="left_arm", seg_index=0, start_frame=0, end_frame=10, start_ns=0,
                      end_ns=0, primitive=-1, residual=0.0, plane=np.zeros(4, np.float32),
                      features=np.zeros(4, np.float32), descriptor=np.zeros(0, np.float32))
    out = concat_segments([([seg], 12), ([seg.replace(start_frame=2, end_frame=8)], 9)], 30.0)
    assert [(s.start_frame, s.end_frame, s.seg_index) for s in out] == [(0, 10, 0), (14, 20, 1)]
    assert out[1].end_ns == int(20 * 1e9 / 30.0)


def test_evaluate_partial_labels_leaves_out_labels_in_unlabelled_time(clips, tmp_path, capsys):
    import json

    from streamer.io.clips import load_clip
    model = tmp_path / "p.npz"
    assert main(["train", "--clips", str(clips / "train"), "--out", str(model), "--states", "3", "--iters", "5",
                 "--mmi-iters", "0", "--lda-dims", "3"]) == 0
    c = load_clip(clips / "test" / "s.npz")
    keep = [k for k, lab in enumerate(c.segment_labels) if lab in ("kick", "squat")]   # labelled in part
    c.segments, c.segment_labels = c.segments[keep], tuple(c.segment_labels[k] for k in keep)
    (tmp_path / "t").mkdir()
    save_clip(tmp_path / "t" / "s.npz", c)
    res = {}
    for flag in ([], ["--partial-labels"]):
        capsys.readouterr()
        assert main(["evaluate", "--model", str(model), "--clips", str(tmp_path / "t"),
                     "--json", str(tmp_path / f"r{len(flag)}.json"), *flag]) == 0
        res[bool(flag)] = (json.loads((tmp_path / f"r{len(flag)}.json").read_text()), capsys.readouterr().out)
    (strict, out_s), (part, out_p) = res[False], res[True]
    assert part["outside"] >= 1 and strict["outside"] == 0            # the labels of the unlabelled tail
    assert strict["insertions"] == part["insertions"] + part["outside"]
    assert strict["accuracy"] == part["accuracy"] and part["f1_50"] >= strict["f1_50"]
    assert "not scored" in out_p and "not scored" not in out_s


def test_clips_of_different_rates_say_which_rate_the_model_takes(clips, tmp_path, capsys, caplog):
    """Clips at 30 and 60 fps (an import that took each file's own median rate): the model's rate
    is the first clip's, now said in a warning and in the summary line (before, nowhere)."""
    out = tmp_path / "m.npz"
    with caplog.at_level("WARNING"):
        assert main(["train", "--clips", str(clips / "train"), str(clips / "test" / "k60.npz"), "--out", str(out),
                     "--clusters", "4,4,3,3", "--states", "3", "--iters", "5", "--restarts", "1",
                     "--feature-set", "descriptor"]) == 0
    fps = load_model(out).fps
    assert f"frame rates differ (30, 60 fps): every clip is resampled to the first one's, {fps:g} fps" in caplog.text
    assert f"clips at {fps:g} fps" in capsys.readouterr().err


def test_class_names_that_differ_only_in_case_are_warned_of(clips, tmp_path, caplog):
    """`Kick` and `kick` (two exporters, one data set) trained as two classes without a word."""
    from streamer.io.clips import load_clip
    d = tmp_path / "c"
    d.mkdir()
    for k, f in enumerate(sorted((clips / "train").glob("*.npz"))):
        c = load_clip(f)
        c.label = "Kick " if c.label == "kick" and k % 2 else c.label
        save_clip(d / f.name, c)
    with caplog.at_level("WARNING"):
        assert main(["train", "--clips", str(d), "--out", str(tmp_path / "m.npz"), "--clusters", "4,4,3,3",
                     "--states", "3", "--iters", "2", "--restarts", "1", "--feature-set", "descriptor"]) == 0
    assert "class names differ only in case or spaces ('Kick ', 'kick')" in caplog.text
    caplog.clear()
    assert main(["train", "--clips", str(clips / "train"), "--out", str(tmp_path / "m2.npz"), "--clusters", "4,4,3,3",
                 "--states", "3", "--iters", "2", "--restarts", "1", "--feature-set", "descriptor"]) == 0
    assert "differ only in case" not in caplog.text

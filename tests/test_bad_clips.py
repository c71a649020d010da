"""Bad clips and bad splits through `streamer train` / `streamer evaluate`: a counted skip with one
warning line per reason, or one `error:` line and exit 2 — never a traceback; subject splits."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from streamer.cli import main
from streamer.errors import ConfigError
from streamer.io.clips import Clip, save_clip
from streamer.io.splits import Split, load_split, parse_subjects, subject_matches

FAST = ["--clusters", "2,2,2,2", "--states", "2", "--iters", "3", "--restarts", "1"]


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    from streamer.synth.motion import generate_action, random_performer
    d = tmp_path_factory.mktemp("bad")
    rng = np.random.default_rng(5)
    for s in (1, 2, 3, 4):
        perf = random_performer(rng)
        for a in ("kick", "squat"):
            c = generate_action(a, perf, rng).to_clip()
            c.subject = f"s{s:02d}"
            save_clip(d / f"{a}_s{s:02d}.npz", c)
    j = np.zeros((30, 16, 3), np.float32)
    save_clip(d / "zeros.npz", Clip(joints=j, fps=30.0, label="kick", subject="s01"))      # MSR a13_s09_e02
    save_clip(d / "nan.npz", Clip(joints=j + np.nan, fps=30.0, label="kick", subject="s01"))
    save_clip(d / "one.npz", Clip(joints=np.ones((1, 16, 3), np.float32), fps=30.0, label="kick", subject="s01"))
    np.savez(d / "shape.npz", joints=np.zeros((30, 15, 3), np.float32), fps=30.0, label="kick")
    short = Clip(joints=np.ones((2, 16, 3), np.float32), fps=30.0, label="squat", subject="s03")
    save_clip(d / "two.npz", short)                                                       # usable, too short to matter
    return d


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.out, cap.err


def test_train_skips_unusable_clips_with_one_line_each(clips, tmp_path, capsys, caplog):
    rc, _, err = _run(["train", "--clips", str(clips), "--out", str(tmp_path / "m.npz"), "--subjects", "1,3", *FAST],
                      capsys)
    assert rc == 0, err
    lines = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]   # (on stderr from the CLI)
    assert len(lines) == 4, err
    assert any("all joint coordinates are zero: zeros.npz" in x for x in lines)
    assert any("no joint data (all NaN): nan.npz" in x for x in lines)
    assert any("1 frame with joints (need >= 2): one.npz" in x for x in lines)
    assert any("unreadable" in x and "shape.npz" in x for x in lines)
    assert "training on 5 clips of the split" in err                    # kick/squat of s01, s03 + two.npz


def test_evaluate_split_and_unknown_labels(clips, tmp_path, capsys, caplog):
    model = tmp_path / "m.npz"
    assert main(["train", "--clips", str(clips), "--out", str(model), "--subjects", "odd", *FAST]) == 0
    odd = Clip(joints=np.load(clips / "kick_s02.npz")["joints"], fps=30.0, label="cartwheel", subject="s02")
    other = tmp_path / "other"
    other.mkdir()
    save_clip(other / "cartwheel.npz", odd)
    capsys.readouterr()
    rc, out, err = _run(["evaluate", "--model", str(model), "--clips", str(clips), str(other),
                         "--exclude-subjects", "odd", "--json", str(tmp_path / "r.json")], capsys)
    assert rc == 0, err
    assert "1 test units have labels the model was not trained on (scored as errors): cartwheel (1)" in caplog.text
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["units"] == 5 and r["per_class"]["cartwheel"]["correct"] == 0     # kick, squat of s02, s04 + cartwheel
    assert out.strip().splitlines()[-1].startswith("accuracy: ") and "f1_50: nan" in out


@pytest.mark.parametrize("extra, message", [
    (["--subjects", "s11"], "subject 's11' matches no clip — subjects in these clips: s01, s02, s03, s04"),
    (["--fold", "1"], "--fold without --split"),
    (["--split", "nowhere.toml"], "split file 'nowhere.toml': cannot read"),
])
def test_bad_split_arguments_are_one_line(clips, tmp_path, capsys, extra, message):
    rc, _, err = _run(["train", "--clips", str(clips), "--out", str(tmp_path / "m.npz"), *extra, *FAST], capsys)
    assert rc == 2 and message in err and err.count("\n") <= 5, err


def test_only_unusable_clips_is_an_error(clips, tmp_path, capsys):
    rc, _, err = _run(["train", "--clips", str(clips / "nan.npz"), str(clips / "one.npz"), "--out",
                       str(tmp_path / "m.npz")], capsys)
    assert rc == 2 and "error: no usable clips among 2 files (no joint data (all NaN): 1; 1 frame with joints (need >= 2): 1)" in err


def test_split_file_parts_folds_and_unknown_class(clips, tmp_path, capsys):
    f = tmp_path / "split.toml"
    f.write_text('classes = ["kick", "jump"]\n[train]\nsubjects = ["s01", "s03"]\n[test]\nsubjects = ["s02"]\n')
    assert load_split(f, "train").subjects == ("s01", "s03")
    assert load_split(f, "test").subjects == ("s02",)
    assert load_split(f, "train", fold=2).subjects == ("s01",) and load_split(f, "test", fold=2).subjects == ("s03",)
    with pytest.raises(ConfigError, match=r"--fold 3: .* has 2 training subjects"):
        load_split(f, "train", fold=3)
    rc, _, err = _run(["train", "--clips", str(clips), "--out", str(tmp_path / "m.npz"), "--split", str(f), *FAST],
                      capsys)
    assert rc == 2 and "class 'jump' matches no clip label — labels in these clips: kick, squat" in err
    f.write_text("[train]\nsubject = 1\n")
    rc, _, err = _run(["train", "--clips", str(clips), "--out", str(tmp_path / "m.npz"), "--split", str(f)], capsys)
    assert rc == 2 and "[train] has unknown keys ['subject']" in err, err     # was "no [train] subjects"


def test_subject_tokens():
    assert subject_matches("1", "s01") and subject_matches("s1", "s01") and subject_matches("S01", "s01")
    assert not subject_matches("1", "s10") and not subject_matches("p1", "s01") and subject_matches("bd", "bd")
    assert subject_matches("odd", "s09") and subject_matches("even", "s10") and not subject_matches("odd", "bd")
    assert parse_subjects("1, 3 5") == ("1", "3", "5") and parse_subjects(None) is None
    sp = Split(subjects=("odd",), exclude_subjects=("s03",))
    assert [sp.keeps(Clip(np.zeros((2, 16, 3)), 30.0, "a", subject=f"s{k:02d}")) for k in (1, 2, 3)] == [True, False, False]


def test_a_folder_of_raw_data_set_files_names_import_clips(tmp_path, capsys):
    """`train --clips <MSR folder>` said "generate some with `streamer synth-clips`"; a folder of
    files `import-clips` reads names that command instead (the clips source node too)."""
    raw = tmp_path / "real_world_coordinates"
    raw.mkdir()
    (raw / "a01_s01_e01_skeleton3D.txt").write_text("0 0 0 1\n" * 20)
    rc, _, err = _run(["train", "--clips", str(raw), "--out", str(tmp_path / "m.npz")], capsys)
    assert rc == 2 and err.count("\n") == 1, err
    assert f"`streamer import-clips msr {raw} <out>`" in err and "synth-clips" not in err
    model = Path(__file__).resolve().parents[1] / "configs" / "model-default.npz"
    rc, _, err = _run(["evaluate", "--model", str(model), "--clips", str(raw)], capsys)
    assert rc == 2 and "`streamer import-clips msr " in err
    (raw / "take.bvh").write_text("HIERARCHY\n")
    rc, _, err = _run(["train", "--clips", str(raw), "--out", str(tmp_path / "m.npz")], capsys)
    assert "files of bvh and msr" in err and f"`streamer import-clips <format> {raw} <out>`" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, _, err = _run(["train", "--clips", str(empty), "--out", str(tmp_path / "m.npz")], capsys)
    assert rc == 2 and "streamer synth-clips" in err
    from streamer.io.clipstream import clip_files
    with pytest.raises(ConfigError, match="import-clips <format> "):
        clip_files(["real_world_coordinates"], tmp_path)


def test_odd_even_over_subjects_without_numbers_is_one_line(clips, tmp_path, capsys):
    """--subjects odd over clips with no subject (a CSV set imported without --pattern) or only
    letters (HDM05's bd, bk): one line saying why nothing matched and how to give subjects;
    before: 'no usable clips among 2 files, 2 not in the split'."""
    for subject, shown in (("", "clips lack subject; import them with --subject, or --pattern"), ("bd", "bd")):
        d = tmp_path / (subject or "none")
        d.mkdir()
        for a in ("kick", "squat"):
            save_clip(d / f"{a}.npz", Clip(joints=np.load(clips / f"{a}_s01.npz")["joints"], fps=30.0, label=a,
                                           subject=subject))
        rc, _, err = _run(["train", "--clips", str(d), "--out", str(tmp_path / "m.npz"), "--subjects", "odd", *FAST],
                          capsys)
        assert rc == 2 and "subject 'odd' matches no clip (odd / even go by a number in the subject)" in err, err
        assert shown in err and err.count("\n") == 1, err


@pytest.mark.parametrize("clip, key", [
    (Clip(joints=np.zeros((10, 3, 16)), fps=30.0, label="kick"), "'joints'"),          # transposed
    (Clip(joints=np.zeros((10, 16, 3)), fps=0.0, label="kick"), "fps"),
    (Clip(joints=np.zeros((10, 16, 3)), fps=30.0), "'label'"),
    (Clip(joints=np.zeros((10, 16, 3)), fps=30.0, segments=np.array([[0, 5], [5, 10]]), segment_labels=("a",)),
     "'segments'"),
])
def test_save_clip_refuses_what_load_clip_would(tmp_path, clip, key):
    """save_clip wrote these, and load_clip refused the file later: now refused when saved, nothing written."""
    from streamer.errors import SchemaError
    with pytest.raises(SchemaError, match=key):
        save_clip(tmp_path / "c.npz", clip)
    assert not list(tmp_path.iterdir())

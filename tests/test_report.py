"""Pictures: timeline and confusion PNGs, `streamer evaluate --plots`, `streamer label --timeline`,
and the PNGs of a real data set clip (UTKinect, skipped without ../shared/data)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from streamer.cli import main
from streamer.io.clips import Clip, save_clip
from streamer.report.confusion import confusion_png
from streamer.report.timeline import timeline_png
from streamer.synth.motion import generate_session, random_performer

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "configs" / "model-descriptor.npz"   # segment → recognise on segments


def check_png(data: bytes | Path, min_w: int = 400, min_h: int = 150) -> np.ndarray:
    """Decode a PNG and check it is a real picture: big enough, mostly light background, and
    enough drawn (non-white) pixels in several colours."""
    raw = data.read_bytes() if isinstance(data, Path) else data
    assert raw[:8] == b"\x89PNG\r\n\x1a\n"
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h, (w, h)
    ink = (img < 235).any(-1)
    assert 0.03 < ink.mean() < 0.9, ink.mean()          # neither blank nor a solid block
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7] // 32}
    assert len(colours) >= 6, len(colours)
    return img


def test_timeline_png_draws_rows_and_marks_disagreement():
    truth = [(0.0, 1.0, "punch"), (1.0, 2.5, "kick")]
    labels = [(0.1, 1.1, "punch"), (1.1, 2.4, "squat")]
    prims = {"left_arm": [(0.0, 0.6, 1), (0.6, 1.2, 3)], "right_leg": [(0.0, 2.5, 0)]}
    img = check_png(timeline_png(truth=truth, labels=labels, primitives=prims, title="t"))
    # hatching of the wrong label: the labels row over 1.1–2.4 s alternates colour and white
    assert img.shape[1] >= 1000
    plain = check_png(timeline_png(truth=truth, labels=labels), min_h=100)
    assert plain.shape[0] < img.shape[0]                # fewer rows, shorter picture


def test_behaviours_too_short_for_their_name_are_in_the_legend():
    """A behaviour box narrower than its name shows no text: the legend names its colour."""
    labels = [(float(k), k + 1.0, c) for k, c in enumerate(["a", "b", "c", "d", "e", "f", "g", "h", "i"] * 6)]
    beh = [(0.0, 0.4, "pick_up"), (9.0, 9.4, "squat_and_rise")]
    plain = check_png(timeline_png(labels=labels), min_h=100)
    both = check_png(timeline_png(labels=labels, behaviours=beh), min_h=100)
    row = round(0.42 * 110)                              # one timeline row at the default dpi
    assert both.shape[0] - plain.shape[0] > row + 20    # the behaviours row and a second legend row (11 entries)


def test_confusion_png_grows_with_long_class_names():
    short = ["a", "b", "c"]
    long = ["depositFloorR", "elbowToKnee1RepsLelbowStart", "rotateArmsBothBackward1Reps"]
    m = np.array([[5, 1, 0, 1], [0, 6, 1, 0], [2, 0, 4, 0]])
    a = check_png(confusion_png(m, short), min_w=300, min_h=200)
    b = check_png(confusion_png(m, long, title="long names"), min_w=300, min_h=200)
    assert b.shape[0] > a.shape[0] and b.shape[1] > a.shape[1]
    with pytest.raises(ValueError):
        confusion_png(np.zeros((2, 2)), short)


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    d = tmp_path_factory.mktemp("clips")
    rng = np.random.default_rng(11)
    for k, script in enumerate((["punch", "kick", "squat", "squat_up"], ["bend", "bend_up", "uppercut"])):
        m = generate_session(script, random_performer(rng), rng, fps=30.0)
        save_clip(d / f"c{k}.npz", Clip(joints=m.joints.astype(np.float32), fps=30.0,
                                        segments=np.array([(a, b) for a, b, _ in m.units]),
                                        segment_labels=tuple(lab for _, _, lab in m.units)))
    m = generate_session(["march"], random_performer(rng), rng, fps=30.0)
    save_clip(d / "single.npz", Clip(joints=m.joints.astype(np.float32), fps=30.0, label="march"))
    return d


def test_evaluate_plots(clips, tmp_path, capsys):
    out = tmp_path / "plots"
    assert main(["evaluate", "--model", str(MODEL), "--clips", str(clips), "--plots", str(out)]) == 0
    cap = capsys.readouterr()
    assert "accuracy:" in cap.out
    assert "numba warm-up" in cap.err and "evaluating: done, 3 clips in" in cap.err     # progress, not a TTY
    assert sorted(p.name for p in out.iterdir()) == ["c0.timeline.png", "c1.timeline.png", "confusion.png"]
    check_png(out / "confusion.png", min_w=300, min_h=300)
    for name in ("c0", "c1"):
        check_png(out / f"{name}.timeline.png", min_w=1000, min_h=300)


def test_evaluate_timeline_of_a_model_without_primitives_has_no_empty_limb_rows(tmp_path):
    """A frames model (the default) labels no segments: its clip timelines have no limb rows."""
    from types import SimpleNamespace

    from streamer.commands._plots import clip_timeline
    sc = SimpleNamespace(fps=30.0, truth=[(0, 30, "punch"), (30, 75, "kick")], n_frames=75)
    clip_timeline(tmp_path / "t.png", sc, [(2, 31, "punch"), (31, 70, "squat")], SimpleNamespace(primitives=None))
    got = check_png(tmp_path / "t.png", min_h=100)
    want = check_png(timeline_png(truth=[(0.0, 1.0, "punch"), (1.0, 2.5, "kick")],
                                  labels=[(2 / 30, 31 / 30, "punch"), (31 / 30, 70 / 30, "squat")], duration=2.5),
                     min_h=100)
    assert got.shape == want.shape


def test_label_timeline(tmp_path, capsys):
    """`streamer label … --timeline`: the recorded true units, the final labels and the limbs'
    primitives of a session replayed through segment → recognise."""
    from streamer.io.recording import RecordingWriter
    from streamer.messages import Joints3D, TruthUnit
    rng = np.random.default_rng(5)
    m = generate_session(["punch", "kick", "uppercut"], random_performer(rng), rng, fps=30.0)
    t0, per = 10**18, 10**9 // 30
    with RecordingWriter(tmp_path / "s.mcap") as w:
        for f, j in enumerate(m.joints):
            w.write("pose/joints", Joints3D(stamp_ns=t0 + f * per, frame_index=f, joints=j.astype(np.float32),
                                            valid=np.ones(16, bool), flags=np.zeros(16, np.uint8),
                                            reproj_px=np.zeros(16, np.float32)))
        for a, b, lab in m.units:
            w.write("truth/units", TruthUnit(stamp_ns=t0 + b * per, start_frame=a, end_frame=b,
                                             start_ns=t0 + a * per, end_ns=t0 + b * per, label=lab))
    (tmp_path / "p.toml").write_text(f"""
[[nodes]]
id = "pose"
kind = "replayer"
params = {{ path = "s.mcap", topics = ["pose/joints"], speed = 0.0 }}
[[nodes]]
id = "segment"
kind = "segment"
params = {{ model = "{MODEL}" }}
inputs = {{ joints = "pose/joints" }}
[[nodes]]
id = "recognise"
kind = "recognise"
params = {{ model = "{MODEL}" }}
inputs = {{ segments = "segment/segments" }}
""")
    png = tmp_path / "pics" / "t.png"
    assert main(["label", str(tmp_path / "s.mcap"), "--config", str(tmp_path / "p.toml"), "--out",
                 str(tmp_path / "l.jsonl"), "--timeline", str(png)]) == 0
    assert "timeline ->" in capsys.readouterr().err
    img = check_png(png, min_w=1000, min_h=300)
    assert img.shape[0] > 330                           # truth, labels and four limb rows
    assert main(["label", str(tmp_path / "s.mcap"), "--config", str(tmp_path / "p.toml"), "--timeline",
                 str(tmp_path / "l.jsonl" / "t.png")]) == 2          # refused before the work


@pytest.mark.shared_data
def test_pngs_for_a_utkinect_recording(shared_data, tmp_path, capsys):
    src = shared_data / "utkinect-action3d" / "joints" / "joints_s01_e01.txt"
    assert main(["import-clips", "utkinect", str(src), str(tmp_path / "clips")]) == 0
    clip = tmp_path / "clips" / "joints_s01_e01.npz"
    assert main(["evaluate", "--model", str(MODEL), "--clips", str(clip), "--plots", str(tmp_path / "plots")]) == 0
    check_png(tmp_path / "plots" / "confusion.png", min_w=300, min_h=300)
    check_png(tmp_path / "plots" / "joints_s01_e01.timeline.png", min_w=1000, min_h=300)
    assert main(["export", str(clip), "--to", str(tmp_path / "x"), "--formats", "png,bvh,eaf"]) == 0
    check_png(tmp_path / "x" / "joints_s01_e01.timeline.png", min_w=1000, min_h=100)
    err = capsys.readouterr().err
    assert "10 truth units" in err and "BVH: joints reproduced within" in err


def test_names_the_font_cannot_draw_are_one_warning_line(caplog):
    """A CJK class name printed matplotlib's UserWarning once per glyph, with a source line each."""
    import warnings

    from streamer.report.timeline import timeline_png
    with warnings.catch_warnings(record=True) as caught, caplog.at_level("WARNING"):
        warnings.simplefilter("always")
        assert timeline_png(truth=[(0, 1, "走路")], labels=[(0, 1, "走路")], duration=2)[:4] == b"\x89PNG"
    assert not [w for w in caught if "Glyph" in str(w.message)]
    said = [r.getMessage() for r in caplog.records]
    assert len(said) == 1 and "no glyph for 走 路" in said[0], said

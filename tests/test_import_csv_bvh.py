"""``streamer import-clips kinect-csv`` / ``bvh``: a known pose through the Kinect CSV importer
(axes, the performer's left/right, units, gaps, labels), its errors, the CLI, and a UTKinect
recording written as CSV matching the UTKinect importer (shared data, skipped when absent)."""
from __future__ import annotations

import numpy as np
import pytest

from streamer.cli import main
from streamer.errors import SchemaError
from streamer.io.clips import load_clip
from streamer.io.importers import KINECT_ANKLE_M, load_utkinect
from streamer.io.kinect_csv import KINECT_V1, load_kinect_csv
from streamer.skeleton import JOINT_INDEX as J

# a performer facing the sensor 2.5 m away, LEFT hand raised above the head, in OUR world frame
# (z up, performer facing -y, their left = +x), Kinect v1 joints
WORLD = {"HipCenter": (0, 0, 1.0), "Spine": (0, 0, 1.2), "ShoulderCenter": (0, 0, 1.45), "Head": (0, 0, 1.65),
         "ShoulderLeft": (0.2, 0, 1.42), "ElbowLeft": (0.25, 0, 1.7), "WristLeft": (0.27, 0, 1.95),
         "HandLeft": (0.27, 0, 2.02), "ShoulderRight": (-0.2, 0, 1.42), "ElbowRight": (-0.22, 0, 1.15),
         "WristRight": (-0.23, 0, 0.9), "HandRight": (-0.23, 0, 0.83), "HipLeft": (0.1, 0, 0.95),
         "KneeLeft": (0.1, 0, 0.52), "AnkleLeft": (0.1, 0, 0.1), "FootLeft": (0.1, -0.1, 0.05),
         "HipRight": (-0.1, 0, 0.95), "KneeRight": (-0.1, 0, 0.52), "AnkleRight": (-0.1, 0, 0.1),
         "FootRight": (-0.1, -0.1, 0.05)}


def _to_kinect(p):
    """Our world point → Kinect camera space (x to the sensor's left, y up, z away from the
    sensor), the sensor 0.8 m above the floor at world y = -2.5 looking along +y."""
    x, y, z = p
    return (-x, z - 0.8, y + 2.5)


def _write_csv(path, times, style="_", sep=",", label=None, drop=()):
    cols = [f"{n}{style}{a}" for n in KINECT_V1 for a in "XYZ"]
    head = ["time_ms", *cols] + (["label"] if label else [])
    lines = [sep.join(head)]
    for k, t in enumerate(times):
        vals = []
        for n in KINECT_V1:
            x, y, z = _to_kinect(WORLD[n])
            vals += ["", "", ""] if (k, n) in drop else [f"{x + 0.001 * k:.4f}", f"{y:.4f}", f"{z:.4f}"]
        lines.append(sep.join([f"{t:.3f}", *vals] + ([label[k]] if label else [])))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_known_pose_lands_in_our_world_frame_with_the_performers_sides(tmp_path):
    times = np.array([0, 33.333, 66.667, 100, 133.333, 166.667, 200])   # ms, 30 fps
    c = load_kinect_csv(_write_csv(tmp_path / "pose.csv", times), subject="p1")
    assert c.fps == 30.0 and c.n_frames == 7 and c.label == "pose" and c.subject == "p1"
    j = c.joints[0].astype(float)
    assert np.all(np.isfinite(j))
    assert np.argmax(j[:, 2]) == J["l_hand"]                        # the raised hand is our l_hand
    assert j[J["l_shoulder"], 0] > j[J["r_shoulder"], 0] and j[J["l_hand"], 0] > j[J["pelvis"], 0]
    assert j[J["head"], 2] > j[J["neck"], 2] > j[J["chest"], 2] > j[J["pelvis"], 2]  # z up
    assert min(j[J["l_foot"], 2], j[J["r_foot"], 2]) == pytest.approx(KINECT_ANKLE_M, abs=1e-3)  # Kinect ankles
    assert j[J["pelvis"], :2] == pytest.approx([0, 0], abs=0.01)     # performer at the origin
    # the body faces -y: forward = left x up
    left = j[J["l_shoulder"]] - j[J["r_shoulder"]]
    assert np.cross(left, [0, 0, 1]) @ [0, -1, 0] > 0.3
    # relative geometry is the known pose's (up to the shift): hand above shoulder by 0.6 m
    assert j[J["l_hand"], 2] - j[J["l_shoulder"], 2] == pytest.approx(1.95 - 1.42, abs=1e-3)
    # Kinect +x (the sensor's left) is the performer's right: the per-frame drift of +1 mm in Kinect x
    assert c.joints[6, J["head"], 0] - c.joints[0, J["head"], 0] == pytest.approx(-0.006, abs=1e-4)


def test_header_styles_separators_gaps_and_labels(tmp_path):
    t = np.arange(12) * 1 / 30                                        # seconds, unit guessed
    lab = ["", "", "wave", "wave", "wave", "", "clap", "clap", "clap", "clap", "", ""]
    p = _write_csv(tmp_path / "a.csv", t * 1000, style=" ", sep=";", label=lab,
                   drop={(5, "HandLeft"), (5, "WristRight")} | {(k, "WristLeft") for k in range(8, 12)})
    text = p.read_text().replace("time_ms", "Timestamp")              # no unit: milliseconds by the step
    p.write_text(text)
    c = load_kinect_csv(p)
    assert c.is_continuous and c.segment_labels == ("wave", "clap")
    assert c.segments.tolist() == [[2, 5], [6, 10]]
    assert np.isfinite(c.joints[:8, J["l_hand"]]).all()               # our l_hand is WristLeft, not HandLeft
    assert np.isnan(c.joints[8:, J["l_hand"]]).all()                  # ... missing from row 8 on
    np.testing.assert_allclose(c.joints[5, J["r_hand"]], c.joints[[4, 6], J["r_hand"]].mean(0), atol=1e-4)  # bridged
    d = _write_csv(tmp_path / "gap.csv", [0, 33.3, 66.7, 600, 633.3])  # a 0.53 s gap
    g = load_kinect_csv(d, max_gap_s=0.3)
    assert g.n_frames == 20 and np.isnan(g.joints[3:17]).all() and np.isfinite(g.joints[[0, 1, 2, 18, 19]]).all()


def test_times_of_day_and_iso_date_times(tmp_path):
    ref = load_kinect_csv(_write_csv(tmp_path / "ref.csv", np.arange(6) * 1000 / 30))
    def clock(t):
        return f"12:59:{59.9 + t:06.3f}".replace("60.", "00.")
    for name, fmt in (("clock", clock), ("midnight", clock),
                      ("iso", lambda t: f"2014-03-01 12:00:{t:06.3f}")):
        p = _write_csv(tmp_path / f"{name}.csv", np.arange(6) * 1000 / 30)
        rows = p.read_text().splitlines()
        p.write_text("\n".join(["Time" + rows[0][len("time_ms"):]] +
                               [fmt(k / 30) + r[r.index(","):] for k, r in enumerate(rows[1:])]))
        if name == "midnight":                                    # 23:59:59.900 … 00:00:00.067: the day rolls
            rows = p.read_text().splitlines()
            p.write_text("\n".join(rows[:1] + [("23:59:" if r.startswith("12:59:59") else "00:00:") + r[6:]
                                               for r in rows[1:]]))
        if name == "clock":                                       # 12:59:59.900 … 13:00:00.067: the hour rolls
            rows = p.read_text().splitlines()
            p.write_text("\n".join(rows[:1] + [r if r.startswith("12:59:59") else "13:00:" + r[6:] for r in rows[1:]]))
        c = load_kinect_csv(p)
        assert (c.fps, c.n_frames) == (30.0, 6)
        np.testing.assert_allclose(c.joints, ref.joints, atol=3e-5)    # (times to the ms: 1 mm per frame drift)


def test_one_row_per_joint_equals_one_row_per_frame(tmp_path, caplog):
    t = np.arange(8) * 1000 / 30
    lab = ["", "wave", "wave", "wave", "", "", "clap", "clap"]
    wide = load_kinect_csv(_write_csv(tmp_path / "wide.csv", t, label=lab, drop={(3, "HandLeft")}))
    rows = [r.split(",") for r in (tmp_path / "wide.csv").read_text().splitlines()]
    head = rows[0]
    long = ["Timestamp (ms);BodyId;JointType;X;Y;Z;State;Action"]
    for r in rows[1:]:
        for k, n in enumerate(KINECT_V1):
            x, y, z = r[1 + 3 * k: 4 + 3 * k]
            if x:
                long.append(";".join([r[0], "72057594037928", n, x, y, z, "Tracked", r[-1]]))
            if k < 3:                                            # a passer-by, tracked for 3 joints only
                long.append(";".join([r[0], "5", n, "0.5", "0.1", "3.0", "Inferred", ""]))
    assert head[0] == "time_ms"
    (tmp_path / "long.csv").write_text("\n".join(long))
    with caplog.at_level("WARNING"):
        c = load_kinect_csv(tmp_path / "long.csv")
    assert "2 performers" in caplog.text and "72057594037928" in caplog.text
    assert c.segment_labels == wide.segment_labels and c.segments.tolist() == wide.segments.tolist()
    np.testing.assert_allclose(c.joints, wide.joints, atol=1e-6, equal_nan=True)
    # JointType as numbers: the SDK v1 order (0 HipCenter … 19 FootRight), or v2's when > 19 occurs
    # (2 the neck, 20 SpineShoulder = our shoulder centre, 21-24 hand tips and thumbs)
    v2 = {"HipCenter": 0, "Spine": 1, "ShoulderCenter": 20} | {n: k for k, n in enumerate(KINECT_V1) if k > 2}
    for name, num in (("v1", {n: k for k, n in enumerate(KINECT_V1)}), ("v2", v2)):
        rows = [long[0]]
        for ln in long[1:]:
            cells = ln.split(";")
            if cells[1] != "5":
                cells[2] = str(num[cells[2]])
                rows.append(";".join(cells))
                if name == "v2" and cells[2] == "20":        # v2's neck and a thumb: not our joints
                    rows += [";".join(cells[:2] + [k] + cells[3:]) for k in ("2", "22")]
        (tmp_path / f"{name}.csv").write_text("\n".join(rows))
        np.testing.assert_allclose(load_kinect_csv(tmp_path / f"{name}.csv").joints, wide.joints, atol=1e-6,
                                   equal_nan=True)
    # a frame column instead of the time: needs --fps; a joint twice in one frame: one clear line
    frames = ["frame,joint,x,y,z"] + [",".join([str(i // 20), *ln.split(";")[2:6]]) for i, ln in enumerate(
        [x for x in long[1:] if ";5;" not in x][:40])]
    (tmp_path / "frames.csv").write_text("\n".join(frames))
    with pytest.raises(SchemaError, match="no time column"):
        load_kinect_csv(tmp_path / "frames.csv")
    assert load_kinect_csv(tmp_path / "frames.csv", fps=30.0).n_frames == 2
    (tmp_path / "twice.csv").write_text("\n".join(frames[:3] + frames[2:3]))
    with pytest.raises(SchemaError, match="joint 'Spine' twice at frame '0'") as e:
        load_kinect_csv(tmp_path / "twice.csv")
    assert "one performer" in e.value.remedy


def test_bad_csv_files_raise_one_clear_error(tmp_path):
    (tmp_path / "cols.csv").write_text("time,HipCenter_X,HipCenter_Y\n0,1,2\n")
    with pytest.raises(SchemaError, match=r"no X/Y/Z columns for .*AnkleLeft"):
        load_kinect_csv(tmp_path / "cols.csv")
    p = _write_csv(tmp_path / "t.csv", [0, 33, 33, 66])
    with pytest.raises(SchemaError, match=r"column 'time_ms' must increase from row to row; data row 3 \(33.000,"
                                          r".*\) repeats the time of the row before") as e:
        load_kinect_csv(p)
    assert "drop repeated frames" in e.value.remedy
    p = _write_csv(tmp_path / "t.csv", [0, 33, 20, 66])
    with pytest.raises(SchemaError, match=r"data row 3 \(20.000,.*\) goes back in time"):
        load_kinect_csv(p)
    # one row per joint: the 3rd frame is the file's data row 41, so it is named as a frame
    rows = [r.split(",") for r in p.read_text().splitlines()[1:]]
    (tmp_path / "long.csv").write_text("\n".join(["time_ms,joint,x,y,z"] + [",".join([r[0], n, *r[1 + 3 * j: 4 + 3 * j]])
                                                                         for r in rows for j, n in enumerate(KINECT_V1)]))
    with pytest.raises(SchemaError, match=r"must increase from row to row; frame 3 \(20.000,.*\) goes back in time"):
        load_kinect_csv(tmp_path / "long.csv")
    p = _write_csv(tmp_path / "n.csv", [0, 33, 66])
    lines = p.read_text().splitlines()
    cells = lines[2].split(",")
    cells[1] = "abc"
    lines[2] = ",".join(cells)
    p.write_text("\n".join(lines))
    with pytest.raises(SchemaError, match=r"'abc' in column .* is not a number"):
        load_kinect_csv(p)
    p.write_text("\n".join(p.read_text().splitlines()[:1]))
    with pytest.raises(SchemaError, match="at least one frame"):
        load_kinect_csv(p)


def test_millimetres_and_centimetres_are_told_from_the_trunk_or_given(tmp_path, capsys):
    m = load_kinect_csv(_write_csv(tmp_path / "m.csv", [0, 33.3, 66.7]))
    for unit, k in (("mm", 1000.0), ("cm", 100.0)):
        src = tmp_path / f"{unit}.csv"
        rows = [r.split(",") for r in _write_csv(src, [0, 33.3, 66.7]).read_text().splitlines()]
        src.write_text("\n".join([",".join(rows[0])] + [",".join([r[0]] + [f"{float(v) * k:.3f}" for v in r[1:]])
                                                        for r in rows[1:]]))
        c = load_kinect_csv(src)
        assert c.extra["scale"] == 1.0 / k
        np.testing.assert_allclose(c.joints, m.joints, atol=2e-5)
    assert load_kinect_csv(src, scale=0.02).extra["scale"] == 0.02          # given, not told
    tall = tmp_path / "tall.csv"                                             # a jittery tall adult's 0.77 m trunk
    rows = [r.split(",") for r in _write_csv(tall, [0, 33.3, 66.7]).read_text().splitlines()]
    tall.write_text("\n".join([",".join(rows[0])] + [",".join([r[0]] + [f"{float(v) * 1.7:.4f}" for v in r[1:]])
                                                     for r in rows[1:]]))
    assert load_kinect_csv(tall).extra["scale"] == 1.0
    big = tmp_path / "odd.csv"                                               # a trunk of 4.5 units: no known unit
    rows = [r.split(",") for r in _write_csv(big, [0, 33.3, 66.7]).read_text().splitlines()]
    big.write_text("\n".join([",".join(rows[0])] + [",".join([r[0]] + [f"{float(v) * 10:.3f}" for v in r[1:]])
                                                    for r in rows[1:]]))
    with pytest.raises(SchemaError, match=r"distance unit .* trunk length .* of 4\.5") as e:
        load_kinect_csv(big)
    assert "--scale" in e.value.remedy
    assert main(["import-clips", "kinect-csv", str(big), str(tmp_path / "o"), "--scale", "0.1"]) == 0
    np.testing.assert_allclose(load_clip(tmp_path / "o" / "odd.npz").joints, m.joints, atol=2e-5)
    assert main(["import-clips", "msr", str(big), str(tmp_path / "o"), "--scale", "0.1"]) == 2
    assert main(["import-clips", "kinect-csv", str(big), str(tmp_path / "o"), "--scale", "metres"]) == 2
    err = capsys.readouterr().err
    assert err.count("--scale") >= 2 and "Traceback" not in err


def test_cli_imports_kinect_csv_and_bvh(tmp_path, capsys):
    from test_importers import _bvh_text
    src = tmp_path / "src"
    src.mkdir()
    _write_csv(src / "wave.csv", np.arange(30) * 33.333)
    (src / "bad.csv").write_text("time,x\n0,1\n")
    (src / "walk.bvh").write_text(_bvh_text())
    assert main(["import-clips", "kinect-csv", str(src), str(tmp_path / "out"), "--subject", "s07",
                 "--label", "wave"]) == 0
    out = capsys.readouterr().out
    assert "wrote 1 clips" in out and "1 failed" in out and "bad.csv" in out
    c = load_clip(tmp_path / "out" / "wave.npz")
    assert (c.label, c.subject, c.fps, c.n_frames) == ("wave", "s07", 30.0, 30)
    assert main(["import-clips", "bvh", str(src / "walk.bvh"), str(tmp_path / "b"), "--subject", "bd"]) == 0
    capsys.readouterr()
    # the same import again overwrites its own clips silently; another data set into the folder is named
    assert main(["import-clips", "bvh", str(src / "walk.bvh"), str(tmp_path / "b"), "--subject", "bd"]) == 0
    assert "also holds" not in capsys.readouterr().out
    assert main(["import-clips", "kinect-csv", str(src / "wave.csv"), str(tmp_path / "b"), "--label", "wave"]) == 0
    out = capsys.readouterr().out
    assert "also holds 1 clips this import did not write (walk.npz)" in out and "empty folder" in out
    b = load_clip(tmp_path / "b" / "walk.npz")
    assert b.label == "walk" and b.subject == "bd" and b.n_frames == 2


def test_utkinect_recording_as_csv_equals_the_utkinect_importer(shared_data, tmp_path):
    src = shared_data / "utkinect-action3d" / "joints" / "joints_s03_e02.txt"
    raw = np.loadtxt(src)
    keep = np.append(np.diff(raw[:, 0]) > 0, True)
    raw = raw[keep]
    head = ["Time (s)"] + [f"{n}_{a}" for n in KINECT_V1 for a in "XYZ"]
    rows = [",".join(head)] + [",".join([f"{(r[0] - raw[0, 0]) / 30.0:.6f}"] + [f"{v:.6f}" for v in r[1:]])
                               for r in raw]
    (tmp_path / "s03.csv").write_text("\n".join(rows))
    a = load_utkinect(src)
    b = load_kinect_csv(tmp_path / "s03.csv", fps=15.0)
    assert a.n_frames == b.n_frames
    np.testing.assert_allclose(b.joints, a.joints, atol=2e-5, equal_nan=True)


def test_cli_reads_labels_and_subjects_from_a_folder_layout_and_never_overwrites(tmp_path, capsys):
    """A data set laid out <subject>/<action>_<take>.csv: ``--pattern`` names every clip's action
    and performer; the same file name in two folders gives two clips (before, the second
    overwrote the first); a file off the pattern is one counted failure."""
    from test_cli_errors import one_error_line
    src = tmp_path / "set"
    for subj in ("adult01", "child02"):
        for take in ("drink_1", "drink_2", "wave_1"):
            (src / subj).mkdir(parents=True, exist_ok=True)
            _write_csv(src / subj / f"{take}.csv", np.arange(20) * 33.333)
    _write_csv(src / "notes.csv", np.arange(20) * 33.333)
    pat = r"(?P<subject>[^/]+)/(?P<label>[^/_]+)_\d+\.csv$"
    assert main(["import-clips", "kinect-csv", str(src), str(tmp_path / "out"), "--pattern", pat]) == 0
    out = capsys.readouterr().out
    assert "wrote 6 clips" in out and "1 failed" in out and "notes.csv" in out and "does not match --pattern" in out
    got = sorted((p.name, load_clip(p).label, load_clip(p).subject) for p in (tmp_path / "out").glob("*.npz"))
    assert got == [(f"{s}_{t}.npz", t.split("_")[0], s) for s in ("adult01", "child02")
                   for t in ("drink_1", "drink_2", "wave_1")]
    assert main(["import-clips", "kinect-csv", str(src / "adult01"), str(tmp_path / "one")]) == 0   # unique: as before
    assert sorted(p.name for p in (tmp_path / "one").glob("*.npz")) == ["drink_1.npz", "drink_2.npz", "wave_1.npz"]
    capsys.readouterr()
    for bad, part in ((["--pattern", "(?P<label>["], "--pattern"), (["--pattern", "[a-z]+"], "no (?P<label>"),
                      (["--pattern", pat, "--label", "drink"], "--label 'drink' and a (?P<label>"),):
        one_error_line(capsys, ["import-clips", "kinect-csv", src, tmp_path / "x", *bad], part)
    one_error_line(capsys, ["import-clips", "msr", src, tmp_path / "x", "--pattern", pat], "--pattern with msr")


def test_two_performers_of_as_many_rows_keep_the_first_in_the_file(tmp_path, caplog):
    """Two skeletons tracked in every frame (the usual case) tie on rows: the first one in the
    file is kept, whatever the process's string hashing (before, a set's order chose: one run
    imported one performer, the next run the other)."""
    rows = _write_csv(tmp_path / "w.csv", np.arange(3) * 33.333).read_text().splitlines()
    for k, (a, b) in enumerate([(f"7205759403792{k}", f"1{k}") for k in range(10)]):
        long = ["time_ms,skeleton,joint,x,y,z"]
        for r in rows[1:]:
            c = r.split(",")
            long += [",".join([c[0], i, n, *c[1 + 3 * j: 4 + 3 * j]]) for i in (a, b) for j, n in enumerate(KINECT_V1)]
        (tmp_path / f"two{k}.csv").write_text("\n".join(long))
        caplog.clear()
        with caplog.at_level("WARNING"):
            load_kinect_csv(tmp_path / f"two{k}.csv")
        assert f"keeping '{a}'" in caplog.text


def test_one_row_per_frame_and_performer_keeps_one_performer(tmp_path, caplog):
    """A wide file with a skeleton id column and a row per tracked skeleton per frame (two
    people in view) imports the performer of the most rows; before, the repeated times were one
    'the time column must increase' line that named neither the cause nor a fix."""
    lab = ["", "wave", "wave", "wave", "", "", "clap", "clap"]
    one = _write_csv(tmp_path / "one.csv", np.arange(8) * 1000 / 30, label=lab)
    rows = one.read_text().splitlines()
    two = [rows[0].replace("time_ms,", "time_ms,SkeletonId,")]
    for k, r in enumerate(rows[1:]):
        t, rest = r.split(",", 1)
        moved = [f"{float(v) + 1.0:.4f}" if i % 3 == 0 else v for i, v in enumerate(rest.split(",")[:60])]
        other = ",".join([t, "9", *moved, ""])
        two += [other, f"{t},3,{rest}"] if k < 7 else [f"{t},3,{rest}"]     # the passer-by leaves early
    (tmp_path / "two.csv").write_text("\n".join(two))
    with caplog.at_level("WARNING"):
        c = load_kinect_csv(tmp_path / "two.csv")
    assert "2 performers (column 'SkeletonId'); keeping '3'" in caplog.text
    a = load_kinect_csv(one)
    assert c.segment_labels == a.segment_labels and c.segments.tolist() == a.segments.tolist()
    np.testing.assert_allclose(c.joints, a.joints, atol=1e-6, equal_nan=True)


def test_frame_numbers_with_dropped_frames_keep_their_timing(tmp_path):
    """A frame column of the sensor's frame numbers (no time column) is timed by them at --fps:
    frames the sensor dropped are gaps, as with a time column. Before, the rows were taken as
    consecutive frames: a recording with every other frame dropped imported twice as fast."""
    k = np.array([100, 102, 104, 105, 106, 108, 110, 112])           # 30 Hz frame numbers, some dropped
    timed = load_kinect_csv(_write_csv(tmp_path / "timed.csv", (k - k[0]) * 1000 / 30), fps=30.0)
    rows = (tmp_path / "timed.csv").read_text().splitlines()
    for name, lines in (("wide", ["FrameNumber," + rows[0].split(",", 1)[1]] +
                         [f"{f},{r.split(',', 1)[1]}" for f, r in zip(k, rows[1:])]),
                        ("long", ["frame;joint;x;y;z"] + [f"{f};{n};" + ";".join(r.split(",")[1 + 3 * j: 4 + 3 * j])
                                                           for f, r in zip(k, rows[1:]) for j, n in enumerate(KINECT_V1)])):
        (tmp_path / f"{name}.csv").write_text("\n".join(lines))
        c = load_kinect_csv(tmp_path / f"{name}.csv", fps=30.0)
        assert c.n_frames == timed.n_frames == 13
        np.testing.assert_allclose(c.joints, timed.joints, atol=1e-6, equal_nan=True)
    with pytest.raises(SchemaError, match="no time column, frame numbers") as e:
        load_kinect_csv(tmp_path / "wide.csv")
    assert "--fps" in e.value.remedy


def test_files_without_a_header_in_the_sdk_order(tmp_path):
    """No header row: a time column, then the 20 joints in the SDK v1 order, x y z (61 cells) or
    x y z and a state / w (81, MSRC-12's layout), separated by , ; tab or spaces, import as the
    same file with its header (the known pose: our l_hand raised, at +x). Before, the first row
    was taken as the header ('no X/Y/Z columns for AnkleLeft, …')."""
    ref = load_kinect_csv(_write_csv(tmp_path / "head.csv", np.arange(6) * 33.333), label="p")
    rows = [r.split(",") for r in (tmp_path / "head.csv").read_text().splitlines()[1:]]
    w = [[r[0]] + [v for j in range(20) for v in r[1 + 3 * j: 4 + 3 * j] + ["2"]] for r in rows]
    for name, body, sep in (("comma", rows, ","), ("tab", rows, "\t"), ("w", w, " "), ("w_semi", w, ";")):
        p = tmp_path / f"{name}.csv"
        p.write_text("\r\n".join(sep.join(r) + ("," if name == "comma" else "") for r in body))
        c = load_kinect_csv(p, label="p")
        np.testing.assert_allclose(c.joints, ref.joints, atol=1e-6, equal_nan=True)
        assert np.argmax(c.joints[0, :, 2]) == J["l_hand"] and c.joints[0, J["l_hand"], 0] > 0
    (tmp_path / "odd.csv").write_text("\n".join(",".join(r[:50]) for r in rows))
    with pytest.raises(SchemaError, match="no header row, and 50 numbers in the first row") as e:
        load_kinect_csv(tmp_path / "odd.csv")
    assert "add a header row" in e.value.remedy


def test_utkinect_recording_without_a_header_equals_the_utkinect_importer(shared_data, tmp_path):
    src = shared_data / "utkinect-action3d" / "joints" / "joints_s03_e02.txt"
    raw = np.loadtxt(src)
    raw = raw[np.append(np.diff(raw[:, 0]) > 0, True)]
    lines = [" ".join([f"{(r[0] - raw[0, 0]) / 30.0:.6f}"] + [f"{v:.6f}" for v in r[1:]]) for r in raw]
    (tmp_path / "s03.txt").write_text("\n".join(lines))
    a, b = load_utkinect(src), load_kinect_csv(tmp_path / "s03.txt", fps=15.0)
    assert a.n_frames == b.n_frames
    np.testing.assert_allclose(b.joints, a.joints, atol=2e-5, equal_nan=True)


def test_decimal_commas_in_semicolon_and_tab_files(tmp_path):
    """A spreadsheet in a comma-decimal locale writes ``;``-separated cells like ``0,2700``: they
    read as the same numbers (before: "'0,2700' … is not a number")."""
    t = np.arange(6) * 33.333
    ref = load_kinect_csv(_write_csv(tmp_path / "dot.csv", t, sep=";"), label="p")
    for sep in (";", "\t"):
        p = _write_csv(tmp_path / "comma.csv", t, sep=sep)
        p.write_text(p.read_text().replace(".", ","))
        np.testing.assert_allclose(load_kinect_csv(p, label="p").joints, ref.joints, atol=1e-6, equal_nan=True)


def test_decimal_commas_in_files_without_a_header(tmp_path):
    """A headerless ``;`` / tab / space separated file with decimal commas (``0,807;-0,063;…``, a
    comma-decimal locale's spreadsheet): its first row holds more commas than separators, so the
    comma was taken for the separator and the file refused ('no X/Y/Z columns for AnkleLeft, …')."""
    t = np.arange(6) * 33.333
    ref = load_kinect_csv(_write_csv(tmp_path / "dot.csv", t), label="p")
    rows = (tmp_path / "dot.csv").read_text().splitlines()[1:]
    for name, sep in (("semi", ";"), ("tab", "\t"), ("space", " ")):
        p = tmp_path / f"{name}.csv"
        p.write_text("\n".join(r.replace(",", sep).replace(".", ",") for r in rows))
        np.testing.assert_allclose(load_kinect_csv(p, label="p").joints, ref.joints, atol=1e-6, equal_nan=True)


def test_utf16_text_with_its_byte_order_mark(tmp_path):
    """Excel's "Unicode text" (UTF-16 with a BOM, tab separated, CRLF) reads as the UTF-8 file;
    before: "cannot read ('utf-8' codec can't decode byte 0xff …)"."""
    p = _write_csv(tmp_path / "u8.csv", np.arange(6) * 33.333, sep="\t")
    ref = load_kinect_csv(p, label="p")
    (tmp_path / "u16.csv").write_bytes(p.read_text().replace("\n", "\r\n").encode("utf-16"))
    np.testing.assert_allclose(load_kinect_csv(tmp_path / "u16.csv", label="p").joints, ref.joints, atol=1e-6)
    (tmp_path / "latin.csv").write_bytes(b"time,\xe9\n0,1\n")
    with pytest.raises(SchemaError, match="cannot read") as e:
        load_kinect_csv(tmp_path / "latin.csv")
    assert "UTF-8" in e.value.remedy


def test_sensor_pitch_is_levelled_when_the_performer_is_tracked_late(tmp_path):
    """A recording that starts before the performer is tracked (all-zero joints for 1.5 s, then
    the known pose seen by a sensor pitched 10°): the pitch is measured on the first second that
    shows the performer. Before, the first second of the file had no body, the angle was 0 and
    the performer stayed tilted by 10° without a word."""
    a = np.radians(10.0)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    lines = ["time_s," + ",".join(f"{n}_{x}" for n in KINECT_V1 for x in "XYZ")]
    for k in range(75):
        pts = [_to_kinect(rot @ np.array(WORLD[n]) if k >= 45 else (0, -2.5, 0.8)) for n in KINECT_V1]
        lines.append(",".join([f"{k / 30:.4f}"] + [f"{v:.4f}" for p in pts for v in p]))
    (tmp_path / "late.csv").write_text("\n".join(lines))
    c = load_kinect_csv(tmp_path / "late.csv")
    assert abs(c.extra["tilt_deg"]) == pytest.approx(10.0, abs=0.1)
    j = c.joints[-1].astype(float)
    feet = 0.5 * (j[J["l_foot"]] + j[J["r_foot"]])
    assert j[J["neck"], 1] - feet[1] == pytest.approx(0.0, abs=0.005)      # upright again
    assert np.isnan(c.joints[:40]).all()


def test_cli_notes_when_every_clip_is_labelled_with_its_own_file_name(tmp_path, capsys):
    """drink_1.csv, drink_2.csv, wave_1.csv imported without --pattern or --label are three
    classes (the file stems), which `streamer train` would learn as such: one note says so and
    how to read the action instead; with --pattern, no note."""
    src = tmp_path / "set"
    src.mkdir()
    for take in ("drink_1", "drink_2", "wave_1"):
        _write_csv(src / f"{take}.csv", np.arange(10) * 33.333)
    assert main(["import-clips", "kinect-csv", str(src), str(tmp_path / "a")]) == 0
    assert "note: each clip is labelled with its file name (3 clips, 3 labels): --pattern" in capsys.readouterr().out
    assert main(["import-clips", "kinect-csv", str(src), str(tmp_path / "b"), "--pattern",
                 r"(?P<label>[^/_]+)_\d+\.csv$"]) == 0
    assert "labelled with its file name" not in capsys.readouterr().out
    assert load_clip(tmp_path / "b" / "drink_2.npz").label == "drink"

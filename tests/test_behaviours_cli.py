"""Behaviour units end to end: timelines from every source, `streamer behaviours`, the behaviours
node in-process and over real processes, planted synthetic sessions, bad input as one line."""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from nodes.behaviours import Behaviours
from streamer.behaviours.timeline import load_timeline, load_timelines
from streamer.behaviours.tracker import BehaviourTracker
from streamer.codec import to_jsonable
from streamer.errors import ConfigError, SchemaError
from streamer.io.clips import Clip, save_clip
from streamer.io.recording import RecordingWriter, read_all
from streamer.messages import ActionLabel, TruthUnit
from streamer.recognise.labels import settled
from streamer.runtime.node import NodeContext, run_inline
from streamer.synth.motion import check_script
from streamer.synth.planted import DEFAULT_PLANTS, STRUCTURAL, parse_plants, planted_script

PY = sys.executable
REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "configs" / "model-default.npz"
CLASSES = ("bend", "bend_up", "squat", "squat_up", "kick", "punch", "uppercut", "march")
SEQ = ["kick", "punch", "uppercut", "kick", "march", "bend", "bend_up", "squat", "squat_up",
       "punch", "uppercut", "kick", "march"]


def labels(seq=SEQ, wrong: dict[int, str] | None = None, provisional=True, t0=10**18):
    """The ActionLabels a recogniser would publish for ``seq`` (1 s units, 0.3 s apart, 30 fps)."""
    out = []
    for i, lab in enumerate(seq):
        shown = (wrong or {}).get(i, lab)
        post = np.full(len(CLASSES), 0.01)
        post[CLASSES.index(shown)] = 1.0
        if shown != lab:                                    # a wrong argmax, the true class second
            post[CLASSES.index(shown)], post[CLASSES.index(lab)] = 0.6, 0.4
        post /= post.sum()
        s, e = i * 39, i * 39 + 30
        kw = {"unit_index": i, "start_frame": s, "start_ns": t0 + s * 33_333_333, "classes": CLASSES,
                  "log_likelihood": np.zeros(len(CLASSES))}
        if provisional:
            out.append(ActionLabel(stamp_ns=t0 + (s + 15) * 33_333_333, end_frame=s + 15,
                                   end_ns=t0 + (s + 15) * 33_333_333, label=shown, final=False, posterior=post, **kw))
        out.append(ActionLabel(stamp_ns=t0 + e * 33_333_333, end_frame=e, end_ns=t0 + e * 33_333_333, label=shown,
                               final=True, posterior=post, **kw))
    return out


BEHAVIOURS = """\
max_gap_s = 1.0
[[behaviour]]
name = "combo"
sequence = ["punch", "uppercut", "kick"]
[[behaviour]]
name = "pick_up"
sequence = ["bend", "bend_up"]
[[behaviour]]
name = "march_pick"
sequence = ["march", "pick_up"]
"""


@pytest.fixture
def bfile(tmp_path):
    p = tmp_path / "behaviours.toml"
    p.write_text(BEHAVIOURS)
    return p


def cli(*args, cwd=None):
    return subprocess.run([PY, "-m", "streamer.cli", *map(str, args)], capture_output=True, text=True, timeout=120,
                          cwd=cwd or REPO)


# ---- timelines from every source -------------------------------------------------------------
def test_timelines_from_recordings_label_outputs_and_clips(tmp_path):
    labs = labels()
    with RecordingWriter(tmp_path / "s.mcap") as w:
        for lab in labs:
            w.write("recognise/labels", lab)
        w.write("truth/units", TruthUnit(10**18, 0, 30, 10**18, 10**18 + 10**9, "kick"))
    rec = load_timeline(tmp_path / "s.mcap")
    assert rec.labels() == SEQ and rec.units[1].index == 1 and rec.units[0].posterior and rec.origin_s == 1e9
    assert load_timeline(tmp_path / "s.mcap", topic="truth/units").labels() == ["kick"]
    with open(tmp_path / "s.jsonl", "w") as f:
        for lab in labs:
            f.write(json.dumps({"topic": "recognise/labels", **to_jsonable(lab)}) + "\n")
    js = load_timeline(tmp_path / "s.jsonl")
    assert [(u.label, u.start_ns, u.end_frame) for u in js.units] == [(u.label, u.start_ns, u.end_frame) for u in rec.units]
    save_clip(tmp_path / "c.npz", Clip(np.zeros((200, 16, 3), np.float32), 30.0, segments=np.array([[0, 30], [60, 90]]),
                                       segment_labels=("kick", "punch")))
    c = load_timeline(tmp_path / "c.npz")
    assert c.labels() == ["kick", "punch"] and c.units[1].start_s == 2.0
    assert [t.name for t in load_timelines([str(tmp_path)])] == ["c", "s.jsonl", "s.mcap"]   # all three


def revised(labs: list[ActionLabel], extra: int = 6) -> list[ActionLabel]:
    """``labs`` with a revision (streamer.recognise.labels) after every final label: its end
    ``extra`` frames later."""
    out = []
    for lab in labs:
        out.append(lab)
        if lab.final:
            d = extra * 33_333_333
            out.append(lab.replace(stamp_ns=lab.stamp_ns + d, end_frame=lab.end_frame + extra, end_ns=lab.end_ns + d))
    return out


def test_timelines_apply_revisions(tmp_path):
    """A revision moves its unit's end in every timeline source; true units are never merged."""
    labs = revised(labels())
    with RecordingWriter(tmp_path / "s.mcap") as w:
        for lab in labs:
            w.write("recognise/labels", lab)
        for _ in range(2):       # two true units in a row: no unit_index, never a revision
            w.write("truth/units", TruthUnit(10**18, 0, 30, 10**18, 10**18 + 10**9, "kick"))
    with open(tmp_path / "s.jsonl", "w") as f:
        for lab in labs:
            f.write(json.dumps({"topic": "recognise/labels", **to_jsonable(lab)}) + "\n")
    for src in ("s.mcap", "s.jsonl"):
        tl = load_timeline(tmp_path / src)
        assert tl.labels() == SEQ
        assert [u.end_frame for u in tl.units] == [i * 39 + 36 for i in range(len(SEQ))]
        assert tl.units[0].end_ns == 10**18 + 36 * 33_333_333
    assert load_timeline(tmp_path / "s.mcap", topic="truth/units").labels() == ["kick", "kick"]


def test_empty_and_unreadable_timelines_are_one_line(tmp_path):
    (tmp_path / "e.jsonl").write_text("")
    with pytest.raises(SchemaError, match="no ActionLabel"):
        load_timeline(tmp_path / "e.jsonl")
    with RecordingWriter(tmp_path / "p.mcap") as w:          # only provisional labels: nothing final
        for lab in labels(provisional=True)[:1]:
            w.write("recognise/labels", lab)
    with pytest.raises(SchemaError, match="empty timeline") as e:
        load_timeline(tmp_path / "p.mcap")
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="unknown source type"):
        load_timeline(tmp_path / "x.txt")
    with pytest.raises(ConfigError, match="does not exist"):
        load_timelines([str(tmp_path / "nope.mcap")])


# ---- the node --------------------------------------------------------------------------------
def test_node_in_process_equals_the_tracker(bfile, tmp_path):
    node = Behaviours("behaviours", {"behaviours": str(bfile)}, NodeContext.for_tests())
    out = [r for _, r in run_inline(node, [("labels", lab) for lab in labels()])]
    fin = [(b.name, tuple(int(i) for i in b.unit_indices)) for b in out if b.final]
    assert fin == [("combo", (1, 2, 3)), ("march_pick", (4, 5, 6)), ("combo", (9, 10, 11))]
    assert any(not b.final for b in out) and node.stats["final_behaviours"] == 3
    from streamer.behaviours.sets import load_behaviours
    from streamer.behaviours.timeline import unit_of
    tr = BehaviourTracker(load_behaviours(bfile))
    ref = [b for lab in labels(provisional=False) for b in tr.update(unit_of(lab), lab.stamp_ns)] + tr.flush()
    assert [(b.name, b.start_ns, b.end_ns) for b in out if b.final] == [(b.name, b.start_ns, b.end_ns) for b in ref if b.final]


def test_node_applies_revisions(bfile):
    """Final labels published 5 frames into their 30-frame units and revised at the units' ends
    give the behaviours of labels published at the ends (the gaps between units count from the
    revised ends: the early ends leave 1.1 s gaps, over the file's max_gap_s); a revision counts
    no unit twice. A final behaviour is published when its last unit's first label is, with
    that label's end (25 frames early here), and revised with the unit's end."""
    outs = []
    early = []
    for x in labels():
        early.append(x.replace(end_frame=x.start_frame + 5, end_ns=x.start_ns + 5 * 33_333_333) if x.final else x)
        if x.final:
            early.append(x)                                            # the revision: the unit's end
    for labs in (labels(), early):
        node = Behaviours("behaviours", {"behaviours": str(bfile)}, NodeContext.for_tests())
        outs.append([b for _, b in run_inline(node, [("labels", x) for x in labs])])
        assert node.stats["revised_behaviours"] == 3 * (labs is early)
    plain, rev = ([(b.name, b.final, b.unit_indices.tolist(), b.end_frame) for b in o] for o in outs)
    assert [x for x in plain if not x[1]] == [x for x in rev if not x[1]]            # provisional ones
    first = [x for x in rev if x[1]][::2]
    assert [x[:3] for x in first] == [x[:3] for x in plain if x[1]] and len(first) == 3
    assert [x[3] for x in plain if x[1]] == [x[3] + 25 for x in first]                # then revised:
    assert [(b.name, b.end_frame) for b in settled(outs[1])] == [(x[0], x[3]) for x in plain if x[1]]


def test_node_applies_revisions_that_end_earlier(bfile):
    """A revision can end its unit earlier than its first final label did (the standing after
    the action left out): the gaps count from the revised end, so the behaviours are those of
    labels published with that end (here the gaps grow past max_gap_s: none)."""
    shorter = [x.replace(end_frame=x.end_frame - 25, end_ns=x.end_ns - 25 * 33_333_333) for x in labels() if x.final]
    late = [y for x, r in zip([x for x in labels() if x.final], shorter) for y in (x, r)]   # first final, revision
    outs = []
    for labs in (shorter, late, [x for x in labels() if x.final]):
        node = Behaviours("behaviours", {"behaviours": str(bfile), "provisional": False}, NodeContext.for_tests())
        outs.append([(b.name, b.end_frame) for b in settled([b for _, b in run_inline(node, [("labels", x) for x in labs])])])
    assert outs[1] == outs[0] == [] and len(outs[2]) == 3       # the first finals' ends alone: 3 behaviours


def test_node_numbers_behaviours_on_through_a_restart(bfile):
    """The recogniser restarts between two runs of the same units: the behaviours of the second
    run get new occurrences (an equal one would read as a revision of the first run's)."""
    node = Behaviours("behaviours", {"behaviours": str(bfile), "provisional": False}, NodeContext.for_tests())
    node.open()
    out = [b for x in labels() for _, b in node.on_input("labels", x)]
    node.on_upstream_restart("labels")
    out += [b for x in labels() for _, b in node.on_input("labels", x)] + [b for _, b in node.flush()]
    occ = [b.occurrence for b in out if b.final]
    assert occ == list(range(6)) and len(settled(out)) == 6


def test_node_keeps_a_behaviour_through_one_wrong_label(bfile):
    """The recogniser's argmax of unit 10 is wrong (squat 0.6) but its posterior keeps 0.4 on uppercut."""
    node = Behaviours("behaviours", {"behaviours": str(bfile), "provisional": False}, NodeContext.for_tests())
    out = [r for _, r in run_inline(node, [("labels", lab) for lab in labels(wrong={10: "squat"})])]
    assert [(b.name, b.units) for b in out] == [("combo", ("punch", "uppercut", "kick")),
                                                ("march_pick", ("march", "bend", "bend_up")),
                                                ("combo", ("punch", "squat", "kick"))]


def test_node_checks_classes(bfile, tmp_path, caplog):
    bad = tmp_path / "bad.toml"
    bad.write_text(BEHAVIOURS.replace('"kick"]', '"kik"]'))
    with pytest.raises(ConfigError, match="unknown class 'kik'"):
        Behaviours.output_specs(Behaviours.resolve_params({"behaviours": str(bad), "model": str(MODEL)}, tmp_path))
    node = Behaviours("behaviours", {"behaviours": str(bad)}, NodeContext.for_tests())
    out = run_inline(node, [("labels", lab) for lab in labels()])
    assert node.stats["unknown_class"] == 1 and all(r.name != "combo" for _, r in out if r.final)
    assert sum("kik" in r.message for r in caplog.records) == 1


# ---- over real processes ---------------------------------------------------------------------
def test_behaviours_node_over_processes(bfile, tmp_path):
    with RecordingWriter(tmp_path / "labels.mcap") as w:
        for lab in labels():
            w.write("recognise/labels", lab)
    (tmp_path / "p.toml").write_text(f"""\
[pipeline]
name = "behtest"
[[nodes]]
id = "recognise"
kind = "replayer"
params = {{ path = "labels.mcap", topics = ["recognise/labels"], speed = 0.0 }}
[[nodes]]
id = "behaviours"
kind = "behaviours"
params = {{ behaviours = "{bfile.name}", model = "{MODEL}" }}
inputs = {{ labels = "recognise/labels" }}
[[nodes]]
id = "rec"
kind = "recorder"
params = {{ path = "out.mcap", topics = ["behaviours/behaviours"] }}
""")
    r = subprocess.run([PY, "-m", "streamer.cli", "run", "p.toml", "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    got = [m.record for m in read_all(tmp_path / "out.mcap")[0]]
    fin = [(b.name, b.occurrence, tuple(int(i) for i in b.unit_indices)) for b in got if b.final]
    assert fin == [("combo", 0, (1, 2, 3)), ("march_pick", 1, (4, 5, 6)), ("combo", 2, (9, 10, 11))]
    off = cli("label", "labels.mcap", "--config", "p.toml", cwd=tmp_path)   # offline: the same finals
    assert off.returncode == 0, off.stderr
    rows = [json.loads(x) for x in off.stdout.splitlines()]
    assert [(d["name"], d["unit_indices"]) for d in rows if d["final"]] == [(n, list(u)) for n, _, u in fin]


# ---- the command line ------------------------------------------------------------------------
def test_mine_check_and_label_on_planted_clips(tmp_path):
    r = cli("synth-clips", tmp_path / "c", "--per-class", "0", "--continuous", "3", "--units", "30", "--plant", "default",
            "--seed", "3")
    assert r.returncode == 0, r.stderr
    man = json.loads((tmp_path / "c" / "synth_manifest.json").read_text())
    assert set(man["plants"]) == set(DEFAULT_PLANTS) and len(man["behaviours"]) == 3
    r = cli("behaviours", "mine", tmp_path / "c", "--out", tmp_path / "b.toml", "--support", "4")
    assert r.returncode == 0, r.stderr
    from streamer.behaviours.sets import load_behaviours
    got = {b.sequence for b in load_behaviours(tmp_path / "b.toml").flat()}
    true = set(DEFAULT_PLANTS.values()) | set(STRUCTURAL.values())
    assert got <= true and len(got) >= 3, got          # from the true units: nothing unplanted
    # the frequent sequences not kept are named (the user sees why a planted one may be missing)
    left = sorted((q for q in tomllib.loads((tmp_path / "b.toml").read_text())["pattern"]
                   if tuple(q["sequence"]) not in got), key=lambda q: (-q["support"], -len(q["sequence"])))
    said = [line for line in r.stdout.splitlines() if line.strip().startswith("frequent, not kept")]
    assert left and len(said) == 1 and "+".join(left[0]["sequence"]) + f" ({left[0]['support']})" in said[0], r.stdout
    r = cli("behaviours", "check", tmp_path / "b.toml", "--model", MODEL)
    assert r.returncode == 0 and r.stdout.strip().endswith(f"ok: {len(got)} behaviours, classes checked against {MODEL}")
    r = cli("behaviours", "label", tmp_path / "c", "--behaviours", tmp_path / "b.toml")
    assert r.returncode == 0, r.stderr
    rows = [json.loads(x) for x in r.stdout.splitlines()]
    to_file = cli("behaviours", "label", tmp_path / "c", "--behaviours", tmp_path / "b.toml", "--out", tmp_path / "o.jsonl")
    assert to_file.returncode == 0 and (tmp_path / "o.jsonl").read_text() == r.stdout, to_file.stderr
    before = (tmp_path / "b.toml").read_text()
    one_error(cli("behaviours", "label", tmp_path / "c", "--behaviours", tmp_path / "b.toml", "--out", tmp_path / "b.toml"),
              "is also an input")
    assert (tmp_path / "b.toml").read_text() == before            # the behaviour file is not destroyed
    names = {"+".join(g) for g in got}
    for k in range(3):
        truth = [(s, e, n) for n, s, e in man["behaviours"][f"session_{k:03d}.npz"]]
        pred = [(d["start_frame"], d["end_frame"], d["name"]) for d in rows if d["source"] == f"session_{k:03d}"]
        assert {t for t in truth if t[2] in names} <= set(pred)                 # every mined one found, exactly
        assert all(any(s <= ps and pe <= e for s, e, _ in truth) for ps, pe, _ in pred)   # and nothing outside


@pytest.mark.parametrize("text, args, words", [
    (BEHAVIOURS.replace('"kick"]', '"kik"]'), ["--model", str(MODEL)], "names unknown class 'kik'"),
    ('[[behaviour]]\nname = "a"\nsequence = ["b"]\n[[behaviour]]\nname = "b"\nsequence = ["a"]\n', [], "is cyclic (a → b → a)"),
    ('[[behaviour]]\nname = "a"\nsequence = []\n', [], "empty sequence"),
])
def test_bad_behaviour_files_on_the_command_line(tmp_path, text, args, words):
    (tmp_path / "b.toml").write_text(text)
    r = cli("behaviours", "check", tmp_path / "b.toml", *args)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error: ") and words in r.stderr, r.stderr


PK_KICK = '[[behaviour]]\nname = "pk"\nsequence = ["punch", "kick"]\n[[behaviour]]\nname = "kick"\nsequence = ["bend", "bend_up"]\n'
KICK_KICK = '[[behaviour]]\nname = "kick"\nsequence = ["kick", "punch"]\n'


def one_error(r, *words):
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error: "), r.stderr
    assert all(w in r.stderr for w in words), r.stderr
    assert not r.stdout, r.stdout


def label_file(tmp_path, seq=SEQ, lacking=()):
    """`streamer label` output for ``seq``, from a recogniser without the classes ``lacking``."""
    keep = [i for i, c in enumerate(CLASSES) if c not in lacking]
    with open(tmp_path / "ok.jsonl", "w") as f:
        for lab in labels(seq, provisional=False):
            d = to_jsonable(lab)
            for k in ("classes", "posterior", "log_likelihood"):
                d[k] = [d[k][i] for i in keep]
            f.write(json.dumps({"topic": "recognise/labels", **d}) + "\n")
    return tmp_path / "ok.jsonl"


def test_label_refuses_classes_the_labels_or_the_model_lack(tmp_path, bfile):
    """Issue 13: `behaviours label` checked nothing — a file naming jump_high printed nothing, exit 0."""
    src = label_file(tmp_path)
    (tmp_path / "u.toml").write_text('[[behaviour]]\nname = "bj"\nsequence = ["bend", "jump_high"]\n')
    one_error(cli("behaviours", "label", src, "--behaviours", tmp_path / "u.toml"),
              "unknown class 'jump_high'", "ok.jsonl", ", ".join(sorted(CLASSES)))
    one_error(cli("behaviours", "label", src, "--behaviours", tmp_path / "u.toml", "--model", MODEL),
              "unknown class 'jump_high'", str(MODEL), ", ".join(sorted(CLASSES)))
    small = tmp_path / "small"                       # the labels of a recogniser without kick: combo is refused
    small.mkdir()
    src2 = label_file(small, [c for c in SEQ if c != "kick"], lacking=("kick",))
    one_error(cli("behaviours", "label", src, src2, "--behaviours", bfile), "unknown class 'kick'", "small/ok.jsonl")
    ok = cli("behaviours", "label", src, "--behaviours", bfile, "--model", MODEL)
    assert ok.returncode == 0, ok.stderr
    assert [json.loads(x)["name"] for x in ok.stdout.splitlines()] == ["combo", "march_pick", "combo"]


@pytest.mark.parametrize("text", [PK_KICK, KICK_KICK], ids=["pk_names_kick", "kick_names_kick"])
def test_a_behaviour_named_like_a_class_is_refused_where_the_classes_are_known(tmp_path, text):
    """Issue 13: `kick` as a behaviour silently replaced the class kick in `pk` (or was called cyclic)."""
    (tmp_path / "b.toml").write_text(text)
    words = ("behaviour 'kick' has the name of a unit class", "rename the behaviour")
    one_error(cli("behaviours", "check", tmp_path / "b.toml", "--model", MODEL), *words, "the model")
    one_error(cli("behaviours", "label", label_file(tmp_path), "--behaviours", tmp_path / "b.toml"), *words, "ok.jsonl")
    params = {"behaviours": str(tmp_path / "b.toml")}
    with pytest.raises(ConfigError, match="behaviour 'kick' has the name of a unit class"):
        Behaviours.output_specs(Behaviours.resolve_params({**params, "model": str(MODEL)}, tmp_path))
    if text == KICK_KICK:                              # no classes known: `kick` can only be a behaviour
        with pytest.raises(ConfigError, match=r"cyclic \(kick → kick\)"):
            Behaviours.output_specs(Behaviours.resolve_params(params, tmp_path))
    else:                                              # the node without `model` carries on, as documented
        node = Behaviours("behaviours", params, NodeContext.for_tests())
        assert any(r.final for _, r in run_inline(node, [("labels", lab) for lab in labels(provisional=False)]))


def test_empty_timeline_and_bad_plan_on_the_command_line(tmp_path, bfile):
    (tmp_path / "e.jsonl").write_text("")
    r = cli("behaviours", "mine", tmp_path / "e.jsonl", "--out", tmp_path / "o.toml")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no ActionLabel" in r.stderr, r.stderr
    assert not (tmp_path / "o.toml").exists()
    (tmp_path / "bad.toml").write_text('[[behaviour]]\nname = "a"\nsequence = ["a", "b"]\n')
    (tmp_path / "p.toml").write_text(f"""\
[pipeline]
name = "bad"
[[nodes]]
id = "recognise"
kind = "replayer"
params = {{ path = "{tmp_path / 'x.mcap'}" }}
[[nodes]]
id = "behaviours"
kind = "behaviours"
params = {{ behaviours = "bad.toml" }}
inputs = {{ labels = "recognise/labels" }}
""")
    with RecordingWriter(tmp_path / "x.mcap") as w:
        w.write("recognise/labels", labels()[0])
    r = cli("plan", tmp_path / "p.toml")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cyclic (a → a)" in r.stderr, r.stderr


# ---- planted synthetic scripts ---------------------------------------------------------------
def test_planted_script_is_valid_and_its_occurrences_are_exact():
    rng = np.random.default_rng(0)
    script, occ = planted_script(rng, 60, DEFAULT_PLANTS, 0.4)
    check_script(script)
    true = {**DEFAULT_PLANTS, **STRUCTURAL}
    assert all(tuple(script[a:b + 1]) == true[n] for n, a, b in occ)
    covered = [i for _, a, b in occ for i in range(a, b + 1)]
    assert len(covered) == len(set(covered))                         # no unit in two occurrences
    assert {n for n, *_ in occ} == set(true)
    assert list(planted_script(np.random.default_rng(0), 60, DEFAULT_PLANTS, 0.4)[1]) == occ
    assert parse_plants(["k=kick,punch"]) == {"k": ("kick", "punch")}
    with pytest.raises(ConfigError, match="needs posture"):
        parse_plants(["bend_up,kick"])


# ---- exports and the timeline show the behaviour level ---------------------------------------
def test_exports_carry_the_behaviour_level(bfile, tmp_path):
    import xml.etree.ElementTree as ET

    from streamer.export import export_session, load_session
    from streamer.report.timeline import timeline_png
    node = Behaviours("behaviours", {"behaviours": str(bfile)}, NodeContext.for_tests())
    labs = labels()
    outs = [r for _, r in run_inline(node, [("labels", lab) for lab in labs])]
    with open(tmp_path / "l.jsonl", "w") as f:
        for r in [lab for lab in labs if lab.final] + outs:
            f.write(json.dumps({"topic": "x", **to_jsonable(r)}) + "\n")
    s = load_session([str(tmp_path / "l.jsonl")])
    got = [(i.index, i.start_frame, i.end_frame, i.label) for i in s.level("behaviour_unit")]
    fin = [b for b in outs if b.final]
    assert got == [(b.occurrence, b.start_frame, b.end_frame, b.name) for b in fin]          # finals only
    res = export_session(s, tmp_path / "o", ["json", "csv", "eaf"])
    doc = json.loads(next(p for p in res.files if p.suffix == ".json").read_text())
    assert [r["label"] for r in doc["levels"]["behaviour_unit"]] == ["combo", "march_pick", "combo"]
    csv = next(p for p in res.files if p.suffix == ".csv").read_text().splitlines()
    assert sum(line.startswith("behaviour_unit,") for line in csv) == 3
    eaf = ET.parse(next(p for p in res.files if p.suffix == ".eaf")).getroot()
    tier = next(t for t in eaf.iter("TIER") if t.get("TIER_ID") == "behaviour units")
    assert [a.text for a in tier.iter("ANNOTATION_VALUE")] == ["combo", "march_pick", "combo"]
    spans = [(i.start_s, i.end_s, i.label) for i in s.level("action_unit")]
    with_b = timeline_png(labels=spans, behaviours=[(i.start_s, i.end_s, i.label) for i in s.level("behaviour_unit")])
    import cv2
    h = [cv2.imdecode(np.frombuffer(p, np.uint8), cv2.IMREAD_COLOR).shape[0] for p in (timeline_png(labels=spans), with_b)]
    assert h[1] > h[0]                                   # one more row


def test_export_refuses_the_behaviours_of_several_sessions(bfile, tmp_path, capsys):
    """`behaviours label` over a folder writes every session's behaviours to one file (a
    "source" per line): exported with one recording they would all land in it."""
    from streamer.cli import main
    from streamer.export import load_session
    for name in ("a", "b"):
        with open(tmp_path / f"{name}.jsonl", "w") as f:
            for lab in labels(provisional=False):
                f.write(json.dumps({"topic": "recognise/labels", **to_jsonable(lab)}) + "\n")
    for out, src in (("one.jsonl", [tmp_path / "a.jsonl"]), ("all.jsonl", [tmp_path / "a.jsonl", tmp_path / "b.jsonl"])):
        assert main(["behaviours", "label", *map(str, src), "--behaviours", str(bfile), "--out", str(tmp_path / out)]) == 0
    one = load_session([str(tmp_path / "a.jsonl"), str(tmp_path / "one.jsonl")])
    assert [i.label for i in one.level("behaviour_unit")] == ["combo", "march_pick", "combo"]
    capsys.readouterr()
    assert main(["export", str(tmp_path / "a.jsonl"), str(tmp_path / "all.jsonl"), "--to", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "2 sessions (a, b" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_random_units_never_spell_a_plant():
    for seed in range(20):
        script, occ = planted_script(np.random.default_rng(seed), 40, DEFAULT_PLANTS, 0.35)
        planted = {(a, b) for n, a, b in occ if n in DEFAULT_PLANTS}
        for seq in DEFAULT_PLANTS.values():
            found = {(i, i + len(seq) - 1) for i in range(len(script)) if tuple(script[i:i + len(seq)]) == seq}
            assert found <= planted, (seed, seq)


def test_the_shipped_seed_behaviours_fit_the_default_model():
    from streamer.behaviours.sets import load_behaviours
    from streamer.recognise.model import load_model
    bs = load_behaviours(REPO / "configs" / "behaviours-seed.toml", load_model(MODEL).classes)
    assert {b.name for b in bs.behaviours} == {"pick_up", "squat_and_rise", "combination", "marching"}


def test_mine_adjacent_steps_on_the_command_line(tmp_path):
    for i, seq in enumerate([["kick", "punch", "squat"], ["kick", "march", "punch", "squat"], ["kick", "punch", "squat"],
                             ["kick", "punch", "bend", "squat"], ["kick", "punch", "squat"]]):
        with open(tmp_path / f"s{i}.jsonl", "w") as f:
            for lab in labels(seq, provisional=False):
                f.write(json.dumps({"topic": "recognise/labels", **to_jsonable(lab)}) + "\n")
    from streamer.behaviours.sets import load_behaviours
    got = {}
    for extra in ([], ["--adjacent-steps"]):
        r = cli("behaviours", "mine", tmp_path, "--out", tmp_path / "b.toml", "--support", "3", "--max-skip", "1", *extra)
        assert r.returncode == 0, r.stderr
        bs = load_behaviours(tmp_path / "b.toml")
        got[bool(extra)] = {tuple(p["sequence"]) for p in bs.patterns}
        assert bs.mining["adjacent_steps"] is bool(extra)
    assert ("kick", "squat") in got[False] and ("kick", "squat") not in got[True]      # a skip made that step
    assert ("kick", "punch", "squat") in got[True]
    r = cli("behaviours", "mine", tmp_path, "--out", tmp_path / "b.toml", "--support", "3", "--min-duration", "2")
    assert r.returncode == 2 and "no unit is left" in r.stderr                  # every unit lasts 1 s

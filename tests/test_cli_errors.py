"""Issue 10 case 7: no config, clip or command-line input gives a Python traceback — each is one
``error:`` line naming the problem and the fix, exit 2. (The fuzzers in tests/test_fuzz.py and
tools/fuzz.py throw random inputs at the same paths.)"""
from __future__ import annotations

import io
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from streamer.cli import main
from streamer.errors import ConfigError
from streamer.skeleton import JOINT_NAMES

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "configs" / "model-default.npz"


def one_error_line(capsys, argv, *parts):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr().err.strip()
    err = out.splitlines()[-1] if out else ""          # after any progress lines
    assert rc == 2, (argv, out)
    assert err.startswith("error: ") and "Traceback" not in out, out
    for p in parts:
        assert p in err, (p, err)
    return err


def test_bad_config_files(tmp_path, capsys):
    (tmp_path / "latin1.toml").write_bytes(b'[pipeline]\nname = "caf\xe9"\n')
    one_error_line(capsys, ["plan", tmp_path / "latin1.toml"], "not UTF-8", "save the config as UTF-8")
    (tmp_path / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    one_error_line(capsys, ["plan", tmp_path / "deep.toml"], "nested too deeply")
    (tmp_path / "inline.toml").write_text("a = " + "{b = " * 2000 + "1" + "}" * 2000 + "\n")
    one_error_line(capsys, ["plan", tmp_path / "inline.toml"], "nested too deeply")
    (tmp_path / "rec.mcap").mkdir()
    (tmp_path / "dir.toml").write_text('[[nodes]]\nid = "camera"\nkind = "replayer"\nparams = { path = "rec.mcap" }\n')
    one_error_line(capsys, ["plan", tmp_path / "dir.toml"], "is a directory, not a file")
    one_error_line(capsys, ["label", tmp_path / "rec.mcap", "--config", REPO / "configs" / "examples" / "replay.toml"])


def _clip(path: Path, **kw) -> Path:
    d = {"joints": np.zeros((60, 16, 3), np.float32), "joint_names": np.array(JOINT_NAMES), "fps": np.float64(30.0),
         "label": np.array("bend")}
    d.update(kw)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **d)
    return path


def _huge_header_clip(path: Path) -> Path:
    """A clip whose joints.npy declares (10¹¹, 16, 3) float32 but holds 64 bytes."""
    hdr = "{'descr': '<f4', 'fortran_order': False, 'shape': (100000000000, 16, 3), }"
    hdr = hdr + " " * (118 - len(hdr)) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("joints.npy", b"\x93NUMPY\x01\x00" + len(hdr).to_bytes(2, "little") + hdr.encode() + b"\0" * 64)
        for k, v in {"fps": np.float64(30.0), "label": np.array("bend")}.items():
            b = io.BytesIO()
            np.save(b, v)
            z.writestr(k + ".npy", b.getvalue())
    return path


@pytest.mark.parametrize("case,make,parts", [
    ("all_nan", lambda p: _clip(p, joints=np.full((60, 16, 3), np.nan, np.float32)), ["no joint data (all NaN)"]),
    ("zero_frames", lambda p: _clip(p, joints=np.zeros((0, 16, 3), np.float32)), ["no usable clips"]),
    ("one_frame", lambda p: _clip(p, joints=np.ones((1, 16, 3), np.float32)), ["1 frame with joints"]),
    ("fps_string", lambda p: _clip(p, fps=np.array("30")), ["'fps' must be one number"]),
    ("fps_array", lambda p: _clip(p, fps=np.array([30.0, 25.0])), ["'fps' must be one number"]),
    ("huge_header", _huge_header_clip, ["declares (100000000000, 16, 3)"]),
    ("not_a_zip", lambda p: (p.parent.mkdir(parents=True, exist_ok=True), p.write_bytes(b"PK\x03\x04junk"), p)[2],
     ["cannot read"]),
    ("object_array", lambda p: _clip(p, label=np.array(["a", 1], dtype=object)), ["holds Python objects"]),
])
def test_bad_clips_for_train_and_evaluate(tmp_path, capsys, case, make, parts):
    clip = make(tmp_path / "clips" / "a.npz")
    one_error_line(capsys, ["train", "--clips", clip, "--out", tmp_path / "m.npz"], *parts)
    assert not (tmp_path / "m.npz").exists()
    one_error_line(capsys, ["evaluate", "--model", MODEL, "--clips", clip], *parts)


def test_binary_utkinect_labels_and_synth_into_a_missing_folder(tmp_path, capsys):
    src = tmp_path / "utk"
    src.mkdir()
    rows = "\n".join(f"{k} " + " ".join(["0.1"] * 60) for k in range(10))
    (src / "joints_s01_e01.txt").write_text(rows + "\n")
    (src / "actionLabel.txt").write_bytes(bytes(range(256)) * 4)
    rc = main(["import-clips", "utkinect", str(src), str(tmp_path / "out")])
    out = capsys.readouterr()
    assert rc == 2 and "not a readable text file" in out.out and "Traceback" not in out.out + out.err
    for bad in (["--context", "2"], ["--units", "--context", "-1"]):       # context without --units, negative
        one_error_line(capsys, ["import-clips", "utkinect", src, tmp_path / "out2", *bad], "--context")
    (tmp_path / "file").write_text("")
    one_error_line(capsys, ["synth", tmp_path / "file" / "s.mcap", "--seconds", "1"], "cannot create directory")


def test_a_closed_stdout_ends_a_command_quietly(tmp_path):
    """`streamer plan X | head` died of BrokenPipeError with a traceback."""
    lines = ["[[nodes]]", 'id = "t"', 'kind = "ticker"']
    for i in range(400):
        lines += ["[[nodes]]", f'id = "r{i}"', 'kind = "relay"', 'inputs = { in = "t/out" }']
    (tmp_path / "big.toml").write_text("\n".join(lines) + "\n")
    with subprocess.Popen([sys.executable, "-m", "streamer.cli", "plan", str(tmp_path / "big.toml"), "--run-dir",
                           str(tmp_path / "run")], stdout=subprocess.PIPE, stderr=subprocess.PIPE) as p:
        p.stdout.read(10)
        p.stdout.close()
        err = p.stderr.read().decode()
        assert p.wait(60) == 0 and err == "", err


ECHO_FOREVER = """
import itertools, sys
import streamer.runtime.subscribe as s
from streamer.messages import Heartbeat
class Sub:
    stats = {}
    def __iter__(self):
        return (("x/heartbeat", {"seq": k}, Heartbeat(stamp_ns=k, node="x", state="running", pid=1, stats={})) for k in itertools.count())
    def close(self):
        pass
s.subscribe = lambda *a, **k: Sub()
from streamer.cli import main
from streamer.errors import ConfigError
sys.exit(main(["echo", "x/heartbeat", "--endpoint", "tcp://127.0.0.1:9"]))
"""


def test_echo_into_a_closed_pipe_ends_quietly():
    """`streamer echo … | head -1` ended in a traceback (stdout set to None, then flushed)."""
    with subprocess.Popen([sys.executable, "-c", ECHO_FOREVER], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          cwd=REPO) as p:
        assert b'"topic": "x/heartbeat"' in p.stdout.readline()
        p.stdout.close()
        err = p.stderr.read().decode()
        assert p.wait(60) == 0 and err == "", err


def test_verbosity_after_the_command_too():
    """The one-line errors say -vv shows the traceback: it works after the sub-command too."""
    from streamer.cli import build_parser
    def level(*argv):
        a = build_parser(list(argv)).parse_args(list(argv))
        return a.verbose + a.verbose_after
    assert level("plan", "x.toml", "-vv") == level("-vv", "plan", "x.toml") == level("-v", "plan", "x.toml", "-v") == 2
    assert level("plan", "x.toml") == 0


@pytest.mark.parametrize("value", ["0.5", "11"])
def test_train_refuses_a_speed_tolerance_out_of_range(tmp_path, capsys, value):
    clip = _clip(tmp_path / "clips" / "a.npz", joints=np.ones((60, 16, 3), np.float32))
    one_error_line(capsys, ["train", "--clips", clip, "--out", tmp_path / "m.npz", "--speed-tolerance", value],
                   "--speed-tolerance", "1…10")
    assert not (tmp_path / "m.npz").exists()


def test_either_hand_needs_a_frames_model(tmp_path, capsys):
    clip = _clip(tmp_path / "clips" / "a.npz", joints=np.ones((60, 16, 3), np.float32))
    one_error_line(capsys, ["train", "--clips", clip, "--out", tmp_path / "m.npz", "--either-hand",
                            "--feature-set", "descriptor"], "--either-hand needs a frames model")


def test_proportions_needs_a_frames_model(tmp_path, capsys):
    clip = _clip(tmp_path / "clips" / "a.npz", joints=np.ones((60, 16, 3), np.float32))
    one_error_line(capsys, ["train", "--clips", clip, "--out", tmp_path / "m.npz", "--proportions", "as-seen",
                            "--feature-set", "descriptor"], "--proportions needs a frames model")
    assert not (tmp_path / "m.npz").exists()


def test_echo_of_a_misspelt_output_is_one_line_and_silence_is_said(tmp_path, capsys, monkeypatch, caplog):
    """`streamer echo pose/jionts` waited for ever; a subscriber of a pipeline that is not
    running now says so after a while (and goes on waiting)."""
    err = one_error_line(capsys, ["echo", "pose/jionts", "--config", REPO / "configs" / "live-oak.toml",
                                  "--seconds", "1"], "node 'pose' has no output 'jionts'", "joints")
    assert "heartbeat" in err
    from streamer.runtime import subscribe as sub_mod
    monkeypatch.setattr(sub_mod, "QUIET_S", 0.3)
    with caplog.at_level("WARNING", logger="streamer.subscribe"):
        got = list(sub_mod.subscribe(["pose/joints"], config=REPO / "configs" / "live-oak.toml",
                                     run_dir=tmp_path / "run", duration_s=1.0))
    assert got == [] and "no heartbeat from pose" in caplog.text and "is the pipeline running" in caplog.text


@pytest.mark.parametrize("argv", [["synth-clips", "{d}", "--n", "1"], ["behaviours", "mine", "{d}", "--out", "b.toml",
                                                                       "--sup", "2"]])
def test_an_abbreviated_option_is_refused_not_guessed(tmp_path, capsys, argv):
    """`streamer synth-clips D --n 1` was taken as `--noise-mm 1` and wrote 360 clips."""
    with pytest.raises(SystemExit) as e:
        main([a.format(d=tmp_path / "c") for a in argv])
    assert e.value.code == 2 and "unrecognized arguments" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_streamer_subscribe_of_a_misspelt_output_is_refused(tmp_path):
    """The documented Python API waited for ever on `recognise/label` (echo refused it, subscribe did not)."""
    import streamer
    with pytest.raises(ConfigError, match=r"node 'pose' has no output 'jionts'.*joints"):
        streamer.subscribe(["pose/jionts"], config=REPO / "configs" / "live-oak.toml", run_dir=tmp_path / "run")


@pytest.mark.parametrize("kw, what", [({"topics": 5}, "topics"), ({"timeout_s": "1"}, "timeout_s"),
                                      ({"duration_s": float("nan")}, "duration_s"), ({"hwm": -1}, "hwm")])
def test_streamer_subscribe_of_wrong_arguments_is_refused(tmp_path, kw, what):
    """They were a TypeError in the first poll, a NaN deadline, or zmq's 'Invalid argument'."""
    import streamer
    args = {"topics": ["pose/joints"], **kw}
    with pytest.raises(ConfigError, match=what):
        streamer.subscribe(args.pop("topics"), config=REPO / "configs" / "live-oak.toml", run_dir=tmp_path / "run",
                           **args)

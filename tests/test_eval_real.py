"""tools/eval_real.py's own behaviour (the protocols themselves run for minutes: docs/real-data.md):
its --help, and the work folder it leaves behind."""
from __future__ import annotations

import importlib.util
import tempfile
from pathlib import Path
from types import SimpleNamespace

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def tool(tmp_path, monkeypatch):
    """tools/eval_real.py with the import, the folds and the table faked; temporary files in tmp_path."""
    spec = importlib.util.spec_from_file_location("_eval_real_under_test", REPO / "tools" / "eval_real.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    (tmp_path / "data").mkdir()

    def fold(clips, split, k, work, args, log, test_dir=None):
        (work / "model.npz").write_bytes(b"a model")
        log.write("trained\n")
        if args.train_args == "--fail":
            raise SystemExit("streamer train failed: see the log")
        return {"ours": SimpleNamespace(accuracy=0.5), "lr": (1, 2), "hmm": (1, 2), "model": work / "model.npz"}

    monkeypatch.setattr(mod, "import_data", lambda name, data, cache, *a: cache)
    monkeypatch.setattr(mod, "run_fold", fold)
    monkeypatch.setattr(mod, "pooled", lambda rs: {**rs[0], "streamed": None, "lr": 0.5, "hmm": 0.5})
    monkeypatch.setattr(mod, "table", lambda rows, a: ["| table |"])
    return mod, tmp_path


def test_help_describes_the_tool_in_whole_sentences(tool, capsys):
    mod, _ = tool
    with pytest.raises(SystemExit):
        mod.main(["--help"])
    out = capsys.readouterr().out
    desc = " ".join(out.split("\n\n")[1].split())
    assert desc.endswith("the published numbers.") and desc.startswith("Real performers:")
    assert "--keep" in out and "always kept" in " ".join(out.split())


@pytest.mark.parametrize("keep", [False, True])
def test_the_work_folder_is_removed_after_a_run_unless_kept(tool, capsys, keep):
    mod, tmp = tool
    argv = ["--dataset", "msr", "--data", str(tmp / "data"), "--cache", str(tmp / "cache")] + (["--keep"] if keep else [])
    assert mod.main(argv) == 0
    first = capsys.readouterr().out.splitlines()[1]
    log = Path(first.split("; log ")[1].split(";")[0])
    assert log.is_file() and log.read_text() == "trained\n" * 3                 # the printed log path is true
    work = [p for p in (tmp / "tmp").iterdir() if p.is_dir()]
    assert len(work) == (1 if keep else 0) and f"work folder {log.with_suffix('')}" in first
    assert [p.name for p in (tmp / "tmp").iterdir() if p.is_file()] == [log.name]


def test_a_failed_run_keeps_its_work_folder(tool, capsys):
    mod, tmp = tool
    with pytest.raises(SystemExit, match="train failed"):
        mod.main(["--dataset", "msr", "--data", str(tmp / "data"), "--cache", str(tmp / "cache"), "--train-args=--fail"])
    (work,) = [p for p in (tmp / "tmp").iterdir() if p.is_dir()]
    assert (work / "model.npz").is_file()

"""Progress of long commands: a tqdm bar on a terminal, short plain lines otherwise."""
from __future__ import annotations

import io

from streamer.commands._common import Progress, phase, progress_iter


def test_plain_lines_every_tenth_and_a_closing_line():
    out = io.StringIO()
    with Progress("segmenting", 20, "clips", stream=out, tty=False) as p:
        for _ in range(20):
            p.update()
    lines = out.getvalue().splitlines()
    assert lines[:-1] == [f"segmenting: {k}/20 clips" for k in range(2, 20, 2)]
    assert lines[-1].startswith("segmenting: done, 20 clips in ") and lines[-1].endswith(" s")


def test_unknown_total_counts_every_n_and_total_can_arrive_late():
    out = io.StringIO()
    with Progress("detecting", None, "frames", every=5, stream=out, tty=False) as p:
        for _ in range(12):
            p.update()
    assert out.getvalue().splitlines()[:2] == ["detecting: 5 frames", "detecting: 10 frames"]
    out = io.StringIO()
    with Progress("rendering", None, "images", stream=out, tty=False) as p:
        p.set_total(10)
        for _ in range(10):
            p.update()
    assert out.getvalue().splitlines()[0] == "rendering: 1/10 images"


def test_terminal_gets_a_bar():
    out = io.StringIO()
    with Progress("evaluating", 8, "clips", stream=out, tty=True) as p:
        for _ in range(8):
            p.update(note="0.9 of 8 units")
    text = out.getvalue()
    assert "evaluating" in text and "100%" in text and "8/8" in text and "\r" in text


def test_phase_and_iter():
    out = io.StringIO()
    with phase("compiling", stream=out, tty=False):
        pass
    assert out.getvalue().startswith("compiling: done, in ")
    assert list(progress_iter([1, 2, 3], "x")) == [1, 2, 3]


def _left_by(exc: BaseException, **kw) -> str:
    out = io.StringIO()
    try:
        with Progress(stream=out, tty=False, **kw) as p:
            p.update(3)
            raise exc
    except BaseException as e:
        assert e is exc
    return out.getvalue().splitlines()[-1]


def test_a_block_left_by_an_exception_does_not_say_done():
    last = _left_by(KeyboardInterrupt(), desc="segmenting", total=20, unit="clips")
    assert last.startswith("segmenting: interrupted after 3/20 clips in ") and "done" not in last
    last = _left_by(ValueError("bad clip"), desc="segmenting", total=20, unit="clips")
    assert last.startswith("segmenting: failed after 3/20 clips in ")
    out = io.StringIO()
    try:
        with phase("compiling", stream=out, tty=False):
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert out.getvalue().startswith("compiling: interrupted after ") and out.getvalue().endswith(" s\n")
    out = io.StringIO()
    try:
        with Progress("evaluating", 8, "clips", stream=out, tty=True) as p:
            p.update()
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert "interrupted" in out.getvalue()


def test_iter_left_early_says_stopped(capsys):
    for x in progress_iter(list(range(10)), "importing", unit="files"):
        if x == 3:
            break
    last = capsys.readouterr().err.splitlines()[-1]
    assert last.startswith("importing: stopped after 3/10 files in ")
    list(progress_iter([1, 2], "importing", unit="files"))
    assert capsys.readouterr().err.splitlines()[-1].startswith("importing: done, 2 files in ")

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

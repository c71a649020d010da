"""Arguments shared by several sub-commands (not a command itself: the name starts with ``_``)."""
from __future__ import annotations

import argparse
import sys
import time


def add_config(p: argparse.ArgumentParser) -> None:
    """The positional pipeline TOML."""
    p.add_argument("config", help="pipeline TOML file")


def add_run_dir(p: argparse.ArgumentParser) -> None:
    """``--run-dir``: where the pipeline's ipc sockets live (must match between run, plan and echo)."""
    p.add_argument("--run-dir", help="directory of the pipeline's ipc sockets "
                                     "(default /tmp/streamer-<uid>/<pipeline name>)")


class Progress:
    """Progress of a long command on stderr: a bar (tqdm) on a terminal, plain lines otherwise.

    Not on a terminal (a log, CI, a pipe) it prints ``desc: i/n`` every ~10 % of ``total`` (or
    ``desc: i`` every ``every`` items when the total is unknown) and a closing ``desc: done,
    i in S s`` line, so logs stay short and the last line says what happened. Use as a context
    manager; ``update(k)`` adds k items, ``note`` sets the text after the bar. A block left by
    an exception closes with ``desc: interrupted after i …`` (Ctrl-C) or ``desc: failed after
    i …`` instead of ``done`` (on a terminal the bar's text says so).
    """

    def __init__(self, desc: str, total: int | None = None, unit: str = "it", every: int = 100,
                 stream=None, tty: bool | None = None):
        self.desc, self.total, self.unit, self.every = desc, total, unit, max(1, int(every))
        self.stream = stream or sys.stderr
        self.n = 0
        self._t0 = time.monotonic()
        self._next = self._step()
        self._bar = None
        if (self.stream.isatty() if tty is None else tty):
            from tqdm import tqdm
            fmt = None if unit else "{desc}: {elapsed}"            # a phase: just the time it has taken
            self._bar = tqdm(total=total, desc=desc, unit=unit, file=self.stream, leave=True, dynamic_ncols=True,
                             bar_format=fmt)

    def _step(self) -> int:
        if self.total:
            return self.n + max(1, -(-self.total // 10))
        return self.n + self.every

    def set_total(self, total: int) -> None:
        """The total, once it is known (after the first item of a stream that counts itself)."""
        self.total = int(total)
        self._next = self._step()
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def update(self, k: int = 1, note: str | None = None) -> None:
        self.n += k
        if self._bar is not None:
            if note is not None:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(k)
        elif self.n >= self._next and (not self.total or self.n < self.total):
            self._next = self._step()
            of = f"/{self.total}" if self.total else ""
            print(f"{self.desc}: {self.n}{of} {self.unit}" + (f" ({note})" if note else ""),
                  file=self.stream, flush=True)

    def close(self, exc: BaseException | None = None) -> None:
        """End the progress; ``exc``: the exception that ended the work early (not "done" then)."""
        how = outcome(exc)
        if self._bar is not None:
            if exc is not None:
                self._bar.set_postfix_str(how, refresh=True)
            self._bar.close()
            self._bar = None
        elif self._t0 is not None:
            of = f"/{self.total}" if self.total and exc is not None else ""
            count = f"{self.n}{of} {self.unit} " if self.unit else ""
            took = f"{time.monotonic() - self._t0:.1f} s"
            line = f"done, {count}in {took}" if exc is None else f"{how} after {count + 'in ' if count else ''}{took}"
            print(f"{self.desc}: {line}", file=self.stream, flush=True)
        self._t0 = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, typ, exc, tb) -> None:
        self.close(exc)


def outcome(exc: BaseException | None) -> str:
    """How work ended: ``done``, ``interrupted`` (Ctrl-C), ``stopped`` (its consumer stopped
    reading, :func:`progress_iter`) or ``failed``."""
    if exc is None:
        return "done"
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    return "stopped" if isinstance(exc, GeneratorExit) else "failed"


def progress_iter(items, desc: str, total: int | None = None, unit: str = "it"):
    """Iterate ``items`` with a :class:`Progress` (total from ``len`` when it has one). Its last
    line says ``done`` only when ``items`` ran out; a loop left early (``break``, an error in
    its body) closes it with ``stopped after i/n``."""
    n = total if total is not None else (len(items) if hasattr(items, "__len__") else None)
    with Progress(desc, n, unit) as p:
        for x in items:
            yield x
            p.update()


def phase(desc: str, stream=None, tty: bool | None = None) -> Progress:
    """An indeterminate step (``with phase("compiling numba kernels"):``): a counter with the
    elapsed time on a terminal, one closing line with its duration otherwise."""
    return Progress(desc, None, "", every=1 << 30, stream=stream, tty=tty)


def warm_numba(fps: float = 30.0) -> None:
    """Compile (or load from numba's cache) the segmenter's kernels under a visible phase, so the
    first clip does not look stuck."""
    from streamer.segment.segmenter import BodySegmenter, warm_joints
    with phase("numba warm-up (segmenter kernels; cached after the first run)") as p:
        seg = BodySegmenter(fps)
        for t, j in enumerate(warm_joints()):
            seg.update(t, t, j)
        seg.flush()
        p.update()


def add_split(p: argparse.ArgumentParser) -> None:
    """``--subjects`` / ``--exclude-subjects`` / ``--split`` / ``--fold`` (see :mod:`streamer.io.splits`)."""
    g = p.add_argument_group("subject split (see streamer/io/splits.py)")
    g.add_argument("--subjects", metavar="LIST", help="only clips of these subjects: 1,3,5 or s01,s03, or odd / even")
    g.add_argument("--exclude-subjects", metavar="LIST", help="leave out clips of these subjects (same forms)")
    g.add_argument("--split", metavar="FILE", help="a split file (TOML, e.g. configs/splits/msr-as1.toml): "
                                                    "train uses its [train] part, evaluate its [test] part")
    g.add_argument("--fold", type=int, metavar="K", help="validation: with --split, hold out the K-th training "
                                                          "subject (train on the others, evaluate on it)")

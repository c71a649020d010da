"""The launcher: one OS process per node of a :class:`~streamer.runtime.plan.Plan`.

- starts consumers before producers, wave by wave (``PlannedNode.level``), waiting for each
  wave's ``ready`` heartbeat (or ``ready_timeout``) so warm-up (numba) does not lose data;
- prefixes every line a child writes with ``[<node id>] `` (stdout → out, stderr → err);
- restarts a crashed node (exit ≠ 0, ≠ 2) with exponential backoff per its restart policy;
  exit 2 (config/user error) is never retried;
- stops everything (SIGINT → wait → SIGTERM → wait → SIGKILL) on request, ``seconds`` after
  the last wave is ready (warm-up does not count),
  when a node failed for good, or by itself once every node exited 0.

Children run in their own process group (a terminal's Ctrl-C reaches only the launcher, which
forwards it in order), get SIGTERM if the launcher dies (``PR_SET_PDEATHSIG``) and start with
SIGINT blocked until their runner handles it (a stop during their imports is not a traceback).
"""
from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO

from streamer.errors import ConfigError
from streamer.runtime.heartbeat_watch import HeartbeatWatch
from streamer.runtime.plan import Plan, PlannedNode

log = logging.getLogger("streamer.launch")
BACKOFF_BASE_S, BACKOFF_MAX_S = 0.25, 8.0
STABLE_S = 30.0  # a node that ran this long without crashing gets its attempt count reset
POLL_S = 0.05


def backoff(attempt: int) -> float:
    """Delay before restart ``attempt`` (1-based): 0.25 s, 0.5 s, 1 s, ... capped at 8 s."""
    return min(BACKOFF_MAX_S, BACKOFF_BASE_S * 2 ** (attempt - 1))


def _pdeathsig() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _runner_child() -> None:
    _pdeathsig()
    # a stop while the child still imports (seconds, with numba) waits, pending, for the runner's
    # handler (NodeRunner.run unblocks it) instead of a KeyboardInterrupt traceback mid-import
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


@dataclass
class Child:
    node: PlannedNode
    proc: subprocess.Popen | None = None
    state: str = "pending"  # pending running backoff done failed
    attempts: int = 0  # restarts since the last stable run
    started_at: float = 0.0
    restart_at: float = 0.0
    exit_code: int | None = None
    threads: list[threading.Thread] = field(default_factory=list)


class Launcher:
    """Run ``nodes`` (default all) of ``plan``; :meth:`run` returns the exit code: 0 ok, 1 a node
    failed, 2 every failed node exited 2 (a configuration / user error, its line printed), 130 /
    143 stopped by SIGINT / SIGTERM. ``runs_runner``: ``command`` starts a node runner (it is
    started with SIGINT blocked; the default command does)."""

    def __init__(self, plan: Plan, nodes: list[PlannedNode] | None = None, *,
                 command: Callable[[PlannedNode], list[str]] | None = None, runs_runner: bool | None = None,
                 out: IO[str] | None = None, err: IO[str] | None = None,
                 ready_timeout: float = 120.0, grace_s: float = 5.0, term_s: float = 2.0):
        self.plan = plan
        self.children = [Child(n) for n in (plan.nodes if nodes is None else nodes)]
        self.command = command or self._runner_command
        self._preexec = _runner_child if (command is None if runs_runner is None else runs_runner) else _pdeathsig
        self.out, self.err = out or sys.stdout, err or sys.stderr
        self.ready_timeout, self.grace_s, self.term_s = ready_timeout, grace_s, term_s
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._signals = 0
        self._locks: list[int] = []
        self._claimed = False
        self._signum = 0
        self.stop_reason = ""

    def _runner_command(self, n: PlannedNode) -> list[str]:
        return [sys.executable, "-m", self.plan.kinds.entry, str(self.plan.pipeline.path), n.id,
                "--run-dir", str(self.plan.run_dir)]

    # ---- children ------------------------------------------------------------------------
    def _pump(self, c: Child, stream: IO[bytes], sink: IO[str]) -> None:
        prefix = f"[{c.node.id}] "
        for raw in iter(stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip("\r\n")
            with self._lock:
                try:
                    sink.write(prefix + line + "\n")
                    sink.flush()
                except (OSError, ValueError):  # our output is gone (a closed pipe): keep draining
                    pass
        stream.close()

    def _spawn(self, c: Child) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        c.proc = subprocess.Popen(self.command(c.node), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, env=env, process_group=0, preexec_fn=self._preexec)
        c.state, c.started_at, c.exit_code = "running", time.monotonic(), None
        c.threads = [threading.Thread(target=self._pump, args=(c, s, k), daemon=True)
                     for s, k in ((c.proc.stdout, self.out), (c.proc.stderr, self.err))]
        for t in c.threads:
            t.start()
        log.info("started %s (pid %d)", c.node.id, c.proc.pid)

    def _on_exit(self, c: Child, code: int) -> None:
        c.exit_code, c.proc = code, None
        for t in c.threads:
            t.join(timeout=1.0)
        n = c.node
        if time.monotonic() - c.started_at > STABLE_S:
            c.attempts = 0
        if code == 0:
            if n.restart != "always":
                c.state = "done"
                log.info("%s finished (exit 0)", n.id)
            else:  # a clean exit is no failure: restart soon, without counting an attempt
                c.attempts, c.state, c.restart_at = 0, "backoff", time.monotonic() + BACKOFF_BASE_S
                log.info("restarting %s (exit 0, restart = \"always\")", n.id)
            return
        if code == 2:
            c.state = "failed"
            log.error("%s failed with a configuration/user error (exit 2): not restarting", n.id)
            return
        if n.restart == "never" or c.attempts >= n.max_restarts:
            c.state = "failed"
            why = "restart = \"never\"" if n.restart == "never" else f"gave up after {c.attempts} restarts"
            log.error("%s failed for good (exit %d, %s)", n.id, code, why)
            return
        c.attempts += 1
        delay = backoff(c.attempts)
        c.state, c.restart_at = "backoff", time.monotonic() + delay
        log.warning("restarting %s (exit %d), attempt %d/%d in %.2f s", n.id, code, c.attempts,
                    n.max_restarts, delay)

    def _poll(self) -> None:
        now = time.monotonic()
        for c in self.children:
            if c.proc is not None and (code := c.proc.poll()) is not None:
                self._on_exit(c, code)
            if c.state == "backoff" and now >= c.restart_at and not self._stop.is_set():
                self._spawn(c)

    def _start(self) -> None:
        waves = sorted({c.node.level for c in self.children})
        with HeartbeatWatch(self.plan, [c.node for c in self.children]) as watch:
            for lvl in waves:
                wave = [c for c in self.children if c.node.level == lvl]
                for c in wave:
                    self._spawn(c)
                deadline = time.monotonic() + self.ready_timeout
                pending = {c.node.id for c in wave}
                while pending and time.monotonic() < deadline and not self._stop.is_set():
                    pending -= watch.ready(timeout=POLL_S)
                    self._poll()
                    pending -= {c.node.id for c in wave if c.state != "running"}
                if pending and not self._stop.is_set():
                    log.info("no ready heartbeat from %s after %.1f s: starting producers anyway",
                             ", ".join(sorted(pending)), self.ready_timeout)
                if self._stop.is_set() or any(c.state == "failed" for c in self.children):
                    return  # the main loop stops everything

    def _on_signal(self, signum: int, _frame: object) -> None:
        self._signals += 1
        self._signum = self._signum or signum
        self.request_stop(signal.Signals(signum).name)

    def request_stop(self, reason: str = "stop requested") -> None:
        self.stop_reason = self.stop_reason or reason
        self._stop.set()

    def stop(self) -> None:
        """SIGINT to every child (producers first) → wait → SIGTERM → wait → SIGKILL."""
        running = [c for c in reversed(self.children) if c.proc is not None]
        steps = ((signal.SIGINT, self.grace_s), (signal.SIGTERM, self.term_s), (signal.SIGKILL, 5.0))
        for k, (sig, wait_s) in enumerate(steps):
            alive = [c for c in running if c.proc.poll() is None]
            if not alive:
                break
            if k:
                log.warning("%s still running after %s: sending %s", ", ".join(c.node.id for c in alive),
                            steps[k - 1][0].name, sig.name)
            for c in alive:
                with contextlib.suppress(ProcessLookupError):
                    c.proc.send_signal(sig)
            deadline, signals = time.monotonic() + wait_s, self._signals
            while any(c.proc.poll() is None for c in alive) and time.monotonic() < deadline \
                    and self._signals == signals:  # another Ctrl-C: escalate at once
                time.sleep(POLL_S / 2)
        for c in running:
            c.exit_code = c.proc.wait()
            for t in c.threads:
                t.join(timeout=1.0)
            c.proc = None
            if c.state in ("running", "backoff"):
                c.state = "stopped"
        for c in self.children:
            if c.state in ("pending", "backoff"):
                c.state = "stopped"

    # ---- main loop -----------------------------------------------------------------------
    def claim(self) -> None:
        """Hold ``<run dir>/<node>.lock`` for every node this launcher runs: a second run of the
        same pipeline (or of another with the same name) would bind the same sockets and read the
        first one's data. ConfigError naming the holder when one is taken. :meth:`run` claims
        them if this was not called first (``streamer run`` does, before its device preflight). A
        file system without locks (some network mounts) is run without them, with a warning."""
        if self._claimed or not self.plan.run_dir.is_dir():
            return
        self._claimed = True
        for c in self.children:
            path = self.plan.run_dir / f"{c.node.id}.lock"
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    os.close(fd)
                    log.warning("run dir %s cannot lock files (%s): a second run of these nodes is not refused",
                                self.plan.run_dir, e.strerror or e)
                    return
                holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
                os.close(fd)
                self._release()
                raise ConfigError(f"node {c.node.id!r} of pipeline {self.plan.pipeline.name!r} is already running "
                                  f"(launcher pid {holder}, run dir {self.plan.run_dir})",
                                  "stop that run first, or give this one another name (the config's name) or "
                                  "--run-dir") from None
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            self._locks.append(fd)

    def _release(self) -> None:
        for fd in self._locks:
            os.close(fd)
        self._locks.clear()
        self._claimed = False

    def run(self, seconds: float | None = None, handle_signals: bool = True) -> int:
        self.claim()
        old = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                old[s] = signal.signal(s, self._on_signal)
        try:
            self._start()            # the waves: their warm-up does not count against ``seconds``
            end = time.monotonic() + seconds if seconds is not None else None
            while not self._stop.is_set():
                self._poll()
                if any(c.state == "failed" for c in self.children):
                    self.request_stop("a node failed for good")
                elif all(c.state == "done" for c in self.children):
                    self.request_stop("all nodes finished")
                elif end is not None and time.monotonic() >= end:
                    self.request_stop(f"--seconds {seconds:g} elapsed")
                else:
                    self._stop.wait(POLL_S)
            log.info("stopping: %s", self.stop_reason)
        finally:
            self.stop()
            self._release()
            for s, h in old.items():
                signal.signal(s, h)
        failed = [c for c in self.children if c.state == "failed"]
        if failed:
            log.error("failed: %s", ", ".join(c.node.id for c in failed))
            return 2 if all(c.exit_code == 2 for c in failed) else 1
        return 128 + self._signum if self._signum else 0

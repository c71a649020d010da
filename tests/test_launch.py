"""The launcher over real processes and sockets: restart after kill -9, Ctrl-C, --seconds,
failure for good; plus its process management with dummy child commands."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from nodes import KINDS
from streamer.config import load_pipeline
from streamer.io.recording import read_all
from streamer.runtime.launch import Launcher, backoff
from streamer.runtime.plan import validate

pytestmark = pytest.mark.slow   # real processes (-m "not slow" skips them)

STREAMER = [sys.executable, "-m", "streamer.cli"]

CHAIN = """
[pipeline]
name = "launch"
[[nodes]]
id = "tick"
kind = "ticker"
restart = "{tick_restart}"
max_restarts = {tick_max}
params = {{ count = {count}, rate_hz = {rate} }}
[[nodes]]
id = "pose"
kind = "relay"
inputs = {{ in = "tick/out" }}
[[nodes]]
id = "rec"
kind = "recorder"
params = {{ path = "rec.mcap", topics = ["tick/out", "pose/out"] }}
"""


class Launch:
    """`streamer run` as a child process; stdout/stderr lines collected with arrival times."""

    def __init__(self, tmp: Path, cfg_text: str, *args: str):
        self.cfg = tmp / "pipe.toml"
        self.cfg.write_text(cfg_text)
        self.lines: list[tuple[float, str]] = []
        self.proc = subprocess.Popen([*STREAMER, "run", str(self.cfg), "--run-dir", str(tmp / "run"), *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp)
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def wait_line(self, pattern: str, timeout: float = 10.0, after: float = 0.0) -> tuple[float, re.Match]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for t, line in list(self.lines):
                if t >= after and (m := re.search(pattern, line)):
                    return t, m
            time.sleep(0.02)
        raise AssertionError(f"no line matching {pattern!r} in:\n" + self.text())

    def text(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def finish(self, timeout: float = 15.0) -> int:
        try:
            rc = self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._t.join(2.0)
            self.proc.stdout.close()
        return rc


def count_topic(path: Path, topic: str) -> list[int]:
    msgs, _ = read_all(path)
    return [m.record.frame_index for m in msgs if m.topic == topic]


def test_kill_middle_node_restarts_and_data_flows_again(tmp_path):
    run = Launch(tmp_path, CHAIN.format(count=100_000, rate=100.0, tick_restart="on-failure", tick_max=5),
                 "--seconds", "40")
    try:
        _, m = run.wait_line(r"started pose \(pid (\d+)\)")
        pid = int(m.group(1))
        rec = tmp_path / "rec.mcap"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(count_topic(rec, "pose/out") if rec.exists() else []) < 50:
            time.sleep(0.1)
        before, _reader_before = read_all(rec)  # readable while being written
        assert len(before) >= 50
        t_kill = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        t_restart, m2 = run.wait_line(r"started pose \(pid (\d+)\)", after=t_kill)
        assert int(m2.group(1)) != pid
        assert t_restart - t_kill < 2.0, f"restart took {t_restart - t_kill:.2f} s"
        run.wait_line(r"restarting pose \(exit -9\), attempt 1/5")
        last = max(count_topic(rec, "pose/out"))
        deadline = time.monotonic() + 8
        while time.monotonic() < deadline and max(count_topic(rec, "pose/out")) < last + 20:
            time.sleep(0.1)
        flowing = time.monotonic() - t_kill
        assert max(count_topic(rec, "pose/out")) >= last + 20, "no data from the restarted relay"
        print(f"restart {t_restart - t_kill:.2f} s after kill -9, data again within {flowing:.2f} s")
        after, _ = read_all(rec)
        assert len(after) > len(before)
        assert all(a.topic == b.topic and a.record.equals(b.record) for a, b in zip(after, before))
        # now crash the recorder itself: nothing already recorded is lost, the restart writes rec-1
        _, m3 = run.wait_line(r"started rec \(pid (\d+)\)")
        snapshot, _ = read_all(rec)
        os.kill(int(m3.group(1)), signal.SIGKILL)
        run.wait_line(r"restarting rec \(exit -9\), attempt 1/5")
        rec1 = tmp_path / "rec-1.mcap"
        deadline = time.monotonic() + 8
        while time.monotonic() < deadline and len(count_topic(rec1, "pose/out") if rec1.exists() else []) < 10:
            time.sleep(0.1)
        assert len(count_topic(rec1, "pose/out")) >= 10
        killed, killed_reader = read_all(rec)
        assert killed_reader.truncated and len(killed) >= len(snapshot)
        assert all(a.record.equals(b.record) for a, b in zip(killed, snapshot))
        run.proc.send_signal(signal.SIGINT)  # Ctrl-C
        assert run.finish() == 130, run.text()          # stopped by Ctrl-C, as any command
        text = run.text()                               # the user sees where each recording went
        assert re.search(r"\[rec\] .*recording \d topics to \S*rec\.mcap", text), text
        assert re.search(r"\[rec\] .*wrote \S*rec-1\.mcap \(\d+ messages\)", text), text
    finally:
        if run.proc.poll() is None:
            run.finish(0.1)
    _final, reader = read_all(tmp_path / "rec-1.mcap")
    assert not reader.truncated and "pipeline.toml" in reader.attachments  # closed on SIGINT
    assert "Traceback" not in run.text()


def test_seconds_stops_everything(tmp_path):
    run = Launch(tmp_path, CHAIN.format(count=100_000, rate=50.0, tick_restart="on-failure", tick_max=5),
                 "--seconds", "3")  # counted once the start-up waves are ready (they took > 6 s under load)
    assert run.finish(timeout=60) == 0, run.text()
    run.wait_line(r"stopping: --seconds 3 elapsed", timeout=0.1)
    assert len(count_topic(tmp_path / "rec.mcap", "pose/out")) > 0


def test_finishes_by_itself_when_sources_are_done(tmp_path):
    run = Launch(tmp_path, CHAIN.format(count=300, rate=0.0, tick_restart="on-failure", tick_max=5))
    assert run.finish(timeout=18) == 0, run.text()
    run.wait_line("stopping: all nodes finished", timeout=0.1)
    assert count_topic(tmp_path / "rec.mcap", "pose/out") == list(range(300))  # nothing lost
    assert all(re.match(r"^(\[(tick|pose|rec)\] |INFO |WARNING |pipeline |\d+ nodes|  )", line)
               for line in run.text().splitlines()), run.text()


def test_node_failing_for_good_is_nonzero(tmp_path):
    run = Launch(tmp_path, CHAIN.format(count=100_000, rate=50.0, tick_restart="never", tick_max=0),
                 "--seconds", "15")
    _, m = run.wait_line(r"started tick \(pid (\d+)\)")
    time.sleep(0.5)
    os.kill(int(m.group(1)), signal.SIGKILL)
    assert run.finish() == 1, run.text()
    run.wait_line(r"tick failed for good \(exit -9", timeout=0.1)


# ---- process management alone (dummy children, no sockets) ---------------------------------
def dummy_plan(tmp_path, restart="on-failure", max_restarts=2):
    cfg = tmp_path / "p.toml"
    cfg.write_text(CHAIN.format(count=1, rate=0.0, tick_restart=restart, tick_max=max_restarts))
    return validate(load_pipeline(cfg), kinds=KINDS)


class Lines:
    def __init__(self):
        self.buf: list[str] = []

    def write(self, s):
        self.buf.append(s)

    def flush(self):
        pass


def test_backoff_grows_and_caps():
    assert [backoff(a) for a in (1, 2, 3, 4)] == [0.25, 0.5, 1.0, 2.0]
    assert backoff(20) == 8.0


def test_crash_loop_gives_up_after_max_restarts(tmp_path, caplog):
    plan = dummy_plan(tmp_path, max_restarts=2)
    out = Lines()

    def cmd(n):
        code = "import sys; print('hello'); sys.exit(3)" if n.id == "tick" else "import time; time.sleep(30)"
        return [sys.executable, "-c", code]

    with caplog.at_level("INFO", logger="streamer.launch"):
        rc = Launcher(plan, command=cmd, out=out, err=out, ready_timeout=0.2, grace_s=2).run(handle_signals=False)
    assert rc == 1
    msgs = [r.getMessage() for r in caplog.records]
    assert [m for m in msgs if m.startswith("restarting")] == [
        "restarting tick (exit 3), attempt 1/2 in 0.25 s", "restarting tick (exit 3), attempt 2/2 in 0.50 s"]
    assert any("tick failed for good (exit 3, gave up after 2 restarts)" in m for m in msgs)
    assert "".join(out.buf).count("[tick] hello\n") == 3


def test_exit_2_is_not_restarted_and_stop_escalates(tmp_path, caplog):
    plan = dummy_plan(tmp_path)
    ignore_int = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); time.sleep(30)"

    def cmd(n):
        return [sys.executable, "-c", "import sys; sys.exit(2)" if n.id == "tick" else ignore_int]

    launcher = Launcher(plan, command=cmd, out=Lines(), err=Lines(), ready_timeout=0.2, grace_s=0.5, term_s=0.5)
    t0 = time.monotonic()
    with caplog.at_level("INFO", logger="streamer.launch"):
        assert launcher.run(handle_signals=False) == 2     # a user error, its line printed: 2, as the CLI
    msgs = [r.getMessage() for r in caplog.records]
    assert not any(m.startswith("restarting") for m in msgs)
    assert any("sending SIGTERM" in m for m in msgs)  # SIGINT ignored → escalated
    assert all(c.proc is None for c in launcher.children)
    assert time.monotonic() - t0 < 10


def test_only_and_host_select_the_local_nodes(tmp_path):
    from streamer.commands.run import local_nodes
    from streamer.errors import ConfigError
    text = CHAIN.format(count=1, rate=0.0, tick_restart="on-failure", tick_max=1).replace(
        'id = "tick"\n', 'id = "tick"\nhost = "camerabox"\nendpoint = "tcp://*:47311"\n')
    text = '[pipeline.security]\ncurve_secret_key_file = "k/server.key_secret"\ncurve_allow_any = true\n' + text
    import zmq.auth
    (tmp_path / "k").mkdir()
    zmq.auth.create_certificates(tmp_path / "k", "server")
    cfg = tmp_path / "p.toml"
    cfg.write_text(text)
    plan = validate(load_pipeline(cfg), kinds=KINDS)
    assert [n.id for n in local_nodes(plan)] == ["rec", "pose"]  # tick runs on camerabox
    assert [n.id for n in local_nodes(plan, host="camerabox")] == ["rec", "pose", "tick"]
    assert [n.id for n in local_nodes(plan, only="tick,pose", host="camerabox")] == ["pose", "tick"]
    with pytest.raises(ConfigError, match="--only: no node 'nope'"):
        local_nodes(plan, only="nope")
    with pytest.raises(ConfigError, match=r"no node of p\.toml to start on this machine"):
        local_nodes(plan, only="tick")


FAKE_NODE = r"""
import sys, time, zmq
from streamer.codec import encode_message
from streamer.messages import Heartbeat
node, endpoint, delay = sys.argv[1], sys.argv[2], float(sys.argv[3])
ctx = zmq.Context()
s = ctx.socket(zmq.XPUB)
s.bind(endpoint)
t_ready = time.time() + delay
print("up", flush=True)
said = False
for i in range(400):
    state = "ready" if time.time() >= t_ready else "starting"
    if state == "ready" and not said:
        said = print(f"ready {time.time():.3f}", flush=True) or True
    s.send_multipart(encode_message(f"{node}/heartbeat", Heartbeat(stamp_ns=0, node=node, state=state, pid=0, stats={}), i))
    time.sleep(0.02)
"""


def test_producers_start_after_their_consumers_are_ready(tmp_path, caplog):
    plan = dummy_plan(tmp_path)
    (tmp_path / "run").mkdir(exist_ok=True)
    plan.run_dir = tmp_path / "run"
    eps = {n.id: f"ipc://{tmp_path / 'run' / (n.id + '.sock')}" for n in plan.nodes}
    for n in plan.nodes:
        n.endpoint = eps[n.id]
    out = Lines()

    def cmd(n):
        return [sys.executable, "-c", FAKE_NODE, n.id, eps[n.id], "1.0" if n.id == "rec" else "0.2"]

    launcher = Launcher(plan, command=cmd, out=out, err=out, ready_timeout=8, grace_s=2)
    with caplog.at_level("INFO", logger="streamer.launch"):
        def stop_when_all_started():
            while not all(c.state == "running" for c in launcher.children):
                time.sleep(0.05)
            launcher.request_stop()
        threading.Thread(target=stop_when_all_started, daemon=True).start()
        assert launcher.run(handle_signals=False) == 0
    started = {r.getMessage().split()[1]: r.created for r in caplog.records if r.getMessage().startswith("started")}
    first_ready = min(float(line.split()[2]) for line in "".join(out.buf).splitlines() if line.startswith("[rec] ready"))
    assert started["rec"] < first_ready <= started["pose"] < started["tick"]
    assert started["pose"] - started["rec"] >= 1.0  # waited for rec's warm-up, not the 8 s timeout
    assert started["pose"] - started["rec"] < 5.0


def test_restart_always_reruns_clean_exits(tmp_path, caplog):
    plan = dummy_plan(tmp_path, restart="always", max_restarts=0)
    out = Lines()

    def cmd(n):
        return [sys.executable, "-c", "print('run')" if n.id == "tick" else "import time; time.sleep(30)"]

    launcher = Launcher(plan, command=cmd, out=out, err=out, ready_timeout=0.1, grace_s=2)
    with caplog.at_level("INFO", logger="streamer.launch"):
        threading.Timer(2.5, launcher.request_stop).start()
        assert launcher.run(handle_signals=False) == 0
    assert "".join(out.buf).count("[tick] run\n") >= 2  # max_restarts does not limit clean exits
    assert not any(r.levelname == "ERROR" for r in caplog.records)


def test_a_second_run_of_the_same_nodes_is_refused_before_starting_anything(tmp_path):
    """Two runs of one pipeline name shared the run directory's sockets: the second read the
    first one's camera. Now the second launcher refuses in one line, and starts no process."""
    from streamer.errors import ConfigError
    from streamer.runtime import transport
    plan = dummy_plan(tmp_path)
    transport.secure_run_dir(plan.run_dir)
    started = []

    def sleeper(n):
        started.append(n.id)
        return [sys.executable, "-c", "import time; time.sleep(30)"]

    first = Launcher(plan, command=sleeper, out=Lines(), err=Lines(), ready_timeout=0.1, grace_s=1, term_s=0.5)
    t = threading.Thread(target=first.run, kwargs={"handle_signals": False})
    t.start()
    try:
        deadline = time.monotonic() + 20
        while len(started) < len(plan.nodes) and time.monotonic() < deadline:
            time.sleep(0.05)
        n_first = len(started)
        second = Launcher(plan, command=sleeper, out=Lines(), err=Lines(), ready_timeout=0.1)
        with pytest.raises(ConfigError, match=r"node '\w+' of pipeline '\w+' is already running \(launcher pid "
                                              rf"{os.getpid()}") as e:
            second.run(handle_signals=False)
        assert "--run-dir" in e.value.remedy and len(started) == n_first
        assert second._locks == []
    finally:
        first.request_stop("test over")
        t.join(30)
    # the first run's locks are gone with it: the same nodes start again
    again = Launcher(plan, command=lambda n: [sys.executable, "-c", "pass"], out=Lines(), err=Lines(),
                     ready_timeout=0.1)
    assert again.run(handle_signals=False) == 0


def test_a_run_dir_that_cannot_lock_runs_without_locks(tmp_path, monkeypatch, caplog):
    """flock unsupported (some network mounts, e.g. a --run-dir shared by hosts): not taken for
    "already running" — the run goes on, with one warning."""
    import errno
    import fcntl

    from streamer.runtime import transport

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")
    plan = dummy_plan(tmp_path)
    transport.secure_run_dir(plan.run_dir)
    monkeypatch.setattr(fcntl, "flock", no_locks)
    with caplog.at_level("WARNING", logger="streamer.launch"):
        rc = Launcher(plan, command=lambda n: [sys.executable, "-c", "pass"], out=Lines(), err=Lines(),
                      ready_timeout=0.1).run(handle_signals=False)
    assert rc == 0 and "cannot lock files (No locks available)" in caplog.text


def test_ctrl_c_while_a_child_is_still_importing_stops_it_quietly(tmp_path):
    cfg = tmp_path / "p.toml"
    cfg.write_text(CHAIN.format(count=1, rate=0.0, tick_restart="never", tick_max=0))
    plan = validate(load_pipeline(cfg), tmp_path / "run", kinds=KINDS)
    slow_import = ("import runpy, time; time.sleep(1.5); "        # an import as slow as numba's on a busy machine
                   "runpy.run_module('nodes', run_name='__main__', alter_sys=True)")

    def cmd(n):
        return [sys.executable, "-c", slow_import, str(cfg), n.id, "--run-dir", str(plan.run_dir)]

    out = Lines()
    launcher = Launcher(plan, [plan.node("rec")], command=cmd, runs_runner=True, out=out, err=out,
                        ready_timeout=10, grace_s=60)   # a SIGTERM only if the SIGINT was lost
    threading.Timer(0.5, launcher.request_stop, ("SIGINT",)).start()     # Ctrl-C during the import
    assert launcher.run(handle_signals=False) == 0
    text = "".join(out.buf)
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    # the runner stopped it, on that SIGINT: the grace period's SIGTERM would be 143 (no wall-clock
    # bound: on two busy cores the child's start alone can take longer than any bound chosen here)
    assert launcher.children[0].exit_code == 130

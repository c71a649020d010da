"""Endpoints, loopback detection, CurveZMQ (real processes), and `streamer echo`."""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zmq
import zmq.auth
from runtime_helpers import REPO, HeartbeatLog, Nodes, short_run_dir, write_pipeline

from streamer import subscribe
from streamer.config import load_pipeline
from streamer.errors import ConfigError
from streamer.runtime import transport


def _pipeline(tmp_path: Path, name: str = "t", **settings) -> object:
    cfg = write_pipeline(tmp_path / "p.toml", name, [
        {"id": "a", "kind": "ticker"},
        {"id": "b", "kind": "relay", "inputs": {"in": "a/out"}, "endpoint": "tcp://127.0.0.1:6001"},
        {"id": "c", "kind": "relay", "inputs": {"in": "b/out"}},
    ], **settings)
    return load_pipeline(cfg)


def test_resolve_endpoints_ipc_tcp_and_explicit(tmp_path):
    pl = _pipeline(tmp_path)
    eps = transport.resolve_endpoints(pl, "/tmp/x")
    assert eps == {"a": "ipc:///tmp/x/a.sock", "b": "tcp://127.0.0.1:6001", "c": "ipc:///tmp/x/c.sock"}
    pl = _pipeline(tmp_path, transport="tcp", base_port=50000)
    eps = transport.resolve_endpoints(pl, "/tmp/x")
    assert eps == {"a": "tcp://127.0.0.1:50000", "b": "tcp://127.0.0.1:6001", "c": "tcp://127.0.0.1:50002"}
    with pytest.raises(ConfigError, match="transport"):
        transport.resolve_endpoints(_pipeline(tmp_path, transport="udp"), "/tmp/x")


def test_run_dir_and_ipc_path_length(tmp_path):
    pl = _pipeline(tmp_path, name="demo")
    import os
    assert transport.default_run_dir(pl) == Path(f"/tmp/streamer-{os.getuid()}/demo")
    with pytest.raises(ConfigError, match="100 characters"):
        transport.resolve_endpoints(pl, "/tmp/" + "d" * 95)
    with pytest.raises(ConfigError, match="too long"):
        transport.default_run_dir(_pipeline(tmp_path, name="n" * 90))


@pytest.mark.parametrize("ep,loop", [
    ("ipc:///tmp/a.sock", True), ("inproc://x", True), ("tcp://127.0.0.1:5", True),
    ("tcp://127.3.4.5:5", True), ("tcp://localhost:5", True), ("tcp://[::1]:5", True),
    ("tcp://*:5", False), ("tcp://0.0.0.0:5", False), ("tcp://192.168.1.4:5", False),
    ("tcp://rig.local:5", False), ("tcp://[::]:5", False)])
def test_is_loopback(ep, loop):
    assert transport.is_loopback(ep) is loop


def test_connect_endpoint_replaces_wildcards_with_the_host(tmp_path):
    pl = _pipeline(tmp_path)
    n = pl.node("a")
    assert transport.connect_endpoint(n, "tcp://*:7000") == "tcp://127.0.0.1:7000"
    n.host = "rig2"
    assert transport.connect_endpoint(n, "tcp://0.0.0.0:7000") == "tcp://rig2:7000"
    assert transport.connect_endpoint(n, "tcp://10.0.0.2:7000") == "tcp://10.0.0.2:7000"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _keys(d: Path) -> dict[str, Path]:
    d.mkdir()
    out = {}
    for name in ("server", "client", "intruder"):
        pub, sec = zmq.auth.create_certificates(d, name)
        out[name], out[name + "_secret"] = Path(pub), Path(sec)
    (d / "authorized").mkdir()
    shutil.copy(out["client"], d / "authorized")
    return out


def test_security_settings_validation(tmp_path):
    keys = _keys(tmp_path / "keys")
    assert transport.security_settings(_pipeline(tmp_path)) is None
    pl = _pipeline(tmp_path, security={"curve_secret_key_file": str(keys["server"])})
    with pytest.raises(ConfigError, match="no secret key"):
        transport.security_settings(pl)
    pl = _pipeline(tmp_path, security={"curve_secret_key_file": str(keys["server_secret"])})
    with pytest.raises(ConfigError, match="curve_authorized_dir"):
        transport.security_settings(pl)
    pl = _pipeline(tmp_path, security={"curve_secret_key_file": "keys/server.key_secret",
                                       "curve_authorized_dir": "keys/authorized",
                                       "curve_client_secret_key_file": "keys/client.key_secret"})
    cs = transport.security_settings(pl)
    assert cs.server_public == zmq.auth.load_certificate(keys["server"])[0]
    assert cs.client_secret == zmq.auth.load_certificate(keys["client_secret"])[1]


@pytest.mark.slow
def test_curve_only_authorised_clients_receive(tmp_path):
    keys = _keys(tmp_path / "keys")
    run_dir = short_run_dir()
    port = _free_port()
    cfg = write_pipeline(run_dir / "p.toml", "curve", [
        {"id": "src", "kind": "ticker", "params": {"count": 10**6, "rate_hz": 200},
         "endpoint": f"tcp://0.0.0.0:{port}"},
        {"id": "r", "kind": "relay", "inputs": {"in": "src/out"}},     # connects over CURVE
    ], done_linger_s=0.3, security={
        "curve_secret_key_file": str(keys["server_secret"]),
        "curve_authorized_dir": str(tmp_path / "keys" / "authorized"),
        "curve_client_secret_key_file": str(keys["client_secret"])})
    ep = f"tcp://127.0.0.1:{port}"
    ctx = zmq.Context()
    plain = ctx.socket(zmq.SUB)
    plain.setsockopt(zmq.SUBSCRIBE, b"")
    plain.connect(ep)
    try:
        with Nodes(cfg, run_dir) as ns:
            ns.start("r")
            ns.start("src")
            hb = HeartbeatLog(cfg, run_dir, ["r"])   # r binds ipc (loopback): no keys needed
            hb.wait_state("r", "running", 10)
            isub = subscribe("src/out", endpoint=ep, timeout_s=1.5, curve_server_public=keys["server"],
                             curve_client_secret=keys["intruder_secret"])
            intruder = list(isub)
            assert isub.stats["refused_src"] >= 1, isub.stats   # refused, and told so (not silence)
            good = []
            for _t, _h, rec in subscribe("src/out", endpoint=ep, timeout_s=5, curve_server_public=keys["server"],
                                         curve_client_secret=keys["client_secret"]):
                good.append(rec.frame_index)
                if len(good) == 5:
                    break
            assert not plain.poll(100), "a client without keys received data"
            time.sleep(0.6)
            r_stats = hb.latest["r"].stats
            hb.close()
            ns["src"].signal(signal.SIGINT)
            ns["r"].signal(signal.SIGINT)
            assert ns.wait_all(10) == {"r": 130, "src": 130}
    finally:
        plain.close(0)
        ctx.term()
    assert intruder == []
    assert len(good) == 5 and good == sorted(good)
    assert r_stats.get("recv_in", 0) > 0   # the in-pipeline consumer is authorised


ECHO_MAIN = ("import argparse, sys; from streamer.commands import echo; p = argparse.ArgumentParser(); "
             "echo.add_arguments(p); sys.exit(echo.run(p.parse_args()))")


@pytest.mark.slow
def test_echo_prints_json_lines(tmp_path):
    run_dir = short_run_dir()
    cfg = write_pipeline(run_dir / "p.toml", "echo", [
        {"id": "src", "kind": "ticker", "params": {"count": 200000, "rate_hz": 500}}], done_linger_s=0.3)
    with Nodes(cfg, run_dir) as ns:
        # the echo command module exactly as `streamer echo` runs it (without importing every
        # other sub-command, which makes the full CLI slow to start)
        echo = subprocess.Popen([sys.executable, "-c", ECHO_MAIN, "src/out",
                                 "--config", str(cfg), "--run-dir", str(run_dir), "--count", "3"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
        ns.start("src")
        out, err = echo.communicate(timeout=12)
        ns["src"].signal(signal.SIGINT)
        ns.wait_all(5)
    assert echo.returncode == 0, err
    lines = [json.loads(x) for x in out.decode().splitlines()]
    assert len(lines) == 3
    assert all(x["topic"] == "src/out" and x["type"] == "Joints3D" for x in lines)
    assert [x["seq"] for x in lines] == list(range(lines[0]["seq"], lines[0]["seq"] + 3))
    assert lines[0]["joints"][1][2] == pytest.approx(lines[0]["frame_index"] % 100000 + 0.012, abs=1e-4)


# issue 10 case 8: the ipc run directory is not trusted blindly
def _foreign_dir(d: Path) -> Path:
    """A directory owned by another user (needs root, as in CI here)."""
    if os.geteuid() != 0:
        pytest.skip("making a directory of another user needs root")
    d.mkdir(mode=0o700)
    os.chown(d, 12345, 12345)
    return d


def test_run_dir_owned_by_another_user_or_open_to_others_is_refused(tmp_path):
    from streamer.errors import TransportError
    mine = tmp_path / "mine"
    assert transport.secure_run_dir(mine) == mine and (mine.stat().st_mode & 0o777) == 0o700
    theirs = _foreign_dir(tmp_path / "theirs")
    with pytest.raises(TransportError, match="belongs to uid 12345"):
        transport.secure_run_dir(theirs)
    with pytest.raises(TransportError, match="belongs to uid 12345"):
        transport.secure_run_dir(theirs, create=False)
    open_dir = tmp_path / "open"
    open_dir.mkdir()
    open_dir.chmod(0o777)
    with pytest.raises(TransportError, match="mode 0777") as ei:
        transport.secure_run_dir(open_dir)
    assert "chmod 700" in ei.value.remedy
    link = tmp_path / "link"
    link.symlink_to(mine)
    with pytest.raises(TransportError, match="not a directory"):
        transport.secure_run_dir(link)
    readable = tmp_path / "readable"
    readable.mkdir(mode=0o755)
    readable.chmod(0o755)
    transport.secure_run_dir(readable, create=False)        # only checked: not writable by others
    assert (readable.stat().st_mode & 0o777) == 0o755
    transport.secure_run_dir(readable)                      # ours: closed
    assert (readable.stat().st_mode & 0o777) == 0o700
    transport.secure_run_dir(tmp_path / "absent", create=False)   # nothing there yet: nothing to trust


def test_plan_and_run_refuse_a_foreign_run_dir(tmp_path):
    cfg = tmp_path / "p.toml"
    cfg.write_text('[pipeline]\nname = "x"\n[[nodes]]\nid = "a"\nkind = "ticker"\nparams = { count = 1 }\n')
    bad = _foreign_dir(tmp_path / "run")
    for cmd in ("plan", "run"):
        r = subprocess.run([sys.executable, "-m", "streamer.cli", cmd, str(cfg), "--run-dir", str(bad)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (cmd, r.stdout, r.stderr)
        assert r.stderr.startswith("error: ") and "belongs to uid 12345" in r.stderr and "Traceback" not in r.stderr
        assert not list(bad.iterdir())

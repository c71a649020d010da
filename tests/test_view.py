"""The live view without a browser: projections, page payloads, the web server's flow control
and security, the node in a plan and over real processes (a Python websocket client stands in
for the page)."""
from __future__ import annotations

import contextlib
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from nodes import KINDS
from nodes.view import View
from streamer.config import load_pipeline
from streamer.errors import ConfigError
from streamer.io.recording import RecordingWriter
from streamer.messages import ActionLabel, FrameSet, Heartbeat, Joints3D, LimbSegment, TruthUnit
from streamer.runtime.node import NodeContext
from streamer.runtime.plan import validate
from streamer.skeleton import JOINT_INDEX, N_JOINTS
from streamer.view.scene import Scene, facing, project
from streamer.view.server import ViewServer
from streamer.view.state import ViewState
from streamer.view.web import bind

J = JOINT_INDEX
NOW = time.time_ns()


def figure(yaw_deg: float = 0.0, at=(0.0, 0.0)) -> np.ndarray:
    """A standing figure facing +y (its left = -x) with the left hand reaching forward, turned by
    ``yaw_deg`` about z and moved to ``at``."""
    p = np.zeros((N_JOINTS, 3))
    pts = {"pelvis": (0, 0, 1.0), "chest": (0, 0, 1.3), "neck": (0, 0, 1.5), "head": (0, 0, 1.7),
           "l_shoulder": (-0.2, 0, 1.45), "l_elbow": (-0.2, 0.3, 1.45), "l_hand": (-0.2, 0.6, 1.45),
           "r_shoulder": (0.2, 0, 1.45), "r_elbow": (0.25, 0, 1.2), "r_hand": (0.25, 0, 0.95),
           "l_hip": (-0.1, 0, 0.95), "l_knee": (-0.1, 0, 0.5), "l_foot": (-0.1, 0, 0.05),
           "r_hip": (0.1, 0, 0.95), "r_knee": (0.1, 0, 0.5), "r_foot": (0.1, 0, 0.05)}
    for k, v in pts.items():
        p[J[k]] = v
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return p @ R.T + np.array([at[0], at[1], 0.0])


def joints_rec(p: np.ndarray, k: int = 0, stamp: int = NOW, valid=None) -> Joints3D:
    v = np.ones(N_JOINTS, bool) if valid is None else valid
    return Joints3D(stamp_ns=stamp, frame_index=k, joints=p.astype(np.float32), valid=v,
                    flags=np.zeros(N_JOINTS, np.uint8), reproj_px=np.zeros(N_JOINTS, np.float32))


# ---- scene ------------------------------------------------------------------------------------
def test_front_shows_the_performers_left_on_the_right_and_side_shows_forward():
    p = figure()
    left = facing(p, np.ones(N_JOINTS, bool))
    np.testing.assert_allclose(left, [-1, 0], atol=1e-12)
    front, side = project(p, left, np.zeros(2))
    assert front[J["l_shoulder"], 0] > 0 > front[J["r_shoulder"], 0]
    assert side[J["l_hand"], 0] == pytest.approx(0.6)           # reaching forward = to the right
    np.testing.assert_allclose(front[:, 1], p[:, 2])             # up is world z


@pytest.mark.parametrize("yaw", [0.0, 37.0, 135.0, -90.0, 180.0])
def test_pictures_do_not_depend_on_where_the_performer_faces_or_stands(yaw):
    ref = Scene(alpha=1.0).update(figure(), np.ones(N_JOINTS, bool))
    got = Scene(alpha=1.0).update(figure(yaw, at=(2.0, -1.5)), np.ones(N_JOINTS, bool))
    np.testing.assert_allclose(got.front, ref.front, atol=1e-9)
    np.testing.assert_allclose(got.side, ref.side, atol=1e-9)


def test_heading_is_smoothed_and_unknown_joints_are_not_drawn():
    sc = Scene(alpha=0.1)
    ok = np.ones(N_JOINTS, bool)
    sc.update(figure(0.0), ok)
    sc.update(figure(90.0), ok)                # a sudden turn moves the view a tenth of the way
    want = np.array([-0.9, -0.1]) / np.hypot(0.9, 0.1)   # 0.9 (-1, 0) + 0.1 (0, -1), normalised
    np.testing.assert_allclose(sc.left, want, atol=1e-9)
    ok[J["l_hand"]] = False
    pic = sc.update(figure(90.0), ok)
    assert np.isnan(pic.front[J["l_hand"]]).all() and np.isfinite(pic.front[J["r_hand"]]).all()
    torso_gone = ok.copy()
    torso_gone[[J["l_hip"], J["r_hip"], J["l_shoulder"], J["r_shoulder"]]] = False
    before = sc.left.copy()
    sc.update(figure(45.0), torso_gone)        # no torso: heading kept, no crash
    np.testing.assert_allclose(sc.left, before)


def test_box_grows_to_hold_a_raised_hand_and_relaxes_slowly():
    sc = Scene(alpha=0.5)
    p = figure()
    p[J["r_hand"]] = (0.25, 0, 2.6)
    box = sc.update(p, np.ones(N_JOINTS, bool)).box
    assert box[3] >= 2.7 and box[2] < 0
    for _ in range(30):
        box = sc.update(figure(), np.ones(N_JOINTS, bool)).box
    assert box[3] == pytest.approx(2.1, abs=0.01)


# ---- page payloads ----------------------------------------------------------------------------
def label(final: bool, unit: int = 0, stamp: int = NOW, name: str = "kick") -> ActionLabel:
    return ActionLabel(stamp_ns=stamp, unit_index=unit, start_frame=0, end_frame=30, start_ns=stamp - 10**9,
                       end_ns=stamp, label=name, final=final, classes=("kick", "punch"),
                       posterior=np.array([0.9, 0.1]), log_likelihood=np.array([-1.0, -3.0]))


def test_state_is_strict_json_with_stamps_as_strings_and_live_latency():
    st = ViewState()
    p = figure()
    p[J["l_hand"]] = np.nan
    st.update_joints(joints_rec(p, stamp=NOW), NOW + 25_000_000)
    s = st.state(NOW + 30_000_000)
    text = json.dumps(s, allow_nan=False)                    # the page's JSON.parse takes no NaN
    sk = json.loads(text)["skeleton"]
    assert sk["stamp"] == str(NOW) and sk["lat_ms"] == pytest.approx(25.0)
    assert sk["front"][J["l_hand"]] == [None, None]


def test_replayed_stamps_measure_latency_from_the_replayed_frames_or_not_at_all():
    st = ViewState(frames_hz=0)
    old = NOW - 3600 * 10**9                                   # a recording made an hour ago
    st.update_joints(joints_rec(figure(), stamp=old), NOW)
    assert st.skeleton["lat_ms"] is None                       # unknown, not a fake number
    fs = FrameSet(stamp_ns=old + 10**9, frame_index=30, cameras=("a",), encoding="jpeg", images=(b"",),
                  stamps_ns=np.zeros(1, np.int64), sizes=np.array([[4, 4]], np.int32))
    st.update_frames(fs, NOW + 10**9)                          # the replayer published frame 30 now + 1 s
    st.update_joints(joints_rec(figure(), 30, stamp=old + 10**9), NOW + 10**9 + 40_000_000)
    assert st.skeleton["lat_ms"] == pytest.approx(40.0)
    assert st.state(NOW)["replay"]


def test_events_finals_and_segments_and_a_reset_when_time_goes_back():
    st = ViewState()
    assert st.update_label(label(False), NOW) == []            # provisional: state only
    assert st.label["label"] == "kick" and not st.label["final"]
    ev = st.update_label(label(True, 0), NOW)
    assert [e["k"] for e in ev] == ["label"] and ev[0]["label"] == "kick" and ev[0]["p"] == 0.9
    seg = LimbSegment(stamp_ns=NOW, limb="left_leg", seg_index=3, start_frame=0, end_frame=9, start_ns=NOW - 10**8,
                      end_ns=NOW, primitive=4, residual=0.0, plane=np.zeros(4, np.float32),
                      features=np.zeros(4, np.float32), descriptor=np.zeros(0, np.float32), provisional=True)
    (e,) = st.update_segment(seg, NOW)
    assert (e["limb"], e["i"], e["prim"], e["prov"]) == (2, 3, 4, True)
    assert st.update_segment(seg.replace(limb="tail"), NOW) == []
    ev = st.update_joints(joints_rec(figure(), stamp=NOW - 5 * 10**9), NOW)
    assert ev == [{"k": "reset"}] and st.label is None


def test_node_states_from_heartbeats_turn_silent():
    st = ViewState(nodes=["pose", "camera"])
    assert st.state(NOW)["nodes"]["camera"]["state"] == "not seen yet"
    st.update_heartbeat(Heartbeat(stamp_ns=NOW, node="pose", state="running", pid=7,
                                  stats={"dropped_frames": 3, "superseded_frames": 2, "bad_frames": 1,
                                         "recv_frames": 100}), NOW)
    n = st.state(NOW + 10**9)["nodes"]["pose"]
    assert (n["state"], n["dropped"], n["errors"], n["silent"]) == ("running", 5, 1, False)
    assert st.state(NOW + 4 * 10**9)["nodes"]["pose"]["silent"]


def test_pictures_at_a_reduced_rate_and_gray8_encoded_for_the_browser():
    st = ViewState(frames_hz=2.0)
    img = (np.arange(12 * 8) % 255).astype(np.uint8).tobytes()
    fs = FrameSet(stamp_ns=NOW, frame_index=0, cameras=("a", "b"), encoding="gray8", images=(img, b""),
                  stamps_ns=np.zeros(2, np.int64), sizes=np.array([[12, 8], [12, 8]], np.int32))
    out = st.update_frames(fs, NOW)
    assert [c["name"] for c in out["cams"]] == ["a"] and out["blobs"][0][:2] == b"\xff\xd8"   # JPEG
    assert st.update_frames(fs, NOW + 100_000_000) is None                                  # < 0.5 s later
    assert st.update_frames(fs, NOW + 600_000_000) is not None


# ---- the server -------------------------------------------------------------------------------
@pytest.fixture
def server():
    srv = ViewServer(bind("127.0.0.1", 0), window=2)
    srv.start()
    yield srv
    srv.stop()


def _ws(srv, **kw):
    return connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=10, **kw)


def _until(ws, kind, pred=lambda m: True):
    """The next message of ``kind`` that satisfies ``pred`` (states sent before an input was
    handled may still be on the way)."""
    while True:
        m = json.loads(ws.recv(timeout=10))
        if m["t"] == kind and pred(m):
            return m


def _wait(pred, what):
    deadline = time.monotonic() + 10
    while not pred():
        assert time.monotonic() < deadline, what
        time.sleep(0.01)


def test_serves_the_shipped_page_with_a_strict_content_policy(server):
    with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/", timeout=10) as r:
        body, csp = r.read().decode(), r.headers["Content-Security-Policy"]
    assert "view.js" in body and "default-src 'self'" in csp and "http" not in csp
    for name in ("view.js", "view.css"):
        with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/{name}", timeout=10) as r:
            assert r.status == 200 and len(r.read()) > 500
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(f"http://127.0.0.1:{server.port}/../../etc/passwd", timeout=10)
    e.value.close()
    assert e.value.code == 404


def test_a_page_that_does_not_draw_gets_no_backlog_only_the_newest_state(server):
    with _ws(server) as ws:
        hello = _until(ws, "hello")
        assert hello["skeleton"]["joints"][0] == "pelvis"
        got = []
        for k in range(2):                                         # the window: 2 unacknowledged
            server.publish_state({"t": "state", "k": k})
            got.append(_until(ws, "state")["k"])
        for k in range(2, 50):
            server.publish_state({"t": "state", "k": k})
        _wait(lambda: server.seq == 50, "states not taken by the server")
        with pytest.raises(TimeoutError):
            ws.recv(timeout=0.3)                                   # nothing more until the page draws
        ws.send(json.dumps({"t": "ack", "seq": 1, "recv_ms": 0.0, "drawn_ms": 5.0}))
        newest = _until(ws, "state")
        assert got == [0, 1] and newest["k"] == 49 and newest["seq"] == 50
    assert server.stats["states_skipped"] == 47 and server.stats["states_drawn"] == 1


def test_timeline_events_are_never_skipped_and_new_pages_get_the_history(server):
    with _ws(server) as ws:
        _until(ws, "hello")
        server.publish_events([{"k": "label", "i": i, "t0": i / 10, "t1": i / 10 + 0.1, "label": "kick"}
                               for i in range(300)])
        seen = []
        while len(seen) < 300:
            seen += [e["i"] for e in _until(ws, "events")["events"]]
        assert seen == list(range(300))
    server.publish_events([{"k": "seg", "limb": 1, "i": 0, "t0": 0, "t1": 1, "prim": 2, "prov": True},
                           {"k": "seg", "limb": 1, "i": 0, "t0": 0, "t1": 2, "prim": 2, "prov": False}])
    server.publish_end()
    _wait(lambda: server.ended, "end not taken")
    with _ws(server) as ws2:
        hello = _until(ws2, "hello")
        segs = [e for e in hello["events"] if e["k"] == "seg"]
        assert len(hello["events"]) == 301 and segs == [dict(segs[0], prov=False, t1=2)] and hello["ended"]


def test_a_page_from_another_site_is_refused(server):
    with pytest.raises(InvalidStatus):
        _ws(server, origin="http://evil.example:8765").recv(timeout=5)
    with _ws(server, origin=f"http://127.0.0.1:{server.port}") as ws:
        assert _until(ws, "hello")


def test_a_token_is_required_when_set():
    srv = ViewServer(bind("127.0.0.1", 0), token="s3cret-token-0123456789")
    srv.start()
    try:
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/", timeout=10)
        e.value.close()
        assert e.value.code == 403
        with urllib.request.urlopen(srv.url, timeout=10) as r:
            assert "streamer_view=" in r.headers["Set-Cookie"] and "HttpOnly" in r.headers["Set-Cookie"]
        with pytest.raises(InvalidStatus):
            _ws(srv).recv(timeout=5)
        with connect(f"ws://127.0.0.1:{srv.port}/ws?token=s3cret-token-0123456789", open_timeout=10) as ws:
            assert _until(ws, "hello")
    finally:
        srv.stop()


def test_a_taken_port_is_one_clear_error():
    with socket.create_server(("127.0.0.1", 0)) as s, pytest.raises(ConfigError) as e:
        bind("127.0.0.1", s.getsockname()[1])
    assert "cannot listen" in str(e.value) and "port" in e.value.remedy


# ---- the node in a plan ---------------------------------------------------------------------------
TICK_VIEW = """
[pipeline]
name = "v"
[[nodes]]
id = "tick"
kind = "ticker"
params = {{ count = 1 }}
[[nodes]]
id = "view"
kind = "view"
[nodes.params]
{params}
"""


def _plan(tmp_path, params=""):
    cfg = tmp_path / "v.toml"
    cfg.write_text(TICK_VIEW.format(params=params))
    return validate(load_pipeline(cfg), tmp_path / "run", kinds=KINDS)


def test_plan_takes_a_view_with_heartbeats_and_no_data_inputs(tmp_path):
    v = _plan(tmp_path, 'nodes = ["tick"]').node("view")
    (hb,) = v.inputs.values()
    assert (hb.topic, hb.record, hb.policy) == ("tick/heartbeat", Heartbeat, "latest")
    assert [n.id for n in _plan(tmp_path, 'nodes = ["tick"]').nodes] == ["view", "tick"]   # consumer first
    assert View.serves(v.params) == ["http://127.0.0.1:8765/"]


@pytest.mark.parametrize("params, problem", [
    ('nodes = ["nosuch"]', "unknown node 'nosuch'"),
    ('nodes = "tick"', "'nodes' = 'tick' has type str"),
    ("port = 70000", "'port' = 70000 is out of range"),
    ("window = 0", "'window' = 0 is out of range"),
    ('host = "0.0.0.0"', "without a token"),
    ('tls_cert_file = "v.toml"', "go together"),
])
def test_plan_refuses_bad_view_params_in_one_line(tmp_path, params, problem):
    with pytest.raises(ConfigError) as e:
        _plan(tmp_path, params)
    assert problem in str(e.value) and "\n" not in str(e.value)


def test_serving_beyond_loopback_needs_the_pipelines_security(tmp_path):
    import zmq.auth
    (tmp_path / "token").write_text("0123456789abcdef0123")
    with pytest.raises(ConfigError, match=r"serves http://0.0.0.0:8765/.*\[pipeline.security\] is not configured"):
        _plan(tmp_path, 'host = "0.0.0.0"\ntoken_file = "token"')
    (tmp_path / "k").mkdir()
    zmq.auth.create_certificates(tmp_path / "k", "server")
    sec = '[pipeline.security]\ncurve_secret_key_file = "k/server.key_secret"\ncurve_allow_any = true'
    text = TICK_VIEW.format(params='host = "0.0.0.0"\ntoken_file = "token"')
    cfg = tmp_path / "v.toml"
    cfg.write_text(text.replace("[[nodes]]", sec + "\n[[nodes]]", 1))
    plan = validate(load_pipeline(cfg), tmp_path / "run", kinds=KINDS)
    assert View.serves(plan.node("view").params) == ["http://0.0.0.0:8765/"]


def test_offline_label_runs_leave_the_view_out(tmp_path):
    from streamer.commands.label import select
    plan = _plan(tmp_path, 'nodes = ["tick"]')
    assert select(plan, {"tick/out"}, set())[0] == []


def test_view_node_in_process_publishes_to_its_page(tmp_path):
    node = View("view", {"port": 0}, NodeContext.for_tests("view", tmp_path))
    node.open()
    try:
        url = (tmp_path / "view.url").read_text().strip()
        with connect(url.replace("http", "ws") + "ws", open_timeout=10) as ws:
            _until(ws, "hello")
            node.on_input("labels", label(True, 4, name="punch"))
            ev = _until(ws, "events")["events"]
            st = _until(ws, "state", lambda m: m.get("label") is not None)
            assert ev[0]["label"] == "punch" and st["label"]["label"] == "punch"
            node.flush()
            _until(ws, "end")
    finally:
        node.close()
    assert node.stats["pages_opened"] == 1


def test_a_restarted_view_with_port_0_serves_on_the_port_its_open_pages_reconnect_to(tmp_path):
    first = View("view", {"port": 0}, NodeContext.for_tests("view", tmp_path))
    first.open()
    url = (tmp_path / "view.url").read_text().strip()
    first.server.stop()                       # killed: its view.url is left behind, the port is free again
    again = View("view", {"port": 0}, NodeContext.for_tests("view", tmp_path))
    again.open()
    try:
        assert (tmp_path / "view.url").read_text().strip() == url
        with connect(url.replace("http", "ws") + "ws", open_timeout=10) as ws:
            _until(ws, "hello")
    finally:
        again.close()
    with socket.create_server(("127.0.0.1", urlsplit(url).port)):    # taken meanwhile: any free port
        (tmp_path / "view.url").write_text(url + "\n")
        other = View("view", {"port": 0}, NodeContext.for_tests("view", tmp_path))
        other.open()
        port = other.server.sock.getsockname()[1]
        other.close()
        assert port != urlsplit(url).port


def test_a_view_restarted_after_a_python_crash_keeps_its_port_0_port(tmp_path):
    """A node that raises is closed by its runner (NodeRunner.run's finally) before the launcher
    restarts it, and close() removes <id>.url: the restarted port-0 view bound a new port and its
    open pages reconnected for ever (only a kill -9 left the address behind)."""
    first = View("view", {"port": 0}, NodeContext.for_tests("view", tmp_path))
    first.open()
    port = first.server.sock.getsockname()[1]
    first.close()                                 # what the runner does after the node crashed
    assert not (tmp_path / "view.url").exists()   # still: no stale address for a poller
    again = View("view", {"port": 0}, NodeContext.for_tests("view", tmp_path))
    again.open()
    try:
        assert again.server.sock.getsockname()[1] == port
    finally:
        again.close()


# ---- over real processes ----------------------------------------------------------------------
@pytest.mark.slow
def test_a_replayed_session_reaches_a_page_with_every_final_label(tmp_path):
    """replayer (as the pipeline) → view, launched by ``streamer run``; a websocket client in
    this test is the page: it acknowledges every state and must see every recorded final label,
    in order, then the end of the stream."""
    from _viewkit import labelled_session, view_pipeline
    info = labelled_session(tmp_path / "s.mcap", n_units=8, seed=2)
    cfg = view_pipeline(tmp_path / "v.toml", tmp_path / "s.mcap", 0, speed=2.0, name="vproc")
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "streamer.cli", "run", str(cfg), "--run-dir", str(run)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out: list[str] = []
    reader = threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        _wait(lambda: (run / "view.url").is_file() or proc.poll() is not None, "no view.url")
        url = (run / "view.url").read_text().strip()
        finals, states, nodes = [], 0, set()
        with connect(url.replace("http", "ws") + "ws", open_timeout=10) as ws:
            while True:
                m = json.loads(ws.recv(timeout=30))
                if m["t"] in ("hello", "events"):
                    finals += [(e["i"], e["label"]) for e in m["events"] if e["k"] == "label"]
                elif m["t"] == "state":
                    states += 1
                    nodes |= set(m["nodes"])
                    with contextlib.suppress(ConnectionClosed):   # the server may be closing
                        ws.send(json.dumps({"t": "ack", "seq": m["seq"], "recv_ms": 0, "drawn_ms": 0}))
                elif m["t"] == "end":
                    break
        assert proc.wait(30) == 0, "".join(out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(5)
        proc.stdout.close()
    assert finals == info["finals"] and len(finals) >= 6
    assert states > 50 and nodes == {"pose"}
    assert any("view: open http://127.0.0.1:" in line for line in out)


def test_the_runner_too_refuses_a_page_beyond_loopback_without_security(tmp_path, caplog):
    from streamer.runtime.runner import run_node
    (tmp_path / "token").write_text("0123456789abcdef0123")
    cfg = tmp_path / "v.toml"
    cfg.write_text(TICK_VIEW.format(params='host = "0.0.0.0"\ntoken_file = "token"\nnodes = ["tick"]'))
    run = Path(tempfile.mkdtemp(prefix="st-", dir="/tmp"))
    try:
        assert run_node(load_pipeline(cfg), "view", run, kinds=KINDS) == 2   # plan was skipped: still refused
    finally:
        shutil.rmtree(run, ignore_errors=True)
    assert "[pipeline.security] is not configured" in caplog.text


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command for a test certificate")
def test_https_and_wss_with_a_certificate(tmp_path):
    import ssl
    crt, key = tmp_path / "c.pem", tmp_path / "k.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(crt),
                    "-days", "2", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
                   check=True, capture_output=True)
    node = View("view", {"port": 0, "tls_cert_file": str(crt), "tls_key_file": str(key)},
                NodeContext.for_tests("view", tmp_path))
    node.open()
    try:
        url = (tmp_path / "view.url").read_text().strip()
        assert url.startswith("https://127.0.0.1:")
        trust = ssl.create_default_context(cafile=str(crt))
        with urllib.request.urlopen(url, context=trust, timeout=10) as r:
            assert b"view.js" in r.read()
        with connect(url.replace("https", "wss") + "ws", ssl=trust, open_timeout=10) as ws:
            assert _until(ws, "hello")
    finally:
        node.close()


def test_demo_view_adds_a_view_node_to_the_demo_pipeline(tmp_path, capsys, monkeypatch):
    from streamer.commands.demo import _announce_view, default_model, write_config
    rec = tmp_path / "session.mcap"
    with RecordingWriter(rec) as w:       # the demo's replayer needs the recorded topics to exist
        w.write("camera/frames", FrameSet(stamp_ns=1, frame_index=0, cameras=("a",), encoding="jpeg", images=(b"",),
                                          stamps_ns=np.zeros(1, np.int64), sizes=np.array([[4, 4]], np.int32)))
        w.write("truth/units", TruthUnit(stamp_ns=1, start_frame=0, end_frame=1, start_ns=0, end_ns=1, label="kick"))
    plain = validate(load_pipeline(write_config(tmp_path / "a.toml", rec, default_model())), kinds=KINDS)
    assert "view" not in [n.kind for n in plain.nodes]
    plan = validate(load_pipeline(write_config(tmp_path / "b.toml", rec, default_model(), view_port=8123)), kinds=KINDS)
    v = plan.node("view")
    assert {i.topic for i in v.inputs.values()} == {
        "pose/joints", "recognise/labels", "segment/segments", "camera/frames", "camera/heartbeat",
        "pose/heartbeat", "segment/heartbeat", "recognise/heartbeat", "monitor/heartbeat"}
    assert View.serves(v.params) == ["http://127.0.0.1:8123/"]
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    _announce_view("http://127.0.0.1:8123/")                 # no desktop: print only, open nothing
    assert "live view: http://127.0.0.1:8123/" in capsys.readouterr().out

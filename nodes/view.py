"""``view``: a live web page of the skeleton, the labels, the timeline, latency and node states.

Subscribes to joints, labels, behaviours, segments and (optionally) camera frames — every input
is optional — and to the heartbeats of the nodes named in ``nodes``; serves the page on
``http://127.0.0.1:8765/`` (printed when it is up, and written to ``<run dir>/<id>.url``).
Open it in any browser; it needs nothing from the internet. See ``docs/view.md``::

    [[nodes]]
    id = "view"
    kind = "view"
    [nodes.params]
    port = 8765                                      # 0 = any free port
    nodes = ["camera", "pose", "segment", "recognise"]   # whose states to show
    [nodes.inputs]
    joints = "pose/joints"
    labels = "recognise/labels"
    behaviours = "behaviours/behaviours"             # optional: a behaviours node's output
    segments = "segment/segments"
    frames = "camera/frames"                         # optional: pictures at frames_hz

The web server is this node's output device, on a thread of its own; the runner owns ZeroMQ.
Off loopback it needs ``[pipeline.security]`` and ``token_file`` (and should get TLS files).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from streamer.errors import ConfigError
from streamer.io.atomic import atomic_write
from streamer.messages import ActionLabel, BehaviourLabel, FrameSet, Heartbeat, Joints3D, LimbSegment
from streamer.runtime.node import Input, Node, Param
from streamer.view.server import ViewServer
from streamer.view.state import ViewState
from streamer.view.web import load_token, page_url, rebind, tls_context

DATA_INPUTS = {"joints": Input(Joints3D, "latest", optional=True), "labels": Input(ActionLabel, "all", optional=True),
               "behaviours": Input(BehaviourLabel, "all", optional=True),
               "segments": Input(LimbSegment, "all", optional=True), "frames": Input(FrameSet, "latest", optional=True)}


class View(Node):
    kind = "view"
    dynamic_io = True
    params = {
        "host": Param(str, "127.0.0.1", "address to serve on (not loopback: needs [pipeline.security] and token_file)"),
        "port": Param(int, 8765, "TCP port of the page (0 = any free port)", min=0, max=65535),
        "nodes": Param(list, [], "ids of the nodes whose heartbeat states the page shows", items=str),
        "frames_hz": Param(float, 5.0, "camera pictures per second on the page (0 = none)", min=0.0, max=60.0),
        "window": Param(int, 2, "states a page may have unacknowledged (keep-latest beyond that)", min=1, max=1000),
        "max_pages": Param(int, 8, "pages open at once", min=1, max=1000),
        "token_file": Param(str, "", "file holding the access token (required off loopback)", path=True),
        "tls_cert_file": Param(str, "", "PEM certificate: serve https", path=True),
        "tls_key_file": Param(str, "", "PEM private key of tls_cert_file", path=True),
    }

    @classmethod
    def input_specs(cls, params):
        nodes = params["nodes"]
        if not all(isinstance(n, str) and n and "/" not in n for n in nodes):
            raise ConfigError(f"param 'nodes' = {nodes!r} is not a list of node ids", 'e.g. nodes = ["pose"]')
        return DATA_INPUTS | {f"{n}/heartbeat": Input(Heartbeat, "latest") for n in nodes}

    @classmethod
    def input_topics(cls, params, configured):
        return {f"{n}/heartbeat": f"{n}/heartbeat" for n in params["nodes"]} | configured

    @classmethod
    def serves(cls, params):
        return [page_url(params)]

    def open(self) -> None:
        self.serves(self.p)
        token = load_token(self.p["token_file"]) if self.p["token_file"] else None
        tls = tls_context(self.p["tls_cert_file"], self.p["tls_key_file"]) if self.p["tls_cert_file"] else None
        self.state = ViewState(frames_hz=self.p["frames_hz"], nodes=self.p["nodes"])
        run = Path(self.ctx.run_dir)                  # port 0: a restart keeps its port (<id>.port)
        self.server = ViewServer(rebind(self.p["host"], self.p["port"], run / f"{self.id}.port"), token=token, tls=tls,
                                 window=self.p["window"], max_pages=self.p["max_pages"])
        url = self.server.start()
        self.server.publish_state(self.state.state(time.time_ns()))
        atomic_write(run / f"{self.id}.url", url + "\n")   # never seen empty by a poller
        sys.stdout.write(f"view: open {url} in a browser\n")
        sys.stdout.flush()

    def on_input(self, name, record):
        now, st = time.time_ns(), self.state
        if name == "joints":
            self.server.publish_events(st.update_joints(record, now))
        elif name in ("labels", "behaviours"):
            self.server.publish_events((st.update_label if name == "labels" else st.update_behaviour)(record, now))
        elif name == "segments":   # the timeline only: the state (skeleton, label) is unchanged
            self.server.publish_events(st.update_segment(record, now))
            return ()
        elif name == "frames":
            img = st.update_frames(record, now)
            if img is not None:
                self.server.publish_image({k: v for k, v in img.items() if k != "blobs"}, img["blobs"])
            return ()
        else:
            st.update_heartbeat(record, now)
        self.server.publish_state(st.state(now))
        for k, v in self.server.stats.items():   # counters of the server thread, into our heartbeat
            self.stats[k] = v
        return ()

    def flush(self):
        self.server.publish_state(self.state.state(time.time_ns()))
        self.server.publish_end()
        return ()

    def close(self) -> None:
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()
            (Path(self.ctx.run_dir) / f"{self.id}.url").unlink(missing_ok=True)   # no stale address for the next run

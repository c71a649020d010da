"""``recorder``: write every record of the chosen topics to an MCAP file.

::

    [[nodes]]
    id = "rec"
    kind = "recorder"
    [nodes.params]
    path = "sessions/take1.mcap"          # relative to the config file, or absolute
    topics = ["camera/frames", "pose/joints"]

Inputs are the topics themselves (input name = topic, policy ``all``, the upstream output's record type). Attachments:
the pipeline config (``pipeline.toml``), every file a node's path param names (``files/<path relative to the config
dir>``) and the calibration (``calibration.toml``; for ``calibration = "device"`` the one the DepthAI camera node
read). The file is created at the first record (cameras that never deliver leave none) and flushed per message, so a
crash loses nothing recorded; a full disk stops it with one error line, keeping what was written (later records:
``error_not_recorded``); a record the file cannot hold is skipped (``unrecordable``). Never overwrites: a restart
writes ``take1-1.mcap``, …
"""
from __future__ import annotations

import logging
import os
import socket
import time
from pathlib import Path

from streamer.capture.oak_calibration import device_calibration_cameras, device_calibration_path
from streamer.errors import ConfigError, SchemaError
from streamer.io.attachments import create_new, pipeline_attachments
from streamer.io.recording import RecordingWriter
from streamer.runtime.node import Input, Node, Param
from streamer.runtime.plan import referenced_files


class Recorder(Node):
    kind = "recorder"
    dynamic_io = True
    params = {
        "path": Param(str, required=True, output=True,
                      help="output .mcap file (relative to the config file, or absolute)"),
        "topics": Param(list, required=True, help="topics to record, e.g. [\"camera/frames\", \"pose/joints\"]",
                        items=str, length=(1, 1024)),
    }

    @classmethod
    def input_specs(cls, params):
        topics = params["topics"]
        if not topics or not all(isinstance(t, str) and "/" in t for t in topics):
            raise ConfigError(f"param 'topics' = {topics!r} is not a list of topics",
                              "e.g. topics = [\"camera/frames\"]")
        return {t: Input(None, "all") for t in topics}  # any type: the plan resolves it

    @classmethod
    def input_topics(cls, params, configured):
        return {t: t for t in params["topics"]} | configured

    def open(self) -> None:
        self.log.setLevel(min(self.log.getEffectiveLevel(), logging.INFO))   # where it writes is always shown
        self.writer, self.failed, self.n_written = None, False, 0
        want = Path(self.p["path"])
        self.want = want if want.is_absolute() else self.ctx.config_dir / want
        self.want.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(self.want.parent, os.W_OK):
            raise ConfigError(f"recorder: cannot write to {str(self.want.parent)!r}", "fix its permissions or the path")
        text = self.ctx.pipeline_text
        self.files = pipeline_attachments(referenced_files(text, self.ctx.config_dir), self.ctx.config_dir,
                                          log=self.log) if text else []     # read now: the first record is waiting
        self.devices = [device_calibration_path(self.ctx.run_dir, c)
                        for c in dict.fromkeys(device_calibration_cameras(text).values())]

    def _start(self) -> None:
        self.writer = create_new(self.want, lambda p: RecordingWriter(p, flush_every=1, exclusive=True))
        self.path = self.writer.path
        self.writer.metadata({"node": self.id, "host": socket.gethostname(), "pid": os.getpid(),
                              "started_ns": time.time_ns(), "topics": ",".join(self.p["topics"])})
        if self.ctx.pipeline_text:
            self.writer.attach("pipeline.toml", self.ctx.pipeline_text.encode(), "application/toml")
            dev = pipeline_attachments((), self.ctx.config_dir, self.devices, self.log)   # written by now
            own = {n for n, _, _ in dev}
            for name, data, media in [f for f in self.files if f[0] not in own] + dev:
                self.writer.attach(name, data, media)
        self.log.info("recording %d topics to %s", len(self.p["topics"]), self.path)

    def on_input(self, name, record):
        if self.failed:
            return self.count("error_not_recorded") or ()
        try:
            if self.writer is None:
                self._start()
            self.writer.write(name, record)
            self.n_written += 1
            self.count("recorded")
        except SchemaError as e:   # a peer's record the file cannot hold (another type on the topic)
            if not self.stats["unrecordable"]:
                self.log.warning("%s: skipped (counted unrecordable)", e.problem)
            self.count("unrecordable")
        except OSError as e:   # a full disk, a file size limit: the part written is kept
            self.failed = True
            self.count("error_not_recorded")
            self.log.error("cannot write %s after %d messages: %s — free space on its disk (or raise the file size limit), then "
                           "restart the pipeline (a new file is written beside it); the messages before are kept, what arrives "
                           "now is not recorded (error_not_recorded)", getattr(self, "path", self.want), self.n_written, e.strerror or e)
            if self.writer is not None and self.writer.abandon(remove=not self.n_written):
                self.writer = None              # it held no message: removed, not left behind empty
        return ()

    def close(self) -> None:
        w = getattr(self, "writer", None)
        if w is None and hasattr(self, "want") and not self.failed:
            self.log.info("nothing arrived; no recording written (%s)", self.want)
        if w is not None and not w.closed:
            try:
                w.close()
            except OSError as e:
                w.abandon()
                self.log.warning("closing %s: %s (it is read like a file cut by a crash)", self.path, e.strerror or e)
        if w is not None:
            self.log.info("wrote %s (%d messages%s)", self.path, self.n_written,
                          f"; {self.stats['error_not_recorded']} later records not recorded" if self.failed else "")

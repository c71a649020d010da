"""``recorder``: write every record of the chosen topics to an MCAP file.

::

    [[nodes]]
    id = "rec"
    kind = "recorder"
    [nodes.params]
    path = "sessions/take1.mcap"          # relative to the config file, or absolute
    topics = ["camera/frames", "pose/joints"]

Inputs are the topics themselves (input name = topic, policy ``all``); each input's record type
is the upstream output's. The pipeline config is stored as attachment ``pipeline.toml`` and every
file named by a path param of a node in the pipeline (calibration, models) as
``files/<path relative to the config dir>``; the calibration also as ``calibration.toml`` (for
``calibration = "device"``, the one the DepthAI camera node read from its device). The file is
created when the first record arrives (a pipeline whose cameras never deliver leaves none
behind). Every message is flushed to the OS at once, so a crash of any process loses nothing
already recorded; a full disk stops the recording with one error line, keeping what was written
(records after it count ``error_not_recorded``). An existing file is never overwritten: a restarted recorder writes
``take1-1.mcap``, ``take1-2.mcap``, ...
"""
from __future__ import annotations

import logging
import os
import socket
import time
from pathlib import Path

from streamer.capture.oak_calibration import device_calibration_cameras, device_calibration_path
from streamer.errors import ConfigError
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
        if not self.failed:
            try:
                if self.writer is None:
                    self._start()
                self.writer.write(name, record)
                self.n_written += 1
                self.count("recorded")
                return ()
            except OSError as e:   # a full disk, a file size limit: the part written is kept
                self.failed = True
                self.log.error("cannot write %s after %d messages: %s — free space on its disk (or raise the file "
                               "size limit), then restart the pipeline (a new file is written beside it); the "
                               "messages before are kept, what arrives now is not recorded (error_not_recorded)",
                               getattr(self, "path", self.want), self.n_written, e.strerror or e)
                if self.writer is not None and self.writer.abandon(remove=not self.n_written):
                    self.writer = None              # it held no message: removed, not left behind empty
        self.count("error_not_recorded")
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

"""``replayer``: republish a recording (MCAP) at ×1, ×N or as fast as possible.

Stand-in for any producer: recorded topic ``"<src>/<out>"`` becomes this node's output
``<out>`` (``rename`` maps a recorded topic to another output name). Give the replayer the id
of the node it replaces and consumers keep their inputs::

    [[nodes]]
    id = "camera"            # stands in for the recorded camera: consumers keep "camera/frames"
    kind = "replayer"
    [nodes.params]
    path = "session.mcap"
    topics = ["camera/frames"]
    speed = 1.0              # 1 = real time by log_time, N = N×, 0 = as fast as possible

As fast as possible loses nothing for ``all`` consumers (the runner applies backpressure). A
truncated recording replays every complete message before the cut and reports the cut once
(once for the whole run when it loops).
"""
from __future__ import annotations

import time

from streamer.config import recording_remedy
from streamer.io.recording import RecordingReader
from streamer.io.replay import LoopShift, Pacer, replay_outputs
from streamer.runtime.node import Node, Param


class Replayer(Node):
    kind = "replayer"
    dynamic_io = True
    params = {
        "path": Param(str, required=True, path=True, help="the .mcap recording (relative to the config file)"),
        "topics": Param(list, [], help="recorded topics to replay (default: all but heartbeats)", items=str),
        "speed": Param(float, 1.0, help="1.0 = real time by log_time, N = N× faster, 0 = as fast as possible",
                       min=0.0, max=1000.0),
        "loop": Param(bool, False, help="start again at the end of the recording (frame numbers and stamps "
                      "continue, so consumers see one stream)"),
        "rename": Param(dict, {}, help="recorded topic -> output name, e.g. {\"cam2/frames\" = \"frames2\"}",
                        items=str),
    }

    @classmethod
    def missing_file_remedy(cls, name, path):
        return recording_remedy(path)

    @classmethod
    def output_specs(cls, params):
        return {name: rc for name, (_, rc) in replay_outputs(params["path"], params["topics"],
                                                              params["rename"]).items()}

    def open(self) -> None:
        outs = replay_outputs(self.p["path"], self.p["topics"], self.p["rename"])
        self._route = {topic: name for name, (topic, _) in outs.items()}
        self._pacer = Pacer(self.p["speed"])

    def produce(self):
        shift, loop = LoopShift(), 0
        while True:
            self._pacer.reset()
            reader = RecordingReader(self.p["path"], warn=loop == 0)  # one warning line if truncated, not per loop
            n = 0
            for m in reader:
                out = self._route.get(m.topic)
                if out is None:
                    continue
                if (w := self._pacer.wait(m.log_time)) > 0:
                    time.sleep(w)
                n += 1
                self.count("replayed")
                if loop == 0:
                    shift.observe(m.record)
                yield out, shift.apply(m.record, loop)
            if reader.truncated:
                self.count("truncated")
            if not self.p["loop"] or n == 0:
                return
            loop += 1
            self.count("loops")

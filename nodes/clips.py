"""``clips``: stream skeleton clip files (``.npz``, e.g. from ``streamer import-clips``) as live
``Joints3D`` records at their frame rate, with the clips' true units as ``TruthUnit`` records.

A skeleton-level source standing in for camera → pose: its ``joints`` feed the segment node
and its ``units`` the monitor (score = true), like a synthetic recording's ``truth/units``.
The clips play end to end, ``gap_s`` seconds of no performer (every joint missing) between
them; ``stamp_ns`` is stream time (frame k at k / fps s), not the wall clock. Logic:
:class:`streamer.io.clipstream.ClipStream`::

    [[nodes]]
    id = "clips"
    kind = "clips"
    [nodes.params]
    paths = ["utk/"]           # clip files, directories, globs (relative to this file)
    fps = 30.0                 # resample to the model's rate (default: the clips' own, if one)
    speed = 1.0                # 1 = real time, N = N×, 0 = as fast as possible
    exclude_subjects = "odd"   # optional subject split, as `streamer evaluate --subjects` takes

Unusable clips (unreadable, all NaN or zero, one frame) are skipped with one warning line.
"""
from __future__ import annotations

import time

from streamer.errors import ConfigError
from streamer.io.clipstream import ClipStream, clip_files
from streamer.io.replay import Pacer
from streamer.io.splits import Split, parse_subjects, select_clips
from streamer.messages import Joints3D, TruthUnit
from streamer.runtime.node import Node, Param


class ClipsSource(Node):
    kind = "clips"
    outputs = {"joints": Joints3D, "units": TruthUnit}
    params = {
        "paths": Param(list, required=True, help="clip files, directories or globs, relative to the config file",
                       items=str),
        "fps": Param(float, None, "resample every clip to this rate (the model's); default: the clips' own",
                     min=1.0, max=1000.0),
        "speed": Param(float, 1.0, "1.0 = real time, N = N× faster, 0 = as fast as possible", min=0.0, max=1000.0),
        "gap_s": Param(float, 1.0, "seconds with no performer (all joints missing) between clips", min=0.0,
                       max=3600.0),
        "loop": Param(bool, False, "start again after the last clip"),
        "subjects": Param(str, None, "only clips of these subjects (1,3,5 / s01,s03 / odd / even)"),
        "exclude_subjects": Param(str, None, "leave out clips of these subjects"),
    }

    @classmethod
    def resolve_params(cls, params, config_dir):
        p = super().resolve_params(params, config_dir)
        p["paths"] = clip_files(p["paths"], config_dir)       # ConfigError naming a missing path
        if p["speed"] < 0:
            raise ConfigError(f"param 'speed' = {p['speed']} is negative", "use 0 (as fast as possible) or > 0")
        return p

    def open(self) -> None:
        split = None
        if self.p["subjects"] or self.p["exclude_subjects"]:
            split = Split(subjects=parse_subjects(self.p["subjects"]),
                          exclude_subjects=parse_subjects(self.p["exclude_subjects"]) or (),
                          source=f"node {self.id!r}")
        sel = select_clips(self.p["paths"], split)
        self.count("clips", len(sel.clips))
        self.count("clips_skipped", sum(len(v) for v in sel.skipped.values()))
        self.stream = ClipStream(sel.clips, self.p["fps"], self.p["gap_s"])
        self.log.info("%d clips, %d frames at %g fps (%.0f s)", len(sel.clips), self.stream.n_frames,
                      self.stream.fps, self.stream.n_frames / self.stream.fps)

    def produce(self):
        pacer = Pacer(self.p["speed"])
        first = 0
        while True:                     # a loop pass continues the frame numbers (the segmenter needs them rising)
            for out, rec in self.stream.records(first):
                if (w := pacer.wait(rec.stamp_ns)) > 0:
                    time.sleep(w)
                yield out, rec
            if not self.p["loop"]:
                return
            first += self.stream.n_frames + self.stream.gap

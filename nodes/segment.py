"""segment: skeleton stream → per-limb motion segments (DESIGN §4.3, seed §3.2).

Input ``joints`` (Joints3D, every frame in order); output ``segments`` (LimbSegment), one
record per closed segment of any limb. Params: every :class:`streamer.segment.params.SegmentParams`
field (unset = the model's value, else the built-in default), ``fps`` and an optional
``model`` file (``streamer.recognise.model`` format) whose primitive centroids label the segments
(without it primitive = -1).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from streamer.messages import Joints3D, LimbSegment
from streamer.runtime.node import Input, Node, Param
from streamer.segment.params import SegmentParams, field_range
from streamer.segment.segmenter import BodySegmenter, warm_joints

_SEG_PARAMS = {f.name: Param(t, None, f"segmentation param (built-in default {f.default}; see SegmentParams)",
                             min=field_range(f.name, t)[0], max=field_range(f.name, t)[1])
               for f in dataclasses.fields(SegmentParams) for t in [float if f.type in (float, "float") else int]}


class SegmentNode(Node):
    kind = "segment"
    inputs = {"joints": Input(Joints3D, "all")}
    outputs = {"segments": LimbSegment}
    params = {
        "fps": Param(float, None, "frame rate of the skeleton stream (default: the model's, else 30)",
                     min=1.0, max=1000.0),
        "model": Param(str, None, "trained model file (streamer train); its primitives label segments",
                       path=True),
        "invalid_as_missing": Param(bool, True, "treat joints with valid = False as missing (NaN)"),
        **_SEG_PARAMS,
    }

    @classmethod
    def check_params(cls, params) -> None:
        SegmentParams.from_dict({k: params[k] for k in _SEG_PARAMS if params.get(k) is not None})
        if params.get("model"):
            from streamer.recognise.model import model_feature_set
            model_feature_set(params["model"])       # an unreadable model is one line at plan, not at open

    def open(self) -> None:
        primitives, seg_defaults, fps = None, {}, 30.0
        if self.p["model"]:
            from streamer.recognise.model import load_model
            m = load_model(self.p["model"])
            primitives, fps = getattr(m, "primitives", None), float(m.fps)   # a frames model has none
            names = {f.name for f in dataclasses.fields(SegmentParams)}
            seg_defaults = {k: v for k, v in (getattr(m, "segment_params", None) or {}).items() if k in names}
        given = {k: self.p[k] for k in _SEG_PARAMS if self.p.get(k) is not None}
        self.params_used = SegmentParams.from_dict({**seg_defaults, **given})
        self.fps = float(self.p["fps"] or fps)
        self.seg = BodySegmenter(self.fps, self.params_used, primitives, stats=self.ctx.stats)
        self._warm()
        self._last_frame = None

    def _warm(self) -> None:
        """Compile/load the numba kernels on a throw-away segmenter (not on the first frame)."""
        tmp = BodySegmenter(self.fps, self.params_used)
        for t, j in enumerate(warm_joints()):
            tmp.update(t, t, j)
        tmp.flush()

    def on_input(self, name: str, record: Joints3D):
        j = np.asarray(record.joints, np.float64)
        if self.p["invalid_as_missing"]:
            bad = ~np.asarray(record.valid, bool)
            if bad.any():
                j = j.copy()
                j[bad] = np.nan
        out = []
        if self._last_frame is not None and record.frame_index <= self._last_frame:
            if record.frame_index == self._last_frame:
                self.count("frame_out_of_order")
                return []
            out = self.seg.flush()               # numbering went back: a new stream (a re-opened camera)
            self.seg.reset()
            self.count("frame_restart")
        self._last_frame = record.frame_index
        out += self.seg.update(record.frame_index, record.stamp_ns, j)
        self.count("segments", len(out))
        return [("segments", s) for s in out]

    def on_upstream_restart(self, name: str) -> None:
        self.seg.reset()
        self._last_frame = None

    def flush(self):
        out = self.seg.flush()
        self.count("segments", len(out))
        return [("segments", s) for s in out]

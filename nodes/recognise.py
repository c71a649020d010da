"""``recognise``: skeletons or LimbSegments → ActionLabels (HMMs with multiple feature streams,
incremental forward scoring).

The model decides the input: a ``frames`` model (``streamer train``'s default) reads ``joints``
(Joints3D: ``pose/joints`` or the ``clips`` node's), every frame in order at the model's rate;
a segment-based model (``--feature-set descriptor|seed``) reads ``segments`` (LimbSegment from
the segment node). Provisional labels (``final = False``, posterior over the classes) are
published as a unit grows, the final label when it closes::

    [nodes.params]
    model = "configs/model-default.npz"   # from `streamer train` (see streamer/recognise/model.py)
    revise_end = false                    # optional: no revisions; trim_still_ends = false: no trimming (below)
    [nodes.inputs]
    joints = "pose/joints"                # a frames model (the shipped default); a segment-based one
                                          # (configs/model-descriptor.npz) reads segments = "segment/segments"
                                          # and takes decoder = "connected" | "units" (the seed's literal
                                          # unit rule) and rest_final = true (final label once every limb rests)

A final label is published as soon as its class is decided (``early_final``); when its unit
ends later (a long carry or walk), the label is published again with the unit's end: a
*revision*, the same ``unit_index`` and start as the final before it (:mod:`streamer.recognise.labels`).
Frames models: final labels leave out standing (≥ 1 s) at their units' ends (``trim_still_ends``).
Unknown limbs' segments are counted (``unknown_limb``) and skipped; joints with ``valid = False``
count as missing; frame numbers going back start a new stream (``frame_restart``).
"""
from __future__ import annotations

import numpy as np

from streamer.errors import ConfigError
from streamer.messages import ActionLabel, Joints3D, LimbSegment
from streamer.recognise.model import load_model, model_feature_set
from streamer.recognise.params import DECODERS
from streamer.recognise.recognizer import Recognizer, warm_up
from streamer.runtime.node import Input, Node, Param
from streamer.skeleton import LIMB_INDEX


class Recognise(Node):
    kind = "recognise"
    dynamic_io = True
    outputs = {"labels": ActionLabel}
    params = {
        "model": Param(str, None, "model file from `streamer train`", required=True, path=True),
        "decoder": Param(str, "", f"override the model's decoder ({' or '.join(DECODERS)})",
                         choices=("", *DECODERS)),
        "provisional": Param(bool, True, "publish provisional labels while a unit grows"),
        "rest_final": Param(bool, None, "override the model's rest_final: true = a unit's final label as "
                            "soon as every limb rests (low latency), false = when the next unit begins"),
        "early_final": Param(bool, None, "override the model's early_final: false = a unit's final label when "
                             "the unit ends, spanning it whole; true = as soon as its class is decided (connected decoder)"),
        "revise_end": Param(bool, None, "override the model's revise_end: false = a final label published "
                            "before its unit ended is not published again with the unit's end"),
        "trim_still_ends": Param(bool, None, "frames models: false = final labels keep standing at their units' ends"),
    }

    @classmethod
    def input_specs(cls, params):
        if params.get("model") and model_feature_set(params["model"]) == "frames":
            return {"joints": Input(Joints3D, "all")}
        return {"segments": Input(LimbSegment, "all")}

    def open(self) -> None:
        self._last_final: int | None = None        # unit_index of the last final label out
        dec = self.p["decoder"] or None
        self.model = load_model(self.p["model"])
        self.frames = getattr(self.model, "feature_set", "") == "frames"
        over = {k: self.p[k] for k in ("early_final", "revise_end")}
        if self.frames:
            from streamer.recognise.frames.recognizer import FramesRecognizer
            from streamer.recognise.frames.recognizer import warm_up as frames_warm_up
            if dec not in (None, "connected"):
                raise ConfigError(f"decoder {dec!r}: a frames model decodes with the connected decoder only",
                                  "leave decoder out, or use a segment-based model")
            frames_warm_up(self.model)
            self.rec = FramesRecognizer(self.model, provisional=self.p["provisional"], stats=self.ctx.stats,
                                        trim_still_ends=self.p["trim_still_ends"], **over)
            return
        warm_up(self.model)
        self.rec = Recognizer(self.model, provisional=self.p["provisional"], stats=self.ctx.stats,
                              decoder=dec, rest_final=self.p["rest_final"], **over)

    def _out(self, labels):
        for lab in labels:       # a revision (the last final's unit_index): the decoder counts it
            if not lab.final:
                self.count("provisional_labels")
            elif lab.unit_index != self._last_final:
                self.count("final_labels")
                self._last_final = lab.unit_index
            yield "labels", lab

    def on_input(self, name, record):
        out, self._pending = getattr(self, "_pending", []), []   # labels closed by a restart
        if self.frames:
            j = np.where(record.valid[:, None], record.joints, np.nan)
            return out + list(self._out(self.rec.update(j, record.frame_index, record.stamp_ns)))
        if record.limb not in LIMB_INDEX:
            self.count("unknown_limb")
            return out
        n = record.end_frame - record.start_frame
        if n >= 10 and not getattr(self, "_rate_checked", False):
            self._rate_checked = True
            fps = n * 1e9 / max(record.end_ns - record.start_ns, 1)
            if abs(fps / self.model.fps - 1) > 0.1:   # λ and unit lengths are in model frames
                self.count("fps_mismatch")
                self.log.warning("segments arrive at ~%.1f fps but the model was trained at %.1f fps; "
                                 "run the segmenter at the model's rate", fps, self.model.fps)
        return out + list(self._out(self.rec.update(record)))

    def on_upstream_restart(self, name: str) -> None:    # the producer restarted: close what we have, start afresh
        self._pending = list(self._out(self.rec.flush()))
        index = self.rec.dec.unit_index
        self.rec.reset()
        self.rec.dec.unit_index = index     # numbering goes on: an equal unit_index is a revision
        self.count("upstream_restart")

    def flush(self):
        out = getattr(self, "_pending", [])
        self._pending = []
        return out + list(self._out(self.rec.flush()))

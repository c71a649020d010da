"""``recognise``: skeletons or LimbSegments → ActionLabels (HMMs with multiple feature streams,
incremental forward scoring).

The model decides the input: a ``frames`` model (``streamer train``'s default) reads ``joints``
(Joints3D: ``pose/joints`` or the ``clips`` node's), every frame in order at the model's rate;
a segment-based model (``--feature-set descriptor|seed``) reads ``segments`` (LimbSegment from
the segment node). Provisional labels (``final = False``, posterior over the classes) are
published as a unit grows, the final label when it closes::

    [nodes.params]
    model = "configs/model-default.npz"   # from `streamer train` (see streamer/recognise/model.py)
    [nodes.inputs]
    joints = "pose/joints"                # a frames model (the shipped default); a segment-based one
                                          # (configs/model-descriptor.npz) reads segments = "segment/segments"
                                          # and takes decoder = "connected" | "units" (the seed's literal
                                          # unit rule) and rest_final = true (final label once every limb rests)
    early_final = false                   # optional: a unit's final label when the unit ends, spanning it
                                          # whole (offline labelling, exports), not as soon as its class is
                                          # sure (the model's default: a long action's label then covers its
                                          # first cycles, published ~1 s sooner)

Segments of unknown limbs are counted (``unknown_limb``) and skipped. Joints with ``valid =
False`` count as missing; frame numbers going back start a new stream (``frame_restart``).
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
    }

    @classmethod
    def input_specs(cls, params):
        if params.get("model") and model_feature_set(params["model"]) == "frames":
            return {"joints": Input(Joints3D, "all")}
        return {"segments": Input(LimbSegment, "all")}

    def open(self) -> None:
        dec = self.p["decoder"] or None
        self.model = load_model(self.p["model"])
        self.frames = getattr(self.model, "feature_set", "") == "frames"
        if self.frames:
            from streamer.recognise.frames.recognizer import FramesRecognizer
            from streamer.recognise.frames.recognizer import warm_up as frames_warm_up
            if dec not in (None, "connected"):
                raise ConfigError(f"decoder {dec!r}: a frames model decodes with the connected decoder only",
                                  "leave decoder out, or use a segment-based model")
            frames_warm_up(self.model)
            self.rec = FramesRecognizer(self.model, provisional=self.p["provisional"], stats=self.ctx.stats,
                                        early_final=self.p["early_final"])
            return
        warm_up(self.model)
        self.rec = Recognizer(self.model, provisional=self.p["provisional"], stats=self.ctx.stats,
                              decoder=dec, rest_final=self.p["rest_final"],
                              early_final=self.p["early_final"])

    def _out(self, labels):
        for lab in labels:
            self.count("final_labels" if lab.final else "provisional_labels")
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

    def on_upstream_restart(self, name: str) -> None:
        # frame numbering restarts with the producer: close what we have, start afresh
        self._pending = list(self._out(self.rec.flush()))
        self.rec.reset()
        self.count("upstream_restart")

    def flush(self):
        out = getattr(self, "_pending", [])
        self._pending = []
        return out + list(self._out(self.rec.flush()))

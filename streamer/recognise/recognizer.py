"""Online action recogniser: LimbSegments in, ActionLabels out (seed §3.4, made online).

Two decoders (:mod:`streamer.recognise.decoders`, chosen by the model's
:class:`~streamer.recognise.decoders.DecoderParams`) share the observation stream of
:class:`streamer.recognise.units.UnitTracker`:

``units`` — the seed's method: a body action unit closes where the limbs' primitive ends
coincide; every class's forward variables advance by one step per observation
(:class:`streamer.recognise.hmm.ForwardState`), a provisional label (argmax, softmax posterior) is
published as the unit grows and a final one when it closes.

``connected`` — our improvement for continuous streams: the class HMMs are joined into one
"grammar" HMM (from each state of class c, with its trained exit probability, into the entry
states of any class, including c itself) and decoded online by fixed-lag Viterbi, so the
class models themselves decide where units begin and end. A unit = a maximal run of
decided states of one class entered once; its posterior is the softmax of the per-class
forward log-likelihoods of the unit's observations. With ``early_final`` the final label is
published as soon as the decided path enters the last state of its class (the class of the
unit can no longer change; its end_frame is then the decision frame, the unit's remaining
observations get no further label) instead of when the next unit begins.

``rest_final`` (both decoders; the default model's setting): when the segmenter reports every
limb at rest (provisional segments, :class:`streamer.recognise.units.UnitTracker` "rest" events) for
``rest_obs`` observations, the open unit is over: the buffered Viterbi steps are decided along
the best path that ends a unit there (state exit probabilities), its final label is published
at once, and the rest itself is no unit (the decoder restarts at the next moving observation).
Units with fewer than ``min_obs`` observations (fragments at boundaries) get no final label.
Measured on rendered sessions (pose output, other seeds than tools/eval_live.py): final-label
latency median 10 frames after the unit's end instead of 42, unit accuracy unchanged.
"""
from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np

from streamer.errors import ModelError, SchemaError
from streamer.messages import ActionLabel, LimbSegment
from streamer.recognise.decoders import DECODERS, STRATEGIES, DecoderParams
from streamer.recognise.grammar import log_emissions, viterbi_step_sparse
from streamer.recognise.model import Model
from streamer.recognise.units import UnitTracker
from streamer.skeleton import LIMB_INDEX

__all__ = ["DECODERS", "DecoderParams", "Recognizer", "warm_up"]

#: a segment ending more than this many seconds (model frames) after every limb's last one
#: starts a new stream (issue 10 case 3: the work per segment stays bounded)
MAX_JUMP_S = 10.0
#: frame numbers beyond this are refused (counted ``bad_frames``): far from any real stream
#: (2⁵³ frames at 1 kHz = 285,000 years) and from int64/float64 trouble
MAX_FRAME = 1 << 53


class Recognizer:
    """``update(segment) -> [ActionLabel]``, ``flush() -> [ActionLabel]``, ``reset()``.

    ``params`` default to the model's :class:`DecoderParams`; keyword ``overrides`` replace
    single fields (``None`` = keep). ``stats`` (the node's counter) receives ``short_units``.
    """

    def __init__(self, model: Model, params: DecoderParams | None = None, *, provisional: bool = True,
                 stats: Counter | None = None, **overrides):
        if not isinstance(model, Model):
            raise ModelError(f"Recognizer takes a segment-based model, got {type(model).__name__}",
                             "recognise a frames model (configs/model-default.npz) with "
                             "streamer.recognise.frames.recognizer.FramesRecognizer, one skeleton per update()")
        self.model = model
        self.params = (params or model.decoder).with_overrides(**overrides)
        self.stats = stats if stats is not None else Counter()
        self.dec = STRATEGIES[self.params.decoder](model, self.params, provisional, self.stats)
        self.max_jump = max(1, int(MAX_JUMP_S * model.fps))
        self.reset()

    @property
    def decoder(self) -> str:
        return self.params.decoder

    @property
    def short_units(self) -> int:
        return self.stats["short_units"]

    def reset(self) -> None:
        self.tracker = UnitTracker(dataclasses.replace(self.model.units))
        self.dec.reset()
        self.rest_buf: list = []    # (t, obs) of the current run of rest observations
        self.silent = False         # resting after a unit closed at a rest

    def update(self, seg: LimbSegment) -> list[ActionLabel]:
        if not isinstance(seg, LimbSegment):
            raise SchemaError(f"Recognizer.update takes a LimbSegment, got {type(seg).__name__}",
                              "feed it the segments of streamer.segment.BodySegmenter (or the segment node)")
        limb = LIMB_INDEX.get(seg.limb)
        if limb is None:
            return []
        if not 0 <= seg.start_frame <= seg.end_frame <= MAX_FRAME:
            self.stats["bad_frames"] += 1
            return []
        out, start = self._gap(seg), seg.start_frame
        start = max(start, seg.end_frame - self.max_jump)     # a segment spans at most max_jump frames
        prim = self.model.primitives.assign(seg.limb, seg.plane, seg.features, seg.descriptor)
        self.dec.ref, self.dec.stamp = (seg.end_frame, seg.end_ns), seg.stamp_ns
        return out + self._events(self.tracker.add(limb, start, seg.end_frame, prim, seg.provisional))

    def _gap(self, seg: LimbSegment) -> list[ActionLabel]:
        """A segment ending more than ``max_jump`` frames after every limb's last one: the frames
        between carry nothing, and sampling them would cost one observation per λ frames (2⁶²
        frames: forever); or as far before (the producer's numbering restarted). Close what is
        open, restart the stream there (counted ``frame_jumps``)."""
        if self.tracker.origin is None or abs(seg.end_frame - int(self.tracker.progress.max())) <= self.max_jump:
            return []
        out = self.flush()
        index = self.dec.unit_index
        self.reset()
        self.dec.unit_index = index               # unit indices keep increasing across the gap
        self.stats["frame_jumps"] += 1
        return out

    def flush(self) -> list[ActionLabel]:
        out = self._events(self.tracker.flush())
        if self.rest_buf:              # the stream ends resting: the open unit ended there
            out += self.dec.rest(self.rest_buf[0][0])
            self.rest_buf = []
        return out + self.dec.flush()

    def _events(self, events) -> list[ActionLabel]:
        out: list[ActionLabel] = []
        rest = False
        for kind, t, obs in events:
            if kind == "rest":
                rest = self.params.rest_final
                continue
            if kind != "obs":
                out += self.dec.boundary(t)
                continue
            if rest:                  # every limb rests at t
                rest = False
                if self.silent:       # a rest after a closed unit: no unit
                    continue
                self.rest_buf.append((t, obs))
                if len(self.rest_buf) >= self.params.rest_obs:
                    out += self.dec.rest(self.rest_buf[0][0])   # the open unit is over
                    self.rest_buf, self.silent = [], True
                continue
            self.silent = False
            held, self.rest_buf = self.rest_buf, []      # a pause inside a unit: decode it
            for th, oh in held:
                out += self.dec.obs(th, oh)
            out += self.dec.obs(t, obs)
        return out


def warm_up(model: Model) -> None:
    """Compile/load every kernel the recogniser uses (call from a node's open())."""
    from streamer.recognise.decoders import ConnectedDecoder
    from streamer.recognise.hmm import warm_up as hw
    hw()
    d = ConnectedDecoder(model, model.decoder, False, None)
    b = d.bank
    log_emissions(b.emis, b.n_symbols, np.zeros(b.emis.shape[1], np.int64), b.floor, d.logb)
    viterbi_step_sparse(d.delta, *d.preds, d.log_start, d.logb, True, np.empty(len(d.delta), np.int64))

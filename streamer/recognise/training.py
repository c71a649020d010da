"""Offline pipeline shared by ``streamer train``/``evaluate`` and the tools.

clip → (resample to the model's fps) → online segmenter → per-limb segments (cached once) →
primitives (k-means, seed §3.3) → observation sequences (λ sampling, §3.4.2) → one HMM/MFS
per class (§3.4.6) → :class:`streamer.recognise.model.Model`. Recognition replays the same segments,
in the segmenter's emission order, through the online :class:`Recognizer`.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from streamer.errors import SchemaError
from streamer.io.clips import Clip, clip_units, resample
from streamer.messages import ActionLabel, LimbSegment
from streamer.recognise.hmm_train import TrainParams, fit
from streamer.recognise.labels import settled
from streamer.recognise.model import Model
from streamer.recognise.params import DecoderParams
from streamer.recognise.primitives import PrimitiveModel
from streamer.recognise.recognizer import Recognizer
from streamer.recognise.units import UnitParams, sample_observations
from streamer.skeleton import LIMB_INDEX, LIMB_NAMES

log = logging.getLogger(__name__)


@dataclass
class SegmentedClip:
    """A clip's segmentation and ground truth, at the model's frame rate."""

    segments: list[LimbSegment]                 # in emission order
    truth: list[tuple[int, int, str]]           # true units (start, end, label), frames
    n_frames: int
    fps: float
    continuous: bool
    path: str = ""


def segment(clip: Clip, fps: float, seg_params=None, noise_m: float = 0.0,
            rng: np.random.Generator | None = None) -> SegmentedClip:
    """Segment one clip at ``fps`` (optionally with Gaussian joint noise σ = noise_m metres)."""
    from streamer.segment.segmenter import segment_clip
    j = resample(clip.joints, clip.fps, fps)
    if noise_m > 0:
        j = j + (rng or np.random.default_rng()).normal(0.0, noise_m, j.shape)
    truth = clip_units(clip, fps, len(j))
    return SegmentedClip(segment_clip(j, fps, seg_params), truth, len(j), fps, clip.is_continuous, clip.path)


def limb_features(clips: list[SegmentedClip]) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per limb: (planes (n, 4), features (n, 4), descriptors (n, DIM); NaN rows if absent)."""
    from streamer.segment.descriptor import DIM
    data: dict[str, tuple[list, list, list]] = {n: ([], [], []) for n in LIMB_NAMES}
    for c in clips:
        for s in c.segments:
            if s.provisional:
                continue
            data[s.limb][0].append(s.plane)
            data[s.limb][1].append(s.features)
            d = np.asarray(s.descriptor, np.float64)
            data[s.limb][2].append(d if d.shape == (DIM,) else np.full(DIM, np.nan))
    return {n: (np.array(p, np.float64).reshape(-1, 4), np.array(f, np.float64).reshape(-1, 4),
                np.array(d, np.float64).reshape(-1, DIM)) for n, (p, f, d) in data.items()}


def labelled(clip: SegmentedClip, prims) -> list[tuple[int, int, int, int]]:
    """(limb index, start, end, primitive) of every segment of a clip."""
    return [(LIMB_INDEX[s.limb], s.start_frame, s.end_frame,
             prims.assign(s.limb, s.plane, s.features, s.descriptor)) for s in clip.segments
            if not s.provisional]


def sequences(clips: list[SegmentedClip], prims, lam: int) -> dict[str, list[np.ndarray]]:
    """Observation matrices O (T, 4) of every true unit, grouped by class."""
    out: dict[str, list[np.ndarray]] = {}
    for c in clips:
        segs = labelled(c, prims)
        for s, e, lab in c.truth:
            o = sample_observations(segs, s, e, lam)
            if len(o):
                out.setdefault(lab, []).append(o)
    return out


def train_model(clips: list[SegmentedClip], clusters, fps: float, units: UnitParams | None = None,
                params: TrainParams | None = None, seg_params=None, seed: int = 0,
                decoder: DecoderParams | None = None, progress=None, plane_fraction: float | None = None,
                feature_set: str = "descriptor", weights: dict | None = None) -> Model:
    """Fit primitives and one HMM/MFS per class from segmented clips (``feature_set``,
    ``weights``: see :mod:`streamer.recognise.primitives`)."""
    units = units or UnitParams()
    params = params or TrainParams(seed=seed)
    from streamer.recognise.primitives import default_plane_fraction
    pf = default_plane_fraction(feature_set) if plane_fraction is None else float(plane_fraction)
    data = limb_features(clips)
    for name, (p, f, _d) in data.items():   # all-NaN or 0/1-frame clips segment into nothing
        if not np.any(np.all(np.isfinite(p), 1) & np.all(np.isfinite(f), 1)):
            raise SchemaError(f"the training clips hold no usable segment of limb {name}",
                              "train on clips with motion of every limb (all-NaN or very short clips give none)")
    prims = PrimitiveModel.fit(data, clusters, seed=seed, plane_fraction=pf,
                               feature_set=feature_set, weights=weights)
    seqs = sequences(clips, prims, units.lam)
    if not seqs:
        raise SchemaError("the training clips hold no labelled unit with observations",
                          "train on labelled clips longer than a few λ frames")
    classes = tuple(sorted(seqs))
    ks = prims.n_labels()
    hmms = []
    for i, c in enumerate(classes):
        if progress:
            progress(f"training HMM {i + 1}/{len(classes)} {c!r} on {len(seqs[c])} units")
        hmms.append(fit(seqs[c], ks, dataclasses.replace(params, seed=params.seed + 7919 * i, history=[])))
    sp = dataclasses.asdict(seg_params) if dataclasses.is_dataclass(seg_params) else dict(seg_params or {})
    return Model(classes=classes, hmms=hmms, primitives=prims, fps=float(fps), units=units,
                 segment_params=sp, train_params={**params.to_dict(), "clusters": list(map(int, clusters)),
                               "plane_fraction": pf, "feature_set": feature_set},
                 decoder=decoder or DecoderParams())


def recognise_labels(model: Model, segments: list[LimbSegment], decoder: str | None = None,
                     primitives=None, **kw) -> list[ActionLabel]:
    """Final ActionLabels of a segment stream replayed in order (``decoder`` and ``kw``:
    :class:`~streamer.recognise.params.DecoderParams` overrides; ``stamp_ns`` of a label: the
    stamp of the segment whose arrival decided it; revisions applied: :func:`~streamer.recognise.labels.settled`)."""
    rec = Recognizer(model, provisional=False, decoder=decoder, **kw)
    if primitives is not None:
        rec.model = dataclasses.replace(model, primitives=primitives)
    out = []
    for s in segments:
        out += rec.update(s)
    out += rec.flush()
    return settled(out)


def recording_labels(model, joints: np.ndarray, fps: float) -> list[ActionLabel]:
    """Final ActionLabels of a recording (T, 16, 3) metres at ``fps``, recognised offline as the
    live nodes do: a ``frames`` model on the skeletons frame by frame, a segment-based one on the
    online segmenter's segments (with the model's segment settings, as the segment node)."""
    j = resample(joints, fps, model.fps)
    if getattr(model, "feature_set", "") == "frames":
        from streamer.recognise.frames.recognizer import recognise_stream
        return recognise_stream(model, j)
    from streamer.segment.params import SegmentParams
    from streamer.segment.segmenter import segment_clip
    names = set(SegmentParams.__dataclass_fields__)
    params = SegmentParams.from_dict({k: v for k, v in (model.segment_params or {}).items() if k in names})
    return recognise_labels(model, segment_clip(j, model.fps, params))


def recognise(model: Model, segments: list[LimbSegment], decoder: str | None = None,
              primitives=None, **kw) -> list[tuple[int, int, str]]:
    """Final labels (start, end, class) of a segment stream replayed in order (as :func:`recognise_labels`)."""
    return [(l.start_frame, l.end_frame, l.label)
            for l in recognise_labels(model, segments, decoder=decoder, primitives=primitives, **kw)]


def concat_segments(parts: list[tuple[list[LimbSegment], int]], fps: float) -> list[LimbSegment]:
    """Concatenate per-sample segment lists (each with its frame count) into one stream,
    shifting frames and times; emission order = per part, then by end frame."""
    out, off, k = [], 0, 0
    per = 1e9 / fps
    for segs, n in parts:
        for s in sorted(segs, key=lambda s: (s.end_frame, LIMB_INDEX[s.limb])):
            a, b = s.start_frame + off, s.end_frame + off
            out.append(s.replace(stamp_ns=int(b * per), seg_index=k, start_frame=a, end_frame=b,
                                 start_ns=int(a * per), end_ns=int(b * per)))
            k += 1
        off += n
    return out

"""A trained recognition model = one ``.npz`` file (no pickles).

Holds: ``format_version``, the skeleton joint names, the segmentation parameters, the motion
primitive centroids of each limb, one HMM/MFS per class, the unit/sampling parameters (λ),
the frame rate, the class list, the training parameters and decoder settings. Anything
wrong with the file (missing, truncated, corrupted, another version) → :class:`ModelError`.

The committed models were made with::

    streamer synth-clips /tmp/dm/train --per-class 40 --performers 8 --noise-mm 2 --seed 0
    streamer synth-clips /tmp/dm/sessions --per-class 0 --performers 8 --noise-mm 2 --seed 1 \
        --continuous 12 --units 15 --rest-prob 0.3
    streamer train --clips /tmp/dm/train /tmp/dm/sessions --speed-tolerance 1.33 --out configs/model-default.npz
    streamer train --clips /tmp/dm/train --feature-set descriptor --out configs/model-descriptor.npz

``model-default.npz`` is a ``frames`` model (the sessions' rests train its background);
``model-descriptor.npz`` the segment-based recogniser of the report, whose primitives also label
the segment node's segments.
"""
from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from streamer.errors import ConfigError, ModelError
from streamer.io.atomic import atomic_path
from streamer.recognise.frames.model import FramesModel
from streamer.recognise.hmm import MFSHMM, ModelBank
from streamer.recognise.params import DecoderParams
from streamer.recognise.primitives import LimbPrimitives, PrimitiveModel
from streamer.recognise.units import UnitParams
from streamer.skeleton import JOINT_NAMES, LIMB_NAMES

#: 2: primitive feature set + level-2 weights; 3: + derived level-2 group "disp"; 4: + "feature_set" in
#: the metadata ("frames": the per-frame Gaussian recogniser, :mod:`streamer.recognise.frames`)
FORMAT_VERSION = 4
#: versions this streamer reads (a version-3 file is a discrete, segment-based model)
READABLE_VERSIONS = (3, 4)


@dataclass
class Model:
    classes: tuple[str, ...]
    hmms: list[MFSHMM]
    primitives: PrimitiveModel
    fps: float
    units: UnitParams = field(default_factory=UnitParams)
    segment_params: dict = field(default_factory=dict)
    train_params: dict = field(default_factory=dict)
    decoder: DecoderParams = field(default_factory=DecoderParams)
    joint_names: tuple[str, ...] = JOINT_NAMES

    @property
    def lam(self) -> int:
        return int(self.units.lam)

    def bank(self, floor: float | None = None) -> ModelBank:
        return ModelBank(self.hmms, **({} if floor is None else {"floor": floor}))


def save_model(path: str | Path, m: Model | FramesModel) -> None:
    """Write ``m`` (a discrete :class:`Model` or a :class:`FramesModel`) to ``path`` (an ``.npz``),
    atomically (temp file + rename)."""
    if isinstance(m, FramesModel):
        return _save_frames(path, m)
    d: dict[str, np.ndarray] = {}
    meta = {"format_version": FORMAT_VERSION, "feature_set": "segments", "classes": list(m.classes), "fps": float(m.fps),
            "units": m.units.to_dict(), "segment_params": m.segment_params,
            "train_params": m.train_params, "decoder": m.decoder.to_dict(),
            "joint_names": list(m.joint_names), "limbs": list(LIMB_NAMES)}
    d["meta"] = np.array(json.dumps(meta))
    d["format_version"] = np.int64(FORMAT_VERSION)
    bank = ModelBank(m.hmms)
    d["hmm_startprob"], d["hmm_transmat"], d["hmm_emis"] = bank.startprob, bank.transmat, bank.emis
    d["hmm_n_symbols"] = bank.n_symbols
    d["hmm_exitprob"] = np.stack([h.exitprob if h.exitprob is not None else np.zeros(h.n_states)
                                  for h in m.hmms])
    for name in LIMB_NAMES:
        lp = m.primitives.limbs[name]
        d[f"prim_{name}_planes"] = lp.plane_centroids
        d[f"prim_{name}_mean"], d[f"prim_{name}_std"] = lp.feat_mean, lp.feat_std
        d[f"prim_{name}_ar"] = np.concatenate(lp.ar_centroids)
        d[f"prim_{name}_counts"] = np.array([len(a) for a in lp.ar_centroids], np.int64)
        d[f"prim_{name}_weights"] = np.asarray(lp.weights, np.float64)
        d[f"prim_{name}_feature_set"] = np.array(lp.feature_set)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **d)


def _save_frames(path: str | Path, m: FramesModel) -> None:
    meta = {"format_version": FORMAT_VERSION, "feature_set": "frames", "classes": list(m.classes),
            "fps": float(m.fps), "train_params": m.train_params, "decoder": m.decoder.to_dict(),
            "joint_names": list(m.joint_names), "frames": m.meta()}
    d = {"meta": np.array(json.dumps(meta)), "format_version": np.int64(FORMAT_VERSION), **m.to_arrays()}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **d)


def model_feature_set(path: str | Path) -> str:
    """``"frames"`` or ``"segments"`` from a model file's metadata alone (cheap: for a node's
    input declaration at plan time). A file that cannot be read raises the :class:`ModelError`
    :func:`load_model` gives (not a guess: a truncated frames model read as a segments model
    made ``streamer plan`` report a wiring error)."""
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:
            return "frames" if json.loads(str(z["meta"])).get("feature_set") == "frames" else "segments"
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, AttributeError):
        load_model(path)          # raises the file's problem and its fix
        return "segments"


def load_model(path: str | Path) -> Model | FramesModel:
    """Read a model file; :class:`ModelError` names the file, the problem and the fix."""
    path = str(path)
    if os.path.isdir(path):
        raise ModelError(f"model file {path!r} is a directory, not a model file",
                         "pass the .npz file `streamer train --out MODEL.npz` wrote (e.g. configs/model-default.npz)")
    if not os.path.isfile(path):
        raise ModelError(f"model file {path!r} does not exist",
                         "train one with `streamer train --clips DIR --out MODEL.npz`")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as e:
        raise ModelError(f"model file {path!r} cannot be read ({e.strerror or e})", "check its permissions") from None
    if head != b"PK\x03\x04":
        raise ModelError(f"{path!r} is not a model file (not a .npz archive)",
                         "pass the .npz file `streamer train --out MODEL.npz` wrote (e.g. configs/model-default.npz), "
                         "or copy it again if it was damaged")
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as e:
        raise ModelError(f"model file {path!r} is corrupted or truncated ({type(e).__name__}: {e})",
                         "re-train it or copy it again") from None
    try:
        meta = json.loads(str(arrays["meta"]))
        version = int(meta["format_version"])
    except (KeyError, ValueError, TypeError) as e:
        raise ModelError(f"model file {path!r} has no readable metadata ({e})",
                         "it is not a streamer model; train one with `streamer train`") from None
    if version not in READABLE_VERSIONS:
        raise ModelError(f"model file {path!r} has format version {version}, this streamer reads versions "
                         f"{', '.join(map(str, READABLE_VERSIONS))}",
                         "re-train it: `streamer train --clips DIR --out MODEL.npz` (add `--feature-set seed` "
                         "for the discrete segment-based recogniser)")
    if meta.get("feature_set") == "frames":
        try:
            return FramesModel.from_arrays(arrays, meta, meta["classes"], meta["fps"],
                                           DecoderParams.from_dict(dict(meta.get("decoder", {}))),
                                           dict(meta.get("train_params", {})), meta.get("joint_names", JOINT_NAMES))
        except (KeyError, ValueError, TypeError, IndexError, ConfigError) as e:
            raise ModelError(f"model file {path!r} is inconsistent ({type(e).__name__}: {e})",
                             "re-train it with `streamer train`") from None
    try:
        classes = tuple(meta["classes"])
        st, tr, em = arrays["hmm_startprob"], arrays["hmm_transmat"], arrays["hmm_emis"]
        ns, ex = arrays["hmm_n_symbols"].astype(np.int64), arrays["hmm_exitprob"]
        if not (len(classes) == len(st) == len(tr) == len(em) == len(ex)):
            raise ValueError("class count differs between the class list and the HMM arrays")
        hmms = [MFSHMM(st[c].astype(np.float64), tr[c].astype(np.float64), em[c].astype(np.float64),
                       ns, ex[c].astype(np.float64)) for c in range(len(classes))]
        limbs = {}
        for name in LIMB_NAMES:
            counts = arrays[f"prim_{name}_counts"]
            ar = np.split(arrays[f"prim_{name}_ar"], np.cumsum(counts)[:-1])
            limbs[name] = LimbPrimitives(arrays[f"prim_{name}_planes"], arrays[f"prim_{name}_mean"],
                                         arrays[f"prim_{name}_std"], ar,
                                         feature_set=str(arrays[f"prim_{name}_feature_set"]),
                                         weights=arrays[f"prim_{name}_weights"])
        for h in hmms:
            if not (np.all(np.isfinite(h.transmat)) and np.allclose(h.transmat.sum(1), 1, atol=1e-6)):
                raise ValueError("transition rows do not sum to 1")
        return Model(classes=classes, hmms=hmms, primitives=PrimitiveModel(limbs), fps=float(meta["fps"]),
                     units=UnitParams(**meta["units"]), segment_params=dict(meta.get("segment_params", {})),
                     train_params=dict(meta.get("train_params", {})), decoder=DecoderParams.from_dict(dict(meta.get("decoder", {}))),
                     joint_names=tuple(meta.get("joint_names", JOINT_NAMES)))
    except (KeyError, ValueError, TypeError, IndexError, ConfigError) as e:
        raise ModelError(f"model file {path!r} is inconsistent ({type(e).__name__}: {e})",
                         "re-train it with `streamer train`") from None

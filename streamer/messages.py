"""Typed, versioned records: the only things that travel between nodes or into recordings.

Each record is a frozen dataclass with a wire ``TYPE`` name and a type ``VERSION``. Field
types are restricted to what the strict codec can check: ``int``, ``float``, ``bool``,
``str``, ``bytes``, ``tuple[str, ...]``, ``tuple[bytes, ...]``, ``dict[str, int]``,
``dict[str, float]`` and ``np.ndarray`` (with a declared dtype and shape, ``None`` = any
length along that axis). Every record carries ``stamp_ns``: the capture time (ns, the
producer's clock) of the frame set it derives from, propagated unchanged downstream.

Change a record's fields ⇒ bump its VERSION and regenerate ``tests/schema_lock.json`` with
``python -m streamer.messages > tests/schema_lock.json`` (a test fails otherwise).
"""
from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from streamer.skeleton import N_JOINTS


def arr(dtype: str, shape: tuple[int | None, ...]) -> Any:
    """Declare an ndarray field: ``x: np.ndarray = arr("float32", (16, 3))``."""
    return field(metadata={"dtype": np.dtype(dtype).str, "shape": tuple(shape)})


@dataclass(frozen=True)
class FieldSpec:
    name: str
    kind: str  # int float bool str bytes tuple_str tuple_bytes dict_int dict_float ndarray
    dtype: str | None = None
    shape: tuple[int | None, ...] | None = None

    def describe(self) -> str:
        if self.kind == "ndarray":
            return f"ndarray[{self.dtype},{self.shape}]"
        return self.kind


_KINDS = {int: "int", float: "float", bool: "bool", str: "str", bytes: "bytes",
          tuple[str, ...]: "tuple_str", tuple[bytes, ...]: "tuple_bytes",
          dict[str, int]: "dict_int", dict[str, float]: "dict_float"}


class Record:
    """Base of all records. Subclasses are ``@dataclass(frozen=True, eq=False)``."""

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 0
    _specs: ClassVar[tuple[FieldSpec, ...]] = ()

    @classmethod
    def specs(cls) -> tuple[FieldSpec, ...]:
        if cls.__dict__.get("_specs"):
            return cls.__dict__["_specs"]
        hints = typing.get_type_hints(cls)
        out = []
        for f in dataclasses.fields(cls):
            t = hints[f.name]
            if t is np.ndarray:
                out.append(FieldSpec(f.name, "ndarray", f.metadata["dtype"], f.metadata["shape"]))
            elif t in _KINDS:
                out.append(FieldSpec(f.name, _KINDS[t]))
            else:
                raise TypeError(f"{cls.__name__}.{f.name}: unsupported field type {t!r}")
        cls._specs = tuple(out)
        return cls._specs

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self, **changes: Any) -> Record:
        return dataclasses.replace(self, **changes)

    def equals(self, other: object) -> bool:
        """Field-wise equality (arrays compared with NaN == NaN)."""
        if type(other) is not type(self):
            return False
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if a.shape != b.shape or a.dtype != b.dtype:
                    return False
                if a.dtype.kind == "f":
                    if not np.array_equal(a, b, equal_nan=True):
                        return False
                elif not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True


RECORD_TYPES: dict[str, type[Record]] = {}


def register(cls: type[Record]) -> type[Record]:
    if cls.TYPE in RECORD_TYPES:
        raise TypeError(f"duplicate record type {cls.TYPE}")
    cls.specs()
    RECORD_TYPES[cls.TYPE] = cls
    return cls


@register
@dataclass(frozen=True, eq=False)
class FrameSet(Record):
    """One synchronised set of camera images.

    ``images[i]`` is camera ``cameras[i]``'s image encoded as ``encoding`` (``jpeg``,
    ``png`` or ``gray8`` = raw row-major uint8 of ``sizes[i]`` = (width, height));
    ``b""`` marks a camera that delivered nothing for this set. ``stamps_ns[i]`` is that
    camera's own capture time; ``stamp_ns`` is the set's time (the reference camera's).
    """

    TYPE: ClassVar[str] = "FrameSet"
    VERSION: ClassVar[int] = 1
    stamp_ns: int
    frame_index: int
    cameras: tuple[str, ...]
    encoding: str
    images: tuple[bytes, ...]
    stamps_ns: np.ndarray = arr("int64", (None,))
    sizes: np.ndarray = arr("int32", (None, 2))


#: Joints3D.flags values
FLAG_TRIANGULATED, FLAG_ONE_VIEW, FLAG_PREDICTED, FLAG_MISSING = 0, 1, 2, 3


@register
@dataclass(frozen=True, eq=False)
class Joints3D(Record):
    """A 3D stick figure (16 joints, metres, world frame z-up; NaN = unknown).

    ``flags``: 0 triangulated from ≥ 2 views, 1 seen by one view and filled by IK,
    2 predicted (unseen), 3 missing. ``reproj_px``: RMS reprojection error per joint
    (NaN when not triangulated). ``valid`` = usable downstream.
    """

    TYPE: ClassVar[str] = "Joints3D"
    VERSION: ClassVar[int] = 1
    stamp_ns: int
    frame_index: int
    joints: np.ndarray = arr("float32", (N_JOINTS, 3))
    valid: np.ndarray = arr("bool", (N_JOINTS,))
    flags: np.ndarray = arr("uint8", (N_JOINTS,))
    reproj_px: np.ndarray = arr("float32", (N_JOINTS,))


@register
@dataclass(frozen=True, eq=False)
class LimbSegment(Record):
    """A closed motion segment of one limb (frames ``[start_frame, end_frame)``).

    ``plane`` = (a, b, c, d) in the limb frame, sign-normalised; ``features`` =
    [β1 f1 β2 f2] (1/s, Hz); ``primitive`` = nearest-centroid label (-1 without a model).
    ``descriptor`` (v2) = kinematic summary of the segment in the limb frame, layout
    :data:`streamer.segment.descriptor.LAYOUT` (empty = not computed).
    ``provisional`` (v3): True = the limb's current segment while it rests, not closed yet:
    the limb rests through ``end_frame`` − 1 as far as the segmenter can tell (a consumer may
    use ``primitive`` up to there); later records with the same ``seg_index`` and start
    supersede it, the last one with ``provisional`` False — which can end up to a few frames
    before a provisional ``end_frame`` when the next move turns out to have started sooner (its
    start is placed with the next peak's band; 7 % of records, ≤ 10 frames, on held-out sessions).
    """

    TYPE: ClassVar[str] = "LimbSegment"
    VERSION: ClassVar[int] = 3
    stamp_ns: int
    limb: str
    seg_index: int
    start_frame: int
    end_frame: int
    start_ns: int
    end_ns: int
    primitive: int
    residual: float
    plane: np.ndarray = arr("float32", (4,))
    features: np.ndarray = arr("float32", (4,))
    descriptor: np.ndarray = arr("float32", (None,))
    provisional: bool = False


@register
@dataclass(frozen=True, eq=False)
class ActionLabel(Record):
    """A body action unit's label: provisional while the unit grows, ``final`` when it closes."""

    TYPE: ClassVar[str] = "ActionLabel"
    VERSION: ClassVar[int] = 1
    stamp_ns: int
    unit_index: int
    start_frame: int
    end_frame: int
    start_ns: int
    end_ns: int
    label: str
    final: bool
    classes: tuple[str, ...]
    posterior: np.ndarray = arr("float64", (None,))
    log_likelihood: np.ndarray = arr("float64", (None,))


@register
@dataclass(frozen=True, eq=False)
class BehaviourLabel(Record):
    """A behaviour unit (a known sequence of action units, :mod:`streamer.behaviours`) under way or done.

    Provisional (``final`` False) while a prefix of behaviour ``name`` is under way: ``matched`` of
    its ``length`` units are seen; ``probability`` = P(this behaviour is under way | the units so
    far). Final when it completes: the span runs from its first unit's start to its last unit's
    end. ``occurrence`` numbers the final behaviour occurrences of a stream (0, 1, …); a
    provisional record carries the number its final would get. ``units`` / ``unit_indices`` are
    the labels and ``unit_index`` values of the ActionLabels that made it (matched units only; an
    inserted unit inside the span is not listed). ``behaviours`` / ``posterior``: every known
    behaviour and P(it is under way or just completed).
    """

    TYPE: ClassVar[str] = "BehaviourLabel"
    VERSION: ClassVar[int] = 1
    stamp_ns: int
    occurrence: int
    name: str
    final: bool
    probability: float
    matched: int
    length: int
    start_frame: int
    end_frame: int
    start_ns: int
    end_ns: int
    units: tuple[str, ...]
    behaviours: tuple[str, ...]
    unit_indices: np.ndarray = arr("int64", (None,))
    posterior: np.ndarray = arr("float64", (None,))


@register
@dataclass(frozen=True, eq=False)
class Heartbeat(Record):
    """Liveness and state of a node: ``state`` in starting/ready/running/done/stopping."""

    TYPE: ClassVar[str] = "Heartbeat"
    VERSION: ClassVar[int] = 1
    stamp_ns: int
    node: str
    state: str
    pid: int
    stats: dict[str, int]


@register
@dataclass(frozen=True, eq=False)
class TruthJoints(Record):
    """Ground-truth 3D joints of a synthetic session (metres, world frame)."""

    TYPE: ClassVar[str] = "TruthJoints"
    VERSION: ClassVar[int] = 1
    stamp_ns: int
    frame_index: int
    joints: np.ndarray = arr("float32", (N_JOINTS, 3))


@register
@dataclass(frozen=True, eq=False)
class TruthUnit(Record):
    """A ground-truth action unit (frames ``[start_frame, end_frame)``) of a session."""

    TYPE: ClassVar[str] = "TruthUnit"
    VERSION: ClassVar[int] = 1
    stamp_ns: int
    start_frame: int
    end_frame: int
    start_ns: int
    end_ns: int
    label: str


def schema_lock() -> dict[str, dict[str, Any]]:
    """The current record schemas, as stored in ``tests/schema_lock.json``."""
    return {name: {"version": cls.VERSION, "fields": [[s.name, s.describe()] for s in cls.specs()]}
            for name, cls in sorted(RECORD_TYPES.items())}


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(schema_lock(), indent=1))

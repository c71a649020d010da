"""Strict msgpack codec for records and the three-frame wire format.

Wire format (see docs in README "Wire format"): a message is three ZeroMQ frames

1. ``topic``  — UTF-8 ``"<node id>/<output>"``
2. ``header`` — msgpack map ``{"v": 1, "type": str, "tv": int, "seq": int, "sent_ns": int}``
3. ``body``   — msgpack map of the record's fields. ndarrays are msgpack ExtType code 1 whose
   payload is ``u8 len, dtype str (numpy .str, e.g. "<f4"), u8 ndim, ndim × u32 LE shape,
   raw C-order bytes``.

Decoding is strict: unknown envelope/type/version, missing or extra fields, wrong field types,
ints outside int64 (header ``seq`` also < 0), disallowed dtypes, wrong shapes and anything over
the size limits raise :class:`DecodeError`
(a :class:`~streamer.errors.SchemaError`) with a short ``reason`` usable as a counter name.
"""
from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from streamer import codec_gen as gen
from streamer.codec_gen import ALLOWED_DTYPES as _ALLOWED_DTYPES  # noqa: F401
from streamer.codec_gen import ENVELOPE_VERSION, EXT_NDARRAY, INT64_MAX, INT64_MIN
from streamer.errors import SchemaError
from streamer.messages import RECORD_TYPES, FieldSpec, Record

_DTYPES, _SHAPES = gen.DTYPES, gen.SHAPES


@dataclass(frozen=True)
class Limits:
    """Decode limits: a bad peer cannot make us allocate more than this."""

    max_message_bytes: int = 64 << 20
    max_header_bytes: int = 1024
    max_array_bytes: int = 32 << 20
    max_items: int = 4096


DEFAULT_LIMITS = Limits()


class DecodeError(SchemaError):
    def __init__(self, reason: str, detail: str):
        self.reason = reason
        super().__init__(f"bad message ({reason}): {detail}",
                         "check that the peer runs the same streamer record versions")


_ENCODERS: dict[type, Callable[[Record], bytes]] = {}


def encode_body(record: Record) -> bytes:
    """Record → msgpack body bytes."""
    enc = _ENCODERS.get(type(record))
    if enc is None:
        enc = _ENCODERS[type(record)] = gen.compile_encoder(type(record))
    return enc(record)


_HEADER_PREFIX: dict[type, bytes] = {}


def encode_header(record: Record, seq: int, sent_ns: int | None = None) -> bytes:
    """The header map ``{"v", "type", "tv", "seq", "sent_ns"}`` (sent_ns defaults to now)."""
    prefix = _HEADER_PREFIX.get(type(record))
    if prefix is None:
        prefix = _HEADER_PREFIX[type(record)] = gen.header_prefix(type(record))
    pk = gen.packer()
    return prefix + pk(int(seq)) + gen.SENT_KEY + pk(time.time_ns() if sent_ns is None else sent_ns)


def encode_message(topic: str, record: Record, seq: int, sent_ns: int | None = None) -> list[bytes]:
    """Record → ``[topic, header, body]`` frames."""
    return [topic.encode(), encode_header(record, seq, sent_ns), encode_body(record)]


def _array_info(data: bytes, n: int, off: int, limits: Limits) -> tuple[np.dtype, tuple[int, ...], int]:
    """Validate an ndarray ext header ``data[:off]``: (dtype, shape, payload bytes)."""
    try:
        dt = data[1:1 + n].decode()
        shape = _SHAPES[data[1 + n]].unpack_from(data, 2 + n)
    except (IndexError, struct.error, UnicodeDecodeError) as e:
        raise DecodeError("ndarray", f"truncated array header ({e})") from None
    dtype = _DTYPES.get(dt)
    if dtype is None:
        raise DecodeError("dtype", f"dtype {dt!r} not allowed")
    nbytes = math.prod(shape) * dtype.itemsize
    if nbytes > limits.max_array_bytes:
        raise DecodeError("oversize", f"array of {nbytes} bytes > {limits.max_array_bytes}")
    return dtype, shape, nbytes


def _make_ext_hook(limits: Limits):
    seen: dict[bytes, tuple[np.dtype, tuple[int, ...], int]] = {}  # validated array headers
    ndarray = np.ndarray

    def hook(code: int, data: bytes) -> Any:
        if code != EXT_NDARRAY:
            raise DecodeError("ext", f"unknown ext type {code}")
        try:
            n = data[0]
            off = 2 + n + 4 * data[1 + n]
        except IndexError as e:
            raise DecodeError("ndarray", f"truncated array header ({e})") from None
        info = seen.get(data[:off])
        if info is None:
            info = _array_info(data, n, off, limits)
            if len(seen) < 1024:
                seen[data[:off]] = info
        if len(data) - off != info[2]:
            raise DecodeError("ndarray", f"array payload {len(data) - off} bytes, shape needs {info[2]}")
        return ndarray(info[1], info[0], data, off)  # a read-only view of ``data``
    return hook


_HOOKS: dict[Limits, Any] = {}


def _unpack(buf: bytes, limits: Limits, max_bytes: int) -> Any:
    if len(buf) > max_bytes:
        raise DecodeError("oversize", f"{len(buf)} bytes > limit {max_bytes}")
    hook = _DEFAULT_HOOK if limits is DEFAULT_LIMITS else _HOOKS.get(limits)
    if hook is None:
        hook = _HOOKS[limits] = _make_ext_hook(limits)
    try:
        return msgpack.unpackb(
            buf, raw=False, strict_map_key=True, ext_hook=hook,
            max_bin_len=max_bytes, max_str_len=min(max_bytes, 1 << 20),
            max_array_len=limits.max_items, max_map_len=limits.max_items, max_ext_len=max_bytes)
    except DecodeError:
        raise
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as e:
        raise DecodeError("msgpack", f"{type(e).__name__}: {e}") from None


_DEFAULT_HOOK = _make_ext_hook(DEFAULT_LIMITS)


def _check_field(spec: FieldSpec, v: Any) -> Any:
    k = spec.kind
    ok: bool
    if k == "ndarray":  # first: the common case in big records
        if not isinstance(v, np.ndarray):
            raise DecodeError("field", f"{spec.name}: expected ndarray, got {type(v).__name__}")
        if v.dtype is not _DTYPES.get(spec.dtype) and v.dtype.str != spec.dtype:
            raise DecodeError("field", f"{spec.name}: dtype {v.dtype.str} != {spec.dtype}")
        shape, want = v.shape, spec.shape
        if len(shape) != len(want):
            raise DecodeError("field", f"{spec.name}: shape {shape} != {want}")
        for w, n in zip(want, shape):
            if w is not None and w != n:
                raise DecodeError("field", f"{spec.name}: shape {shape} != {want}")
        return v
    if k == "int":
        ok = type(v) is int
        if ok and not INT64_MIN <= v <= INT64_MAX:
            raise DecodeError("field", f"{spec.name}: {v} is outside int64")
    elif k == "float":
        if type(v) is int:
            v = float(v)
        ok = type(v) is float
    elif k == "bool":
        ok = type(v) is bool
    elif k == "str":
        ok = type(v) is str
    elif k == "bytes":
        ok = type(v) is bytes
    elif k in ("tuple_str", "tuple_bytes"):
        want = str if k == "tuple_str" else bytes
        ok = type(v) is list and all(type(x) is want for x in v)
        v = tuple(v) if ok else v
    elif k in ("dict_int", "dict_float"):
        ok = type(v) is dict and all(type(a) is str for a in v)
        if ok and k == "dict_int":
            ok = all(type(x) is int and INT64_MIN <= x <= INT64_MAX for x in v.values())
        elif ok:
            v = {a: float(x) if type(x) is int else x for a, x in v.items()}
            ok = all(type(x) is float for x in v.values())
    else:  # pragma: no cover
        raise AssertionError(k)
    if not ok:
        raise DecodeError("field", f"{spec.name}: expected {k}, got {type(v).__name__}")
    return v


_DECODERS: dict[type, tuple[frozenset[str], Callable[[dict], Record]]] = {}


def decode_body(type_name: str, version: int, body: bytes, limits: Limits = DEFAULT_LIMITS) -> Record:
    """msgpack body (bytes or any buffer) → record of the given type and version (strict)."""
    cls = RECORD_TYPES.get(type_name)
    if cls is None:
        raise DecodeError("type", f"unknown record type {type_name!r}")
    if version != cls.VERSION:
        raise DecodeError("version", f"{type_name} v{version}, this build reads v{cls.VERSION}")
    d = _unpack(body, limits, limits.max_message_bytes)
    if type(d) is not dict:
        raise DecodeError("body", "body is not a map")
    dec = _DECODERS.get(cls)
    if dec is None:
        dec = _DECODERS[cls] = gen.compile_decoder(cls, _check_field)
    if d.keys() != dec[0]:
        want = set(dec[0])
        raise DecodeError("fields", f"{type_name}: missing {sorted(want - set(d))}, "
                                    f"unexpected {sorted(set(d) - want)}")
    return dec[1](d)


def decode_header(header: bytes, limits: Limits = DEFAULT_LIMITS) -> dict[str, Any]:
    if type(header) is bytes and len(header) <= limits.max_header_bytes:
        h = gen.header_fast(header)
        if h is not None:
            return h
    h = _unpack(header, limits, limits.max_header_bytes)
    if type(h) is not dict:
        raise DecodeError("header", "header is not a map")
    if h.get("v") != ENVELOPE_VERSION:
        raise DecodeError("envelope", f"envelope version {h.get('v')!r} != {ENVELOPE_VERSION}")
    if type(h.get("type")) is not str or type(h.get("tv")) is not int or type(h.get("seq")) is not int \
            or type(h.get("sent_ns")) is not int:
        for key, t in (("type", str), ("tv", int), ("seq", int), ("sent_ns", int)):
            if type(h.get(key)) is not t:
                raise DecodeError("header", f"header field {key!r} missing or not {t.__name__}")
    if not 0 <= h["seq"] <= INT64_MAX or not INT64_MIN <= h["sent_ns"] <= INT64_MAX:
        raise DecodeError("header", f"seq {h['seq']} / sent_ns {h['sent_ns']} outside int64 (seq ≥ 0)")
    return h


def decode_message(frames: list[bytes], limits: Limits = DEFAULT_LIMITS) -> tuple[str, dict[str, Any], Record]:
    """``[topic, header, body]`` → (topic, header, record). Raises DecodeError."""
    if len(frames) != 3:
        raise DecodeError("frames", f"{len(frames)} frames, expected 3 (topic, header, body)")
    try:
        topic = bytes(frames[0]).decode()
    except UnicodeDecodeError:
        raise DecodeError("topic", "topic is not UTF-8") from None
    h = decode_header(bytes(frames[1]), limits)
    rec = decode_body(h["type"], h["tv"], bytes(frames[2]), limits)
    return topic, h, rec


def to_jsonable(record: Record) -> dict[str, Any]:
    """A record as plain JSON-able data (for ``streamer echo``): arrays → nested lists
    (NaN → None), bytes → their length as ``{"bytes": n}``."""
    def conv(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            if v.dtype.kind == "f":
                return [conv(x) for x in v] if v.ndim > 1 else [None if not np.isfinite(x) else float(x) for x in v]
            return v.tolist()
        if isinstance(v, bytes):
            return {"bytes": len(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        if isinstance(v, float) and not np.isfinite(v):
            return None
        return v
    out = {"type": record.TYPE}
    out.update({k: conv(v) for k, v in record.to_dict().items()})
    return out

"""Generated per-record-type msgpack encoders and decoders behind :mod:`streamer.codec`.

The wire bytes are exactly those of ``msgpack.packb({field: value, ...}, use_bin_type=True)``
with ndarrays as ExtType 1 (README "Wire format"); this module only makes producing and checking
them cheap: one ``b"".join`` per message (big payloads copied once), precomputed keys and
headers, straight-line field checks. Strictness stays in :mod:`streamer.codec`: the generated
decoders send anything unusual to its ``_check_field``.
"""
from __future__ import annotations

import struct
import threading
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from streamer.messages import RECORD_TYPES, Record

ENVELOPE_VERSION = 1
EXT_NDARRAY = 1
#: every int on the wire (header seq and sent_ns, record fields) is an int64; seq is also ≥ 0
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1


def clamp_int64(v: float) -> int:
    """``v`` as the int64 the wire can carry (saturated; NaN → 0): heartbeat stats counters."""
    return 0 if v != v else int(max(INT64_MIN, min(INT64_MAX, v)))
ALLOWED_DTYPES = frozenset(np.dtype(t).str for t in (
    "bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64",
    "float32", "float64"))

DTYPES = {s: np.dtype(s) for s in ALLOWED_DTYPES}
SHAPES = [struct.Struct(f"<{k}I") for k in range(256)]  # ndim is one byte


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return msgpack.ExtType(EXT_NDARRAY, b"".join(_array_parts(obj)[1:]))
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


# ---- encoding ---------------------------------------------------------------------------------
# A message is assembled with ONE b"".join of precomputed constant pieces (map header, msgpack
# keys, ext/bin headers) and the payload buffers themselves (array memory, image bytes): big
# payloads are copied once, small values are packed by a reused per-thread Packer. The bytes are
# identical to ``msgpack.packb({field: value, ...}, use_bin_type=True)`` with arrays as ExtType 1.
_tls = threading.local()


def packer() -> Callable[[Any], bytes]:
    try:
        return _tls.pack
    except AttributeError:
        _tls.pack = msgpack.Packer(default=_default, use_bin_type=True).pack
        return _tls.pack


_FIXEXT = {1: 0xd4, 2: 0xd5, 4: 0xd6, 8: 0xd7, 16: 0xd8}


def _ext_header(n: int) -> bytes:
    """msgpack ext header for an ``n``-byte payload of type EXT_NDARRAY (fixext/ext8/16/32)."""
    if n in _FIXEXT:
        return bytes((_FIXEXT[n], EXT_NDARRAY))
    size = bytes((0xc7, n)) if n < 256 else b"\xc8" + n.to_bytes(2, "big") if n < 65536 else b"\xc9" + n.to_bytes(4, "big")
    return size + bytes((EXT_NDARRAY,))


_ARRAY_HEADS: dict[tuple[np.dtype, tuple[int, ...]], tuple[bytes, bytes, bool]] = {}


def _array_parts(a: np.ndarray) -> tuple[bytes, bytes, Any]:
    """(msgpack ext header, array header, C-order data buffer) of an ndarray; headers cached."""
    if not a.flags.c_contiguous:
        a = np.ascontiguousarray(a)
    key = (a.dtype, a.shape)
    heads = _ARRAY_HEADS.get(key)
    if heads is None:
        dt = a.dtype.str.encode()
        head = bytes((len(dt),)) + dt + bytes((a.ndim,)) + SHAPES[a.ndim].pack(*a.shape)
        heads = (_ext_header(len(head) + a.nbytes) + head, head, a.dtype.str in ALLOWED_DTYPES)
        if len(_ARRAY_HEADS) < 4096:
            _ARRAY_HEADS[key] = heads
    return heads[0], heads[1], (a if heads[2] and type(a) is np.ndarray else a.tobytes())  # join reads plain arrays


def _ndarray_parts(v: Any, pack: Callable[[Any], bytes]) -> tuple[Any, Any]:
    if type(v) is not np.ndarray:
        return pack(v), b""
    prefix, _, data = _array_parts(v)
    return prefix, data


def _bin_header(n: int) -> bytes:
    return bytes((0xc4, n)) if n < 256 else b"\xc5" + n.to_bytes(2, "big") if n < 65536 else b"\xc6" + n.to_bytes(4, "big")


def _bytes_parts(v: Any, pack: Callable[[Any], bytes]) -> tuple[Any, ...]:
    if type(v) is bytes and len(v) > 1024:
        return _bin_header(len(v)), v
    return (pack(v),)


def _tuple_bytes_parts(v: Any, pack: Callable[[Any], bytes]) -> Any:
    if type(v) is not tuple or len(v) >= 16:
        return (pack(v),)
    out: list[Any] = [bytes((0x90 | len(v),))]
    for x in v:
        if type(x) is not bytes:
            return (pack(v),)
        if len(x) > 1024:
            out += (_bin_header(len(x)), x)
        else:
            out.append(pack(x))
    return out


def _var_head(cache: dict, key: bytes, a: np.ndarray) -> bytes:
    """Key + ext header + array header of a C-contiguous array of its field's dtype, by shape."""
    h = cache.get(a.shape)
    if h is None:
        h = key + _array_parts(a)[0]
        if len(cache) < 256:
            cache[a.shape] = h
    return h


_PART_FUNCS = {"ndarray": "_nd", "bytes": "_by", "tuple_bytes": "_tb"}


def compile_encoder(cls: type[Record]) -> Callable[[Record], bytes]:
    """Generate ``encode(record) -> body bytes`` for one record type (straight-line code).

    A fixed-shape array field holding exactly its declared dtype, shape and C layout costs one
    check: its key, ext header and array header are one precomputed constant."""
    const = msgpack.Packer(use_bin_type=True)
    specs = cls.specs()
    env: dict[str, Any] = {"_packer": packer, "_join": b"".join, "_nd": _ndarray_parts,
                           "_by": _bytes_parts, "_tb": _tuple_bytes_parts, "_arr": np.ndarray,
                           "_vh": _var_head}
    lines = ["def encode(r):", "    d = r.__dict__", "    pk = _packer()"]
    parts = []
    for i, spec in enumerate(specs):
        key = env[f"K{i}"] = (const.pack_map_header(len(specs)) if i == 0 else b"") + const.pack(spec.name)
        f = _PART_FUNCS.get(spec.kind)
        if spec.kind == "ndarray" and None not in spec.shape and spec.dtype in DTYPES:
            proto = np.zeros(spec.shape, DTYPES[spec.dtype])
            env[f"D{i}"], env[f"H{i}"], env[f"T{i}"] = proto.dtype, proto.shape, proto.strides
            env[f"X{i}"] = key + _array_parts(proto)[0]
            lines += [f"    v = d[{spec.name!r}]",
                      f"    if type(v) is _arr and v.dtype is D{i} and v.shape == H{i} and v.strides == T{i}:",
                      f"        h{i}, v{i} = X{i}, v",
                      "    else:",
                      f"        h{i}, v{i} = _nd(v, pk)",
                      f"        h{i} = K{i} + h{i}"]
            parts += [f"h{i}", f"v{i}"]
        elif spec.kind == "ndarray" and spec.dtype in DTYPES:
            env[f"D{i}"], env[f"C{i}"] = DTYPES[spec.dtype], {}
            lines += [f"    v = d[{spec.name!r}]",
                      f"    if type(v) is _arr and v.dtype is D{i} and v.ndim == {len(spec.shape)} and v.flags.c_contiguous:",
                      f"        h{i}, v{i} = _vh(C{i}, K{i}, v), v",
                      "    else:",
                      f"        h{i}, v{i} = _nd(v, pk)",
                      f"        h{i} = K{i} + h{i}"]
            parts += [f"h{i}", f"v{i}"]
        else:
            parts += [f"K{i}", f"*{f}(d[{spec.name!r}], pk)" if f else f"pk(d[{spec.name!r}])"]
    lines.append(f"    return _join(({', '.join(parts)},))")
    exec(compile("\n".join(lines) + "\n", f"<encode {cls.__name__}>", "exec"), env)
    return env["encode"]


SENT_KEY = msgpack.packb("sent_ns")


def header_prefix(cls: type[Record]) -> bytes:
    four = msgpack.packb({"v": ENVELOPE_VERSION, "type": cls.TYPE, "tv": cls.VERSION, "seq": 0})
    return b"\x85" + four[1:-1]  # a 5-entry map; seq's value follows


_PLAIN = {"int": "int", "float": "float", "bool": "bool", "str": "str", "bytes": "bytes"}


def compile_decoder(cls: type[Record], check: Callable[[Any, Any], Any]) -> tuple[frozenset[str], Callable[[dict], Record]]:
    """Generate ``build(fields dict) -> record`` for one record type: the common case is checked
    inline, anything else goes through ``check(spec, value)`` (which converts or raises)."""
    specs = cls.specs()
    env: dict[str, Any] = {"_chk": check, "_nd": np.ndarray, "C": cls,
                           "_new": object.__new__, "_set": object.__setattr__}
    lines = ["def build(d):"]
    for i, spec in enumerate(specs):
        env[f"S{i}"] = spec
        v = f"v{i}"
        lines.append(f"    {v} = d[{spec.name!r}]")
        if spec.kind == "int":
            lines.append(f"    if type({v}) is not int or not {INT64_MIN} <= {v} <= {INT64_MAX}: {v} = _chk(S{i}, {v})")
        elif spec.kind in _PLAIN:
            lines.append(f"    if type({v}) is not {_PLAIN[spec.kind]}: {v} = _chk(S{i}, {v})")
        elif spec.kind == "ndarray" and None not in spec.shape and spec.dtype in DTYPES:
            env[f"D{i}"], env[f"H{i}"] = DTYPES[spec.dtype], tuple(spec.shape)
            lines.append(f"    if type({v}) is not _nd or {v}.dtype is not D{i} or {v}.shape != H{i}: "
                         f"{v} = _chk(S{i}, {v})")
        elif spec.kind == "ndarray" and spec.dtype in DTYPES:
            env[f"D{i}"] = DTYPES[spec.dtype]
            dims = "".join(f" and {v}.shape[{j}] == {w}" for j, w in enumerate(spec.shape) if w is not None)
            lines.append(f"    if not (type({v}) is _nd and {v}.dtype is D{i} and {v}.ndim == {len(spec.shape)}{dims}): "
                         f"{v} = _chk(S{i}, {v})")
        elif spec.kind in ("tuple_str", "tuple_bytes"):  # msgpack yields exact types only
            env[f"E{i}"] = {str} if spec.kind == "tuple_str" else {bytes}
            lines.append(f"    {v} = tuple({v}) if type({v}) is list and (not {v} or set(map(type, {v})) == E{i}) "
                         f"else _chk(S{i}, {v})")
        else:
            lines.append(f"    {v} = _chk(S{i}, {v})")
    fields = ", ".join(f"{s.name!r}: v{i}" for i, s in enumerate(specs))
    if hasattr(cls, "__post_init__"):
        lines.append(f"    return C(**{{{fields}}})")
    else:  # a frozen dataclass without __post_init__: __init__ would only set these attributes
        lines += ["    r = _new(C)", f"    _set(r, '__dict__', {{{fields}}})", "    return r"]
    exec(compile("\n".join(lines) + "\n", f"<decode {cls.__name__}>", "exec"), env)
    return frozenset(s.name for s in specs), env["build"]


_CANON: dict[bytes, tuple[bytes, str, int]] = {}  # type str → its canonical header prefix
_SENT_TAIL = SENT_KEY + b"\xcf"  # sent_ns as uint64 (any time after 1970-01-01 00:00:04)
_UINT_FORMS = {0xcc: 1, 0xcd: 2, 0xce: 4, 0xcf: 8}


def header_fast(h: Any) -> dict[str, Any] | None:
    """The header exactly as :func:`encode_header` writes it for a known record type and
    version (the common case), parsed without msgpack; None = anything else."""
    if not _CANON:
        for cls in RECORD_TYPES.values():
            _CANON[msgpack.packb(cls.TYPE)] = (header_prefix(cls), cls.TYPE, cls.VERSION)
    try:
        canon = _CANON.get(h[9:10 + h[9] - 0xa0])
        if canon is None or not h.startswith(canon[0]):
            return None
        pos = len(canon[0])
        seq = h[pos]
        if seq >= 0x80:
            n = _UINT_FORMS.get(seq)
            if n is None:
                return None
            seq = int.from_bytes(h[pos + 1:pos + 1 + n], "big")
            pos += n
        if len(h) != pos + 18 or h[pos + 1:pos + 10] != _SENT_TAIL:
            return None
    except IndexError:
        return None
    sent = int.from_bytes(h[pos + 10:], "big")
    if seq > INT64_MAX or sent > INT64_MAX:
        return None                    # the slow path names the problem
    return {"v": ENVELOPE_VERSION, "type": canon[1], "tv": canon[2], "seq": seq, "sent_ns": sent}

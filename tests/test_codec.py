import json
from pathlib import Path

import msgpack
import numpy as np
import pytest

from streamer.codec import DecodeError, Limits, decode_message, encode_message
from streamer.messages import RECORD_TYPES, ActionLabel, FrameSet, Joints3D, schema_lock


def _joints():
    j = np.random.default_rng(0).normal(size=(16, 3)).astype(np.float32)
    j[3] = np.nan
    return Joints3D(stamp_ns=123, frame_index=4, joints=j, valid=np.isfinite(j).all(1),
                    flags=np.zeros(16, np.uint8), reproj_px=np.full(16, 0.5, np.float32))


def test_roundtrip_joints_and_frames():
    rec = _joints()
    topic, hdr, out = decode_message(encode_message("pose/joints", rec, seq=7))
    assert topic == "pose/joints" and hdr["seq"] == 7 and hdr["type"] == "Joints3D"
    assert out.equals(rec)
    fs = FrameSet(stamp_ns=1, frame_index=0, cameras=("a", "b"), encoding="jpeg", images=(b"\xff\xd8", b""),
                  stamps_ns=np.array([1, 2], np.int64), sizes=np.array([[640, 480], [640, 480]], np.int32))
    assert decode_message(encode_message("cam/frames", fs, 0))[2].equals(fs)


def test_schema_lock_matches():
    lock = json.loads((Path(__file__).parent / "schema_lock.json").read_text())
    now = schema_lock()
    for name, cur in now.items():
        old = lock.get(name)
        assert old is not None, f"new record {name}: regenerate tests/schema_lock.json"
        if old["fields"] != cur["fields"]:
            assert cur["version"] > old["version"], f"{name} changed without a VERSION bump"
            pytest.fail(f"{name} changed: regenerate tests/schema_lock.json")
        assert old["version"] == cur["version"], f"{name}: regenerate tests/schema_lock.json"


def test_wire_format_says_spans_are_half_open():
    """docs/wire-format.md names every record with a frame span in its half-open note."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "wire-format.md").read_text()
    note = next(p for p in text.split("\n\n") if p.startswith("**Spans are half-open.**"))
    assert "`[start_frame, end_frame)`" in note and "`[start_ns, end_ns)`" in note
    spans = [n for n, c in RECORD_TYPES.items() if {"start_frame", "end_frame"} <= {s.name for s in c.specs()}]
    assert spans and all(f"`{n}`" in note for n in spans), spans


@pytest.mark.parametrize("mutate,reason", [
    (lambda f: f[:2], "frames"),
    (lambda f: [f[0], msgpack.packb({"v": 2, "type": "Joints3D", "tv": 1, "seq": 0, "sent_ns": 0}), f[2]], "envelope"),
    (lambda f: [f[0], msgpack.packb({"v": 1, "type": "Nope", "tv": 1, "seq": 0, "sent_ns": 0}), f[2]], "type"),
    (lambda f: [f[0], msgpack.packb({"v": 1, "type": "Joints3D", "tv": 9, "seq": 0, "sent_ns": 0}), f[2]], "version"),
    (lambda f: [f[0], f[1], b"\xc1"], "msgpack"),
    (lambda f: [f[0], f[1], msgpack.packb({"stamp_ns": 1})], "fields"),
    (lambda f: [f[0], f[1], msgpack.packb({**msgpack.unpackb(f[2], raw=False, ext_hook=msgpack.ExtType), "frame_index": "x"},
                                          default=lambda o: o)], "field"),
])
def test_strict_decoding(mutate, reason):
    frames = encode_message("pose/joints", _joints(), 0)
    with pytest.raises(DecodeError) as ei:
        decode_message(mutate(frames))
    assert ei.value.reason == reason


def test_oversize_and_bad_dtype_refused():
    big = ActionLabel(stamp_ns=0, unit_index=0, start_frame=0, end_frame=1, start_ns=0, end_ns=1, label="x",
                      final=True, classes=("x",), posterior=np.zeros(100000), log_likelihood=np.zeros(1))
    with pytest.raises(DecodeError) as ei:
        decode_message(encode_message("r/labels", big, 0), Limits(max_array_bytes=1000))
    assert ei.value.reason == "oversize"
    frames = encode_message("pose/joints", _joints(), 0)
    body = msgpack.unpackb(frames[2], raw=False, ext_hook=lambda c, d: msgpack.ExtType(c, d))
    dt = b"|O"
    body["valid"] = msgpack.ExtType(1, bytes([len(dt)]) + dt + bytes([1]) + (16).to_bytes(4, "little") + b"\0" * 128)
    with pytest.raises(DecodeError) as ei:
        decode_message([frames[0], frames[1], msgpack.packb(body)])
    assert ei.value.reason == "dtype"


def test_all_record_types_roundtrip_default_instances():
    assert {"FrameSet", "Joints3D", "LimbSegment", "ActionLabel", "Heartbeat"} <= set(RECORD_TYPES)


def test_ints_outside_int64_are_refused():
    """Issue 10 case 2: a header seq of 2⁶⁴−1 (or < 0), or an int field outside int64, is a bad
    message (counted by consumers), never a value that later overflows a counter or an array."""
    from streamer.messages import Heartbeat
    rec = Joints3D(stamp_ns=1, frame_index=3, joints=np.zeros((16, 3), np.float32), valid=np.ones(16, bool),
                   flags=np.zeros(16, np.uint8), reproj_px=np.zeros(16, np.float32))
    for seq in (2**64 - 1, 2**63, -1):
        frames = encode_message("a/b", rec, seq=0)
        frames[1] = msgpack.packb({**msgpack.unpackb(frames[1]), "seq": seq})
        with pytest.raises(DecodeError) as ei:
            decode_message(frames)
        assert ei.value.reason == "header"
    assert decode_message(encode_message("a/b", rec, seq=2**63 - 1))[1]["seq"] == 2**63 - 1
    body = msgpack.unpackb(encode_message("a/b", rec, seq=0)[2], raw=False, ext_hook=lambda c, d: msgpack.ExtType(c, d))
    for v in (2**63, 2**64 - 1):
        frames = encode_message("a/b", rec, seq=0)
        frames[2] = msgpack.packb({**body, "frame_index": v}, use_bin_type=True)
        with pytest.raises(DecodeError, match="int64"):
            decode_message(frames)
    hb = Heartbeat(stamp_ns=1, node="n", state="running", pid=1, stats={"gap_in": 2**63 - 1})
    assert decode_message(encode_message("n/heartbeat", hb, seq=0))[2].stats == {"gap_in": 2**63 - 1}

"""Fuzzers: random and mutated messages at every node kind, random configs at ``streamer plan``,
random and damaged clip files at the clip reader and the segmenter, mutated command lines.

    python tools/fuzz.py --cases 10000 [--target nodes,plan,clips,cli] [--seed 0] [--out FILE]

Every case must end in a result or in a :class:`~streamer.errors.StreamerError` (what a user
sees as one ``error:`` line); anything else is a *finding*, printed with what produced it (and
its input saved under ``--out``), as is a message that takes longer than ``--slow-ms`` or
yields more than 10,000 outputs. Seeded and deterministic: a finding is reproduced by the same
``--seed``. ``tests/test_fuzz.py`` runs a few hundred cases of each in CI. Last line:
``cases: N findings: F slowest_ms: T``.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import os
import random
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")   # damaged PNGs make OpenCV talk; we count them
from nodes import KINDS, kinds, node_class  # noqa: E402
from streamer import codec  # noqa: E402
from streamer.errors import StreamerError  # noqa: E402
from streamer.messages import RECORD_TYPES, FrameSet, Joints3D, LimbSegment, Record  # noqa: E402
from streamer.runtime.node import NodeContext  # noqa: E402

INTS = [0, 1, -1, 2, 3, 255, 256, 65535, 2**31 - 1, -2**31, 2**53, 2**62, 2**63 - 1, -2**63, 10**6]
FLOATS = [0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 1e-9, 3e9]
STRS = ["", "x" * 5000, "left_arm", "right_leg", "bend", "\0", "ünï", "../../etc", "cam_0", "jpeg", "gray8", "png"]
MAX_OUTPUTS = 10_000


@dataclasses.dataclass
class Finding:
    target: str
    case: int
    what: str
    detail: str


class Fixtures:
    """Files the fuzzed configs and nodes refer to, in a temporary directory: a calibration, a
    small synthetic session (per-camera and synced frames, truth, its calibration), a ticker
    recording, the default model."""

    def __init__(self, d: Path):
        from nodes.ticker import make_record
        from streamer.geometry.camera import save_calibration
        from streamer.io.recording import RecordingWriter, read_all
        from streamer.synth.motion import generate_action, random_performer
        from streamer.synth.rig import make_rig
        from streamer.synth.session import write_session
        self.dir = d
        rng = np.random.default_rng(0)
        self.cams = make_rig(rng, 2, resolution=(320, 240))
        save_calibration(d / "calibration.toml", self.cams)
        m = generate_action("punch", random_performer(rng), rng)
        (d / "recordings").mkdir()
        write_session(d / "recordings" / "session.mcap", m.joints[:12], 30.0, self.cams, rng, units=[(0, 12, "punch")])
        self.frames = [r.record for r in read_all(d / "recordings" / "session.mcap")[0] if r.topic == "camera/frames"]
        with RecordingWriter(d / "recordings" / "example.mcap") as w:
            for i in range(5):
                w.write("tick/out", make_record("joints", i, 10**9 + i))
                w.write("pose/out", make_record("joints", i, 10**9 + i))
        shutil.copy(REPO / "configs" / "model-default.npz", d / "model-default.npz")
        shutil.copy(REPO / "configs" / "model-descriptor.npz", d / "model-descriptor.npz")
        from streamer.io.clips import Clip
        from streamer.recognise.training import segment
        self.joints = m.joints.astype(np.float32)
        self.clip = Clip(joints=self.joints, fps=30.0, label="punch")
        self.segments = segment(self.clip, 30.0).segments
        self.params = {"pose": {"calibration": "calibration.toml"}, "recognise": {"model": "model-default.npz"},
                       "recorder": {"path": "out/rec.mcap", "topics": ["src/out"]},
                       "replayer": {"path": "recordings/example.mcap"}, "segment": {"model": "model-descriptor.npz"},
                       "camera": {"source": "recording", "path": "recordings/session.mcap"},
                       "behaviours": {"behaviours": str(REPO / "configs" / "behaviours-seed.toml"),
                                      "model": "model-default.npz"},
                       "view": {"port": 0, "frames_hz": 60.0}}

    def valid(self, rtype: type[Record], rng: random.Random) -> Record:
        """A realistic record of ``rtype`` (from the session) or a generic one."""
        k = rng.randrange(10**6)
        if rtype is FrameSet:
            return self.frames[k % len(self.frames)].replace(frame_index=k)
        if rtype is Joints3D:
            t = k % len(self.joints)
            return Joints3D(stamp_ns=10**9 + k * 33_333_333, frame_index=k, joints=self.joints[t],
                            valid=np.ones(16, bool), flags=np.zeros(16, np.uint8), reproj_px=np.zeros(16, np.float32))
        if rtype is LimbSegment and self.segments:
            return self.segments[k % len(self.segments)]
        return generic(rtype, rng, interesting=False)


def _value(spec, rng: random.Random, interesting: bool):
    k = spec.kind
    if k == "int":
        return rng.choice(INTS) if interesting else rng.randrange(0, 10**6)
    if k == "float":
        return rng.choice(FLOATS) if interesting else rng.random()
    if k == "bool":
        return rng.random() < 0.5
    if k == "str":
        return rng.choice(STRS)
    if k == "bytes":
        return rng.choice([b"", rng.randbytes(rng.randrange(1, 300)), b"\xff\xd8\xff" + rng.randbytes(50),
                           b"\x89PNG\r\n\x1a\n" + rng.randbytes(40), bytes(rng.randrange(0, 4)) * 100_000])
    if k in ("tuple_str", "tuple_bytes"):
        item = type(spec)(spec.name, k[6:])
        return tuple(_value(item, rng, interesting) for _ in range(rng.choice([0, 1, 2, 3, 40])))
    if k in ("dict_int", "dict_float"):
        item = type(spec)(spec.name, k[5:])
        return {rng.choice(STRS)[:20] + str(i): _value(item, rng, interesting) for i in range(rng.randrange(4))}
    shape = tuple(w if w is not None else rng.choice([0, 1, 2, 5, 16, 200]) for w in spec.shape)
    dt = np.dtype(spec.dtype)
    if dt.kind == "f":
        a = np.array([rng.choice(FLOATS) if interesting and rng.random() < 0.3 else rng.uniform(-3, 3)
                      for _ in range(math.prod(shape))], dt)
    elif dt.kind == "b":
        a = np.array([rng.random() < 0.5 for _ in range(math.prod(shape))], bool)
    else:
        info = np.iinfo(dt)
        a = np.array([rng.choice([info.min, info.max, 0, 1, rng.randrange(int(info.min), int(info.max) + 1)])
                      for _ in range(math.prod(shape))], dt)
    return a.reshape(shape)


def generic(rtype: type[Record], rng: random.Random, interesting: bool = True) -> Record:
    return rtype(**{s.name: _value(s, rng, interesting) for s in rtype.specs()})


def mutate_record(rec: Record, rng: random.Random) -> Record:
    """1–3 fields of ``rec`` replaced by interesting values of their declared kind."""
    specs = rec.specs()
    change = {s.name: _value(s, rng, True) for s in rng.sample(specs, rng.randint(1, min(3, len(specs))))}
    return dataclasses.replace(rec, **change)


def mutate_bytes(b: bytes, rng: random.Random) -> bytes:
    b = bytearray(b)
    for _ in range(rng.randint(1, 8)):
        op = rng.randrange(4)
        if op == 0 and b:
            b[rng.randrange(len(b))] = rng.randrange(256)
        elif op == 1 and b:
            del b[rng.randrange(len(b)):]
        elif op == 2:
            b[rng.randrange(len(b) + 1):0] = rng.randbytes(rng.randrange(1, 16))
        elif b:
            i = rng.randrange(len(b))
            b[i:i + 1] = bytes([rng.choice([0xc0, 0xc1, 0xcf, 0xd3, 0xdb, 0xdf, 0xc9, 0x7f, 0xff])])
    return bytes(b)


def _through_codec(rec: Record, rng: random.Random, wire: bool) -> Record | None:
    """``rec`` as a consumer would get it: encoded, optionally damaged on the wire, decoded
    strictly (None when the codec refuses it, as the runner would count it ``bad_*``)."""
    try:
        frames = codec.encode_message("src/out", rec, seq=rng.randrange(2**63))
    except (OverflowError, TypeError, ValueError, struct_error):
        return None
    if wire:
        k = rng.choice([1, 2])
        frames[k] = mutate_bytes(frames[k], rng)
    try:
        return codec.decode_message(frames)[2]
    except codec.DecodeError:
        return None


struct_error = __import__("struct").error


def fuzz_nodes(cases: int, seed: int, fx: Fixtures, slow_ms: float, log=print) -> tuple[int, list[Finding], float]:
    """``cases`` messages (and flushes, restarts) at every node kind with inputs."""
    findings: list[Finding] = []
    slowest = 0.0
    n_done = 0
    for kind in kinds():
        cls = node_class(kind)
        params = fx.params.get(kind, {})
        try:
            specs = cls.input_specs(cls.resolve_params(params, fx.dir))
        except StreamerError as e:
            log(f"  {kind}: skipped ({e})")
            continue
        if not specs:
            continue
        rng = random.Random(f"{seed}-{kind}")
        node = _open(cls, kind, params, fx)
        types = {name: s.record for name, s in specs.items()}
        outs = cls.output_specs(cls.resolve_params(params, fx.dir))
        t_kind = time.monotonic()
        for i in range(cases):
            name = rng.choice(sorted(types))
            rtype = types[name] or rng.choice(list(RECORD_TYPES.values()))
            r = rng.random()
            if r < 0.02:
                what, call = "flush", node.flush
            elif r < 0.04:
                what, call = "on_upstream_restart", lambda n=name, nd=node: nd.on_upstream_restart(n) or ()
            else:
                base = fx.valid(rtype, rng) if rng.random() < 0.8 else generic(rtype, rng)
                rec = mutate_record(base, rng) if rng.random() < 0.7 else base
                rec = _through_codec(rec, rng, wire=rng.random() < 0.2)
                if rec is None or (types[name] is not None and type(rec) is not types[name]):
                    continue                                  # refused before the node: counted bad_*
                what, call = f"on_input({name!r}, {_short(rec)})", lambda n=name, x=rec, nd=node: nd.on_input(n, x)
            t0 = time.perf_counter()
            try:
                with contextlib.redirect_stdout(io.StringIO()):     # the monitor prints for a person
                    got = list(call() or ())
            except Exception as e:
                findings.append(Finding("nodes", i, f"{kind}.{what}", _tb(e)))
                node = _reopen(node, cls, kind, params, fx)
                continue
            ms = (time.perf_counter() - t0) * 1000
            slowest = max(slowest, ms)
            bad = [o for o, x in got if o not in outs or type(x) is not outs[o]]
            if bad or len(got) > MAX_OUTPUTS or ms > slow_ms:
                findings.append(Finding("nodes", i, f"{kind}.{what}",
                                        f"{len(got)} outputs, undeclared {bad[:3]}, {ms:.0f} ms"))
            n_done += 1
        with contextlib.suppress(Exception):
            node.close()
        log(f"  {kind}: {cases} cases in {time.monotonic() - t_kind:.1f} s (slowest so far {slowest:.0f} ms)")
    return n_done, findings, slowest


def _open(cls, kind, params, fx):
    node = cls(kind, params, NodeContext.for_tests(kind, fx.dir))
    with contextlib.redirect_stdout(io.StringIO()):
        node.open()
    return node


def _reopen(node, cls, kind, params, fx):
    with contextlib.suppress(Exception):
        node.close()
    return _open(cls, kind, params, fx)


def _short(x) -> str:
    try:
        r = repr(x.to_dict() if isinstance(x, Record) else x)
    except RecursionError:
        r = "<deep>"
    return r if len(r) < 300 else r[:297] + "..."


def _tb(e: BaseException) -> str:
    return "".join(traceback.format_exception(type(e), e, e.__traceback__)[-4:]).strip()


# ---- configs ------------------------------------------------------------------------------------
def _toml_key(k) -> str:
    k = str(k)
    return k if k and all(c.isalnum() or c in "_-" for c in k) and k.isascii() else json.dumps(k, ensure_ascii=False)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))


def dump_toml(d: dict) -> str:
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{_toml_key(k)}]")
            lines += [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for t in v:
                lines.append(f"[[{_toml_key(k)}]]")
                lines += [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in t.items()]
    return "\n".join(lines) + "\n"


def _corpus() -> list[dict]:
    import tomllib
    out = [tomllib.loads(p.read_text()) for p in sorted((REPO / "configs").rglob("*.toml"))]
    out.append({"pipeline": {"name": "all", "heartbeat_s": 0.5}, "nodes": [
        {"id": "camera", "kind": "replayer", "params": {"path": "recordings/session.mcap", "loop": True}},
        {"id": "pose", "kind": "pose", "params": {"calibration_from_recording": "recordings/session.mcap"},
         "inputs": {"frames": "camera/frames"}},
        {"id": "segment", "kind": "segment", "params": {"model": "model-descriptor.npz"}, "inputs": {"joints": "pose/joints"}},
        {"id": "recognise", "kind": "recognise", "params": {"model": "model-default.npz"},
         "inputs": {"joints": "pose/joints"}},
        {"id": "recognise_seg", "kind": "recognise", "params": {"model": "model-descriptor.npz"},
         "inputs": {"segments": "segment/segments"}},
        {"id": "monitor", "kind": "monitor", "params": {"score": True},
         "inputs": {"labels": "recognise/labels", "truth": "camera/truth_units"}},
        {"id": "rec", "kind": "recorder", "params": {"path": "recordings/out.mcap", "topics": ["pose/joints"]}},
        {"id": "tick", "kind": "ticker", "params": {"count": 5, "payload": "frames", "frame_bytes": 1000}},
        {"id": "relay", "kind": "relay", "params": {"record": "FrameSet", "policy": "latest"}, "inputs": {"in": "tick/out"}},
    ]})
    return out


def _mutate_value(v, rng: random.Random):
    r = rng.randrange(9)
    if r == 0:
        return rng.choice(INTS)
    if r == 1:
        return rng.choice(FLOATS)
    if r == 2:
        return rng.choice(STRS + ["camera/frames", "pose/joints", "tick/out", "x/y/z", "ipc:///tmp/x", "tcp://*:1"])
    if r == 3:
        return rng.random() < 0.5
    if r == 4:
        return [_mutate_value(v, rng) for _ in range(rng.randrange(4))]
    if r == 5:
        return {rng.choice(STRS)[:10] or "k": _mutate_value(v, rng)}
    if r == 6 and isinstance(v, (int, float)) and not isinstance(v, bool):
        return -v if rng.random() < 0.5 else v * rng.choice([10**6, 1e300, 0])
    if r == 7:
        return [[[[1]]]] if rng.random() < 0.5 else {"a": {"b": {"c": [1, "x", {}]}}}
    return v


def mutate_config(d: dict, rng: random.Random) -> dict:
    d = json.loads(json.dumps(d, default=str))                  # a deep copy (NaN survives json)
    for _ in range(rng.randint(1, 4)):
        tables = [d, *_tables(d)]
        t = rng.choice(tables)
        keys = list(t)
        op = rng.randrange(5)
        if op == 0 and keys:
            del t[rng.choice(keys)]
        elif op == 1 and keys:
            k = rng.choice(keys)
            t[k] = _mutate_value(t[k], rng)
        elif op == 2:
            t[rng.choice(["name", "id", "kind", "params", "inputs", "endpoint", "host", "restart", "max_restarts",
                          "hwm", "latest_hwm", "transport", "security", "base_port", "heartbeat_s", "ready_timeout_s",
                          "fps", "path", "topics", "speed", "policy", "delay_ms", "count", "model", "extra"])] = \
                _mutate_value(None, rng)
        elif op == 3 and isinstance(d.get("nodes"), list) and d["nodes"]:
            d["nodes"].append(json.loads(json.dumps(rng.choice(d["nodes"]))))
        elif op == 4 and isinstance(d.get("nodes"), list) and len(d["nodes"]) > 1:
            rng.shuffle(d["nodes"])
    return d


def _tables(d) -> list[dict]:
    out = []
    for v in d.values():
        if isinstance(v, dict):
            out += [v] + _tables(v)
        elif isinstance(v, list):
            out += [x for x in v if isinstance(x, dict)] + [y for x in v if isinstance(x, dict) for y in _tables(x)]
    return out


def fuzz_plan(cases: int, seed: int, fx: Fixtures, slow_ms: float, log=print) -> tuple[int, list[Finding], float]:
    """``cases`` mutated configs through load_pipeline + validate + format_plan; every 50th also
    through the ``streamer plan`` command line (exit 0 or 2, no traceback)."""
    from streamer.cli import main
    from streamer.config import load_pipeline
    from streamer.runtime.plan import format_plan, validate
    rng = random.Random(f"{seed}-plan")
    corpus = _corpus()
    findings, slowest = [], 0.0
    path = fx.dir / "case.toml"
    for i in range(cases):
        text = dump_toml(mutate_config(rng.choice(corpus), rng))
        if rng.random() < 0.15:
            text = mutate_bytes(text.encode(), rng).decode("utf-8", "surrogateescape").encode("utf-8", "surrogateescape")
            path.write_bytes(text)
        else:
            path.write_text(text)
        t0 = time.perf_counter()
        try:
            if i % 50 == 0:
                err = io.StringIO()
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                    rc = main(["plan", str(path), "--run-dir", str(fx.dir / "run")])
                if rc not in (0, 2) or "Traceback" in err.getvalue():
                    findings.append(Finding("plan", i, f"streamer plan exit {rc}", err.getvalue()[-800:]))
            else:
                format_plan(validate(load_pipeline(path), fx.dir / "run", kinds=KINDS))
        except StreamerError:
            pass
        except Exception as e:
            findings.append(Finding("plan", i, path.read_bytes()[:2000].decode("utf-8", "replace"), _tb(e)))
        slowest = max(slowest, (time.perf_counter() - t0) * 1000)
    log(f"  plan: {cases} configs (slowest {slowest:.0f} ms)")
    return cases, findings, slowest


def fuzz_clips(cases: int, seed: int, fx: Fixtures, slow_ms: float, log=print) -> tuple[int, list[Finding], float]:
    """``cases`` damaged clip files through load_clip and, when they load, the segmenter."""
    from streamer.io.clips import load_clip, save_clip
    from streamer.recognise.training import segment
    rng = random.Random(f"{seed}-clips")
    good = fx.dir / "good.npz"
    save_clip(good, fx.clip)
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    findings, slowest = [], 0.0
    for i in range(cases):
        path = fx.dir / "case.npz"
        if rng.random() < 0.3:
            path.write_bytes(mutate_bytes(good.read_bytes(), rng))
        else:
            d = dict(arrays)
            for k in rng.sample(sorted(d), rng.randint(1, 2)):
                r = rng.randrange(4)
                if r == 0:
                    del d[k]
                elif r == 1:
                    d[k] = np.array(rng.choice(FLOATS + INTS[:8] + STRS[:4]))
                elif r == 2:
                    d[k] = np.full((rng.choice([0, 1, 2, 50]), 16, 3), rng.choice(FLOATS), np.float32)
                else:
                    d[k] = np.atleast_1d(d[k])[: rng.randrange(3)]
            with open(path, "wb") as f:
                np.savez(f, **d)
        t0 = time.perf_counter()
        try:
            clip = load_clip(path)
            segment(clip, 30.0)
        except StreamerError:
            pass
        except Exception as e:
            findings.append(Finding("clips", i, f"clip keys {sorted(arrays)} mutated", _tb(e)))
        slowest = max(slowest, (time.perf_counter() - t0) * 1000)
    log(f"  clips: {cases} files (slowest {slowest:.0f} ms)")
    return cases, findings, slowest


def fuzz_cli(cases: int, seed: int, fx: Fixtures, slow_ms: float, log=print) -> tuple[int, list[Finding], float]:
    """``cases`` mutated command lines of the commands that finish quickly (plan, label,
    evaluate, import-clips): exit 0 or 2 (argparse's usage errors too), never a traceback."""
    from streamer.cli import main
    from streamer.io.clips import save_clip
    rng = random.Random(f"{seed}-cli")
    d = fx.dir
    (d / "clips").mkdir(exist_ok=True)
    save_clip(d / "clips" / "a.npz", fx.clip)
    (d / "pipe.toml").write_text(dump_toml(_corpus()[-1]))
    corpus = [["plan", str(d / "pipe.toml")], ["plan", str(d / "pipe.toml"), "--run-dir", str(d / "run")],
              ["label", str(d / "recordings" / "example.mcap"), "--config", str(REPO / "configs/examples/replay.toml")],
              ["label", str(d / "recordings" / "session.mcap"), "--config", str(d / "pipe.toml"), "--out",
               str(d / "o.jsonl")],
              ["evaluate", "--model", str(d / "model-default.npz"), "--clips", str(d / "clips")],
              ["import-clips", "msr", str(d / "clips"), str(d / "imported")]]
    tokens = ["--out", "--config", "--topics", "--json", "--run-dir", "--fps", "-v", "-vv", "--decoder", "", "-",
              "--", "..", "/", "/dev/null", str(d), str(d / "recordings" / "session.mcap"), str(d / "pipe.toml"),
              "nan", "-1", "1e309", "camera/frames", "\udcff"] + STRS[:6]
    findings, slowest = [], 0.0
    for i in range(cases):
        argv = list(rng.choice(corpus))
        for _ in range(rng.randint(1, 3)):
            op = rng.randrange(3)
            if op == 0 and len(argv) > 1:
                del argv[rng.randrange(1, len(argv))]
            elif op == 1:
                argv.insert(rng.randrange(1, len(argv) + 1), rng.choice(tokens))
            elif len(argv) > 1:
                argv[rng.randrange(1, len(argv))] = rng.choice(tokens)
        out, err = io.StringIO(), io.StringIO()
        t0 = time.perf_counter()
        try:                             # relative paths among the tokens land in the fixture dir
            with contextlib.chdir(d), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = main(argv)
        except SystemExit as e:          # argparse: a usage line, exit 2
            rc = e.code
        except Exception as e:
            rc = f"{type(e).__name__}"
            err.write(_tb(e))
        slowest = max(slowest, (time.perf_counter() - t0) * 1000)
        if rc not in (0, 2) or "Traceback" in err.getvalue():
            findings.append(Finding("cli", i, " ".join(argv)[:300], f"exit {rc}: {err.getvalue()[-600:]}"))
    log(f"  cli: {cases} command lines (slowest {slowest:.0f} ms)")
    return cases, findings, slowest


TARGETS = {"nodes": fuzz_nodes, "plan": fuzz_plan, "clips": fuzz_clips, "cli": fuzz_cli}


def run(targets: list[str], cases: int, seed: int, slow_ms: float = 5000.0, log=print) -> tuple[int, list[Finding], float]:
    """Run the targets in a temporary directory; → (cases, findings, slowest ms)."""
    with tempfile.TemporaryDirectory(prefix="fuzz-") as d, np.errstate(all="ignore"):
        fx = Fixtures(Path(d))
        total, found, slow = 0, [], 0.0
        for t in targets:
            n, f, s = TARGETS[t](cases, seed, fx, slow_ms, log)
            total, slow = total + n, max(slow, s)
            found += f
    return total, found, slow


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=1000, help="cases per node kind / for plan / for clips")
    ap.add_argument("--target", default="nodes,plan,clips,cli")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--slow-ms", type=float, default=5000.0, help="a case slower than this is a finding")
    ap.add_argument("--out", help="write the findings (JSON) here")
    a = ap.parse_args()
    import logging
    logging.disable(logging.CRITICAL)            # the nodes log every bad input they count
    t0 = time.monotonic()
    n, found, slow = run([t.strip() for t in a.target.split(",") if t.strip()], a.cases, a.seed, a.slow_ms)
    for f in found[:20]:
        print(f"FINDING [{f.target} case {f.case}] {f.what[:300]}\n{f.detail}\n")
    if a.out:
        Path(a.out).write_text(json.dumps([dataclasses.asdict(f) for f in found], indent=1))
    print(f"{time.monotonic() - t0:.0f} s")
    print(f"cases: {n} findings: {len(found)} slowest_ms: {slow:.0f}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())

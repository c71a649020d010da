"""``streamer label RECORDING --config CONFIG``: run a pipeline's stages offline over a recording.

The config's non-source nodes (recorders excluded) run in this process, deterministically and
as fast as possible (:mod:`streamer.runtime.inline`). Recorded topics feed the inputs that
reference them; a recorded topic that an included node recomputes is ignored, unless it is
named with ``--topics`` (then its producer is left out and the recording feeds it). Nodes whose
inputs nothing can feed are left out. A pose node with ``calibration = "device"`` (an OAK) uses
the calibration the recording stores instead. Printed: every ``ActionLabel`` and
``BehaviourLabel`` output as a JSON line (or, when no node produces labels, the outputs of the
last stages).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from nodes import KINDS
from streamer.codec import to_jsonable
from streamer.commands import _plots
from streamer.commands._common import Progress, outcome
from streamer.config import load_pipeline
from streamer.errors import ConfigError
from streamer.export.session import RecordCollector
from streamer.io.atomic import atomic_path, ensure_dir, refuse_overwrite
from streamer.io.recording import RecordingReader, RecordingWriter
from streamer.io.replay import recording_channels, recording_message_count
from streamer.messages import ActionLabel, BehaviourLabel
from streamer.runtime.inline import InlineGraph
from streamer.runtime.plan import Plan, validate

HELP = "label a recording offline: run the config's stages over it in one process (JSON lines)"
OFFLINE_EXCLUDED = {"recorder", "view"}   # no files or web servers from an offline run


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="recorded session (.mcap)")
    p.add_argument("--config", required=True, help="pipeline TOML whose stages to run")
    p.add_argument("--out", help="write the results to this .jsonl or .mcap file instead of stdout")
    p.add_argument("--timeline", metavar="PNG", help="also draw the session's timeline: true units (if recorded), "
                                                     "final labels and each limb's primitives")
    p.add_argument("--topics", help="comma-separated recorded topics to feed (default: every recorded "
                                    "topic a stage needs and no included stage recomputes)")


def select(plan: Plan, recorded: set[str], forced: set[str]) -> tuple[list[str], set[str]]:
    """Nodes to run and recorded topics to feed them (see the module docstring)."""
    ids = {n.id for n in plan.nodes if not n.is_source and n.kind not in OFFLINE_EXCLUDED
           and not any(f"{n.id}/{o}" in forced for o in n.outputs)}
    while True:
        produced = {f"{i}/{o}" for i in ids for o in plan.node(i).outputs}
        drop = {i for i in ids if any(t.topic not in recorded and t.topic not in produced
                                      for t in plan.node(i).inputs.values())}
        if not drop:
            break
        ids -= drop
    feed = {t.topic for i in ids for t in plan.node(i).inputs.values() if t.topic not in produced}
    return [n.id for n in plan.topological() if n.id in ids], feed


def wanted_topics(plan: Plan, ids: list[str]) -> set[str]:
    """ActionLabel/BehaviourLabel outputs if any, else the outputs of nodes no included node consumes."""
    labels = {f"{i}/{o}" for i in ids for o, t in plan.node(i).outputs.items() if t in (ActionLabel, BehaviourLabel)}
    if labels:
        return labels
    consumed = {t.producer for i in ids for t in plan.node(i).inputs.values()}
    return {f"{i}/{o}" for i in ids if i not in consumed for o in plan.node(i).outputs}


def _refuse_not_mcap(path: str) -> None:
    """ConfigError when ``path`` is not an MCAP recording (e.g. a skeleton clip), saying what runs on it."""
    with open(path, "rb") as f:
        head = f.read(5)
    if head == b"\x89MCAP":
        return
    if head[:4] == b"PK\x03\x04" or path.endswith(".npz"):
        raise ConfigError(f"{path!r} is not an MCAP recording but a skeleton clip (.npz)",
                          f"score a clip with `streamer evaluate --model MODEL.npz --clips {path}`, or stream it "
                          "through a pipeline with a `clips` source node (nodes/clips.py) and `streamer run`")
    raise ConfigError(f"{path!r} is not an MCAP recording", "pass an .mcap file (from a recorder node, "
                      "`streamer synth` or `streamer demo`)")


def run(args: argparse.Namespace) -> int:
    if not Path(args.recording).is_file():
        raise ConfigError(f"recording {args.recording!r} not found", "pass the path of an .mcap file")
    _refuse_not_mcap(args.recording)
    pipeline = load_pipeline(args.config)
    for nc in pipeline.nodes:   # no device offline: the recorder stored its calibration in the recording
        if nc.params.get("calibration") == "device":
            nc.params = {k: v for k, v in nc.params.items() if k != "calibration"} | {
                "calibration_from_recording": str(Path(args.recording).resolve())}
    plan = validate(pipeline, kinds=KINDS)
    channels = recording_channels(args.recording)
    recorded = set(channels)
    forced = {t.strip() for t in (args.topics or "").split(",") if t.strip()}
    for t in sorted(forced - recorded):
        raise ConfigError(f"--topics: {t!r} is not in {args.recording}",
                          f"it holds: {', '.join(sorted(recorded)) or '(nothing)'}")
    ids, feed = select(plan, forced or recorded, forced)
    if not ids:
        raise ConfigError(f"no stage of {args.config} can run on {args.recording}",
                          f"its topics ({', '.join(sorted(recorded))}) feed none of the config's inputs")
    wanted = wanted_topics(plan, ids)
    produced = {f"{i}/{o}" for i in ids for o in plan.node(i).outputs}
    for out, flag in ((args.out, "--out"), (args.timeline, "--timeline")):
        refuse_overwrite(out, [args.recording, args.config], flag)
    if args.out and not args.out.endswith((".jsonl", ".mcap")):
        raise ConfigError(f"--out {args.out!r}: unknown format", "use a .jsonl or .mcap file name")
    timeline = RecordCollector(args.recording) if args.timeline else None
    if args.timeline:                          # fail before the work, not after it
        ensure_dir(Path(args.timeline).resolve().parent)
        made = {f"{i}/{o}" for i in ids for o, k in plan.node(i).outputs.items() if k is ActionLabel}
        _one_labels_row(args, made | {t for t, k in channels.items() if k == "ActionLabel"})
    reader = RecordingReader(args.recording)
    warm = Progress("opening stages (numba warm-up)", len(ids), "nodes")
    bar = None
    # written under a temporary name, renamed when done; an error mid-way still leaves a
    # complete --out file of everything before it — unless nothing was written (a stage that
    # failed to open): then an earlier --out file stays as it was
    sink = None

    def wrote() -> bool:
        return sink is not None and sink.n > 0
    with atomic_path(args.out, keep_partial=wrote) if args.out else contextlib.nullcontext() as tmp:
        sink = _Sink(tmp, args.out, plan)
        try:
            with InlineGraph(plan, ids, on_open=lambda nid: warm.update(note=nid)) as g:
                warm.close()
                bar = Progress(f"labelling {Path(args.recording).name}", recording_message_count(args.recording),
                               "messages", every=1000)
                for m in reader:
                    bar.update()
                    out = g.feed(m.topic, m.record) if m.topic in feed else []
                    sink.write([o for o in out if o[0] in wanted])
                    if timeline is not None:
                        for t, r in ([] if m.topic in produced else [(m.topic, m.record)]) + out:
                            timeline.add(t, r)
                out = g.flush()
                sink.write([o for o in out if o[0] in wanted])
                for t, r in out if timeline is not None else ():
                    timeline.add(t, r)
        except BaseException as e:
            warm.close(e)
            if bar is not None:
                bar.close(e)
            sink.close()
            if args.out and wrote():           # kept (keep_partial): say it is not the whole recording
                read = f"{bar.n} of {bar.total or '?'}" if bar is not None else "0"
                print(f"label {outcome(e)}: {args.out} holds only the part done, {sink.n} records "
                      f"from {read} messages", file=sys.stderr)
            raise
        warm.close()
        bar.close()
        sink.close()
    if timeline is not None:
        session = timeline.session()
        print(f"timeline -> {_plots.session_timeline(args.timeline, session, title=Path(args.recording).name)}",
              file=sys.stderr)
    if args.out:
        print(f"{sink.n} records from {reader.count} messages ({', '.join(sorted(wanted))}) -> {args.out}",
              file=sys.stderr)
    return 0


def _one_labels_row(args: argparse.Namespace, topics: set[str]) -> None:
    """ConfigError when the timeline's one row of final labels would hold two recognisers'."""
    if len(topics) > 1:
        raise ConfigError(f"--timeline draws one recogniser's labels; {args.recording} with {args.config} gives "
                          f"several ActionLabel topics ({', '.join(sorted(topics))})",
                          f"write them with --out X.jsonl, then `streamer export {args.recording} X.jsonl "
                          "--labels TOPIC --formats png`")


class _Sink:
    def __init__(self, path: Path | None, out: str | None, plan: Plan):
        """Write to ``path`` (None: stdout) in the format of the name ``out``."""
        self.n = 0
        self.mcap = RecordingWriter(path) if out and out.endswith(".mcap") else None
        if self.mcap is not None:
            self.mcap.attach("pipeline.toml", plan.pipeline.text.encode(), "application/toml")
            self.f = None
        else:
            self.f = open(path, "w") if path else sys.stdout

    def write(self, items) -> None:
        for topic, rec in items:
            self.n += 1
            if self.mcap is not None:
                self.mcap.write(topic, rec)
            else:
                self.f.write(json.dumps({"topic": topic, **to_jsonable(rec)}) + "\n")

    def close(self) -> None:
        if self.mcap is not None:
            self.mcap.close()
        elif self.f is not sys.stdout:
            self.f.close()
        else:
            self.f.flush()

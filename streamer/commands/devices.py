"""``streamer devices``: the cameras attached to this machine, and what they can deliver.

V4L2 webcams (path, name, driver, bus, pixel formats, sizes, frame rates) and DepthAI/OAK
devices (id, name, state), found without opening a stream (see
:mod:`streamer.capture.discovery`). Exit 0 also when nothing is found: the output then says
where to look. ``--json`` prints one JSON document for programs.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from streamer.capture.depthai import NO_DEVICE_REMEDY as DEPTHAI_HINT
from streamer.capture.discovery import DepthAIDevice, V4L2Device, list_depthai, list_v4l2
from streamer.capture.v4l2 import NO_DEVICE_REMEDY as V4L2_HINT

HELP = "list the V4L2 webcams and DepthAI (OAK) cameras attached, with their formats, sizes and rates"



def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--no-depthai", action="store_true", help="skip DepthAI discovery (≈ 0.5–1 s)")


def _rates(r: list[float]) -> str:
    return ", ".join(f"{x:g}" for x in r) + " fps" if r else "rate not reported"


def format_v4l2(devs: list[V4L2Device]) -> list[str]:
    cams = [d for d in devs if d.capture]
    lines = [f"V4L2 cameras: {len(cams)}" + (f" (and {len(devs) - len(cams)} other video nodes)"
                                             if len(devs) > len(cams) else "")]
    for d in devs:
        what = f"{d.name!r}" + (f" ({d.driver}, {d.bus})" if d.driver else "")
        if d.error:
            lines.append(f"  {d.path}  {what}: {d.error}")
            continue
        if not d.capture:
            lines.append(f"  {d.path}  {what}: no video capture (a metadata or output node)")
            continue
        lines.append(f"  {d.path}  {what}")
        for f in d.formats:
            lines.append(f"    {f.fourcc} ({f.description}):")
            for (w, h), r in sorted(f.sizes.items(), key=lambda kv: (-kv[0][0] * kv[0][1], kv[0])):
                lines.append(f"      {w}x{h} @ {_rates(r)}")
            lines += [f"      {x}" for x in f.ranges]
    if not cams:
        lines.append(f"  hint: {V4L2_HINT}")
    return lines


def format_depthai(devs: list[DepthAIDevice]) -> list[str]:
    lines = [f"DepthAI devices: {len(devs)}"]
    lines += [f"  {d.device_id}  {d.name}  state {d.state}" + (f", {d.protocol}" if d.protocol else "")
              + (f", {d.platform}" if d.platform else "") for d in devs]
    if not devs:
        lines.append(f"  hint: no DepthAI devices: {DEPTHAI_HINT}")
    return lines


def run(args: argparse.Namespace) -> int:
    v4l2 = list_v4l2()
    dai = [] if args.no_depthai else list_depthai()
    if args.json:
        doc = {"v4l2": [asdict(d) | {"formats": [asdict(f) | {"sizes": [[w, h, r] for (w, h), r in f.sizes.items()]}
                                                 for f in d.formats]} for d in v4l2],
               "depthai": None if args.no_depthai else [asdict(d) for d in dai]}
        print(json.dumps(doc, indent=1))
        return 0
    lines = format_v4l2(v4l2)
    if not args.no_depthai:
        lines += format_depthai(dai)
    if any(d.capture for d in v4l2):
        lines.append("use in configs/live-webcams.toml: devices = [\"/dev/videoN\", …] with a size, fps and "
                     "fourcc listed above")
    if dai:
        lines.append("use in configs/live-oak.toml: device_id = \"<id>\" (or \"\" for the first one)")
    print("\n".join(lines))
    return 0

"""What a recording stores besides messages: the files a pipeline names, and where a new take goes.

:func:`pipeline_attachments` turns the files named by a pipeline's node params (calibrations,
models; see :func:`streamer.runtime.plan.referenced_files`) and the calibrations DepthAI camera
nodes read from their devices into ``(name, data, media type)`` attachments:
``files/<path relative to the config dir>`` for each file and ``calibration.toml`` for the
calibration (the name ``pose``'s ``calibration_from_recording`` reads), copied from a source
recording when the pipeline takes its calibration from one.
"""
from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

from streamer.io.replay import recording_attachment

MAX_ATTACHMENT = 16 << 20
T = TypeVar("T")
TOML = "application/toml"


def create_new(path: Path, create: Callable[[Path], T]) -> T:
    """``create(path)``, or ``create`` of the first ``<stem>-<k><suffix>`` it does not raise
    FileExistsError on: ``create`` makes the file exclusively (``open(p, "xb")``), so two
    writers starting at the same moment never share one, and no file is written over."""
    k, cand = 0, path
    while True:
        try:
            return create(cand)
        except FileExistsError:
            k += 1
            cand = path.with_name(f"{path.stem}-{k}{path.suffix}")


def pipeline_attachments(referenced: Iterable[tuple[str, Path]], config_dir: Path,
                         device_calibrations: Iterable[Path] = (), log: logging.Logger | None = None
                         ) -> list[tuple[str, bytes, str]]:
    """Attachments for a new recording (see the module docstring).

    ``referenced``: (param name, file) pairs; ``device_calibrations``: calibration files written
    by DepthAI camera nodes (a missing one is logged: its camera has not published it).
    """
    log = log or logging.getLogger(__name__)
    out: list[tuple[str, bytes, str]] = []
    calib = None
    for param, f in referenced:
        if f.suffix == ".mcap":
            calib = calib or recording_attachment(f, "calibration.toml")
            continue
        if f.stat().st_size > MAX_ATTACHMENT:
            log.warning("not attaching %s (%d bytes > %d)", f, f.stat().st_size, MAX_ATTACHMENT)
            continue
        data = f.read_bytes()
        rel = os.path.relpath(f, config_dir)
        out.append((f"files/{f.name if rel.startswith('..') else rel}", data, "application/octet-stream"))
        if param == "calibration":
            calib = data
    for f in device_calibrations:
        if f.is_file():
            calib = f.read_bytes()
            out.append((f"files/{f.name}", calib, TOML))
        else:
            log.warning("no device calibration to store: %s was not written (is its camera node a depthai source?)", f)
    if calib is not None:
        out.append(("calibration.toml", calib, TOML))
    return out

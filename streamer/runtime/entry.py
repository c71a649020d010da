"""The command line of one child process of a launched pipeline:
``python -m <kinds.entry> CONFIG NODE_ID [--run-dir DIR] [-v]`` (``python -m nodes`` here)."""
from __future__ import annotations

import argparse
import faulthandler
import logging
import os
import signal
import sys
from pathlib import Path

from streamer.config import load_pipeline
from streamer.errors import StreamerError
from streamer.runtime import transport
from streamer.runtime.node import NodeKinds
from streamer.runtime.runner import EXIT_CONFIG, run_node


def main(argv: list[str] | None, kinds: NodeKinds) -> int:
    """Command line of one child process: ``python -m <kinds.entry> CONFIG NODE_ID [--run-dir D]``."""
    ap = argparse.ArgumentParser(prog=f"python -m {kinds.entry}",
                                 description="run one node of a pipeline (the launcher starts each child so)")
    ap.add_argument("config", help="pipeline TOML file")
    ap.add_argument("node_id", help="id of the node to run")
    ap.add_argument("--run-dir", default=None, help="directory for ipc sockets (default /tmp/streamer-<uid>/<name>)")
    ap.add_argument("-v", "--verbose", action="count", default=0)
    args = ap.parse_args(argv)
    os.environ.setdefault("DEPTHAI_TELEMETRY", "0")
    faulthandler.register(signal.SIGUSR1)  # `kill -USR1 <pid>` dumps every thread's stack
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), stream=sys.stderr,
                        format=f"%(asctime)s %(levelname)s [{args.node_id}] %(name)s: %(message)s")
    try:
        pipeline = load_pipeline(args.config)
        run_dir = Path(args.run_dir) if args.run_dir else transport.default_run_dir(pipeline)
    except StreamerError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_CONFIG
    return run_node(pipeline, args.node_id, run_dir, kinds=kinds)

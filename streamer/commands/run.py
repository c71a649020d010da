"""``streamer run CONFIG``: validate, print the plan, run one process per node."""
from __future__ import annotations

import argparse
import logging
import socket

from nodes import KINDS
from streamer.commands._common import add_config, add_run_dir
from streamer.config import load_pipeline
from streamer.errors import ConfigError
from streamer.runtime import transport
from streamer.runtime.launch import Launcher
from streamer.runtime.plan import Plan, PlannedNode, format_plan, validate

HELP = "run a pipeline: one process per node, restarts on crash, Ctrl-C stops everything"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config(p)
    p.add_argument("--seconds", type=float, help="stop this many seconds after every node is started and ready (warm-up excluded)")
    add_run_dir(p)
    p.add_argument("--only", help="comma-separated node ids to start (the others are assumed running)")
    p.add_argument("--host", help="this machine's name in the config's host keys (split pipelines); "
                                  "nodes with host = localhost or this machine's hostname also run")
    p.add_argument("--ready-timeout", type=float, default=120.0,
                   help="seconds to wait for a node's ready heartbeat before starting its producers")


def local_names(extra: str | None = None) -> set[str]:
    names = {"localhost", "127.0.0.1", socket.gethostname(), socket.getfqdn()}
    return names | ({extra} if extra else set())


def local_nodes(plan: Plan, only: str | None = None, host: str | None = None) -> list[PlannedNode]:
    """The nodes this machine starts: ``--only`` ids (all by default) whose host is this machine."""
    nodes = plan.nodes
    if only:
        want = [s.strip() for s in only.split(",") if s.strip()]
        for w in want:
            if w not in {n.id for n in nodes}:
                raise ConfigError(f"--only: no node {w!r} in {plan.pipeline.path.name}",
                                  f"node ids are: {', '.join(n.id for n in nodes)}")
        nodes = [n for n in nodes if n.id in want]
    here = local_names(host)
    nodes = [n for n in nodes if n.host in here]
    if not nodes:
        raise ConfigError(f"no node of {plan.pipeline.path.name} to start on this machine "
                          f"({', '.join(sorted(here))})", "pass --host NAME matching the nodes' host keys")
    return nodes


def run(args: argparse.Namespace) -> int:
    plan = validate(load_pipeline(args.config), args.run_dir, kinds=KINDS)
    print(format_plan(plan), flush=True)
    nodes = local_nodes(plan, args.only, args.host)
    logging.getLogger("streamer.launch").setLevel(logging.INFO)
    transport.secure_run_dir(plan.run_dir)
    launcher = Launcher(plan, nodes, ready_timeout=args.ready_timeout)
    launcher.claim()                 # a second run is said first (its OAK would look absent: in use)
    for n in nodes:                  # a camera not plugged in: said now, not after the others warmed up
        n.cls.preflight(n.params)
    return launcher.run(args.seconds)

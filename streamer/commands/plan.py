"""``streamer plan CONFIG``: validate a pipeline and print its plan; starts nothing."""
from __future__ import annotations

import argparse

from nodes import KINDS
from streamer.commands._common import add_config, add_run_dir
from streamer.config import load_pipeline
from streamer.runtime.plan import format_plan, validate

HELP = "validate a pipeline config and print its plan (start order, endpoints, topics); starts nothing"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config(p)
    add_run_dir(p)


def run(args: argparse.Namespace) -> int:
    plan = validate(load_pipeline(args.config), args.run_dir, kinds=KINDS)
    print(format_plan(plan))
    return 0

"""``streamer echo TOPIC...``: subscribe and print one JSON line per record (the reference consumer)."""
from __future__ import annotations

import argparse
import json
import sys

from streamer.codec import to_jsonable
from streamer.commands._common import add_run_dir
from streamer.errors import ConfigError

HELP = "subscribe to topics of a running pipeline and print one JSON line per record"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("topics", nargs="+", metavar="TOPIC", help='e.g. "pose/joints" or "recognise/heartbeat"')
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--config", help="pipeline TOML (endpoints are resolved from it)")
    g.add_argument("--endpoint", help="connect to this endpoint, e.g. tcp://127.0.0.1:47100")
    add_run_dir(p)
    p.add_argument("--count", type=int, default=None, help="exit after N records")
    p.add_argument("--seconds", type=float, default=None, help="exit after S seconds")
    p.add_argument("--curve-server-key", help="server public key (.key file or z85) for a remote endpoint")
    p.add_argument("--curve-client-key", help="this client's secret certificate (.key_secret)")
    p.add_argument("--keep-going", action="store_true", help="keep listening after producers report done")


def run(args: argparse.Namespace) -> int:
    from streamer.runtime.subscribe import subscribe
    if args.count is not None and args.count < 1:
        raise ConfigError(f"--count {args.count} must be ≥ 1")
    from nodes import KINDS
    sub = subscribe(args.topics, config=args.config, endpoint=args.endpoint, kinds=KINDS,
                    curve_server_public=args.curve_server_key, curve_client_secret=args.curve_client_key,
                    duration_s=args.seconds, run_dir=args.run_dir, stop_on_done=not args.keep_going)
    n = 0
    try:
        for topic, header, rec in sub:
            line = {"topic": topic, "seq": header["seq"]}
            line.update(to_jsonable(rec))
            sys.stdout.write(json.dumps(line) + "\n")
            sys.stdout.flush()
            n += 1
            if args.count is not None and n >= args.count:
                break
    except KeyboardInterrupt:
        pass
    finally:                    # (a closed stdout, `streamer echo … | head`, ends quietly in streamer.cli)
        sub.close()
        bad = {k: v for k, v in sub.stats.items() if k.startswith("bad_")}
        if bad:
            print(f"echo: skipped malformed messages: {bad}", file=sys.stderr)
    return 0

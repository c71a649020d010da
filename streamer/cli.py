"""``streamer`` command line. Each sub-command is a module in :mod:`streamer.commands`
defining ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.

Errors the user can fix (:class:`~streamer.errors.StreamerError`) print one line and exit 2; so
do a file system refusal (OSError: permission, full disk …) and running out of memory (``-vv``
keeps their traceback). A closed stdout (``streamer plan X | head``) ends the command quietly.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import sys

from streamer import commands
from streamer.errors import StreamerError


def _command_modules() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; given ``argv`` naming a sub-command, only that command's module is imported
    (some import OpenCV/numba/scipy, seconds that ``streamer plan`` should not pay)."""
    # no abbreviations: `synth-clips --n 1` was taken as --noise-mm 1, silently
    p = argparse.ArgumentParser(prog="streamer", description="Live action recognition from two synchronised cameras.",
                                allow_abbrev=False)
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    names = _command_modules()
    chosen = next((a.replace("-", "_") for a in argv or () if not a.startswith("-")), None)
    for name in [chosen] if chosen in names else names:
        mod = importlib.import_module(f"streamer.commands.{name}")
        sp = sub.add_parser(name.replace("_", "-"), help=mod.HELP, description=mod.HELP, allow_abbrev=False)
        sp.add_argument("-v", "--verbose", action="count", default=0, dest="verbose_after",
                        help="more logging (-vv for debug; also before the command)")
        mod.add_arguments(sp)
        sp.set_defaults(_run=mod.run)
    return p


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("DEPTHAI_TELEMETRY", "0")
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    args.verbose += getattr(args, "verbose_after", 0)     # -v before and after the command add up
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        rc = int(args._run(args) or 0)
        if sys.stdout is not None:
            sys.stdout.flush()          # here, where a closed pipe is caught (not at exit)
        return rc
    except StreamerError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:             # `streamer plan X | head`: the reader has all it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (OSError, MemoryError) as e:  # the file system or the machine refused: one line, no traceback
        if args.verbose >= 2:
            raise
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        print(f"error: {getattr(e, 'strerror', None) or type(e).__name__}{where} — check the path, free space "
              "and permissions (-vv shows the traceback)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

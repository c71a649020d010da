"""``streamer behaviours mine|check|label``: behaviour units — recurring sequences of action units.

``mine SRC... --out behaviours.toml`` finds the recurring sequences in the action-unit timelines
of clip files, recordings or ``streamer label`` outputs (:mod:`streamer.behaviours.mine`) and
writes them as a behaviour file; ``check FILE`` validates a (hand-written) behaviour file,
against a model's classes with ``--model``; ``label SRC... --behaviours FILE`` runs the live
tracker over the sources' final units offline and prints the BehaviourLabels as JSON lines, after
checking the file against the classes of ``--model`` or, without it, of the recognised labels.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys

from streamer.errors import ConfigError
from streamer.io.atomic import atomic_path, atomic_write, refuse_overwrite

HELP = "behaviour units: mine recurring sequences of action units, check behaviour files, label offline"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    m = sub.add_parser("mine", allow_abbrev=False, help="mine recurring sequences of action units into a behaviour file")
    m.add_argument("src", nargs="+", help="clip files (.npz), recordings (.mcap), `streamer label` outputs (.jsonl), "
                                          "directories or globs; one timeline each")
    m.add_argument("--out", required=True, help="behaviour file to write (.toml)")
    m.add_argument("--support", type=float, default=3,
                   help="minimum occurrences (≥ 2), or a fraction of the timelines in (0, 1) (default 3)")
    m.add_argument("--max-gap", type=float, default=2.0, metavar="S",
                   help="still time allowed between consecutive units of a behaviour, s (default 2)")
    m.add_argument("--max-skip", type=int, default=0, metavar="K",
                   help="other units allowed between consecutive units of a behaviour (default 0)")
    m.add_argument("--adjacent-steps", action="store_true",
                   help="with --max-skip: every step of a behaviour must also occur with no unit between (at the "
                        "support); skips then only tolerate inserted units")
    m.add_argument("--min-length", type=int, default=2, help="action units per behaviour, at least (default 2)")
    m.add_argument("--max-length", type=int, default=6, help="action units per behaviour, at most (default 6)")
    m.add_argument("--min-confidence", type=float, default=0.0,
                   help="ignore recognised units whose posterior of their own label is lower (default 0)")
    m.add_argument("--min-duration", type=float, default=0.0, metavar="S",
                   help="ignore units shorter than this, s (a recogniser's fragments; default 0)")
    m.add_argument("--merge-repeats", action="store_true", help="fuse runs of one label into one unit first")
    m.add_argument("--max-behaviours", type=int, default=50, help="select at most this many (default 50)")
    m.add_argument("--topic", help="recordings/label outputs: the topic to read (default: the ActionLabel topic, "
                                   "else truth/units)")
    c = sub.add_parser("check", allow_abbrev=False, help="validate a behaviour file (and its classes against a model)")
    c.add_argument("file", help="behaviour file (.toml)")
    c.add_argument("--model", help="recognition model whose classes the behaviours must use")
    lab = sub.add_parser("label", allow_abbrev=False, help="run the live behaviour tracker offline over sources' final units")
    lab.add_argument("src", nargs="+", help="recordings (.mcap) or `streamer label` outputs (.jsonl) with ActionLabels, "
                                            "or clip files")
    lab.add_argument("--behaviours", required=True, help="behaviour file (.toml)")
    lab.add_argument("--model", help="recognition model whose classes the behaviours must use (default: the "
                                     "classes the sources' ActionLabels carry)")
    lab.add_argument("--out", help="write JSON lines here instead of stdout")
    lab.add_argument("--topic", help="the topic to read (as for mine)")
    lab.add_argument("--provisional", action="store_true", help="also print provisional BehaviourLabels")


def _mine(args) -> int:
    from streamer.behaviours.mine import MineParams, mine
    from streamer.behaviours.sets import dumps_behaviours
    from streamer.behaviours.timeline import load_timelines
    if not args.out.endswith(".toml"):
        raise ConfigError(f"--out {args.out!r}: a behaviour file is TOML", "name it *.toml")
    p = MineParams(min_support=args.support, max_gap_s=args.max_gap, max_skip=args.max_skip,
                   min_length=args.min_length, max_length=args.max_length, min_confidence=args.min_confidence,
                   merge_repeats=args.merge_repeats, max_behaviours=args.max_behaviours,
                   min_duration_s=args.min_duration, adjacent_steps=args.adjacent_steps)
    p.check()
    refuse_overwrite(args.out, args.src)
    tls = load_timelines(args.src, args.topic)
    bs = mine(tls, p)
    bs.mining["sources"] = [t.source for t in tls][:50]
    atomic_write(args.out, dumps_behaviours(bs, "streamer behaviours mine " + " ".join(sys.argv[3:])))
    m = bs.mining
    print(f"{m['timelines']} timelines, {m['units']} units, {m['seconds']:.0f} s; support ≥ {m['support']}, "
          f"gap ≤ {p.max_gap_s:g} s, skip ≤ {p.max_skip}, length {p.min_length}..{p.max_length}: "
          f"{len(bs.patterns)} frequent sequences, {len(bs.behaviours)} behaviours -> {args.out}")
    for b in bs.behaviours:
        st = b.stats
        print(f"  {st['rank']:2d}. {b.name:40s} support {st['support']:3d} in {st['sequences']:3d} timelines  "
              f"gain {st['gain_bits']:7.1f} bits  duration {st['duration_s'][1] if st['duration_s'] else 0:.1f} s")
    kept = {tuple(b.sequence) for b in bs.flat()}
    left = sorted((r for r in bs.patterns if tuple(r["sequence"]) not in kept),
                  key=lambda r: (-r["support"], -len(r["sequence"]), r["sequence"]))
    if left:
        print("  frequent, not kept (they do not shorten the description of these timelines; more timelines, or "
              f"[[pattern]] in {args.out}): " + ", ".join(f"{'+'.join(r['sequence'])} ({r['support']})" for r in left[:5])
              + (f", … {len(left) - 5} more" if len(left) > 5 else ""))
    return 0


def _check(args) -> int:
    from streamer.behaviours.sets import load_behaviours
    classes = None
    if args.model:
        from streamer.recognise.model import load_model
        classes = load_model(args.model).classes
    bs = load_behaviours(args.file, classes, f"the model {args.model}")
    for b in bs.flat():
        gaps = sorted(set(b.max_gap_s))
        print(f"{b.name}: {' '.join(b.sequence)} (gap ≤ {', '.join(f'{g:g}' for g in gaps) or '-'} s, rate {b.rate:.3g})")
    print(f"ok: {len(bs.behaviours)} behaviours" + (f", classes checked against {args.model}" if args.model else ""))
    return 0


def _label(args) -> int:
    from streamer.behaviours.hmm import TrackerParams
    from streamer.behaviours.sets import load_behaviours
    from streamer.behaviours.timeline import load_timelines
    from streamer.behaviours.tracker import BehaviourTracker
    from streamer.codec import to_jsonable
    refuse_overwrite(args.out, [*args.src, args.behaviours, *([args.model] if args.model else [])])
    tls = load_timelines(args.src, args.topic)
    bs = None
    for classes, source in _known_classes(tls, args.model):
        bs = load_behaviours(args.behaviours, classes, source)
    bs = bs or load_behaviours(args.behaviours)
    tp = TrackerParams(merge_repeats=bool(bs.mining.get("merge_repeats", False)))
    n = 0
    # to a file: through a temporary name, kept up to where it stopped if interrupted (JSON lines)
    with contextlib.ExitStack() as stack:
        f = stack.enter_context(open(stack.enter_context(atomic_path(args.out, keep_partial=True)), "w")) \
            if args.out else sys.stdout
        for tl in tls:
            tr = BehaviourTracker(bs, tp)
            out = []
            for u in tl.units:
                out += tr.update(u, u.end_ns)
            out += tr.flush()
            for b in out:
                if b.final or args.provisional:
                    f.write(json.dumps({"source": tl.name, **to_jsonable(b)}) + "\n")
                    n += b.final
    if args.out:
        print(f"{n} final behaviours from {len(tls)} timelines -> {args.out}", file=sys.stderr)
    return 0


def _known_classes(tls, model: str | None) -> list[tuple[tuple[str, ...], str]]:
    """The class lists a behaviour file must fit, each with who knows it: the model's, else each
    distinct list the timelines' recognised units carry (none for clips and truth units)."""
    if model:
        from streamer.recognise.model import load_model
        return [(tuple(load_model(model).classes), f"the model {model}")]
    seen: dict[tuple[str, ...], str] = {}
    for tl in tls:
        for u in tl.units:
            if u.classes and u.classes not in seen:
                seen[u.classes] = f"the recogniser of {tl.source}"
    return list(seen.items())


def run(args) -> int:
    actions = {"mine": _mine, "check": _check, "label": _label}
    if args.action not in actions:
        raise ConfigError("streamer behaviours needs an action", "use: streamer behaviours mine|check|label ...")
    return actions[args.action](args)

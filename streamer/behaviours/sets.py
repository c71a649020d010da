"""Behaviour files: a TOML list of named sequences of action units, hand-written or mined.

Minimal hand-written file::

    max_gap_s = 2.0                      # default gap for every behaviour (optional)

    [[behaviour]]
    name = "pick_up"
    sequence = ["bend", "bend_up"]

    [[behaviour]]
    name = "pick_and_throw"
    sequence = ["pick_up", "punch"]      # an element may name another behaviour
    max_gap_s = [1.5]                    # one value, or one per step (len(sequence) − 1)

A sequence element is an action-unit class or the name of another behaviour of the file
(expanded in place, with that behaviour's own gaps); references must not form a cycle.
``max_gap_s`` bounds the still time from one unit's end to the next unit's start. Optional keys
per behaviour: ``rate`` (prior: occurrences per action unit, used by the live tracker; mined
files hold the measured one) and the mined statistics ``support``, ``sequences``, ``gain_bits``,
``rank``, ``duration_s`` ([10 %, median, 90 %] s) and ``occurrences`` ([timeline, start s,
end s] rows). Top-level ``classes`` (optional) lists the unit classes the file is about;
``[background]`` (optional; mined files have it) counts, per class, the units that belong to no
behaviour — the live tracker's model of everything else (without it: every class alike);
``[mining]`` records how a mined file was made; ``[[pattern]]`` rows (mined files) list every
frequent sequence with its statistics — informational, the live tracker uses ``[[behaviour]]``.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamer.errors import ConfigError
from streamer.geometry.camera import toml_value

#: gap used when neither the behaviour nor the file gives ``max_gap_s`` (seconds)
DEFAULT_GAP_S = 2.0
#: prior rate (occurrences per action unit) of a behaviour without ``rate``
DEFAULT_RATE = 0.05
FORMAT = "streamer-behaviours"
STAT_KEYS = ("support", "sequences", "gain_bits", "rank", "duration_s", "occurrences")
_KEYS = {"name", "sequence", "max_gap_s", "rate", *STAT_KEYS}
_TOP = {"format", "version", "classes", "max_gap_s", "mining", "background", "behaviour", "pattern"}


@dataclass(frozen=True)
class Behaviour:
    """One behaviour: ``sequence`` of classes (or behaviour names, before :meth:`BehaviourSet.flat`),
    ``max_gap_s`` (len(sequence) − 1,) seconds, prior ``rate`` per unit, mined ``stats``."""

    name: str
    sequence: tuple[str, ...]
    max_gap_s: tuple[float, ...]
    rate: float = DEFAULT_RATE
    stats: dict[str, Any] = field(default_factory=dict, compare=False)

    def to_table(self) -> dict[str, Any]:
        gaps = self.max_gap_s
        g: Any = gaps[0] if gaps and all(x == gaps[0] for x in gaps) else list(gaps)
        out = {"name": self.name, "sequence": list(self.sequence), "max_gap_s": g if gaps else DEFAULT_GAP_S,
               "rate": round(self.rate, 6)}
        out.update({k: self.stats[k] for k in STAT_KEYS if k in self.stats})
        return out


@dataclass
class BehaviourSet:
    """The behaviours of a file, as written (references unexpanded); see the module docstring."""

    behaviours: list[Behaviour]
    classes: tuple[str, ...] | None = None
    mining: dict[str, Any] = field(default_factory=dict)
    patterns: list[dict[str, Any]] = field(default_factory=list)
    path: str = ""
    background: dict[str, int] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return [b.name for b in self.behaviours]

    def flat(self) -> list[Behaviour]:
        """Every behaviour with its references expanded: sequences of unit classes only."""
        by = {b.name: b for b in self.behaviours}
        memo: dict[str, Behaviour] = {}

        def expand(name: str, stack: tuple[str, ...]) -> Behaviour:
            if name in stack:
                cyc = " → ".join(stack[stack.index(name):] + (name,))
                raise ConfigError(f"{self._where()}: behaviour {name!r} is cyclic ({cyc})",
                                  "a behaviour may name other behaviours, but not itself through them")
            if name in memo:
                return memo[name]
            b = by[name]
            seq: list[str] = []
            gaps: list[float] = []
            for i, el in enumerate(b.sequence):
                part = expand(el, stack + (name,)) if el in by else None
                if seq:
                    gaps.append(b.max_gap_s[i - 1])
                seq += part.sequence if part else [el]
                gaps += part.max_gap_s if part else []
            memo[name] = Behaviour(b.name, tuple(seq), tuple(gaps), b.rate, b.stats)
            return memo[name]

        return [expand(b.name, ()) for b in self.behaviours]

    def unit_classes(self) -> set[str]:
        """The action-unit classes the behaviours use."""
        return {c for b in self.flat() for c in b.sequence}

    def check_classes(self, classes: list[str] | tuple[str, ...], source: str = "the model") -> None:
        """ConfigError naming the first behaviour that uses a class not in ``classes``."""
        known = set(classes)
        for b in self.flat():
            bad = [c for c in b.sequence if c not in known]
            if bad:
                raise ConfigError(f"{self._where()}: behaviour {b.name!r} names unknown class {bad[0]!r}",
                                  f"{source} knows: {', '.join(sorted(known))}")

    def _where(self) -> str:
        return f"behaviour file {self.path}" if self.path else "behaviour set"


def _fail(path: str, problem: str, remedy: str | None = None) -> ConfigError:
    return ConfigError(f"behaviour file {path}: {problem}", remedy)


def _gaps(path: str, where: str, v: Any, n_steps: int) -> tuple[float, ...]:
    vals = v if isinstance(v, list) else [v] * n_steps
    if len(vals) != n_steps or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals):
        raise _fail(path, f"{where}: max_gap_s = {v!r} must be a number or a list of {n_steps}",
                    "one gap in seconds per step between consecutive units")
    if any(not (x >= 0 and math.isfinite(x)) for x in vals):
        raise _fail(path, f"{where}: max_gap_s = {v!r} must be ≥ 0 and finite")
    return tuple(float(x) for x in vals)


def _check_names(path: str, names: list[str], classes: list[str] | tuple[str, ...], source: str) -> None:
    """ConfigError naming a behaviour called like one of ``classes`` (it would replace that class
    in every sequence naming it)."""
    if clash := sorted(set(names) & set(classes)):
        raise _fail(path, f"behaviour {clash[0]!r} has the name of a unit class ({source} knows {clash[0]!r})",
                    f"rename the behaviour (e.g. {clash[0] + '_seq'!r}): a name equal to a class would stand for the "
                    "behaviour, not the class, in every sequence")


def parse_behaviours(raw: dict[str, Any], path: str = "", classes: list[str] | tuple[str, ...] | None = None,
                     source: str = "the model") -> BehaviourSet:
    """Validate a parsed behaviour file (see the module docstring); ConfigError names the problem.

    ``classes`` (a model's or a recogniser's labels', called ``source`` in messages), when known,
    are checked too: behaviours must use only them and none may be named like one.
    """
    path = path or "(text)"
    if unknown := sorted(set(raw) - _TOP):
        raise _fail(path, f"unknown key {unknown[0]!r}", f"top-level keys are {', '.join(sorted(_TOP))}")
    if raw.get("format", FORMAT) != FORMAT:
        raise _fail(path, f"format = {raw['format']!r}", f"a behaviour file has format = {FORMAT!r} or none")
    listed = raw.get("classes")
    if listed is not None and (not isinstance(listed, list) or not all(isinstance(c, str) and c for c in listed)):
        raise _fail(path, "classes must be a list of class names")
    default_gap = _gaps(path, "file", raw.get("max_gap_s", DEFAULT_GAP_S), 1)[0]
    rows = raw.get("behaviour", [])
    if not isinstance(rows, list) or not rows:
        raise _fail(path, "no [[behaviour]] tables", "add at least one: name = \"...\", sequence = [\"...\", ...]")
    out: list[Behaviour] = []
    for i, r in enumerate(rows):
        where = f"behaviour {i + 1}"
        if not isinstance(r, dict):
            raise _fail(path, f"{where} is not a table", "write it as [[behaviour]]")
        if unknown := sorted(set(r) - _KEYS):
            raise _fail(path, f"{where}: unknown key {unknown[0]!r}", f"keys are {', '.join(sorted(_KEYS))}")
        name = r.get("name")
        if not isinstance(name, str) or not name.strip():
            raise _fail(path, f"{where}: missing name", "give each behaviour name = \"...\"")
        where = f"behaviour {name!r}"
        seq = r.get("sequence")
        if not isinstance(seq, list) or not all(isinstance(x, str) and x for x in seq):
            raise _fail(path, f"{where}: sequence must be a list of class or behaviour names")
        if not seq:
            raise _fail(path, f"{where}: empty sequence", "list at least one action-unit class")
        gaps = _gaps(path, where, r.get("max_gap_s", default_gap), len(seq) - 1)
        rate = r.get("rate", DEFAULT_RATE)
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 < rate < 1:
            raise _fail(path, f"{where}: rate = {rate!r} must be in (0, 1)", "occurrences per action unit")
        out.append(Behaviour(name, tuple(seq), gaps, float(rate), {k: r[k] for k in STAT_KEYS if k in r}))
    names = [b.name for b in out]
    if dup := sorted({n for n in names if names.count(n) > 1}):
        raise _fail(path, f"behaviour {dup[0]!r} is defined twice", "give each behaviour its own name")
    for known, src in ((listed, "its classes list"), (classes, source)):
        _check_names(path, names, known or (), src)   # before cycles: `kick = ["kick", ...]` is a clash
    bg = raw.get("background", {})
    if not isinstance(bg, dict) or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in bg.values()):
        raise _fail(path, "[background] must map class names to unit counts ≥ 0")
    bs = BehaviourSet(out, tuple(listed) if listed else None, dict(raw.get("mining", {})),
                      list(raw.get("pattern", [])), path, dict(bg))
    bs.flat()                                    # cycles → ConfigError
    if bs.classes:
        bs.check_classes(bs.classes, "its classes list")
    if classes is not None:
        bs.check_classes(classes, source)
    return bs


def load_behaviours(path: str | Path, classes: list[str] | tuple[str, ...] | None = None,
                    source: str = "the model") -> BehaviourSet:
    """Read and validate a behaviour file; with ``classes`` (a model's, or the labels' — ``source``
    in messages) also check the classes it names and that no behaviour is named like one."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"behaviour file {str(p)!r} not found",
                          "write one by hand or mine one with `streamer behaviours mine SRC... --out FILE`")
    try:
        raw = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise _fail(str(p), f"not valid TOML ({e})") from None
    return parse_behaviours(raw, str(p), classes, source)


def dumps_behaviours(bs: BehaviourSet, header: str = "") -> str:
    """The TOML text of a behaviour set (mined statistics and patterns included)."""
    lines = [f"# {ln}" for ln in header.splitlines()] + [f"format = {toml_value(FORMAT)}", "version = 1"]
    if bs.classes:
        lines.append(f"classes = {toml_value(list(bs.classes))}")
    for table, values in (("mining", bs.mining), ("background", bs.background)):
        if values:
            lines += ["", f"[{table}]"] + [f"{_key(k)} = {toml_value(v)}" for k, v in values.items()]
    for table, rows in (("behaviour", [b.to_table() for b in bs.behaviours]), ("pattern", bs.patterns)):
        for row in rows:
            lines += ["", f"[[{table}]]"] + [f"{k} = {toml_value(v)}" for k, v in row.items()]
    return "\n".join(lines) + "\n"


def _key(k: str) -> str:
    """A TOML key: bare when it can be, else quoted."""
    return k if k and all(c.isalnum() or c in "_-" for c in k) else toml_value(k)

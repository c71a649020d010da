"""Declared settings: :class:`Param` (a type, a default and a range) and the one checker of them.

Node parameters (``Node.params``) and the ``[pipeline]`` keys (:mod:`.settings`) are declared
with :class:`Param`; :func:`check_value` checks a configured value against its declaration, so
``streamer plan`` refuses a bad value with one line (type, range, choices, list items, input
files that must exist, output files that must be writable) before anything starts::

    "fps": Param(float, 30.0, "requested rate", min=0.1, max=1000.0)
    "encoding": Param(str, "jpeg", "image encoding", choices=("jpeg", "png", "gray8"))
    "devices": Param(list, [], "v4l2 devices", items=(int, str), length=(0, 16))
"""
from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from streamer.errors import ConfigError, StreamerError

#: longest string a param may hold (paths, names); longer ones are refused, not truncated
MAX_STR = 4096


@dataclass(frozen=True)
class Param:
    """A declared parameter.

    Parameters
    ----------
    type : type or tuple of types
        Accepted value types (an int is accepted for ``float``; a bool never for ``int``).
    default : any
        Used when the key is absent (``None`` = unset; not checked).
    help : str
        One line shown in errors.
    required : bool
        The key must be given.
    path : bool
        An input file (relative to the config's directory); it must exist and be a file.
    output : bool
        An output file; its directory must exist or be creatable, and be writable.
    min, max : float, optional
        Inclusive range of a number, or of every number in a list / dict.
    choices : tuple, optional
        The allowed values (of the value, or of every item of a list).
    items : type or tuple of types, optional
        Type of every item of a list (or value of a dict).
    length : (int, int or None), optional
        Allowed length of a list, dict or string (default: strings ≤ 4096 characters,
        lists and dicts ≤ 4096 items).
    check : callable, optional
        ``check(value)`` raises ConfigError (or ValueError/TypeError) for what the fields
        above cannot say (e.g. a dict of IK overrides: ``IKParams.from_dict``).
    literals : tuple, optional
        Values of a ``path``/``output`` param that are words, not files (pose's
        ``calibration = "device"``).
    """

    type: type | tuple[type, ...]
    default: Any = None
    help: str = ""
    required: bool = False
    path: bool = False
    output: bool = False
    min: float | None = None
    max: float | None = None
    choices: tuple | None = None
    items: type | tuple[type, ...] | None = None
    length: tuple[int, int | None] | None = None
    check: Callable[[Any], Any] | None = None
    literals: tuple = ()

    def describe(self) -> str:
        """The accepted values in a few words (for remedies)."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        types = self.type if isinstance(self.type, tuple) else (self.type,)
        what = " or ".join(t.__name__ for t in types)
        if self.min is not None and self.max is not None:
            return f"{what} in [{self.min:g}, {self.max:g}]"
        if self.min is not None:
            return f"{what} ≥ {self.min:g}"
        if self.max is not None:
            return f"{what} ≤ {self.max:g}"
        return what


def _types(t: type | tuple[type, ...]) -> tuple[type, ...]:
    return t if isinstance(t, tuple) else (t,)


def _typed(v: Any, types: tuple[type, ...]) -> Any:
    """``v`` converted/accepted as one of ``types``, or raise TypeError."""
    if type(v) is int and float in types and int not in types:
        v = float(v)
    if not isinstance(v, types) or (type(v) is bool and bool not in types):
        raise TypeError(f"has type {type(v).__name__}, expected {' or '.join(t.__name__ for t in types)}")
    return v


def _number(v: Any, spec: Param) -> None:
    if type(v) is float and not math.isfinite(v):
        raise ValueError(f"is not a finite number (use {spec.describe()})")
    if type(v) in (int, float):
        if spec.min is not None and v < spec.min:
            why = "negative" if spec.min == 0 else f"below {spec.min:g}"
            raise ValueError(f"is out of range: {why} (use {spec.describe()})")
        if spec.max is not None and v > spec.max:
            raise ValueError(f"is out of range: above {spec.max:g} (use {spec.describe()})")


def _scalar(v: Any, spec: Param) -> None:
    if type(v) is str:
        if len(v) > MAX_STR or "\0" in v:
            raise ValueError(f"is not a usable string ({len(v)} characters{', a NUL' if chr(0) in v else ''})")
    else:
        _number(v, spec)
    if spec.choices is not None and v not in spec.choices:
        raise ValueError(f"is unknown: use {spec.describe()}")


def _length(v: Any, spec: Param) -> None:
    lo, hi = spec.length if spec.length is not None else (0, MAX_STR)
    if len(v) < lo or (hi is not None and len(v) > hi):
        rng = f"{lo}..{hi}" if hi is not None else f"≥ {lo}"
        raise ValueError(f"has {len(v)} items/characters (allowed: {rng})")


def check_value(spec: Param, v: Any) -> Any:
    """``v`` checked against ``spec`` (type, range, choices, items, ``check``); the value to use
    (ints widened to float where a float is declared). Raises ValueError/TypeError naming the
    problem; :func:`check_param` turns it into a one-line ConfigError."""
    v = _typed(v, _types(spec.type))
    if isinstance(v, (list, dict, str)):
        _length(v, spec)
    if isinstance(v, list):
        out = []
        for k, x in enumerate(v):
            try:
                x = _typed(x, _types(spec.items)) if spec.items is not None else x
                if isinstance(x, (list, dict)):
                    raise TypeError("nested lists/tables are not allowed here")
                _scalar(x, spec)
            except (TypeError, ValueError) as e:
                raise type(e)(f"item {k} ({_short(x, 40)}) {e}") from None
            out.append(x)
        v = out
    elif isinstance(v, dict):
        out_d = {}
        for k, x in v.items():
            try:
                x = _typed(x, _types(spec.items)) if spec.items is not None else x
                if spec.items is not None:
                    _scalar(x, spec)
            except (TypeError, ValueError) as e:
                raise type(e)(f"key {_short(k, 40)} {e}") from None
            out_d[k] = x
        v = out_d
    else:
        _scalar(v, spec)
    if spec.check is not None:
        spec.check(v)
    return v


def check_param(where: str, spec: Param, v: Any, config_dir: Path | str,
                missing_remedy: Callable[[Path], str | None] | None = None) -> Any:
    """:func:`check_value` plus paths (inputs must exist, outputs must be writable), with any
    problem raised as ConfigError ``"<where> = <value> <problem>"`` and the param's help
    (``missing_remedy(path)``, if it gives one, for an input file that does not exist)."""
    try:
        v = check_value(spec, v)
    except StreamerError as e:
        raise ConfigError(f"{where}: {e.problem}", e.remedy or spec.help or None) from None
    except (TypeError, ValueError, OverflowError) as e:
        raise ConfigError(f"{where} = {_short(v)} {e}", spec.help or None) from None
    if (spec.path or spec.output) and isinstance(v, str) and v not in spec.literals:
        p = Path(v) if Path(v).is_absolute() else Path(config_dir) / v
        if spec.path:
            if not p.exists():
                raise ConfigError(f"{where}: file {str(p)!r} does not exist",
                                  (missing_remedy and missing_remedy(p)) or spec.help
                                  or "fix the path (relative paths are relative to the config file)")
            if not p.is_file():
                raise ConfigError(f"{where}: {str(p)!r} is a directory, not a file", spec.help or "name the file")
        else:
            problem = unwritable(p)
            if problem:
                raise ConfigError(f"{where}: cannot write {str(p)!r}: {problem}",
                                  "choose a path in a directory you can write")
        v = str(p)
    return v


def unwritable(path: Path) -> str | None:
    """Why ``path`` cannot be created or written (None if it can): a directory in the way, a
    parent that is a file, a directory without write permission."""
    if path.is_dir():
        return "it is a directory"
    if path.exists() and not os.access(path, os.W_OK):
        return "permission denied"
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            return "no existing parent directory"
        parent = parent.parent
    if not parent.is_dir():
        return f"{str(parent)!r} is not a directory"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"directory {str(parent)!r} is not writable"
    return None


def _short(v: Any, n: int = 60) -> str:
    try:
        r = repr(v)
    except RecursionError:
        return f"<deeply nested {type(v).__name__}>"
    return r if len(r) <= n else r[:n - 3] + "..."

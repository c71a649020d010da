"""streamer: live recognition of human actions from two synchronised cameras.

Numerics (skeleton, camera, triangulate, ik, planes, rls, segmenter, primitives, units, hmm,
recognizer) never import zmq/msgpack/mcap; only :mod:`streamer.runtime` imports zmq.

Importing the package points numba's on-disk cache (``NUMBA_CACHE_DIR``) at a directory keyed by
a hash of the kernel sources (:func:`configure_kernel_cache`), before any kernel is compiled:
numba keys a cached kernel on its own file's timestamp only, so after an edit to a callee or a
constant in another module it would serve the old machine code. See ``docs/kernels.md``.
"""
from __future__ import annotations

import hashlib as _hashlib
import os as _os
import re as _re
import sys as _sys
import tempfile as _tempfile
from pathlib import Path as _Path

_os.environ.setdefault("DEPTHAI_TELEMETRY", "0")

__version__ = "0.1.0"

_NUMBA_IMPORT = _re.compile(rb"^[ \t]*(?:from[ \t]+numba\b|import[ \t]+numba\b)", _re.M)
_KEYED_DIR = _re.compile(r"^[\w.]+-kernels-[0-9a-f]{16}$")


_FROM = _re.compile(rb"^[ \t]*from[ \t]+(\.*)([\w.]*)[ \t]+import[ \t]*(\([^)]*\)|[^\n]*)", _re.M)
_IMPORT = _re.compile(rb"^[ \t]*import[ \t]+([\w., \t]+)", _re.M)


def _local_imports(path: _Path, pkg_dir: _Path) -> set[_Path]:
    """Files of the package in ``pkg_dir`` that ``path`` imports (any import statement, at any
    indentation, relative ones too; a line in a docstring that looks like one counts as well)."""
    text = path.read_bytes()
    rel = path.relative_to(pkg_dir.parent).with_suffix("").parts
    here = rel[:-1]  # the importing module's package
    mods: list[str] = []
    for dots, base, names in _FROM.findall(text):
        b = base.decode()
        if dots:
            b = ".".join(here[: len(here) - len(dots) + 1] + ((b,) if b else ()))
        mods.append(b)
        for n in names.decode().strip("()").split(","):
            n = n.split("#")[0].split(" as ")[0].strip()
            if n.isidentifier():
                mods.append(f"{b}.{n}")
    for names in _IMPORT.findall(text):
        mods += [n.split(" as ")[0].strip() for n in names.decode().split(",")]
    out: set[_Path] = set()
    for m in mods:
        if m == pkg_dir.name or m.startswith(pkg_dir.name + "."):
            stem = pkg_dir.parent.joinpath(*m.split("."))
            out.update(f for f in (stem.with_suffix(".py"), stem / "__init__.py") if f.is_file())
    return out


def kernel_source_key(package_dir: str | _Path) -> str:
    """16 hex digits naming the numba cache of the package in ``package_dir``.

    The hash covers every module of the package that imports numba and every module of the
    package those import (a kernel freezes the constants and inlines the kernels it takes from
    them); an edit to any of these files gives a new key, an edit anywhere else keeps it.
    """
    pkg_dir = _Path(package_dir).resolve()
    kernels = []
    for p in sorted(pkg_dir.rglob("*.py")):
        text = p.read_bytes()
        if b"numba" in text and _NUMBA_IMPORT.search(text):
            kernels.append(p)
    deps = set(kernels)
    for p in kernels:
        deps |= _local_imports(p, pkg_dir)
    h = _hashlib.sha256()
    for p in sorted(deps):
        h.update(p.relative_to(pkg_dir).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def configure_kernel_cache(package_dir: str | _Path) -> _Path:
    """Set ``NUMBA_CACHE_DIR`` to ``<base>/<package>-kernels-<kernel_source_key>`` and return it.

    ``<base>`` is the parent of a keyed directory already in ``NUMBA_CACHE_DIR`` (a parent
    process set it), else a user-given ``NUMBA_CACHE_DIR``, else ``$XDG_CACHE_HOME/streamer``
    (default ``~/.cache/streamer``); if that cannot be created, the system temp directory.
    Old keyed directories are left alone (another checkout may use them); deleting them is safe
    while no streamer process runs.
    """
    pkg_dir = _Path(package_dir).resolve()
    cur = _os.environ.get("NUMBA_CACHE_DIR", "")
    if cur and _KEYED_DIR.match(_Path(cur).name):
        base = _Path(cur).parent
    elif cur:
        base = _Path(cur)
    else:
        base = _Path(_os.environ.get("XDG_CACHE_HOME") or _Path.home() / ".cache") / "streamer"
    d = base / f"{pkg_dir.name}-kernels-{kernel_source_key(pkg_dir)}"
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        d = _Path(_tempfile.gettempdir()) / f"streamer-{_os.getuid()}" / d.name
        d.mkdir(parents=True, exist_ok=True)
    _os.environ["NUMBA_CACHE_DIR"] = str(d)
    cfg = _sys.modules.get("numba.core.config")
    if cfg is not None:  # numba was imported first: make it read the variable again
        cfg.reload_config()
    return d


configure_kernel_cache(_Path(__file__).parent)


def subscribe(*args, **kwargs):
    """Iterate decoded records from a running pipeline; see :func:`streamer.runtime.subscribe.subscribe`
    (with ``config``, a topic of an output its node does not have is refused, as by ``streamer echo``)."""
    from nodes import KINDS
    from streamer.runtime.subscribe import subscribe as _subscribe
    return _subscribe(*args, **{"kinds": KINDS, **kwargs})

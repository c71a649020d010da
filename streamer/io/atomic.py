"""Atomic file writing: a temporary name in the target's directory, then ``os.replace``.

A reader never sees a half-written export, and a failure (disk full, a bug mid-way) leaves the
previous file, if any, in place. Errors the user can fix (a missing or unwritable directory, a
path through a file) become one-line :class:`~streamer.errors.ConfigError`\\ s.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from streamer.errors import ConfigError

_REMEDY = "choose a directory you can write to"


def ensure_dir(path: str | Path) -> Path:
    """Create directory ``path`` (and parents) or raise ConfigError naming it."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create directory {str(p)!r} ({e.strerror or e})",
                          "choose a directory you can write to") from None
    if not os.access(p, os.W_OK):
        raise ConfigError(f"directory {str(p)!r} is not writable", "choose a directory you can write to")
    return p


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` atomically (text as UTF-8); → the path."""
    p = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as e:
        raise ConfigError(f"cannot write {str(p)!r} ({e.strerror or e})", _REMEDY) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise ConfigError(f"cannot write {str(p)!r} ({e.strerror or e})", _REMEDY) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m

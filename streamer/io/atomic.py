"""Atomic file writing: a temporary name in the target's directory, then ``os.replace``.

A reader never sees a half-written export, and a failure (disk full, a bug mid-way) leaves the
previous file, if any, in place. Errors the user can fix (a missing or unwritable directory, a
path through a file) become one-line :class:`~streamer.errors.ConfigError`\\ s.

Every command writes its outputs so (:func:`atomic_write` for bytes in memory,
:func:`atomic_path` for writers that want a path) after :func:`refuse_overwrite` checked that an
output is none of the command's inputs — ``streamer label S.mcap --out S.mcap`` used to
truncate the recording it was reading — and, for a long command, :func:`refuse_unwritable`
that it can be written at all.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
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


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` name the same file (links and ``..`` resolved; False if either is missing)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def refuse_overwrite(out: str | Path | None, inputs: Iterable[str | Path], flag: str = "--out") -> None:
    """ConfigError when output ``out`` is one of ``inputs`` (or a directory)."""
    if out is None:
        return
    for i in inputs:
        if same_file(out, i):
            raise ConfigError(f"{flag} {str(out)!r} is also an input ({str(i)!r}): writing it would destroy it",
                              f"choose another {flag} file name")
    if Path(out).is_dir():
        raise ConfigError(f"{flag} {str(out)!r} is a directory", "give a file name")


def refuse_unwritable(out: str | Path | None) -> None:
    """ConfigError now, before the work, when ``out`` could not be written at the end (its
    directory is missing or not writable): a temporary file is made there and removed."""
    if out is not None:
        _temp(Path(out)).unlink()


def _temp(p: Path) -> Path:
    if not p.parent.is_dir():
        raise ConfigError(f"cannot write {str(p)!r}: directory {str(p.parent)!r} does not exist",
                          "create it first, or choose another path")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as e:
        raise ConfigError(f"cannot write {str(p)!r} ({e.strerror or e})", _REMEDY) from None
    os.close(fd)
    return Path(tmp)


def _place(tmp: Path, p: Path) -> None:
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write {str(p)!r} ({e.strerror or e})", _REMEDY) from None


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` atomically (text as UTF-8); → the path."""
    p = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    tmp = _temp(p)
    try:
        with open(tmp, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write {str(p)!r} ({e.strerror or e})", _REMEDY) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _place(tmp, p)
    return p


def keep_previous(path: str | Path, data: bytes | str | None = None) -> Path | None:
    """Copy an existing file at ``path`` to ``<path>.bak`` before it is replaced (one generation:
    an older ``.bak`` goes) → the copy, or None when there is no file or it already holds ``data``."""
    p = Path(path)
    if not p.is_file():
        return None
    if data is not None and p.read_bytes() == (data.encode("utf-8") if isinstance(data, str) else bytes(data)):
        return None
    bak = p.with_name(p.name + ".bak")
    shutil.copy2(p, bak)
    return bak


@contextlib.contextmanager
def atomic_path(path: str | Path, *, keep_partial: bool | Callable[[], bool] = False) -> Iterator[Path]:
    """Yield a temporary path (an empty file) to write ``path`` through; renamed to ``path``
    when the block ends normally. On an exception it is removed (``keep_partial``: renamed
    anyway, for outputs valid up to where they stopped, like an MCAP recording; a callable:
    asked then, e.g. whether anything was written — if not, the previous file stays)."""
    p = Path(path)
    tmp = _temp(p)
    try:
        yield tmp
    except BaseException:
        if (keep_partial() if callable(keep_partial) else keep_partial) and tmp.exists():
            _place(tmp, p)
        else:
            tmp.unlink(missing_ok=True)
        raise
    _place(tmp, p)


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m

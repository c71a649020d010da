"""numba's on-disk cache never serves a stale kernel: the cache directory is keyed by a hash of
the kernel sources (streamer.configure_kernel_cache), because numba itself only checks the
timestamp of the file that defines the cached function, not of the callees it inlined."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import streamer

CALLEE = "from numba import njit\n\n\n@njit(cache=True)\ndef f():\n    return {}\n"
CALLER = ("from numba import njit\n\nfrom toy.callee import f\nfrom toy.consts import K\n\n\n"
          "@njit(cache=True)\ndef g():\n    return f() + K\n")


def _toy(root: Path) -> Path:
    pkg = root / "toy"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(CALLEE.format(1))
    (pkg / "consts.py").write_text("K = 10\n")           # no numba: a constant the caller freezes
    (pkg / "other.py").write_text("X = 1\n")             # imported by no kernel module
    (pkg / "sub").mkdir()
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "rel.py").write_text("from numba import njit\nfrom ..consts import K\n")
    return pkg


def test_key_follows_kernel_sources_and_their_imports_only(tmp_path):
    pkg = _toy(tmp_path)
    k0 = streamer.kernel_source_key(pkg)
    (pkg / "other.py").write_text("X = 2\n")
    assert streamer.kernel_source_key(pkg) == k0          # not a kernel source: the cache stays
    keys = {k0}
    for name, text in [("callee.py", CALLEE.format(2)), ("consts.py", "K = 11\n"),
                       ("caller.py", CALLER), ("sub/rel.py", "from numba import njit\n")]:
        (pkg / name).write_text(text)
        keys.add(streamer.kernel_source_key(pkg))
    assert len(keys) == 5                                 # every edit gave a new key
    # the package's own key covers its callee modules (step.py freezes planes.N_SUMS, …)
    src = Path(streamer.__file__).parent
    assert len(streamer.kernel_source_key(src)) == 16


def _run(root: Path, env: dict, keyed: bool) -> str:
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import streamer\n"
            + ("streamer.configure_kernel_cache(sys.argv[1] + '/toy')\n" if keyed else "")
            + "from toy.caller import g; print(g())")
    r = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout.strip()


def _edit_callee(pkg: Path, value: int) -> None:
    p = pkg / "callee.py"
    st = p.stat()
    p.write_text(CALLEE.format(value))
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 2_000_000_000))   # a later timestamp, as an edit has


@pytest.mark.slow
def test_an_edit_to_a_callee_module_recompiles_the_caller(tmp_path):
    """Two real runs: compile and cache, edit the callee module only, run again."""
    pkg = _toy(tmp_path)
    (pkg / "caller.py").write_text(CALLER)
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    env.pop("NUMBA_CACHE_DIR", None)
    assert _run(tmp_path, env, keyed=True) == "11"
    cached = list((tmp_path / "cache" / "streamer").glob("toy-kernels-*/**/*caller*.nbi"))
    assert len(cached) == 1, "the caller was cached in the keyed directory"
    _edit_callee(pkg, 2)
    assert _run(tmp_path, env, keyed=True) == "12"        # the caller saw its callee's edit


@pytest.mark.slow
def test_plain_numba_cache_is_stale_after_a_callee_edit(tmp_path):
    """The numba behaviour the keyed directory works around (if this fails, numba learned to
    track callees and the keying is merely harmless)."""
    pkg = _toy(tmp_path)
    (pkg / "caller.py").write_text(CALLER)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "plain")}
    assert _run(tmp_path, env, keyed=False) == "11"
    _edit_callee(pkg, 2)
    assert _run(tmp_path, env, keyed=False) == "11"       # stale: the old callee's machine code


def test_a_keyed_directory_in_the_environment_is_replaced_not_nested(tmp_path):
    pkg = _toy(tmp_path)
    saved = os.environ.get("NUMBA_CACHE_DIR")
    try:
        os.environ["NUMBA_CACHE_DIR"] = str(tmp_path / "base" / "toy-kernels-0123456789abcdef")  # a parent's
        d = streamer.configure_kernel_cache(pkg)
        assert d.parent == tmp_path / "base" and d.name == f"toy-kernels-{streamer.kernel_source_key(pkg)}"
        os.environ["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")          # a user's own choice: the base
        assert streamer.configure_kernel_cache(pkg).parent == tmp_path / "mine"
    finally:
        os.environ.pop("NUMBA_CACHE_DIR")
        if saved is not None:
            os.environ["NUMBA_CACHE_DIR"] = saved
        if "numba.core.config" in sys.modules:
            sys.modules["numba.core.config"].reload_config()

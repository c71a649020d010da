"""The tree's layering: stages import downward only, numerics never touch transport, the
runtime never imports the node kinds (they reach it through :class:`NodeKinds`)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "streamer"

#: package → packages it must not import (prefix match on absolute module names)
FORBIDDEN = {
    "streamer.runtime": ("nodes",),
    "streamer.segment": ("streamer.recognise", "streamer.pose", "nodes"),
    "streamer.recognise": ("streamer.pose", "nodes"),
    "streamer.pose": ("streamer.segment", "streamer.recognise", "nodes"),
    "streamer.geometry": ("streamer.pose", "streamer.segment", "streamer.recognise", "nodes"),
    "streamer.behaviours": ("streamer.pose", "streamer.segment", "streamer.runtime", "nodes"),
}
#: the stage above recognise: only the node kinds and the commands use it
TOP_STAGE, TOP_STAGE_USERS = "streamer.behaviours", ("streamer.behaviours", "streamer.commands")
#: numerics: no transport or container libraries
NUMERIC = ("streamer.geometry", "streamer.pose", "streamer.segment", "streamer.recognise", "streamer.calib",
           "streamer.synth", "streamer.behaviours")
TRANSPORT = ("zmq", "msgpack", "mcap")
TOP_LEVEL = {"__init__", "cli", "config", "codec", "codec_gen", "errors", "messages", "skeleton"}


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module an import statement in ``path`` names (function-level imports included)."""
    mod = _module(path)
    pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.add(name)
            out.update(f"{name}.{a.name}" for a in node.names)
    return out


def _hits(names: set[str], prefixes: tuple[str, ...]) -> list[str]:
    return sorted(n for n in names if any(n == p or n.startswith(p + ".") for p in prefixes))


MODULES = sorted(PKG.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_go_downward(path):
    mod, names = _module(path), _imports(path)
    for pkg, bad in FORBIDDEN.items():
        if mod == pkg or mod.startswith(pkg + "."):
            assert not _hits(names, bad), f"{mod} imports {_hits(names, bad)}"
    if any(mod == p or mod.startswith(p + ".") for p in NUMERIC):
        assert not _hits(names, TRANSPORT), f"numeric module {mod} imports {_hits(names, TRANSPORT)}"
    if not mod.startswith("streamer.runtime"):
        assert not _hits(names, ("zmq",)), f"{mod} imports zmq: only streamer/runtime touches sockets"
    if not any(mod == p or mod.startswith(p + ".") for p in TOP_STAGE_USERS):
        assert not _hits(names, (TOP_STAGE,)), f"{mod} imports {TOP_STAGE}: only nodes and commands may"


def test_top_level_holds_only_shared_modules():
    flat = {p.stem for p in PKG.glob("*.py")}
    assert flat <= TOP_LEVEL, f"modules at the top of streamer/ that belong to a stage: {sorted(flat - TOP_LEVEL)}"



def test_modules_stay_readable():
    long = {str(p.relative_to(ROOT)): n for p in MODULES + sorted((ROOT / "nodes").glob("*.py"))
            if (n := len(p.read_text().splitlines())) > (120 if p.parent.name == "nodes" else 300)}
    assert not long, f"modules over 300 lines (node files over 120): {long}"

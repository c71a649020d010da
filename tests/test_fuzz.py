"""The fuzzers of tools/fuzz.py for a short, seeded budget (the tool runs ≥ 10,000 cases each):
random and mutated messages at every node kind, random configs at `plan`, damaged clips, mutated
command lines. Every case must end in a result or a StreamerError; the findings list is empty."""
from __future__ import annotations

import importlib.util
import logging
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("fuzz_tool", REPO / "tools" / "fuzz.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("fuzz_tool", mod)     # its dataclasses resolve annotations via sys.modules
    spec.loader.exec_module(mod)
    logging.disable(logging.CRITICAL)            # nodes log every bad input they count
    try:
        with np.errstate(all="ignore"):
            yield mod, mod.Fixtures(tmp_path_factory.mktemp("fuzz"))
    finally:
        logging.disable(logging.NOTSET)


@pytest.mark.parametrize("target,cases", [("nodes", 200), ("plan", 300), ("clips", 150), ("cli", 60)])
def test_fuzz(fuzz, target, cases):
    mod, fx = fuzz
    with np.errstate(all="ignore"):
        n, findings, _slowest = mod.TARGETS[target](cases, 10, fx, slow_ms=float("inf"), log=lambda *_: None)
    assert n > cases / 2
    assert not findings, "\n\n".join(f"{f.what[:300]}\n{f.detail}" for f in findings[:5])


def test_the_fuzzer_finds_what_it_looks_for(fuzz, monkeypatch):
    """A node that crashes on a field value is reported (the fuzz test above can fail)."""
    mod, fx = fuzz
    from nodes.relay import Relay

    def on_input(self, name, record):
        if record.frame_index > 10**7:
            raise IndexError("planted bug")
        yield "out", record
    monkeypatch.setattr(Relay, "on_input", on_input)
    monkeypatch.setattr(mod, "kinds", lambda: ["relay"])
    _n, findings, _ = mod.fuzz_nodes(300, 0, fx, slow_ms=float("inf"), log=lambda *_: None)
    assert findings and all("planted bug" in f.detail for f in findings)

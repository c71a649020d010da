"""Which numba kernels a node calls from Python while it works, and whether its ``open()``
(warm-up) had compiled or loaded each one first. Run in a fresh interpreter (nothing compiled
by anyone else yet)::

    python tests/kernel_calls.py KIND PARAMS_JSON CONFIG_DIR INPUTS.pkl

``INPUTS.pkl``: a pickled list of ``(input name, record)``. Prints one JSON object
``{"module.kernel": warmed}`` for every kernel called from Python code (a kernel called only
from other kernels is compiled into them and needs no warm-up of its own).
"""
from __future__ import annotations

import json
import pickle
import sys
from pathlib import Path


def main(kind: str, params: str, config_dir: str, inputs: str) -> None:
    from numba.core.registry import CPUDispatcher

    from nodes import KINDS
    from streamer.runtime.node import NodeContext
    node = KINDS.resolve(kind)(kind, json.loads(params), NodeContext.for_tests(kind, config_dir))
    node.open()
    kernels = {}
    for name, mod in list(sys.modules.items()):
        if name.startswith("streamer."):
            for v in list(vars(mod).values()):
                if isinstance(v, CPUDispatcher):
                    kernels.setdefault(id(v), v)
    warmed = {i: bool(v.signatures) for i, v in kernels.items()}
    calls: dict[str, bool] = {}

    def wrapper(v):
        key = f"{v.py_func.__module__}.{v.py_func.__name__}"

        def call(*a, **kw):
            calls.setdefault(key, warmed[id(v)])
            return v(*a, **kw)
        return call
    # kernels are called from Python through module globals (``from m import k`` copies them):
    # replace every one; kernels compiled before (the warm-up) keep their own references
    for name, mod in list(sys.modules.items()):
        if name.startswith("streamer."):
            for k, v in list(vars(mod).items()):
                if isinstance(v, CPUDispatcher):
                    setattr(mod, k, wrapper(v))
    for name, rec in pickle.loads(Path(inputs).read_bytes()):
        list(node.on_input(name, rec))
    list(node.flush())
    print(json.dumps(calls, sort_keys=True))


if __name__ == "__main__":
    main(*sys.argv[1:5])

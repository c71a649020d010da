"""streamer: live recognition of human actions from two synchronised cameras.

Numerics (skeleton, camera, triangulate, ik, planes, rls, segmenter, primitives, units, hmm,
recognizer) never import zmq/msgpack/mcap; only :mod:`streamer.runtime` imports zmq.
"""
import os as _os

_os.environ.setdefault("DEPTHAI_TELEMETRY", "0")

__version__ = "0.1.0"


def subscribe(*args, **kwargs):
    """Iterate decoded records from a running pipeline; see :func:`streamer.runtime.subscribe.subscribe`."""
    from streamer.runtime.subscribe import subscribe as _subscribe
    return _subscribe(*args, **kwargs)

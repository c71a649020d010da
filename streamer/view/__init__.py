"""The live view: a web page of the skeleton, labels, timeline, latency and node states.

:mod:`.scene` projects the stick figure (front and side, turning with the performer),
:mod:`.state` turns records into page payloads, :mod:`.server` serves the page and its
websocket (keep-latest per page); the page itself is ``static/`` (no external assets).
The ``view`` node (``nodes/view.py``) wires them to a pipeline. See ``docs/view.md``.
"""

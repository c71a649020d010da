"""Final action labels with their revisions applied (``DecoderParams.revise_end``).

A unit's final label is published as soon as its class is decided (``early_final``: when the
decided path enters the class's last state), which is often seconds before the unit ends: a
carry or a walk goes on for several cycles. When the unit then closes, the decoder publishes
the same label again, ``final`` still true, with the same ``unit_index``, class, start and
scores and the unit's end: a *revision*. A revision always refers to the latest final label
of its stream (units are sequential), so a subscriber tells the two apart by ``unit_index``:

    a final label whose ``unit_index`` and start equal the previous final label's is its revision.

A final BehaviourLabel completed at a unit whose label is then revised is revised the same way
(the behaviours node), with its ``occurrence`` as the key. :func:`settled` applies the rule to
a list (:func:`settled_with` to timed pairs, :func:`add_final_label` to records as dicts, e.g.
JSON lines); :class:`Finals` to a stream, one record at a time.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

from streamer.messages import ActionLabel, BehaviourLabel

#: the field that names a record's unit: a final record with the previous final's value revises it
KEY = {"ActionLabel": "unit_index", "BehaviourLabel": "occurrence"}


def settled(labels: Iterable[ActionLabel]) -> list[ActionLabel]:
    """The final labels of one stream, one per unit in the order they were first published,
    each with the end of its last revision.

    Parameters
    ----------
    labels : ActionLabel records of one stream in publication order (provisional ones are
        skipped).

    Returns
    -------
    list of ActionLabel: the first final record of each unit with ``end_frame`` / ``end_ns``
    of its last revision; ``stamp_ns`` stays the first's (when the class was decided: the
    final-label latency is measured from it).
    """
    f = Finals()
    for lab in labels:
        f.add(lab)
    return f.labels


def settled_with(pairs: Iterable[tuple[object, ActionLabel]]) -> list[tuple[object, ActionLabel]]:
    """:func:`settled` of ``(time, label)`` pairs (arrival or decision times): each unit's label
    with the time of its first final record (the final-label latency counts from it)."""
    f = Finals()
    for t, lab in pairs:
        f.add(lab, t)
    return list(zip(f.times, f.labels))


def add_final_label(labels: list[dict], last: dict, topic, d: dict, key: str = "unit_index") -> None:
    """Append a final label ``d`` (a dict; ``key``: its :data:`KEY`) to ``labels``, or, when it
    revises the last final label of ``topic`` (the same ``key`` value and start), move that label's end.
    ``last``: topic (any key) → index of its last final label in ``labels``."""
    k = last.get(topic)
    if k is not None and (labels[k].get(key), labels[k].get("start_ns")) == (d.get(key), d.get("start_ns")):
        labels[k].update(end_frame=d["end_frame"], end_ns=d["end_ns"])
    else:
        last[topic] = len(labels)
        labels.append(d)


class Finals:
    """The settled final labels of a stream (ActionLabels, or BehaviourLabels: their revisions
    share ``occurrence``), updated one record at a time."""

    def __init__(self) -> None:
        self.labels: list = []
        self.times: list = []           # the time given with each one's first final record
        self.revisable = False        # whether the next final with the last's unit_index revises it

    def restart(self) -> None:
        """The publisher restarted (its unit numbering may begin again): the labels so far stay,
        the next final label is a new unit."""
        self.revisable = False

    def add(self, lab: ActionLabel | BehaviourLabel, time=None) -> str | None:
        """Take one record (arriving at ``time``, any unit): ``"new"`` (a unit's first final
        label, appended), ``"revised"`` (a revision: the last label's end moves) or ``None`` (a
        provisional label, ignored)."""
        if not lab.final:
            return None
        key, last = KEY[lab.TYPE], self.labels[-1] if self.labels else None
        if self.revisable and (getattr(lab, key), lab.start_ns) == (getattr(last, key), last.start_ns):
            self.labels[-1] = replace(self.labels[-1], end_frame=lab.end_frame, end_ns=lab.end_ns)
            return "revised"
        self.labels.append(lab)
        self.times.append(time)
        self.revisable = True
        return "new"

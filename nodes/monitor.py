"""``monitor``: print live action labels for a person watching; score them against ground truth.

Prints one line per final label (and, with ``provisional = true``, a line whenever the
provisional class of the growing unit changes). With ``score = true`` it also takes the
session's ``TruthUnit`` records (``truth/units`` of a synthetic recording or the ``clips``
node's ``units``, published at each unit's end) and scores one-to-one
(:mod:`streamer.recognise.evaluation`: each true unit is credited to at most one label, by
maximum overlap). Each final label is marked against the true units ended so far: ``ok`` /
``WRONG, true X`` (the unit it is matched to), ``extra, true X already labelled`` (it is matched
to no unit: a split or a merge's leftover), nothing while no ended unit overlaps it. A label
arriving later can take over a unit (the summary is authoritative). At the end of the stream
it prints one summary line: ``units: N correct: C accuracy: A f1_50: F insertions: I merged: M
finals: F provisional: P latency_p50_s: L``, where L is the median final-label latency: the
wall time from the true unit's end being replayed (its TruthUnit arriving here) to the arrival
of the final label matched to it::

    [[nodes]]
    id = "monitor"
    kind = "monitor"
    [nodes.params]
    score = true
    [nodes.inputs]
    labels = "recognise/labels"
    truth = "camera/units"            # the replayer's output for the recorded truth/units
"""
from __future__ import annotations

import sys
import time

import numpy as np

from streamer.messages import ActionLabel, TruthUnit
from streamer.recognise.evaluation import assign, match_units
from streamer.runtime.node import Input, Node, Param


class Monitor(Node):
    kind = "monitor"
    dynamic_io = True
    params = {
        "provisional": Param(bool, False, "also print provisional labels when their class changes"),
        "score": Param(bool, False, "take a 'truth' input (TruthUnit) and print accuracy and latency at the end"),
    }

    @classmethod
    def input_specs(cls, params):
        ins = {"labels": Input(ActionLabel, "all")}
        if params.get("score"):
            ins["truth"] = Input(TruthUnit, "all")
        return ins

    def open(self) -> None:
        self.finals: list[tuple[int, int, str, float]] = []   # start, end, label, arrival (s)
        self.truth: list[tuple[int, int, str, float]] = []
        self._last_prov = ""
        self.n_prov = 0

    def _say(self, text: str) -> None:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()

    def on_input(self, name, record):
        now = time.monotonic()
        if name == "truth":
            self.truth.append((record.start_frame, record.end_frame, record.label, now))
            return ()
        p = float(np.max(record.posterior)) if record.posterior.size else float("nan")
        span = f"frames {record.start_frame:5d}-{record.end_frame:5d}"
        if record.final:
            self.finals.append((record.start_frame, record.end_frame, record.label, now))
            self._say(f"label  unit {record.unit_index:3d}  {span}  {record.label:9s} p={p:.2f}"
                      + self._verdict(record))
            self._last_prov = ""
            return ()
        self.n_prov += 1
        if self.p["provisional"] and record.label != self._last_prov:
            self._last_prov = record.label
            self._say(f"  ...  unit {record.unit_index:3d}  {span}  {record.label:9s} p={p:.2f} (provisional)")
        return ()

    def _verdict(self, lab) -> str:
        """The new final label ``lab`` (the last of ``self.finals``) against the ended true units."""
        if not self.p["score"] or not self.truth:
            return ""
        truth = [t[:3] for t in self.truth]
        m = assign(truth, [f[:3] for f in self.finals]).tolist()
        k = len(self.finals) - 1
        if k in m:
            c = truth[m.index(k)][2]
            return "  ok" if c == lab.label else f"  WRONG, true {c}"
        ov = [(min(e, lab.end_frame) - max(s, lab.start_frame), c) for s, e, c in truth]
        best = max(ov, key=lambda x: x[0])
        return f"  extra, true {best[1]} already labelled" if best[0] > 0 else ""

    def summary(self) -> dict[str, float]:
        """One-to-one scores and final-label latency against the truth units seen so far."""
        sc = match_units([t[:3] for t in self.truth], [f[:3] for f in self.finals],
                         label_times=[f[3] for f in self.finals], truth_times=[t[3] for t in self.truth])
        return {"units": sc.n, "correct": sc.correct, "accuracy": sc.accuracy, "f1_50": sc.f1_score(0.5),
                "insertions": sc.insertions, "merged": sc.merged, "finals": len(self.finals),
                "provisional": self.n_prov, "latency_p50_s": sc.latency_quantile(0.5)}

    def flush(self):
        if self.p["score"]:
            s = self.summary()
            self._say(f"units: {s['units']} correct: {s['correct']} accuracy: {s['accuracy']:.3f} "
                      f"f1_50: {s['f1_50']:.3f} insertions: {s['insertions']} merged: {s['merged']} "
                      f"finals: {s['finals']} provisional: {s['provisional']} "
                      f"latency_p50_s: {s['latency_p50_s']:.3f}" + ("" if s["units"] else
                                                                      "  (no true unit ended before the stop)"))
        return ()

"""``monitor``: print live action labels for a person watching; score them against ground truth.

Prints one line per final label (with ``provisional = true`` also a line whenever the growing
unit's provisional class changes, and one when a revision gives a unit its end; scores use the
revised ends). With ``score = true`` it takes the session's ``TruthUnit`` records (``truth/units``
of a synthetic recording, the ``clips`` node's ``units``; each at its unit's end) and scores
one-to-one (:mod:`streamer.recognise.evaluation`: a true unit is credited to at most one label,
by maximum overlap). Each final label is marked against the true units ended so far: ``ok`` /
``WRONG, true X`` (its matched unit), ``extra, true X already labelled`` (matched to none: a split
or a merge's leftover), nothing while no ended unit overlaps it; a later label can take over a
unit (the summary is authoritative). At the end it prints ``units: N correct: C accuracy: A
f1_50: F insertions: I merged: M finals: F provisional: P latency_p50_s: L``, L the median
final-label latency: wall time from a true unit's TruthUnit arriving here to the arrival of the
final label matched to it::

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

import time

import numpy as np

from streamer.messages import ActionLabel, TruthUnit
from streamer.recognise.evaluation import assign, match_units
from streamer.recognise.labels import Finals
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
        self.fin = Finals()        # final labels, revisions applied; times: first final's arrival (s)
        self.truth: list[tuple[int, int, str, float]] = []
        self._last_prov, self.n_prov = "", 0

    def _say(self, text: str) -> None:
        print(text, flush=True)

    def on_input(self, name, record):
        now = time.monotonic()
        if name == "truth":
            self.truth.append((record.start_frame, record.end_frame, record.label, now))
            return ()
        p = float(np.max(record.posterior)) if record.posterior.size else float("nan")
        span = f"frames {record.start_frame:5d}-{record.end_frame:5d}"
        kind = self.fin.add(record, now)
        if kind == "new":
            self._say(f"label  unit {record.unit_index:3d}  {span}  {record.label:9s} p={p:.2f}"
                      + self._verdict(record))
            self._last_prov = ""
        elif kind == "revised" and self.p["provisional"]:      # its unit's end (the scores use it)
            self._say(f"  end  unit {record.unit_index:3d}  {span}  {record.label:9s}")
        elif kind is None:
            self.n_prov += 1
            if self.p["provisional"] and record.label != self._last_prov:
                self._last_prov = record.label
                self._say(f"  ...  unit {record.unit_index:3d}  {span}  {record.label:9s} p={p:.2f} (provisional)")
        return ()

    @property
    def finals(self) -> list[tuple[int, int, str, float]]:
        """(start, end, label, arrival s) of every final label, revisions applied."""
        return [(r.start_frame, r.end_frame, r.label, a) for r, a in zip(self.fin.labels, self.fin.times)]

    def on_upstream_restart(self, name: str) -> None:
        if name == "labels":                 # unit numbering restarts: the next final is a new unit
            self.fin.restart()

    def _verdict(self, lab) -> str:
        """The new final label ``lab`` (the last of ``self.finals``) against the ended true units."""
        if not self.p["score"] or not self.truth:
            return ""
        truth, finals = [t[:3] for t in self.truth], self.finals
        m, k = assign(truth, [f[:3] for f in finals]).tolist(), len(finals) - 1
        if k in m:
            c = truth[m.index(k)][2]
            return "  ok" if c == lab.label else f"  WRONG, true {c}"
        ov = [(min(e, lab.end_frame) - max(s, lab.start_frame), c) for s, e, c in truth]
        best = max(ov, key=lambda x: x[0])
        return f"  extra, true {best[1]} already labelled" if best[0] > 0 else ""

    def summary(self) -> dict[str, float]:
        """One-to-one scores and final-label latency against the truth units seen so far."""
        f = self.finals
        sc = match_units([t[:3] for t in self.truth], [x[:3] for x in f], label_times=[x[3] for x in f],
                         truth_times=[t[3] for t in self.truth])
        return {"units": sc.n, "correct": sc.correct, "accuracy": sc.accuracy, "f1_50": sc.f1_score(0.5),
                "insertions": sc.insertions, "merged": sc.merged, "finals": len(f),
                "provisional": self.n_prov, "latency_p50_s": sc.latency_quantile(0.5)}

    def flush(self):
        if self.p["score"]:
            s = self.summary()
            self._say(f"units: {s['units']} correct: {s['correct']} accuracy: {s['accuracy']:.3f} "
                      f"f1_50: {s['f1_50']:.3f} insertions: {s['insertions']} merged: {s['merged']} "
                      f"finals: {s['finals']} provisional: {s['provisional']} "
                      f"latency_p50_s: {s['latency_p50_s']:.3f}"
                      + ("" if s["units"] else "  (no true unit ended before the stop)"))
        return ()

"""``behaviours``: ActionLabels → BehaviourLabels (known sequences of action units, live).

Each final action label advances the behaviour HMM of :mod:`streamer.behaviours.tracker` by one
forward step over the label's posterior; provisional labels of the growing unit give tentative
steps. Published: a provisional BehaviourLabel while a prefix of a behaviour is under way (with
its probability), the final one when a behaviour completes (with the units that made it; again,
the same ``occurrence``, when the revision of its last unit's label gives that unit's end)::

    [[nodes]]
    id = "behaviours"
    kind = "behaviours"
    [nodes.params]
    behaviours = "behaviours.toml"       # `streamer behaviours mine ...` output, or hand-written
    model = "configs/model-default.npz"  # optional: refuse a file naming classes the model lacks
    [nodes.inputs]
    labels = "recognise/labels"

Without ``model`` the classes are checked against the first label's: behaviours naming a class
the recogniser does not have are reported once (``unknown_class``) and can never complete.
"""
from __future__ import annotations

from streamer.behaviours.hmm import TrackerParams
from streamer.behaviours.sets import BehaviourSet, load_behaviours
from streamer.behaviours.timeline import unit_of
from streamer.behaviours.tracker import BehaviourTracker
from streamer.messages import ActionLabel, BehaviourLabel
from streamer.recognise.labels import Finals
from streamer.runtime.node import Input, Node, Param

_D = TrackerParams()


def _load(params) -> BehaviourSet:
    classes = None
    if params.get("model"):
        from streamer.recognise.model import load_model
        classes = load_model(params["model"]).classes
    return load_behaviours(params["behaviours"], classes)


class Behaviours(Node):
    kind = "behaviours"
    inputs = {"labels": Input(ActionLabel, "all")}
    outputs = {"behaviours": BehaviourLabel}
    params = {
        "behaviours": Param(str, None, "behaviour file (TOML; see streamer/behaviours/sets.py)", required=True, path=True),
        "model": Param(str, None, "recognition model whose classes the file must use (checked at start)", path=True),
        "provisional": Param(bool, True, "publish provisional BehaviourLabels while a behaviour is under way"),
        "p_final": Param(float, _D.p_final, "smoothed probability a completion needs to be published final", min=0.0, max=1.0),
        "p_provisional": Param(float, _D.p_provisional, "probability a behaviour under way needs to be published", min=0.0, max=1.0),
        "substitution": Param(float, _D.substitution, "chance a behaviour's unit is something else anyway", min=0.0, max=1.0),
        "insertion": Param(float, _D.insertion, "chance of an extra unit inside a behaviour", min=0.0, max=1.0),
        "max_insertions": Param(int, _D.max_insertions, "extra units tolerated in a row inside a behaviour", min=0, max=100),
        "merge_repeats": Param(bool, None, "a unit with the previous unit's label extends it (default: as the "
                               "file was mined, [mining] merge_repeats; else false)"),
    }

    @classmethod
    def output_specs(cls, params):
        _load(params)                                  # a bad file fails `streamer plan`, one line
        return dict(cls.outputs)

    def open(self) -> None:
        self.bset = _load(self.p)
        merge = self.p["merge_repeats"]
        merge = bool(self.bset.mining.get("merge_repeats", False)) if merge is None else merge
        tp = TrackerParams(**{k: self.p[k] for k in ("p_final", "p_provisional", "substitution", "insertion",
                                                      "max_insertions")}, merge_repeats=merge)
        self.tracker = BehaviourTracker(self.bset, tp, stats=self.ctx.stats)
        self._checked, self.fin, self._ended = None, Finals(), []   # _ended: finals at the last unit

    def _check(self, classes: tuple[str, ...]) -> None:
        if classes == self._checked:
            return
        self._checked = classes
        missing = sorted(self.bset.unit_classes() - set(classes))
        if missing:
            self.count("unknown_class", len(missing))
            self.log.error("behaviour file %s names classes the recogniser does not have: %s (its classes: %s); "
                           "those behaviours cannot complete", self.p["behaviours"], ", ".join(missing),
                           ", ".join(classes))

    def _out(self, labels):
        for b in labels:
            if b.final or self.p["provisional"]:
                self.count("final_behaviours" if b.final else "provisional_behaviours")
                yield "behaviours", b

    def on_input(self, name, record: ActionLabel):
        out, self._pending = getattr(self, "_pending", []), []     # finals closed by a restart
        self._check(record.classes)
        unit = unit_of(record)
        if record.final:
            if self.fin.add(record) == "revised":        # the unit's end (recognise.labels)
                self.tracker.revise(unit, record.stamp_ns)
                return out + list(self._revise(record))
            new = list(self._out(self.tracker.update(unit, record.stamp_ns)))
            self._ended = [b for _, b in new if b.final and b.unit_indices[-1:].tolist() == [record.unit_index]]
            return out + new
        return out + (list(self._out(self.tracker.provisional(unit, record.stamp_ns))) if self.p["provisional"] else [])

    def _revise(self, lab: ActionLabel):
        """Final behaviours that ended with the unit ``lab`` revises: again, with its end."""
        for k, b in enumerate(self._ended):
            if lab.end_ns != b.end_ns:
                self._ended[k] = b.replace(stamp_ns=lab.stamp_ns, end_frame=lab.end_frame, end_ns=lab.end_ns)
                self.count("revised_behaviours")
                yield "behaviours", self._ended[k]

    def on_upstream_restart(self, name: str) -> None:
        self._pending = list(self._out(self.tracker.flush()))   # unit numbering restarts: start afresh
        self.tracker.restart()
        self.fin.restart()
        self._ended = []
        self.count("upstream_restart")

    def flush(self):
        out, self._pending = getattr(self, "_pending", []), []
        return out + list(self._out(self.tracker.flush()))

"""Settings of the recogniser's unit decoders (stored in the model, see
:mod:`streamer.recognise.decoders`)."""
from __future__ import annotations

from dataclasses import asdict, dataclass

from streamer.config import dataclass_from_dict
from streamer.errors import ConfigError

DECODERS = ("connected", "units")


@dataclass(frozen=True)
class DecoderParams:
    """Decoder settings, stored in the model (one set of defaults for training, the node and
    the tools).

    decoder: ``connected`` (grammar HMM, fixed-lag Viterbi) or ``units`` (the seed's unit rule).
    lag [observations]: Viterbi decision lag of the connected decoder.
    switch_penalty [log-prob]: added to every class-to-class transition of the grammar HMM.
    exit_last: 1 = a class is left from its last state only.
    early_final: final label when the decided path enters the class's last state.
    rest_final: final label as soon as every limb rests for ``rest_obs`` observations (the
    rest itself is no unit).
    min_obs [observations]: shorter units (fragments at boundaries) get no final label.
    repeats_one_unit: a class that re-enters itself directly (a repeated action: waving on) goes
    on as the same unit instead of starting a new one (off by default: two back-to-back kicks
    are two units; `streamer train --repeats-one-unit`).
    merge_gap [observations]: connected decoder: a unit of the class whose final label came
    last, starting at most this many observations after that unit's last decided step (the same
    action resumed after a pause or a slip into the background), goes on as that unit: no new
    label (0 = off; `streamer train --merge-gap N`).
    revise_end: a final label published before its unit ended (``early_final``, or a unit
    resumed within ``merge_gap``) is published again, once its unit closes, with the same
    ``unit_index``, class, start and scores and the unit's end (a revision: the later record
    replaces the earlier one's extent; :func:`streamer.recognise.labels.settled`).
    trim_still_ends: frames models: a final label leaves out an end of its unit where the
    performer stands still for 1 s or more, as an isolated clip's
    (:class:`streamer.recognise.frames.endpoints.StillEnds`; segment-based decoders ignore it).
    """

    decoder: str = "connected"
    lag: int = 2
    switch_penalty: float = 0.0
    exit_last: int = 0
    early_final: bool = True
    rest_final: bool = True
    rest_obs: int = 1
    min_obs: int = 4
    repeats_one_unit: bool = False
    merge_gap: int = 0
    revise_end: bool = True
    trim_still_ends: bool = True

    def __post_init__(self) -> None:
        if self.decoder not in DECODERS:
            raise ConfigError(f"decoder {self.decoder!r} unknown", f"use one of {', '.join(DECODERS)}")
        for name in ("lag", "exit_last", "rest_obs", "min_obs", "merge_gap"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 10_000:
                raise ConfigError(f"decoder param {name} = {v!r}", "use an integer in 0…10000")
        for name in ("early_final", "rest_final", "repeats_one_unit", "revise_end", "trim_still_ends"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"decoder param {name} = {getattr(self, name)!r}", "use true or false")
        if not isinstance(self.switch_penalty, int | float) or not -1e6 <= self.switch_penalty <= 1e6:
            raise ConfigError(f"decoder param switch_penalty = {self.switch_penalty!r}", "use a number (log-prob)")

    @classmethod
    def from_dict(cls, d: dict) -> DecoderParams:
        """From a model file's or a config's table; unknown keys, wrong types and values out of
        range → ConfigError naming them."""
        return dataclass_from_dict(cls, d, "decoder param", {"switch_penalty": (-1e6, 1e6), "lag": (0, 10_000),
                                                             "rest_obs": (0, 10_000), "min_obs": (0, 10_000),
                                                             "merge_gap": (0, 10_000)})

    def to_dict(self) -> dict:
        return asdict(self)

    def with_overrides(self, **kw) -> DecoderParams:
        """A copy with the given fields replaced; ``None`` values leave a field as it is."""
        return DecoderParams(**{**asdict(self), **{k: v for k, v in kw.items() if v is not None}})

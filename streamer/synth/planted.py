"""Scripts with planted behaviours: known sequences of action units repeated among random units.

The synthetic world has two kinds of recurring sequences. **Planted** ones (``plants``, name →
sequence) are placed by :func:`planted_script`; **structural** ones follow from postures: bend
is always followed by bend_up and squat by squat_up (:func:`streamer.synth.motion.check_script`),
so a random bend is a ``bend+bend_up`` behaviour (the seed's "pick up") and a random squat a
``squat+squat_up``. Both are true behaviours of a session; a planted sequence that contains a
structural pair contains it as a part (the pair is then no occurrence of its own).
"""
from __future__ import annotations

import numpy as np

from streamer.errors import ConfigError
from streamer.synth.motion import STARTERS, check_script

#: the structural pairs, named as the miner names sequences (units joined by '+')
STRUCTURAL: dict[str, tuple[str, ...]] = {"bend+bend_up": ("bend", "bend_up"), "squat+squat_up": ("squat", "squat_up")}
#: ``--plant default``: a punch–uppercut–kick combination, and a march step into a pick-up
DEFAULT_PLANTS: dict[str, tuple[str, ...]] = {"punch+uppercut+kick": ("punch", "uppercut", "kick"),
                                             "march+bend+bend_up": ("march", "bend", "bend_up")}
_FOLLOW = {"bend": "bend_up", "squat": "squat_up"}

Occurrence = tuple[str, int, int]          # (behaviour name, first unit index, last unit index)


def parse_plants(specs: list[str]) -> dict[str, tuple[str, ...]]:
    """``["default"]`` or ``["a,b,c", "NAME=d,e"]`` → name → sequence (name default: 'a+b+c')."""
    out: dict[str, tuple[str, ...]] = {}
    for spec in specs:
        if spec == "default":
            out.update(DEFAULT_PLANTS)
            continue
        name, _, seq = spec.rpartition("=")
        units = tuple(x.strip() for x in seq.split(",") if x.strip())
        if len(units) < 2:
            raise ConfigError(f"--plant {spec!r}: a planted behaviour needs ≥ 2 units", "e.g. --plant punch,uppercut,kick")
        check_script(list(units))
        out[name.strip() or "+".join(units)] = units
    return out


def planted_script(rng: np.random.Generator, n_units: int, plants: dict[str, tuple[str, ...]],
                   plant_prob: float = 0.35) -> tuple[list[str], list[Occurrence]]:
    """A valid script of about ``n_units`` units: at each step, with ``plant_prob`` a planted
    sequence (uniform among ``plants``), else one random unit (bend/squat with their *_up) that
    does not complete a plant's sequence by chance (so the truth is what the data show), and
    never a plant right after a plant. Returns the script and every true behaviour occurrence
    (planted and structural) as (name, first unit, last unit) indices into the script's units."""
    if not 0 <= plant_prob < 1:
        raise ConfigError(f"plant probability {plant_prob} must be in [0, 1)")
    for name, seq in plants.items():
        check_script(list(seq))
        if seq[-1] in _FOLLOW:
            raise ConfigError(f"planted behaviour {name!r} ends with {seq[-1]!r}", f"end it with {_FOLLOW[seq[-1]]!r}")
    names = list(plants)
    script: list[str] = []
    occ: list[Occurrence] = []
    after_plant = False
    while len(script) < n_units:
        if names and not after_plant and rng.random() < plant_prob:
            name = names[int(rng.integers(len(names)))]
            occ.append((name, len(script), len(script) + len(plants[name]) - 1))
            script += plants[name]
            after_plant = True
            continue
        for _ in range(50):                 # random units never spell a plant by chance
            a = str(STARTERS[int(rng.integers(len(STARTERS)))])
            unit = [a, _FOLLOW[a]] if a in _FOLLOW else [a]
            tail = script + unit
            if not any(len(seq) <= len(tail) and tuple(tail[-len(seq):]) == seq for seq in plants.values()):
                break
        if len(unit) == 2:
            occ.append((f"{a}+{_FOLLOW[a]}", len(script), len(script) + 1))
        script += unit
        after_plant = False
    return script, occ

"""Behaviour units: recurring sequences of action units, mined offline and recognised live.

A behaviour is a named sequence of action-unit classes with a maximum gap (seconds) between
consecutive units — bend then bend_up = "pick up", punch–uppercut–kick = a combination, several
march steps = "marching" (the seed's §2/§3.5 *behaviour units*). This stage sits above
``recognise``: it works on the recogniser's action units (or true ones), never on joints.

- :mod:`.timeline` — action-unit timelines from clip files, recordings and ``streamer label``
  outputs;
- :mod:`.sets` — behaviour files (TOML, hand-written or mined): load, validate, expand, write;
- :mod:`.mine` — frequent gap-constrained sequences and their description-length ranking;
- :mod:`.tracker` — live recognition: the forward algorithm over unit posteriors;
- :mod:`.score` — occurrences, interval F1 and pattern precision/recall for the evaluations.

Only ``nodes`` and ``streamer.commands`` import this package (``tests/test_layering.py``).
"""

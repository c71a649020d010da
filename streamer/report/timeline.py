"""Timeline picture of a session: behaviours, true units, final labels and the four limbs' primitives.

Rows, top to bottom: ``behaviours`` (final behaviour units, when there are any), ``truth``
(when known), ``labels`` (final action units, hatched where they
disagree with the truth unit they overlap most), then one row per limb with its primitive
numbers laid on the time axis — the seed's figure 5. Dotted lines mark the label (action
unit) boundaries across the primitive rows. Input is plain intervals in seconds; output PNG
bytes (matplotlib's Agg canvas, no display, no global pyplot state).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from streamer.report import png_bytes
from streamer.skeleton import LIMB_NAMES

Span = tuple[float, float, str]                  # (start s, end s, label)


def class_colours(classes: Sequence[str]) -> dict[str, tuple]:
    """A fixed colour per class (sorted order, matplotlib's qualitative tab10/tab20)."""
    from matplotlib import colormaps
    names = sorted(set(classes))
    cmap = colormaps["tab10" if len(names) <= 10 else "tab20"]
    return {c: cmap(i % cmap.N) for i, c in enumerate(names)}


def _best_truth(a: float, b: float, truth: Sequence[Span]) -> str | None:
    best, lab = 0.0, None
    for s, e, t in truth:
        ov = min(b, e) - max(a, s)
        if ov > best:
            best, lab = ov, t
    return lab


def _boxes(ax, y: float, spans: Sequence[Span], colour, fig_w_px: float, t_span: float, dpi: int, hatch=None,
           fontsize=8) -> None:
    for k, (s, e, lab) in enumerate(spans):
        col = colour(lab, k)
        ax.broken_barh([(s, max(e - s, 1e-3))], (y - 0.4, 0.8), facecolors=[col], edgecolors="white", linewidth=0.8,
                       hatch=hatch(k) if hatch else None)
        width_px = (e - s) / t_span * fig_w_px
        if width_px > 0.62 * fontsize * dpi / 72 * len(lab) + 4:   # the text fits in the box
            ax.text(0.5 * (s + e), y, lab, ha="center", va="center", fontsize=fontsize, clip_on=True)


def timeline_png(*, truth: Sequence[Span] = (), labels: Sequence[Span] = (),
                 primitives: dict[str, Sequence[tuple[float, float, int]]] | None = None,
                 duration: float | None = None, title: str = "", dpi: int = 110,
                 behaviours: Sequence[Span] = ()) -> bytes:
    """Draw the timeline; → PNG bytes.

    Parameters
    ----------
    truth, labels : (start s, end s, class) intervals.
    behaviours : (start s, end s, behaviour name) intervals, named in their boxes and the legend.
    primitives : limb name (:data:`streamer.skeleton.LIMB_NAMES`) → (start s, end s, primitive
        number) intervals; limbs without data are drawn empty, None = no primitive rows.
    duration : the time axis length, s (default: the last interval end).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    rows: list[str] = ["behaviours"] if behaviours else []
    if truth:
        rows.append("truth")
    if labels or not truth:
        rows.append("labels")
    limbs = list(LIMB_NAMES) if primitives is not None else []
    rows += [l.replace("_", " ") for l in limbs]
    ends = [e for s, e, _ in list(truth) + list(labels) + list(behaviours)]
    ends += [e for v in (primitives or {}).values() for _, e, _ in v]
    t_end = float(duration or max(ends, default=1.0)) or 1.0
    classes = [c for _, _, c in list(truth) + list(labels)]
    colours = class_colours(classes)
    from matplotlib import colormaps
    bcol = {b: colormaps["Pastel2"](i % 8) for i, b in enumerate(sorted({b for _, _, b in behaviours}))}
    n_legend = len(colours) + len(bcol) + bool(truth and labels)
    top, row_h, axis_h, legend_h = (0.4 if title else 0.15), 0.42, 0.5, 0.28 * -(-n_legend // 10)
    width = float(np.clip(6 + t_end / 6, 10, 26))
    height = top + row_h * len(rows) + axis_h + legend_h
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.085, (axis_h + legend_h) / height, 0.9, row_h * len(rows) / height))
    fig_w_px = width * dpi * 0.9
    y = {name: len(rows) - 1 - i for i, name in enumerate(rows)}
    if behaviours:
        _boxes(ax, y["behaviours"], behaviours, lambda b, k: bcol[b], fig_w_px, t_end, dpi, fontsize=7)
    if truth:
        _boxes(ax, y["truth"], truth, lambda c, k: colours.get(c, "0.7"), fig_w_px, t_end, dpi)
    if "labels" in y:
        wrong = [truth and _best_truth(s, e, truth) not in (None, c) for s, e, c in labels]
        _boxes(ax, y["labels"], labels, lambda c, k: colours.get(c, "0.7"), fig_w_px, t_end, dpi,
               hatch=lambda k: "////" if wrong[k] else None)
    pal = colormaps["Set3"]
    for limb in limbs:
        spans = [(s, e, str(int(p))) for s, e, p in (primitives or {}).get(limb, ())]
        _boxes(ax, y[limb.replace("_", " ")], spans, lambda c, k: pal(int(c) % 12) if int(c) >= 0 else "0.85",
               fig_w_px, t_end, dpi, fontsize=7)
    if limbs and labels:
        for t in sorted({round(t, 3) for s, e, _ in labels for t in (s, e)}):
            ax.plot([t, t], [-0.5, len(limbs) - 0.5], ls=":", lw=0.7, color="0.35")
    ax.set_yticks([y[r] for r in rows], rows)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xlim(0, t_end)
    ax.set_xlabel("time (s)")
    for side in ("top", "right", "left"):
        ax.spines[side].set_visible(False)
    ax.tick_params(axis="y", length=0)
    ax.grid(axis="x", color="0.9", lw=0.6)
    ax.set_axisbelow(True)
    if title:
        fig.suptitle(title, x=0.085, ha="left", y=1 - 0.08 / height, va="top", fontsize=10)
    handles = [Patch(facecolor=colours[c], label=c) for c in sorted(colours)]
    handles += [Patch(facecolor=bcol[b], label=b) for b in bcol]     # a box too short for its name is told by colour
    if truth and labels:
        handles.append(Patch(facecolor="white", edgecolor="0.3", hatch="////", label="label ≠ truth"))
    if handles:
        fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.08, 0.02 / height), ncol=min(len(handles), 10),
                   fontsize=8, frameon=False, handlelength=1.2, columnspacing=1.0)
    return png_bytes(fig)

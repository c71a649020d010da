"""Confusion-matrix picture: rows true class, columns predicted class (+ ``none`` = no label).

Cells are coloured by the row share (so rare classes read as well as common ones) and carry
the count; the diagonal is outlined. Rows are the classes with true units, columns the classes
true or predicted (a model's classes that never occur are left out) and ``none``. Long class
names (HDM05's ``depositFloorR``…) get rotated column labels and a figure that grows with the
names. Input is the plain count matrix of
:meth:`streamer.recognise.evaluation.UnitScore.confusion`; output PNG bytes (Agg).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from streamer.report import png_bytes


def confusion_png(counts: np.ndarray, classes: Sequence[str], title: str = "", dpi: int = 110) -> bytes:
    """Draw ``counts`` (C, C) or (C, C + 1) (last column: true units with no label); → PNG bytes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    m = np.asarray(counts, np.float64)
    C = len(classes)
    if m.shape not in ((C, C), (C, C + 1)):
        raise ValueError(f"confusion counts {m.shape} do not fit {C} classes")
    # rows: classes with true units; columns: classes that are true or predicted, then "none"
    rows = [i for i in range(C) if m[i].sum() > 0] or list(range(C))
    cols = [j for j in range(m.shape[1]) if m[:, j].sum() > 0 or (j < C and j in rows)]
    names = [classes[j] if j < C else "none" for j in cols]
    diag = [(r, cols.index(i)) for r, i in enumerate(rows) if i in cols]
    row_names = [classes[i] for i in rows]
    m = m[np.ix_(rows, cols)]
    C = len(rows)
    rows_n = m.sum(1, keepdims=True)
    share = np.divide(m, rows_n, out=np.zeros_like(m), where=rows_n > 0)
    cols = names
    name_in = 0.075 * max(len(c) for c in cols + row_names) + 0.3     # inches for the longest (8 pt) name
    big = max(C, len(cols)) > 15
    cell = 0.3 if big else 0.42
    w = name_in + cell * len(cols) + 1.4
    h = 0.82 * name_in + 0.25 + cell * C + (0.5 if title else 0.3)
    fig = Figure(figsize=(max(w, 4.0), max(h, 3.0)), dpi=dpi)
    FigureCanvasAgg(fig)
    W, H = fig.get_size_inches()
    bottom = (0.82 * name_in + 0.25) / H
    ax = fig.add_axes((name_in / W + 0.25 / W, bottom, cell * len(cols) / W, cell * C / H))
    im = ax.imshow(share, cmap="Blues", vmin=0, vmax=1, aspect="auto")
    fs = 7 if big else 8
    for i in range(C):
        for j in range(len(cols)):
            if m[i, j]:
                ax.text(j, i, f"{int(m[i, j])}", ha="center", va="center", fontsize=fs,
                        color="white" if share[i, j] > 0.55 else "black")
    for r, c in diag:
        ax.add_patch(_square(r, c))
    ax.set_xticks(range(len(cols)), cols, rotation=55, ha="right", rotation_mode="anchor", fontsize=fs)
    ax.set_yticks(range(C), [f"{c} ({int(n)})" for c, n in zip(row_names, rows_n[:, 0])], fontsize=fs)
    ax.set_xlabel("predicted", fontsize=9)
    ax.set_ylabel("true (units)", fontsize=9)
    ax.tick_params(length=0)
    for s in ax.spines.values():
        s.set_visible(False)
    cax = fig.add_axes(((name_in + 0.25 + cell * len(cols) + 0.15) / W, bottom, 0.12 / W, cell * C / H))
    cb = fig.colorbar(im, cax=cax)
    cb.set_label("share of the true class", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title, x=0.02, ha="left", y=1 - 0.08 / H, va="top", fontsize=10)
    return png_bytes(fig)


def _square(r: int, c: int):
    from matplotlib.patches import Rectangle
    return Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, edgecolor="0.25", linewidth=0.8)

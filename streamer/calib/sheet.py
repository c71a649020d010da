"""Printable sheets at true physical size: the joint markers and a ChArUco calibration board.

Pages are grey rasters (uint8, white paper) at ``dpi``; every length is given in millimetres
and rounded to the nearest pixel once (±0.5 px = ±0.04 mm at 300 dpi). A joint marker is the
ArUco marker (its black border included: the *black square* whose side is the marker size the
pose stage and ``streamer synth`` use) on a white quiet zone of one marker cell, inside a thin
grey cut line, labelled with the joint, the id and the size. Each page carries a 100 mm scale
bar, to check the print was not scaled. :mod:`streamer.io.pages` writes the pages as PDF or PNG.
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from streamer.calib.board import BoardSpec
from streamer.errors import ConfigError

PAPERS = {"a4": (210.0, 297.0), "a3": (297.0, 420.0), "a2": (420.0, 594.0), "a1": (594.0, 841.0),
          "a0": (841.0, 1189.0), "letter": (215.9, 279.4), "tabloid": (279.4, 431.8)}
MARGIN_MM, HEADER_MM, FOOTER_MM, LABEL_MM, GAP_MM = 8.0, 13.0, 14.0, 9.0, 4.0
CUT_GREY = 170


@dataclass
class Page:
    """One sheet: ``image`` (H, W) uint8 at ``dpi``, ``size_mm`` (width, height) of the paper."""

    image: np.ndarray
    size_mm: tuple[float, float]
    dpi: float


def paper_size(name: str) -> tuple[float, float]:
    """(width, height) mm of a named paper (a4, letter, …) or of ``WIDTHxHEIGHT`` in mm."""
    key = name.lower()
    if key in PAPERS:
        return PAPERS[key]
    m = re.fullmatch(r"(\d+(?:\.\d+)?)x(\d+(?:\.\d+)?)", key)
    if not m or min(float(m.group(1)), float(m.group(2))) < 50:
        raise ConfigError(f"paper {name!r} is unknown", f"use one of {', '.join(PAPERS)} or WIDTHxHEIGHT in mm "
                          "(each ≥ 50)")
    return float(m.group(1)), float(m.group(2))


class Canvas:
    """A white page; coordinates in mm from the top-left corner."""

    def __init__(self, size_mm: tuple[float, float], dpi: float):
        self.size_mm, self.dpi = size_mm, float(dpi)
        self.img = np.full((self.px(size_mm[1]), self.px(size_mm[0])), 255, np.uint8)

    def px(self, mm: float) -> int:
        return int(round(mm / 25.4 * self.dpi))

    def paste(self, tile: np.ndarray, x: float, y: float, w: float, h: float) -> None:
        """``tile`` scaled (nearest neighbour: crisp cells) into the box (x, y, w, h) mm."""
        x0, y0, x1, y1 = self.px(x), self.px(y), self.px(x + w), self.px(y + h)
        self.img[y0:y1, x0:x1] = cv2.resize(tile, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)

    def box(self, x: float, y: float, w: float, h: float, grey: int = CUT_GREY) -> None:
        t = max(1, self.px(0.2))
        cv2.rectangle(self.img, (self.px(x), self.px(y)), (self.px(x + w), self.px(y + h)), grey, t)

    def text(self, s: str, x: float, y: float, height_mm: float = 3.5, width_mm: float | None = None) -> float:
        """Text whose capitals are ``height_mm`` tall, first baseline at y mm, wrapped at words to
        ``width_mm`` (default: to the right margin). Returns the baseline of the next line (mm)."""
        scale = self.px(height_mm) / 22.0            # Hershey simplex capitals: ≈ 22 px at scale 1
        thick = max(1, int(round(scale * 1.4)))
        limit = self.px(width_mm if width_mm is not None else self.size_mm[0] - x - MARGIN_MM)
        line = ""
        for word in [*s.split(), None]:
            cand = line + (" " if line else "") + (word or "")
            fits = cv2.getTextSize(cand, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)[0][0] <= limit
            if word is not None and (fits or not line):
                line = cand
                continue
            cv2.putText(self.img, line, (self.px(x), self.px(y)), cv2.FONT_HERSHEY_SIMPLEX, scale, 0, thick,
                        cv2.LINE_AA)
            y += 1.7 * height_mm
            line = word or ""
        return y

    def scale_bar(self, x: float, y: float) -> None:
        self.img[self.px(y):self.px(y + 2.0), self.px(x):self.px(x + 100.0)] = 0
        for k in range(0, 101, 10):
            self.img[self.px(y - 2.0):self.px(y), self.px(x + k) - 1:self.px(x + k) + 1] = 0
        self.text("100 mm: measure it. If it is not 100 mm, print again at 100 % / actual size (no fit to page).",
                  x, y + 7.0, 2.8)


def _marker(dictionary: str, marker_id: int) -> np.ndarray:
    code = getattr(cv2.aruco, dictionary, None) if dictionary.startswith("DICT_") else None
    if code is None:
        raise ConfigError(f"ArUco dictionary {dictionary!r} is unknown", "e.g. DICT_4X4_50")
    d = cv2.aruco.getPredefinedDictionary(code)
    n = d.markerSize + 2
    return cv2.aruco.generateImageMarker(d, int(marker_id), n, borderBits=1)      # 1 px per cell


def marker_pages(names: Sequence[str], ids: Sequence[int], sizes_m: Sequence[float], dictionary: str = "DICT_4X4_50",
                 paper: str = "a4", dpi: float = 300.0) -> list[Page]:
    """Pages of joint markers (a size of 0 = no marker), packed in rows, largest first."""
    W, H = paper_size(paper)
    cards = []
    for name, mid, s in zip(names, ids, sizes_m):
        if s <= 0:
            continue
        tile = _marker(dictionary, mid)
        side = 1000.0 * float(s)
        quiet = side / tile.shape[0]                   # one marker cell of white around the black square
        w, h = side + 2 * quiet, side + 2 * quiet + LABEL_MM
        if w > W - 2 * MARGIN_MM or h > H - 2 * MARGIN_MM - HEADER_MM - FOOTER_MM:
            raise ConfigError(f"the {side:.0f} mm marker of {name} does not fit on {paper} paper",
                              "pass a larger --paper (a3, a2, or WIDTHxHEIGHT mm)")
        cards.append((side, name, mid, tile, quiet, w, h))
    cards.sort(key=lambda c: -c[0])
    pages: list[list[tuple]] = [[]]
    x, y, row_h = MARGIN_MM, MARGIN_MM + HEADER_MM, 0.0
    for c in cards:
        w, h = c[5], c[6]
        if x + w > W - MARGIN_MM:
            x, y, row_h = MARGIN_MM, y + row_h + GAP_MM, 0.0
        if y + h > H - MARGIN_MM - FOOTER_MM:
            pages.append([])
            x, y, row_h = MARGIN_MM, MARGIN_MM + HEADER_MM, 0.0
        pages[-1].append((c, x, y))
        x, row_h = x + w + GAP_MM, max(row_h, h)
    out = []
    for k, placed in enumerate(pages, 1):
        cv = Canvas((W, H), dpi)
        cv.text(f"streamer joint markers, {dictionary}, id = joint index; page {k}/{len(pages)}. Size = side of the "
                "black square. Cut along the grey line: keep the white border.", MARGIN_MM, MARGIN_MM + 3.0, 3.0)
        for (side, name, mid, tile, quiet, w, h), x0, y0 in placed:
            cv.box(x0, y0, w, h)
            cv.paste(tile, x0 + quiet, y0 + quiet, side, side)
            cv.text(f"{name}  id {mid}  {side:.1f} mm", x0 + quiet, y0 + side + 2 * quiet + 6.0, 3.5)
        cv.scale_bar(MARGIN_MM, H - MARGIN_MM - FOOTER_MM + 5.0)
        out.append(Page(cv.img, (W, H), dpi))
    return out


def board_page(spec: BoardSpec, paper: str = "a4", dpi: float = 300.0, command: str = "") -> Page:
    """The ChArUco board ``spec`` centred on one page, with its sizes and ``command`` printed."""
    if spec.kind != "charuco":
        raise ConfigError("only ChArUco boards are rendered", "use --board-kind charuco")
    W, H = paper_size(paper)
    bw, bh = 1000 * spec.columns * spec.square_m, 1000 * spec.rows * spec.square_m
    avail_w, avail_h = W - 2 * MARGIN_MM, H - 2 * MARGIN_MM - HEADER_MM - FOOTER_MM
    if bw > avail_w or bh > avail_h:
        raise ConfigError(f"a {spec.columns}x{spec.rows} board of {1000 * spec.square_m:g} mm squares is "
                          f"{bw:.0f} x {bh:.0f} mm and does not fit on {paper} paper ({avail_w:.0f} x {avail_h:.0f} mm "
                          "printable)", "pass a larger --paper or a smaller --board-square-m")
    cv = Canvas((W, H), dpi)
    y = cv.text(f"ChArUco board {spec.columns} x {spec.rows} squares, square {1000 * spec.square_m:.1f} mm, marker "
                f"{1000 * spec.marker_m:.1f} mm, {spec.dictionary}. Glue it flat on a rigid board; keep it out of "
                "view while capturing (its markers are joint ids too).", MARGIN_MM, MARGIN_MM + 3.0, 3.0)
    if command:
        y = cv.text(command, MARGIN_MM, y + 0.5, 2.4)
    top = y - 1.0
    if bh > H - MARGIN_MM - FOOTER_MM - top:
        raise ConfigError(f"a {spec.columns}x{spec.rows} board of {1000 * spec.square_m:g} mm squares is "
                          f"{bw:.0f} x {bh:.0f} mm and does not fit on {paper} paper with its notes",
                          "pass a larger --paper or a smaller --board-square-m")
    sq = cv.px(1000 * spec.square_m)                       # render at whole pixels per square, then place by mm
    img = spec.cv_board().generateImage((spec.columns * sq, spec.rows * sq), marginSize=0, borderBits=1)
    cv.paste(img, (W - bw) / 2, top + (H - MARGIN_MM - FOOTER_MM - top - bh) / 2, bw, bh)
    cv.scale_bar(MARGIN_MM, H - MARGIN_MM - FOOTER_MM + 5.0)
    return Page(cv.img, (W, H), dpi)

"""``streamer markers --out sheet.pdf``: the joint markers and the ChArUco board, ready to print.

Joint markers: ArUco ``--dictionary`` (default DICT_4X4_50), id = joint index, one per joint,
sized like ``streamer synth`` sizes them (``--marker-m``, default 0.14 m ≈ 28 px at 3 m from a
640×480 webcam; ``--marker-layout compact`` shrinks the crowded torso markers and leaves the
pelvis without one; ``--joint-marker-m NAME=M`` overrides one). Then one page with a ChArUco
board (``--board-*``, default 5 × 7 squares of 35 mm, markers 26 mm: it fits A4) and the
``streamer calibrate`` options that match it. Every page states the sizes and carries a 100 mm
scale bar: print at 100 % ("actual size"). ``.pdf`` → one file; ``.png`` → one file per page
with its resolution in the file (``sheet.png``, ``sheet-2.png``, …).
"""
from __future__ import annotations

import argparse

from streamer.calib.board import BoardSpec
from streamer.calib.sheet import board_page, marker_pages
from streamer.commands.synth import joint_marker_sizes
from streamer.config import A4_BOARD, CALIBRATION_TAKE
from streamer.errors import ConfigError
from streamer.io.pages import write_pages
from streamer.skeleton import DEFAULT_MARKER_IDS, JOINT_NAMES
from streamer.synth.render import DEFAULT_MARKER_M, MARKER_LAYOUTS

HELP = "render the joint markers and a ChArUco board at true size for printing (PDF or PNG)"
_A4 = dict(zip(A4_BOARD.split()[2::2], A4_BOARD.split()[3::2]))   # --columns 5 --rows 7 … as a dict


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output file: NAME.pdf (all pages) or NAME.png (one per page)")
    p.add_argument("--paper", default="a4", help="a4 (default), a3, a2, a1, a0, letter, tabloid or WIDTHxHEIGHT mm")
    p.add_argument("--dpi", type=float, default=300.0, help="raster resolution (default 300)")
    p.add_argument("--marker-m", type=float, default=DEFAULT_MARKER_M, help="joint marker black-square side, m")
    p.add_argument("--marker-layout", choices=tuple(MARKER_LAYOUTS), default="compact",
                   help="compact (default: smaller torso markers, none on the pelvis) or uniform")
    p.add_argument("--joint-marker-m", action="append", default=[], metavar="JOINT=M",
                   help="marker size for one joint, e.g. l_hand=0.10 (repeatable); 0 = no marker")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ArUco dictionary of the joint markers")
    p.add_argument("--no-board", action="store_true", help="markers only")
    p.add_argument("--board-columns", type=int, default=int(_A4["--columns"]), help="ChArUco squares across")
    p.add_argument("--board-rows", type=int, default=int(_A4["--rows"]), help="ChArUco squares down")
    p.add_argument("--board-square-m", type=float, default=float(_A4["--square-m"]), help="ChArUco square side, m")
    p.add_argument("--board-marker-m", type=float, default=float(_A4["--marker-m"]), help="ChArUco marker side, m")
    p.add_argument("--board-dictionary", default="DICT_4X4_50", help="ArUco dictionary of the board")


def run(args: argparse.Namespace) -> int:
    if not args.out.lower().endswith((".pdf", ".png")):
        raise ConfigError(f"--out {args.out!r}: unknown format", "name a .pdf or .png file")
    if not 50 <= args.dpi <= 1200:
        raise ConfigError(f"--dpi {args.dpi:g} is out of range", "give 50–1200")
    if not 0 < args.marker_m < 1:
        raise ConfigError(f"--marker-m {args.marker_m:g} is out of range", "give a value in (0, 1) m")
    sizes = joint_marker_sizes(args.marker_m, args.marker_layout, args.joint_marker_m)
    sizes = sizes if isinstance(sizes, list) else [sizes] * len(JOINT_NAMES)
    pages = marker_pages(JOINT_NAMES, DEFAULT_MARKER_IDS, sizes, args.dictionary, args.paper, args.dpi)
    board = None
    if not args.no_board:
        board = BoardSpec(kind="charuco", columns=args.board_columns, rows=args.board_rows,
                          square_m=args.board_square_m, marker_m=args.board_marker_m, dictionary=args.board_dictionary)
        opts = (f"--board charuco --columns {board.columns} --rows {board.rows} --square-m {board.square_m:g} "
                f"--marker-m {board.marker_m:g}" + ("" if board.dictionary == "DICT_4X4_50" else
                                                     f" --dictionary {board.dictionary}"))
        pages.append(board_page(board, args.paper, args.dpi, f"streamer calibrate --recording {CALIBRATION_TAKE} {opts} "
                                "--world camera0-level --out configs/calibration.toml"))
    files = write_pages(args.out, pages, title="streamer markers")
    n = sum(1 for s in sizes if s > 0)
    print(f"wrote {', '.join(map(str, files))}: {n} joint markers ({args.dictionary}, "
          f"{min(s for s in sizes if s > 0) * 1000:.0f}–{max(sizes) * 1000:.0f} mm) on {len(pages) - (board is not None)}"
          f" page(s)" + (f" + a ChArUco board {board.columns}x{board.rows} of {board.square_m * 1000:g} mm squares"
                         if board else "") + f", {args.paper} at {args.dpi:g} dpi")
    print("print at 100 % (actual size) and check the 100 mm scale bar on every page with a ruler")
    if board is not None:
        print(f"calibrate with: streamer run configs/record-webcams.toml (move the board through both views; "
              f"Ctrl-C when done), then streamer calibrate --recording {CALIBRATION_TAKE} {opts} --world camera0-level "
              "--out configs/calibration.toml (docs/session-guide.md, 3a)")
    return 0

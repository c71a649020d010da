"""Calibration targets: ChArUco boards and plain chessboards.

Board frame (OpenCV's): origin at the board's top-left outer corner as printed, x along the
columns, y along the rows (down the printed page), z into the board (away from a camera that
sees its face), metres.

A board file is a small TOML document. Both our own keys and caliscope's ``charuco.toml``
are understood::

    kind = "charuco"            # or "chessboard"
    columns = 4                 # squares across (chessboard: inner corners across)
    rows = 5                    # squares down   (chessboard: inner corners down)
    square_m = 0.054
    marker_m = 0.0405           # or caliscope's aruco_scale = 0.75 (marker = scale × square)
    dictionary = "DICT_4X4_1000"
    legacy_pattern = false      # boards made by OpenCV < 4.6 / calib.io with an even row count
    inverted = true             # printed white-on-black: the image is inverted before detection
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from streamer.errors import ConfigError

KINDS = ("charuco", "chessboard")


@dataclass(frozen=True)
class BoardSpec:
    """A calibration target.

    Attributes
    ----------
    kind : "charuco" or "chessboard".
    columns, rows : ChArUco: squares across/down; chessboard: *inner corners* across/down
        (OpenCV's ``patternSize``).
    square_m : square side (metres).
    marker_m : ChArUco marker side (metres); ignored for chessboards.
    dictionary : name of a predefined ArUco dictionary (``cv2.aruco.DICT_*``).
    legacy_pattern : OpenCV < 4.6 ChArUco layout (matters only for an even row count).
    inverted : white-on-black print; detection inverts the image (255 − img).
    """

    kind: str = "charuco"
    columns: int = 5
    rows: int = 7
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_4X4_50"
    legacy_pattern: bool = False
    inverted: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"board kind {self.kind!r} is unknown", f"use one of {', '.join(KINDS)}")
        if self.columns < 2 or self.rows < 2:
            raise ConfigError(f"board {self.columns}×{self.rows} is too small", "columns and rows must be ≥ 2")
        if not self.square_m > 0:
            raise ConfigError(f"board square_m = {self.square_m} must be > 0 (metres)")
        if self.kind == "charuco":
            if not 0 < self.marker_m < self.square_m:
                raise ConfigError(f"board marker_m = {self.marker_m} must be in (0, square_m = {self.square_m})",
                                  "the marker sits inside a square")
            if not hasattr(cv2.aruco, self.dictionary):
                raise ConfigError(f"ArUco dictionary {self.dictionary!r} is unknown",
                                  "use a cv2.aruco name such as DICT_4X4_50 or DICT_4X4_1000")
            n_markers = (self.columns * self.rows) // 2
            dict_size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
            if n_markers > dict_size:
                raise ConfigError(f"board needs {n_markers} markers but {self.dictionary} has {dict_size}",
                                  "use a larger dictionary")

    # ---- geometry ------------------------------------------------------------------------
    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the patterned area (metres)."""
        if self.kind == "charuco":
            return self.columns * self.square_m, self.rows * self.square_m
        return (self.columns + 1) * self.square_m, (self.rows + 1) * self.square_m

    @property
    def n_corners(self) -> int:
        if self.kind == "charuco":
            return (self.columns - 1) * (self.rows - 1)
        return self.columns * self.rows

    def corners_m(self) -> np.ndarray:
        """(n_corners, 3) float64 board-frame positions of the corners, indexed by corner id."""
        if self.kind == "charuco":
            return np.asarray(self.cv_board().getChessboardCorners(), np.float64).reshape(-1, 3)
        j, i = np.meshgrid(np.arange(self.columns), np.arange(self.rows))
        # chessboard inner corner (i, j) sits one square in from the outer edge
        return np.stack([(j.ravel() + 1) * self.square_m, (i.ravel() + 1) * self.square_m,
                         np.zeros(self.n_corners)], axis=1)

    def cv_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (ChArUco only)."""
        if self.kind != "charuco":
            raise ConfigError("a chessboard has no ArUco board object")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        b = cv2.aruco.CharucoBoard((self.columns, self.rows), self.square_m, self.marker_m, d)
        b.setLegacyPattern(bool(self.legacy_pattern))
        return b

    def image(self, px_per_m: float, margin_px: int = 0) -> tuple[np.ndarray, float]:
        """Render the board face: (grey uint8 image, scale px/m). Pixel (col, row) centre =
        board point ((col + 0.5 − margin)/scale, (row + 0.5 − margin)/scale)."""
        w_m, h_m = self.size_m
        w, h = int(round(w_m * px_per_m)), int(round(h_m * px_per_m))
        if self.kind == "charuco":
            img = self.cv_board().generateImage((w + 2 * margin_px, h + 2 * margin_px), marginSize=margin_px)
        else:
            jj, ii = np.meshgrid(np.arange(w), np.arange(h))
            sq = ((jj / px_per_m // self.square_m).astype(int) + (ii / px_per_m // self.square_m).astype(int)) % 2
            img = np.where(sq == 0, 0, 255).astype(np.uint8)
            img = cv2.copyMakeBorder(img, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255)
        if self.inverted:
            img = 255 - img
        return img, w / w_m

    def to_toml_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "columns": self.columns, "rows": self.rows, "square_m": self.square_m,
                "marker_m": self.marker_m, "dictionary": self.dictionary,
                "legacy_pattern": self.legacy_pattern, "inverted": self.inverted}


def board_from_dict(raw: dict[str, Any], where: str = "board") -> BoardSpec:
    """Build a :class:`BoardSpec` from our keys or caliscope's ``charuco.toml`` keys."""
    try:
        kind = str(raw.get("kind", "charuco"))
        square = raw.get("square_m")
        if square is None and "square_size_override_cm" in raw:
            square = float(raw["square_size_override_cm"]) / 100.0
        if square is None:
            raise ConfigError(f"{where}: no square size", "set square_m (metres)")
        marker = raw.get("marker_m")
        if marker is None and "aruco_scale" in raw:
            marker = float(raw["aruco_scale"]) * float(square)
        if marker is None:
            marker = 0.75 * float(square)
        return BoardSpec(kind=kind, columns=int(raw["columns"]), rows=int(raw["rows"]), square_m=float(square),
                         marker_m=float(marker), dictionary=str(raw.get("dictionary", "DICT_4X4_50")),
                         legacy_pattern=bool(raw.get("legacy_pattern", False)),
                         inverted=bool(raw.get("inverted", False)))
    except KeyError as e:
        raise ConfigError(f"{where}: missing key {e.args[0]!r}", "a board needs columns, rows and square_m") from None
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: malformed value: {e}") from None


def load_board(path: str | Path) -> BoardSpec:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"board file {str(path)!r} not found", "write a board TOML (see streamer/calib/board.py)")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"board file {path}: invalid TOML: {e}") from None
    return board_from_dict(raw, str(path))

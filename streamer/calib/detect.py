"""Corner detection: ChArUco (``cv2.aruco.CharucoDetector``) and chessboards
(``cv2.findChessboardCornersSB``, falling back to ``findChessboardCorners`` + ``cornerSubPix``).

A detection is the set of board corners seen in one image: corner ids (indices into
:meth:`BoardSpec.corners_m`) and their sub-pixel positions (OpenCV pixel convention: the
centre of the top-left pixel is (0, 0)).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from streamer.calib.board import BoardSpec

_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)


@dataclass
class Detection:
    """Board corners found in one image.

    Attributes
    ----------
    ids : (N,) int32 corner ids.
    uv : (N, 2) float64 pixel positions.
    mirrored : the board was found in the horizontally flipped image (seen from behind).
    """

    ids: np.ndarray
    uv: np.ndarray
    mirrored: bool = False

    def __len__(self) -> int:
        return len(self.ids)


EMPTY = Detection(np.zeros(0, np.int32), np.zeros((0, 2)))


def to_gray(img: np.ndarray) -> np.ndarray:
    """uint8 (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA → (H, W) grey (grey is returned as is)."""
    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return img


class BoardDetector:
    """Detect a board's corners in grey or BGR images.

    Parameters
    ----------
    spec : the board.
    try_mirror : ChArUco only — if the face is not found, also look for it in the horizontally
        flipped image (a board printed on thin paper and seen from behind, as caliscope does).
    min_corners : detections with fewer corners are returned empty.
    """

    def __init__(self, spec: BoardSpec, try_mirror: bool = True, min_corners: int = 4):
        self.spec = spec
        self.try_mirror = try_mirror
        self.min_corners = min_corners
        if spec.kind == "charuco":
            board = spec.cv_board()
            params = cv2.aruco.DetectorParameters()
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE  # ChArUco refines the chess corners
            self._det = cv2.aruco.CharucoDetector(board, cv2.aruco.CharucoParameters(), params)
            self._n = spec.n_corners

    def detect(self, img: np.ndarray) -> Detection:
        """Corners of the board in ``img`` (uint8 (H, W) grey or (H, W, 3) BGR); :data:`EMPTY`
        when fewer than ``min_corners`` are found."""
        g = to_gray(img)
        if self.spec.inverted:
            g = 255 - g
        d = self._charuco(g) if self.spec.kind == "charuco" else self._chessboard(g)
        if self.spec.kind == "charuco" and len(d) < self.min_corners and self.try_mirror:
            m = self._charuco(np.ascontiguousarray(g[:, ::-1]))
            if len(m) > len(d):
                # cv2.flip maps column j to w − 1 − j (pixel centres at integers)
                m.uv[:, 0] = g.shape[1] - 1 - m.uv[:, 0]
                d = Detection(m.ids, m.uv, mirrored=True)
        return d if len(d) >= self.min_corners else EMPTY

    def _charuco(self, g: np.ndarray) -> Detection:
        cc, ids, _, _ = self._det.detectBoard(g)
        if ids is None or len(ids) == 0:
            return EMPTY
        ids = ids.ravel().astype(np.int32)
        uv = cc.reshape(-1, 2).astype(np.float64)
        keep = (ids >= 0) & (ids < self._n)
        order = np.argsort(ids[keep])
        return Detection(ids[keep][order], uv[keep][order])

    def _chessboard(self, g: np.ndarray) -> Detection:
        pattern = (self.spec.columns, self.spec.rows)
        # (CALIB_CB_NORMALIZE_IMAGE makes the SB detector miss most real boards here)
        ok, corners = cv2.findChessboardCornersSB(g, pattern, flags=cv2.CALIB_CB_EXHAUSTIVE)
        if not ok:
            ok, corners = cv2.findChessboardCorners(g, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                                    | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not ok:
                return EMPTY
            corners = cv2.cornerSubPix(g, corners, (5, 5), (-1, -1), _SUBPIX)
        uv = corners.reshape(-1, 2).astype(np.float64)
        # a chessboard's corner order is only defined up to a 180° turn for some sizes: make
        # corner 0 the one nearest the image's top-left so both views of a pair agree
        if np.sum(uv[0]) > np.sum(uv[-1]):
            uv = uv[::-1].copy()
        return Detection(np.arange(len(uv), dtype=np.int32), uv)


"""``streamer markers``: the printed sheets hold detectable markers and board at their true size
(OpenCV's detectors as the oracle on the page rasters), and the PDF/PNG files carry that size."""
from __future__ import annotations

import re
import struct
import subprocess
import sys
import zlib

import cv2
import numpy as np
import pytest

from streamer.calib.board import BoardSpec
from streamer.calib.sheet import board_page, marker_pages, paper_size
from streamer.errors import ConfigError
from streamer.io.pages import pdf_bytes, png_bytes
from streamer.skeleton import DEFAULT_MARKER_IDS, JOINT_NAMES
from streamer.synth.render import marker_sizes

DPI = 100.0
PX_PER_MM = DPI / 25.4


def detect(img):
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = det.detectMarkers(img)
    return {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)} if ids is not None else {}


def test_joint_markers_are_found_at_their_printed_size():
    sizes = marker_sizes(0.14, "compact")
    pages = marker_pages(JOINT_NAMES, DEFAULT_MARKER_IDS, sizes, paper="a3", dpi=DPI)
    found = {}
    for p in pages:
        assert p.image.shape == (round(420 * PX_PER_MM), round(297 * PX_PER_MM)) and p.size_mm == (297.0, 420.0)
        found |= detect(p.image)
    want = {DEFAULT_MARKER_IDS[j]: s for j, s in enumerate(sizes) if s > 0}
    assert set(found) == set(want)                                   # every worn marker, no pelvis (compact)
    for mid, c in found.items():
        side_mm = np.linalg.norm(np.diff(c, axis=0, append=c[:1]), axis=1).mean() / PX_PER_MM
        assert side_mm == pytest.approx(1000 * want[mid], abs=1.5 / PX_PER_MM)   # ±1.5 px
    assert len(pages) < len(want)                                    # several per A3 page


def test_charuco_board_page_has_every_corner_at_the_square_size():
    spec = BoardSpec(kind="charuco", columns=5, rows=7, square_m=0.035, marker_m=0.026)
    page = board_page(spec, "a4", DPI, "streamer calibrate …")
    det = cv2.aruco.CharucoDetector(spec.cv_board())
    corners, ids, _, _ = det.detectBoard(page.image)
    assert ids is not None and len(ids) == (5 - 1) * (7 - 1)
    c = corners.reshape(-1, 2)[np.argsort(ids.ravel())].reshape(6, 4, 2)
    pitch = np.concatenate([np.linalg.norm(np.diff(c, axis=0), axis=2).ravel(),
                            np.linalg.norm(np.diff(c, axis=1), axis=2).ravel()]) / PX_PER_MM
    assert pitch.mean() == pytest.approx(35.0, abs=0.05) and np.abs(pitch - 35).max() < 0.6


def test_what_does_not_fit_is_refused():
    with pytest.raises(ConfigError, match="does not fit on a4"):
        board_page(BoardSpec(kind="charuco", columns=5, rows=7, square_m=0.16, marker_m=0.12), "a4", DPI)
    with pytest.raises(ConfigError, match=r"marker of head does not fit on letter.*--paper"):
        marker_pages(["head"], [3], [0.25], paper="letter", dpi=DPI)
    with pytest.raises(ConfigError, match="paper 'b5' is unknown"):
        paper_size("b5")
    assert paper_size("500x700") == (500.0, 700.0)


def test_pdf_and_png_carry_the_physical_size():
    pages = marker_pages(["l_hand"], [6], [0.10], paper="a4", dpi=DPI) * 2
    pdf = pdf_bytes(pages)
    assert pdf.startswith(b"%PDF-1.4") and pdf.rstrip().endswith(b"%%EOF")
    # every xref offset points at its object; the page box is A4 in points; the image is the raster
    xref = int(re.search(rb"startxref\n(\d+)", pdf).group(1))
    n = int(re.search(rb"xref\n0 (\d+)", pdf[xref:]).group(1))
    offsets = [int(x) for x in re.findall(rb"(\d{10}) 00000 n", pdf[xref:])]
    assert len(offsets) == n - 1 and all(pdf[o:].startswith(b"%d 0 obj" % (i + 1)) for i, o in enumerate(offsets))
    boxes = re.findall(rb"/MediaBox \[0 0 ([\d.]+) ([\d.]+)\]", pdf)
    assert len(boxes) == 2 and all(abs(float(w) - 595.2756) < 1e-3 and abs(float(h) - 841.8898) < 1e-3
                                   for w, h in boxes)
    m = re.search(rb"/Width (\d+) /Height (\d+) .*?/Length (\d+) >>\nstream\n", pdf)
    raw = zlib.decompress(pdf[m.end():m.end() + int(m.group(3))])
    img = np.frombuffer(raw, np.uint8).reshape(int(m.group(2)), int(m.group(1)))
    np.testing.assert_array_equal(img, pages[0].image)
    png = png_bytes(pages[0])
    k = png.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", png[k + 4:k + 13])
    assert (ppm_x, ppm_y, unit) == (round(DPI / 0.0254),) * 2 + (1,)
    assert struct.unpack(">I", png[k + 13:k + 17])[0] == zlib.crc32(png[k:k + 13])
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE), pages[0].image)


def test_markers_command(tmp_path):
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "markers", "--out", str(tmp_path / "s.png"), "--dpi",
                        "60", "--paper", "a3"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    files = sorted(tmp_path.glob("s*.png"))
    assert len(files) >= 2 and "--square-m 0.035 --marker-m 0.026" in r.stdout and "100 %" in r.stdout
    r = subprocess.run([sys.executable, "-m", "streamer.cli", "markers", "--out", str(tmp_path / "s.svg")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("error: --out") and "Traceback" not in r.stderr

"""Page rasters → files a printer takes at true size: a PDF (one grey image per page, placed at
the paper's size in points) or PNG (``pHYs`` chunk = the rendering's dots per metre).

Only the standard library and OpenCV: the PDF is written object by object (catalog, pages,
one page + content stream + Flate-compressed DeviceGray image each, xref table)."""
from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

PT_PER_MM = 72.0 / 25.4


class PageLike(Protocol):
    image: np.ndarray                 # (H, W) uint8 grey
    size_mm: tuple[float, float]      # paper width, height
    dpi: float


def pdf_bytes(pages: Sequence[PageLike], title: str = "streamer") -> bytes:
    """A PDF of ``pages``, each page the paper's size, its raster stretched over the whole page."""
    objs: list[bytes] = []

    def add(body: bytes) -> int:
        objs.append(body)
        return len(objs)

    catalog = add(b"")                                   # filled in once the page ids are known
    pages_id = add(b"")
    kids = []
    for k, p in enumerate(pages):
        h, w = p.image.shape
        data = zlib.compress(np.ascontiguousarray(p.image, np.uint8).tobytes(), 6)
        img = add(b"<< /Type /XObject /Subtype /Image /Width %d /Height %d /ColorSpace /DeviceGray "
                  b"/BitsPerComponent 8 /Filter /FlateDecode /Length %d >>\nstream\n" % (w, h, len(data))
                  + data + b"\nendstream")
        wpt, hpt = p.size_mm[0] * PT_PER_MM, p.size_mm[1] * PT_PER_MM
        content = b"q %.4f 0 0 %.4f 0 0 cm /Im%d Do Q" % (wpt, hpt, k)
        cid = add(b"<< /Length %d >>\nstream\n" % len(content) + content + b"\nendstream")
        kids.append(add(b"<< /Type /Page /Parent %d 0 R /MediaBox [0 0 %.4f %.4f] /Resources << /XObject << /Im%d "
                        b"%d 0 R >> >> /Contents %d 0 R >>" % (pages_id, wpt, hpt, k, img, cid)))
    objs[catalog - 1] = b"<< /Type /Catalog /Pages %d 0 R >>" % pages_id
    objs[pages_id - 1] = (b"<< /Type /Pages /Kids [" + b" ".join(b"%d 0 R" % i for i in kids)
                          + b"] /Count %d >>" % len(kids))
    info = add(b"<< /Title (" + title.encode("latin-1", "replace").replace(b"(", b"[").replace(b")", b"]")
               + b") /Producer (streamer) >>")
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objs, 1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % i + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(objs) + 1)
    out += b"".join(b"%010d 00000 n \n" % o for o in offsets)
    out += b"trailer\n<< /Size %d /Root %d 0 R /Info %d 0 R >>\nstartxref\n%d\n%%%%EOF\n" % (
        len(objs) + 1, catalog, info, xref)
    return bytes(out)


def png_bytes(page: PageLike) -> bytes:
    """A PNG of the page whose pHYs chunk tells a printer its true size."""
    ok, buf = cv2.imencode(".png", page.image)
    if not ok:
        raise ValueError("PNG encoding failed")
    png = buf.tobytes()
    ppm = int(round(page.dpi / 0.0254))
    data = struct.pack(">IIB", ppm, ppm, 1)                       # pixels per metre, unit = metre
    chunk = struct.pack(">I", len(data)) + b"pHYs" + data + struct.pack(">I", zlib.crc32(b"pHYs" + data))
    end_ihdr = 8 + 8 + 13 + 4                                      # signature + IHDR (length, type, 13, crc)
    return png[:end_ihdr] + chunk + png[end_ihdr:]


def write_pages(path: str | Path, pages: Sequence[PageLike], title: str = "streamer") -> list[Path]:
    """Write ``pages`` to ``path`` (.pdf: one file; .png: one file per page, ``NAME-2.png`` … after
    the first). Returns the files written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".pdf":
        path.write_bytes(pdf_bytes(pages, title))
        return [path]
    out = []
    for k, p in enumerate(pages):
        f = path if k == 0 else path.with_name(f"{path.stem}-{k + 1}{path.suffix}")
        f.write_bytes(png_bytes(p))
        out.append(f)
    return out
